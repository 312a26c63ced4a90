//! The session loop on the simulated patient: episodes and rests, the safety gate between the
//! controller and the rig, fine-tuning between episodes, and Stop on every way out. (The same loop
//! against the emulated RehaStim and IMU is tested in tests/hardware_session.rs.)

#![allow(clippy::unwrap_used)] // test helpers outside #[test] functions
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use stimloop::closed_loop::Clock;
use stimloop::closed_loop::rig::{ElbowSample, Rig, RigFault};
use stimloop::closed_loop::simulated::SimulatedRig;
use stimloop::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use stimloop::profile::Profile;
use stimloop::safety::{SafetyEvent, StopReason};
use stimloop::session::clock::Pace;
use stimloop::session::events::{EndReason, SessionEvent, StepSample};
use stimloop::session::review::Recording;
use stimloop::session::runner::{
    ControllerChoice, RigChoice, SessionConfig, SessionError, SessionHandle, TaskChoice,
};
use stimloop::task::builtin::TaskName;
use stimloop::units::Stimulus;
use stimloop::units::{MuscleGroup, Plant};

fn config(episodes: usize, episode_s: f64, rest_s: f64) -> SessionConfig {
    let mut c = SessionConfig::new(
        Profile::demo(),
        ControllerChoice::Pid,
        TaskChoice::Builtin(TaskName::Random),
    );
    c.episodes = episodes;
    c.episode_s = episode_s;
    c.rest_s = rest_s;
    c.pace = Pace::AsFastAsPossible;
    c
}

fn steps(events: &[SessionEvent]) -> Vec<&StepSample> {
    events.iter().filter_map(SessionEvent::step).collect()
}

fn ended(events: &[SessionEvent]) -> &EndReason {
    match events.last() {
        Some(SessionEvent::Ended { reason, .. }) => reason,
        other => panic!("the last event is not Ended: {other:?}"),
    }
}

/// Every step's levels stay within the profile, and rise at most `max_rise_per_step` above the
/// level last delivered, which is 0 after any time with stimulation off (episode start, rest,
/// pause): the ramp starts from 0 again.
fn assert_ramps_from_zero(events: &[SessionEvent]) {
    let limits = Profile::demo().limits;
    let mut previous = 0u8;
    for e in events {
        match e {
            SessionEvent::EpisodeStarted { .. }
            | SessionEvent::RestStarted { .. }
            | SessionEvent::Paused { .. }
            | SessionEvent::Resumed { .. } => previous = 0,
            SessionEvent::Step(s) => {
                let level = s.levels[0].get();
                assert!(level <= limits.max_level);
                assert!(
                    level <= previous + limits.max_rise_per_step,
                    "at {:.1} s: {previous} -> {level}",
                    s.time_s
                );
                previous = level;
            }
            _ => {}
        }
    }
}

/// What a rig was asked to do, and faults to inject into a real simulated rig.
#[derive(Default)]
struct Script {
    calls: Vec<String>,
    fail_apply_at: Option<usize>,
    panic_apply_at: Option<usize>,
    silent_after: Option<usize>,
    /// Before the step with this many applies done, the session thread stalls this long.
    stall_at: Option<(usize, Duration)>,
    /// When each apply happened.
    applied_at: Vec<Instant>,
    /// How long preparing stimulation takes (a stimulator's Init round trip).
    slow_start: Option<Duration>,
}

struct Watched {
    inner: SimulatedRig,
    script: Arc<Mutex<Script>>,
    applied: usize,
}

fn watched(script: Script) -> (Box<dyn Rig>, Arc<Mutex<Script>>) {
    let script = Arc::new(Mutex::new(script));
    let patient = SimulatedPatient::new(
        Plant::VerticalArm,
        PatientParams::typical(),
        rest_angle(Plant::VerticalArm),
        true,
    );
    let rig = Watched {
        inner: SimulatedRig::new(patient, Clock::Wall),
        script: script.clone(),
        applied: 0,
    };
    (Box::new(rig), script)
}

impl Rig for Watched {
    fn channels(&self) -> &[MuscleGroup] {
        self.inner.channels()
    }
    fn start(&mut self) -> Result<(), RigFault> {
        let slow = self.script.lock().unwrap().slow_start;
        if let Some(how_long) = slow {
            std::thread::sleep(how_long);
        }
        self.script.lock().unwrap().calls.push("start".into());
        self.inner.start()
    }
    fn sample(&mut self) -> Option<ElbowSample> {
        let stall = self.script.lock().unwrap().stall_at;
        if let Some((_, how_long)) = stall.filter(|(at, _)| *at == self.applied) {
            self.script.lock().unwrap().stall_at = None;
            std::thread::sleep(how_long);
        }
        let silent_after = self.script.lock().unwrap().silent_after;
        let mut s = self.inner.sample()?;
        if let Some(n) = silent_after.filter(|n| self.applied >= *n) {
            // The sensor went silent: its newest sample ages one control period per step.
            let stale_steps = (self.applied - n + 1) as u32;
            s.received -= Duration::from_millis(100) * stale_steps;
        }
        Some(s)
    }
    fn use_clock(&mut self, clock: &Clock) {
        self.inner.use_clock(clock);
    }
    fn apply(&mut self, pulses: &[Stimulus], period_s: f64) -> Result<(), RigFault> {
        let (fail, panic) = {
            let mut s = self.script.lock().unwrap();
            s.calls.push("apply".into());
            s.applied_at.push(Instant::now());
            (s.fail_apply_at, s.panic_apply_at)
        };
        if fail == Some(self.applied) {
            return Err(RigFault::Link("no acknowledgement within 50 ms".into()));
        }
        if panic == Some(self.applied) {
            panic!("injected panic in the rig");
        }
        self.applied += 1;
        self.inner.apply(pulses, period_s)
    }
    fn idle(&mut self, period_s: f64) {
        self.inner.idle(period_s);
    }
    fn stop(&mut self) -> Result<(), RigFault> {
        self.script.lock().unwrap().calls.push("stop".into());
        self.inner.stop()
    }
    fn true_fatigue(&self) -> Option<Vec<f64>> {
        self.inner.true_fatigue()
    }
}

fn run(
    config: SessionConfig,
    rig: RigChoice,
) -> (Vec<SessionEvent>, Result<EndReason, SessionError>) {
    let session = SessionHandle::spawn(config, rig, || {}).unwrap();
    let events: Vec<SessionEvent> = session.events().iter().collect();
    let outcome = session.join().map(|o| o.reason);
    (events, outcome)
}

#[test]
fn a_pid_session_runs_episodes_and_rests_within_the_profile() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(2, 20.0, 5.0);
    c.record = Some(dir.path().join("simulated.mcap"));
    let (events, outcome) = run(
        c,
        RigChoice::Simulated {
            patient: PatientParams::typical().into(),
        },
    );
    assert_eq!(outcome.unwrap(), EndReason::Completed);
    // The recording reads back as exactly the events published.
    let recorded = Recording::open(&dir.path().join("simulated.mcap")).unwrap();
    assert_eq!(recorded.events, events);
    assert!(recorded.info.simulated);
    assert!(matches!(events[0], SessionEvent::Started(_)));
    let kinds: Vec<&str> = events
        .iter()
        .filter_map(|e| match e {
            SessionEvent::EpisodeStarted { .. } => Some("episode"),
            SessionEvent::EpisodeEnded { .. } => Some("end"),
            SessionEvent::RestStarted { .. } => Some("rest"),
            _ => None,
        })
        .collect();
    assert_eq!(kinds, ["episode", "end", "rest", "episode", "end"]);
    let steps = steps(&events);
    assert_eq!(steps.len(), 400);
    // The second episode starts after 20 s of episode and 5 s of rest, in session time (whole
    // periods: the last step's pulses and the last rest period each last 100 ms).
    assert!(
        (steps[200].time_s - 25.0).abs() < 1e-6,
        "{}",
        steps[200].time_s
    );
    assert_ramps_from_zero(&events);
    let profile = Profile::demo();
    let allowed = profile.allowed_pulses(0);
    for s in &steps {
        let sent = s.intensities[0];
        let own = profile.intensity(0, s.levels[0]);
        match s.sublevels.first().copied().unwrap_or(0.0) {
            // A level's own pulse (or off).
            0.0 => assert_eq!(sent, own),
            // Pulse-width resolution: the level's current, a wider pulse the profile allows.
            _ => {
                let (sent, own) = (sent.expect("a pulse"), own.expect("a level"));
                assert_eq!(sent.current_ma, own.current_ma);
                assert!(sent.pulse_width_us > own.pulse_width_us);
                assert!(allowed.iter().any(|a| a.current_ma == sent.current_ma
                    && a.pulse_width_us.contains(&sent.pulse_width_us)));
            }
        }
        assert!(s.true_fatigue.is_some() && s.estimated_fatigue.is_none());
    }
    assert!(
        steps.iter().any(|s| s.sublevels.iter().any(|&f| f > 0.0)),
        "the demo profile delivers between levels"
    );
    let max_angle = steps.iter().map(|s| s.angle_deg).fold(0.0, f64::max);
    assert!(max_angle > 40.0, "the arm hardly moved: {max_angle}");
    let metrics: Vec<f64> = events
        .iter()
        .filter_map(|e| match e {
            SessionEvent::EpisodeEnded { metrics, .. } => Some(metrics.rmse_deg),
            _ => None,
        })
        .collect();
    assert!(metrics.iter().all(|r| *r < 25.0), "{metrics:?}");
}

#[test]
fn the_emergency_stop_ends_stimulation_at_once_from_another_thread() {
    let (rig, script) = watched(Script::default());
    let mut c = config(1, 60.0, 0.0);
    c.pace = Pace::RealTime;
    let session = SessionHandle::spawn(c, RigChoice::Other(rig), || {}).unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    let pressed = Instant::now();
    let estop = session.emergency_stop();
    std::thread::spawn(move || estop.press()).join().unwrap();
    let events: Vec<SessionEvent> = session.events().iter().collect();
    assert!(pressed.elapsed() < Duration::from_millis(200));
    assert_eq!(
        *ended(&events),
        EndReason::Safety(StopReason::EmergencyStop.to_string())
    );
    assert!(events.iter().any(|e| matches!(
        e,
        SessionEvent::Safety {
            event: SafetyEvent::Stopped(StopReason::EmergencyStop),
            ..
        }
    )));
    let calls = script.lock().unwrap().calls.clone();
    assert_eq!(calls.last().map(String::as_str), Some("stop"));
    let applies = calls.iter().filter(|c| *c == "apply").count();
    assert!((8..=12).contains(&applies), "{applies} steps in ~1 s");
    session.join().unwrap();
}

#[test]
fn a_stimulator_fault_stops_and_is_reported() {
    let (rig, script) = watched(Script {
        fail_apply_at: Some(30),
        ..Script::default()
    });
    let (events, outcome) = run(config(1, 20.0, 0.0), RigChoice::Other(rig));
    let reason = outcome.unwrap();
    assert!(
        matches!(&reason, EndReason::Rig(RigFault::Link(why)) if why.contains("no acknowledgement")),
        "{reason:?}"
    );
    assert_eq!(steps(&events).len(), 30);
    assert!(events.iter().any(|e| matches!(
        e,
        SessionEvent::Safety {
            event: SafetyEvent::Stopped(StopReason::StimulatorLink(_)),
            ..
        }
    )));
    assert_eq!(script.lock().unwrap().calls.last().unwrap(), "stop");
}

#[test]
fn a_silent_sensor_stops_within_the_watchdog_time() {
    let (rig, script) = watched(Script {
        silent_after: Some(20),
        ..Script::default()
    });
    let (events, outcome) = run(config(1, 20.0, 0.0), RigChoice::Other(rig));
    let reason = outcome.unwrap();
    assert!(matches!(&reason, EndReason::Safety(why) if why.contains("no fresh sensor sample")));
    // Ages 100, 200, 300 ms pass; 400 ms trips the 300 ms watchdog before a 24th pulse.
    assert_eq!(steps(&events).len(), 23);
    assert_eq!(script.lock().unwrap().calls.last().unwrap(), "stop");
}

#[test]
fn a_panic_on_the_session_thread_still_stops_the_rig() {
    let (rig, script) = watched(Script {
        panic_apply_at: Some(10),
        ..Script::default()
    });
    let (_events, outcome) = run(config(1, 20.0, 0.0), RigChoice::Other(rig));
    assert!(matches!(outcome, Err(SessionError::Thread(_))));
    assert_eq!(script.lock().unwrap().calls.last().unwrap(), "stop");
}

#[test]
fn pause_turns_stimulation_off_and_resume_goes_on() {
    let (rig, script) = watched(Script::default());
    let mut c = config(1, 1.0, 0.0);
    c.pace = Pace::RealTime;
    let session = SessionHandle::spawn(c, RigChoice::Other(rig), || {}).unwrap();
    std::thread::sleep(Duration::from_millis(350));
    session.pause();
    std::thread::sleep(Duration::from_millis(400));
    let calls_while_paused = script.lock().unwrap().calls.clone();
    session.resume();
    let events: Vec<SessionEvent> = session.events().iter().collect();
    assert_eq!(*ended(&events), EndReason::Completed);
    assert_eq!(steps(&events).len(), 10);
    // After the pause the gate ramps from 0 again.
    assert_ramps_from_zero(&events);
    // Paused: Stop was sent and nothing applied after it.
    let last_stop = calls_while_paused
        .iter()
        .rposition(|c| c == "stop")
        .unwrap();
    assert!(calls_while_paused[last_stop..].iter().all(|c| c == "stop"));
    let calls = script.lock().unwrap().calls.clone();
    assert_eq!(calls[last_stop + 1], "start", "{calls:?}");
    assert!(
        events
            .iter()
            .any(|e| matches!(e, SessionEvent::Paused { .. }))
    );
    assert!(
        events
            .iter()
            .any(|e| matches!(e, SessionEvent::Resumed { .. }))
    );
    session.join().unwrap();
}

#[test]
fn the_learning_controller_fine_tunes_between_episodes() {
    let policy = std::path::PathBuf::from("assets/pretrained/vertical-arm");
    let session_with = |fine_tune: bool| {
        let mut c = config(2, 10.0, 2.0);
        c.controller = ControllerChoice::Rl {
            policy: policy.clone(),
        };
        c.task = TaskChoice::Builtin(TaskName::Periodic);
        c.fine_tune = fine_tune;
        run(
            c,
            RigChoice::Simulated {
                patient: PatientParams::typical().into(),
            },
        )
    };
    let (tuned, outcome) = session_with(true);
    assert_eq!(outcome.unwrap(), EndReason::Completed);
    let (fixed, _) = session_with(false);
    let learner: Vec<_> = tuned
        .iter()
        .filter_map(|e| match e {
            SessionEvent::Learner { update, .. } => Some(update.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(learner.len(), 1);
    assert_eq!(learner[0].after_episode, 0);
    assert!(
        learner[0].transitions > 0 && learner[0].model_loss.is_finite(),
        "{:?}",
        learner[0]
    );
    // The learner event comes between the rest and the second episode.
    let at = |pred: &dyn Fn(&SessionEvent) -> bool| tuned.iter().position(pred).unwrap();
    let learned = at(&|e| matches!(e, SessionEvent::Learner { .. }));
    let second = at(&|e| matches!(e, SessionEvent::EpisodeStarted { episode: 1, .. }));
    assert!(learned < second);
    // The round was judged on the twin fitted to the first episode, which reproduces it: a
    // candidate is kept only where it did better there.
    let round = &learner[0];
    assert!(
        round.current_twin_rmse_deg.is_finite() && round.candidate_twin_rmse_deg.is_finite(),
        "{round:?}"
    );
    // (Kept also needs the rerun to finish without a gate stop and away from the top level.)
    assert!(round.trusted, "{round:?}");
    // The round names the twin it judged on: a patient the simulator takes.
    let twin = round.twin.expect("the round's twin");
    assert_eq!(
        stimloop::model::patient::PatientSpec::from(twin).problem(),
        None
    );
    assert!(
        !round.accepted || round.candidate_twin_rmse_deg < round.current_twin_rmse_deg,
        "{round:?}"
    );
    // Same patient, same targets: the first episodes match; the second ones differ exactly
    // when the candidate was kept (a rejected one leaves every weight as it was).
    let (a, b) = (steps(&tuned), steps(&fixed));
    assert_eq!(
        a[..100].iter().map(|s| &s.action).collect::<Vec<_>>(),
        b[..100].iter().map(|s| &s.action).collect::<Vec<_>>()
    );
    let later = |s: &[&StepSample]| {
        s[100..]
            .iter()
            .map(|s| s.action.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(later(&a) != later(&b), round.accepted, "{round:?}");
    // Review tells which version ran each episode: the second ran the kept candidate, if any.
    let versions = stimloop::session::policy_version::PolicyVersions::of(&tuned);
    assert_eq!(versions.of_episode(0).unwrap().to_string(), "as loaded");
    assert_eq!(
        versions.of_episode(1).unwrap().number,
        usize::from(round.accepted)
    );
    assert_eq!(
        stimloop::session::view::SessionView::from_events(&tuned).policy_versions,
        versions
    );
    // The patient starts rested: the first episode shows the known-start estimate where its
    // calibration for rested starts trusts it (the general one never does). The hidden state is
    // published.
    let calibration = stimloop::control::rl::fatigue_estimate::Calibration::load(&policy)
        .unwrap()
        .unwrap();
    let rested = calibration.rested.as_deref().unwrap();
    let first: Vec<_> = a.iter().filter(|s| s.episode == 0).collect();
    assert!(
        first
            .iter()
            .enumerate()
            .all(|(k, s)| s.estimated_fatigue.is_some()
                == rested.trusted(k as f64 * stimloop::units::CONTROL_PERIOD_S))
    );
    assert!(first.iter().any(|s| s.estimated_fatigue.is_some()));
    assert!(
        a.iter()
            .all(|s| s.hidden.as_ref().is_some_and(|h| h.len() == 20))
    );
}

/// A policy with a fatigue head and a calibration: the session withholds the estimate until the
/// episode time the calibration trusts it from, in every episode (the GRU starts each one
/// afresh), and says so in its info.
#[test]
fn the_fatigue_estimate_is_withheld_until_the_calibrated_time() {
    use stimloop::control::rl::agent::Agent;
    use stimloop::control::rl::config::RlConfig;
    use stimloop::control::rl::fatigue_estimate::Calibration;
    let dir = tempfile::tempdir().unwrap();
    let agent = Agent::new(Plant::VerticalArm, RlConfig::default()).unwrap();
    agent.save(dir.path()).unwrap();
    assert!(
        Agent::load(dir.path(), None).unwrap().has_fatigue_head(),
        "the head is saved and loaded"
    );
    Calibration {
        trusted_after_s: Some(0.5),
        trusted_until_s: None,
        tolerance: 0.05,
        measured_s: 180.0,
        mae: 0.05,
        mae_fresh: 0.05,
        mae_trusted: 0.03,
        r_squared: vec![0.9],
        patients: 2,
        seed: 0,
        delivery: None,
        bins: vec![],
        rested: None,
        carried: None,
        in_sessions: None,
    }
    .save(dir.path())
    .unwrap();
    let mut c = config(2, 5.0, 1.0);
    c.controller = ControllerChoice::Rl {
        policy: dir.path().to_owned(),
    };
    let (events, _) = run(
        c,
        RigChoice::Simulated {
            patient: PatientParams::typical().into(),
        },
    );
    let Some(SessionEvent::Started(info)) = events.first() else {
        panic!("{events:?}")
    };
    assert_eq!(info.fatigue_estimate_after_s, Some(0.5));
    let mut started_s = 0.0;
    let (mut shown, mut withheld) = (0, 0);
    for e in &events {
        match e {
            SessionEvent::EpisodeStarted { time_s, .. } => started_s = *time_s,
            SessionEvent::Step(s) => {
                let trusted = s.time_s - started_s >= 0.5 - 1e-9;
                assert_eq!(s.estimated_fatigue.is_some(), trusted, "at {}", s.time_s);
                shown += usize::from(trusted);
                withheld += usize::from(!trusted);
            }
            _ => {}
        }
    }
    // An untrained policy: the gate may stop it early, but not within 0.5 s.
    assert!(
        shown > 0 && withheld >= 5,
        "shown {shown}, withheld {withheld}: {:?}",
        events.last()
    );
}

#[test]
fn a_profile_that_does_not_fit_the_rig_is_refused() {
    let mut c = config(1, 10.0, 0.0);
    c.profile.limits.max_level = 0;
    let err = SessionHandle::spawn(
        c,
        RigChoice::Simulated {
            patient: PatientParams::typical().into(),
        },
        || {},
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("max_level"), "{err}");
}

#[test]
fn after_every_rest_the_ramp_starts_from_zero() {
    // The periodic task asks for high levels at each episode's end and start: without the ramp
    // restarting, the first pulse after a rest jumped from 0 to the level before it.
    let mut c = config(3, 9.0, 5.0);
    c.task = TaskChoice::Builtin(TaskName::Periodic);
    let (events, outcome) = run(
        c,
        RigChoice::Simulated {
            patient: PatientParams::typical().into(),
        },
    );
    assert_eq!(outcome.unwrap(), EndReason::Completed);
    assert_ramps_from_zero(&events);
    // The case that matters happened: an episode ended above one rise of the ramp.
    let max_rise = Profile::demo().limits.max_rise_per_step;
    let ends: Vec<u8> = events
        .windows(2)
        .filter_map(|w| match w {
            [SessionEvent::Step(s), SessionEvent::EpisodeEnded { .. }] => Some(s.levels[0].get()),
            _ => None,
        })
        .collect();
    assert!(ends.iter().any(|&l| l > max_rise), "{ends:?}");
    // Limits applied as designed are counted per episode, not reported one by one.
    assert!(!events.iter().any(|e| matches!(
        e,
        SessionEvent::Safety {
            event: SafetyEvent::Limited { .. },
            ..
        }
    )));
    let rises: Vec<u32> = events
        .iter()
        .filter_map(|e| match e {
            SessionEvent::EpisodeEnded { limits, .. } => Some(limits.rise),
            _ => None,
        })
        .collect();
    assert_eq!(rises.len(), 3);
    assert!(rises.iter().all(|&r| r > 0), "{rises:?}");
}

const DEMO_POLICY: &str = "assets/pretrained/vertical-arm-demo";

/// Two 10 s periodic episodes, 2 s apart, of the shipped demo policy (weights fixed).
fn demo_policy_periodic() -> SessionConfig {
    let mut c = config(2, 10.0, 2.0);
    c.controller = ControllerChoice::Rl {
        policy: DEMO_POLICY.into(),
    };
    c.fine_tune = false;
    c.task = TaskChoice::Builtin(TaskName::Periodic);
    c
}

/// Runs a session on the typical simulated patient; it must complete.
fn run_to_completion(c: SessionConfig) -> Vec<SessionEvent> {
    let (events, outcome) = run(
        c,
        RigChoice::Simulated {
            patient: PatientParams::typical().into(),
        },
    );
    assert_eq!(
        outcome.unwrap(),
        EndReason::Completed,
        "{:?}",
        events.last()
    );
    events
}

#[test]
fn rests_restart_the_continuous_stimulation_timer() {
    // The demo policy holds the arm up (stimulation on) through two 10 s episodes with only a 2 s
    // rest between: 20 s against a 15 s limit that no episode reaches by itself. (The same as
    // two 180 s episodes against the demo's 190 s, only shorter.)
    let mut c = demo_policy_periodic();
    c.profile.limits.max_continuous_stimulation_s = 15.0;
    let events = run_to_completion(c);
    // Counted over the episodes alone, as if the rest were not there, stimulation stayed on
    // longer than the limit: a timer that survived the rest would have stopped the session.
    let (mut run, mut longest) = (0usize, 0usize);
    for s in steps(&events) {
        run = if !s.levels[0].is_off() { run + 1 } else { 0 };
        longest = longest.max(run);
    }
    assert!(
        longest > 150,
        "longest run {longest} steps: the test would not show the fault"
    );
}

#[test]
fn a_late_step_is_skipped_not_caught_up() {
    let (rig, script) = watched(Script {
        stall_at: Some((10, Duration::from_millis(450))),
        ..Script::default()
    });
    let mut c = config(1, 3.0, 0.0);
    c.pace = Pace::RealTime;
    let (events, outcome) = run(c, RigChoice::Other(rig));
    assert_eq!(outcome.unwrap(), EndReason::Completed);
    let applied = script.lock().unwrap().applied_at.clone();
    // No step runs back to back to make up for the late one (catching up fired them within a
    // millisecond of each other): every gap is about a period, so each rise of
    // max_rise_per_step takes about 100 ms of wall time.
    let gaps: Vec<Duration> = applied.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(
        gaps.iter().all(|g| *g > Duration::from_millis(25)),
        "{gaps:?}"
    );
    assert!(gaps.iter().any(|g| *g > Duration::from_millis(400)));
    let Some(SessionEvent::Ended { timing, .. }) = events.last() else {
        panic!("no end")
    };
    assert!(
        (3..=5).contains(&timing.missed_ticks),
        "{} deadlines missed",
        timing.missed_ticks
    );
    assert_ramps_from_zero(&events);
}

/// The deadlines of an episode start once the stimulator is ready: a slow Init is not counted as
/// the first step's lateness (jitter), and the first step still comes at once after it.
#[test]
fn a_slow_start_is_not_the_first_steps_jitter() {
    let (rig, script) = watched(Script {
        slow_start: Some(Duration::from_millis(60)),
        ..Script::default()
    });
    let mut config = config(1, 1.0, 0.0);
    config.pace = Pace::RealTime;
    let (events, outcome) = run(config, RigChoice::Other(rig));
    assert_eq!(outcome.unwrap(), EndReason::Completed);
    let steps = steps(&events);
    assert_eq!(steps.len(), 10);
    // Under 30 ms: not the 60 ms start (a start longer than a period would instead be counted
    // as a missed deadline).
    assert!(
        steps[0].jitter_us < 30_000,
        "first step {} us late after a 60 ms start",
        steps[0].jitter_us
    );
    let Some(SessionEvent::Ended { timing, .. }) = events.last() else {
        panic!("no end")
    };
    assert_eq!(timing.missed_ticks, 0);
    assert!(
        script
            .lock()
            .unwrap()
            .calls
            .first()
            .is_some_and(|c| c == "start")
    );
}

/// A session records the version of its profile that the history beside it holds; session
/// info written before versions were kept (no `profile_version` key) still reads, as None.
#[test]
fn a_recorded_session_carries_its_profile_version() {
    use stimloop::profile::history;
    use stimloop::session::events::SessionInfo;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("demo.toml");
    Profile::demo().save(&path).unwrap();
    assert_eq!(history::version_of(&path, &Profile::demo()).unwrap(), None);
    let mut changed = Profile::demo();
    changed.limits.max_level = 16;
    let saved = history::save(
        &changed,
        &path,
        Some("lower cap"),
        std::time::SystemTime::now(),
    );
    assert_eq!(saved.unwrap(), 2, "version 1 is the profile as found");

    let mut c = config(1, 2.0, 0.0);
    c.profile = changed.clone();
    c.profile_version = history::version_of(&path, &changed).unwrap();
    c.record = Some(dir.path().join("s.mcap"));
    let (events, outcome) = run(
        c,
        RigChoice::Simulated {
            patient: PatientParams::typical().into(),
        },
    );
    assert_eq!(outcome.unwrap(), EndReason::Completed);
    let Some(SessionEvent::Started(published)) = events.first() else {
        panic!("{events:?}")
    };
    assert_eq!(published.profile_version, Some(2));
    let recorded = Recording::open(&dir.path().join("s.mcap")).unwrap();
    assert_eq!(recorded.info.profile_version, Some(2));
    assert_eq!(recorded.info.profile, changed);

    let mut before = serde_json::to_value(&recorded.info).unwrap();
    assert!(before["profile_version"] == 2);
    before.as_object_mut().unwrap().remove("profile_version");
    let before: SessionInfo = serde_json::from_value(before).unwrap();
    assert_eq!(before.profile_version, None);
    assert_eq!(
        SessionInfo {
            profile_version: Some(2),
            ..before
        },
        recorded.info
    );
}

/// `fatigue-probe --sessions` scores what whole sessions show: a rested patient's estimate is
/// shown from the first step (the demo policy's calibration for a rested start trusts it from
/// 0 s) and carried into the next episode; a patient not said to be rested is shown none (its
/// general estimate is never trusted, so no later start is known either).
#[test]
fn whole_sessions_score_the_estimate_they_show() {
    use stimloop::control::rl::fatigue_estimate::Calibration;
    use stimloop::session::fatigue_shown;
    let calibration = Calibration::load(std::path::Path::new(DEMO_POLICY))
        .unwrap()
        .unwrap();
    let (rested, carried) = (
        calibration.rested.as_deref().unwrap(),
        calibration.carried.as_deref().unwrap(),
    );
    assert!(rested.trusted(0.0) && carried.trusted(0.0) && carried.trusted(19.9));
    assert_eq!(calibration.trusted_after_s, None);
    let mut profile = Profile::load("profiles/demo.toml".as_ref()).unwrap();
    (profile.controller.episodes, profile.controller.episode_s) = (2, 20.0);
    profile.controller.rest_s = 5.0;
    let shown = fatigue_shown::measure(DEMO_POLICY.as_ref(), &profile, 2, 11).unwrap();
    assert_eq!((shown.sessions, shown.episodes.len()), (2, 2));
    for e in &shown.episodes {
        assert_eq!((e.rested.sessions, e.fatigued.sessions), (1, 1));
        assert_eq!(e.rested.shown_share, 1.0, "episode {}", e.episode);
        assert!(e.rested.mae <= rested.tolerance, "{e:?}");
        assert_eq!(e.fatigued.shown_share, 0.0, "episode {}", e.episode);
        assert!(e.fatigued.mae.is_nan());
    }
    assert!(
        (shown.shown_share - 0.5).abs() < 1e-9,
        "{}",
        shown.shown_share
    );
}

/// The demo policy knows what a rested patient starts from: its known-start estimate is shown
/// from the time its calibration for rested patients trusts it, close to the truth; the next
/// episode starts from the estimate the last one ended on, shown as its calibration for carried
/// starts says. Not rested, only the general estimate's calibration counts.
#[test]
fn a_rested_patients_fatigue_estimate_starts_from_none() {
    use stimloop::control::rl::fatigue_estimate::Calibration;
    let calibration = Calibration::load(std::path::Path::new(DEMO_POLICY))
        .unwrap()
        .unwrap();
    let rested = calibration
        .rested
        .as_deref()
        .expect("a known-start calibration");
    let carried = calibration
        .carried
        .as_deref()
        .expect("a known-start calibration");
    for rested_at_start in [true, false] {
        let mut c = demo_policy_periodic();
        c.rested_at_start = rested_at_start;
        let events = run_to_completion(c);
        let Some(SessionEvent::Started(info)) = events.first() else {
            panic!("{events:?}")
        };
        let first = if rested_at_start {
            rested
        } else {
            &calibration
        };
        let earliest = [first.trusted_after_s, calibration.trusted_after_s]
            .into_iter()
            .flatten()
            .reduce(f64::min);
        assert_eq!(info.fatigue_estimate_after_s, earliest);
        let (mut started_s, mut episode) = (0.0, 0);
        let (mut shown, mut error) = ([0usize; 2], 0.0);
        // Whether the last episode ended with the estimate shown: the next one's start is known.
        let mut carried_over = false;
        let mut last_shown = false;
        for e in &events {
            match e {
                SessionEvent::EpisodeStarted { time_s, episode: k } => {
                    (started_s, episode) = (*time_s, *k);
                    carried_over = *k > 0 && last_shown;
                }
                SessionEvent::Step(s) => {
                    let t = s.time_s - started_s;
                    let known = match episode {
                        0 if rested_at_start => rested.trusted(t),
                        0 => false,
                        _ => carried_over && carried.trusted(t),
                    };
                    let expected = known || calibration.trusted(t);
                    assert_eq!(
                        s.estimated_fatigue.is_some(),
                        expected,
                        "episode {episode} at {t}"
                    );
                    if let (Some(estimate), Some(truth)) = (&s.estimated_fatigue, &s.true_fatigue) {
                        shown[episode] += 1;
                        error += (estimate[0] - truth[0]).abs();
                    }
                    last_shown = s.estimated_fatigue.is_some();
                }
                _ => {}
            }
        }
        if rested_at_start {
            assert!(shown[0] > 90, "shown {shown:?}: a rested start is known");
            let mean = error / (shown[0] + shown[1]) as f64;
            assert!(mean <= rested.tolerance, "mean |estimate - true| {mean}");
        } else {
            assert_eq!(
                shown[0], 0,
                "not rested, the general estimate is never trusted"
            );
        }
    }
}
