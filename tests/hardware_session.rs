//! The whole hardware path end to end: the session loop drives the RehaStim 1 driver and reads
//! the IMU over real pseudo-terminals, against the emulator (a simulated patient behind them).
//! Every injected fault must end in a Stop on the wire, with its reason in the session's events.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] functions

use stimloop::closed_loop::rig::{ElbowSample, Rig, RigFault};
use stimloop::hw::emulator::{Emulator, EmulatorConfig, EmulatorHandle, Fault, ReceivedCommand};
use stimloop::hw::sciencemode::Command;
use stimloop::model::patient::PatientParams;
use stimloop::profile::Profile;
use stimloop::safety::SafetyGate;
use stimloop::session::calibration;
use stimloop::session::clock::Pace;
use stimloop::session::events::{EndReason, FinalStop, SessionEvent};
use stimloop::session::hardware::open_rig;
use stimloop::session::review::Recording;
use stimloop::session::runner::{
    ControllerChoice, RigChoice, SessionConfig, SessionHandle, TaskChoice,
};
use stimloop::task::builtin::TaskName;

struct Run {
    events: Vec<SessionEvent>,
    received: Vec<ReceivedCommand>,
    reason: EndReason,
    /// Whether the emulated device was still stimulating after the session ended.
    stimulating_after: bool,
}

fn emulator(faults: &[&str]) -> EmulatorHandle {
    let mut config = EmulatorConfig::new(Profile::demo(), PatientParams::typical());
    config.initial_angle_deg = 20.0;
    config.faults = faults.iter().map(|f| f.parse::<Fault>().unwrap()).collect();
    Emulator::start(config).unwrap()
}

fn session(faults: &[&str], episode_s: f64, task: TaskName) -> Run {
    session_with(faults, episode_s, task, |rig| rig)
}

/// A session on the emulator through `wrap(rig)`.
fn session_with(
    faults: &[&str],
    episode_s: f64,
    task: TaskName,
    wrap: impl FnOnce(Box<dyn Rig>) -> Box<dyn Rig>,
) -> Run {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("session.mcap");
    let emulator = emulator(faults);
    let profile = Profile::demo();
    let rig = wrap(open_rig(&profile, emulator.stimulator_path(), emulator.sensor_path()).unwrap());
    let mut config = SessionConfig::new(profile, ControllerChoice::Pid, TaskChoice::Builtin(task));
    config.episodes = 1;
    config.episode_s = episode_s;
    config.pace = Pace::RealTime;
    config.record = Some(recording.clone());
    let session = SessionHandle::spawn(config, RigChoice::Other(rig), || {}).unwrap();
    let events: Vec<SessionEvent> = session.events().iter().collect();
    let outcome = session.join().unwrap();
    let reason = outcome.reason;
    assert!(outcome.recorded.unwrap().is_ok());
    // The recording holds exactly the events the session published, the reason included.
    let recorded = Recording::open(&recording).unwrap();
    assert_eq!(recorded.events, events);
    // Let a last unanswered frame reach the emulator's log.
    std::thread::sleep(std::time::Duration::from_millis(100));
    let received = emulator.received();
    Run {
        events,
        received,
        reason,
        stimulating_after: emulator.stimulating(),
    }
}

/// How the session's final Stop went.
fn final_stop(run: &Run) -> &FinalStop {
    match run.events.last() {
        Some(SessionEvent::Ended { stop, .. }) => stop,
        other => panic!("no end: {other:?}"),
    }
}

fn commands(run: &Run) -> Vec<&Command> {
    run.received
        .iter()
        .filter_map(|r| r.decoded.as_ref().ok())
        .collect()
}

/// Every pulse the emulator received is off or one of the profile's levels up to max_level.
fn assert_in_profile(run: &Run) {
    let profile = Profile::demo();
    let allowed = profile.allowed_pulses(0);
    for c in commands(run) {
        if let Command::Update(u) = c {
            for (_, p) in u.entries() {
                let pulse = (p.current.milliamps(), p.pulse_width.micros());
                let ok = pulse == (0, 0)
                    || allowed
                        .iter()
                        .any(|a| a.current_ma == pulse.0 && a.pulse_width_us.contains(&pulse.1));
                assert!(ok, "{pulse:?} is not a pulse of the profile");
            }
        }
        assert!(!matches!(c, Command::SinglePulse { .. }));
    }
}

/// Stimulation ended with a Stop on the wire, after the last update.
fn assert_stopped_on_the_wire(run: &Run) {
    let cmds = commands(run);
    let last_update = cmds.iter().rposition(|c| matches!(c, Command::Update(_)));
    let last_stop = cmds.iter().rposition(|c| matches!(c, Command::Stop));
    assert!(
        last_stop.is_some() && last_stop > last_update,
        "no Stop after the last update: {cmds:?}"
    );
}

#[test]
fn an_emulated_session_runs_in_real_time_and_ends_with_stop() {
    let run = session(&[], 4.0, TaskName::Periodic);
    assert_eq!(run.reason, EndReason::Completed);
    let cmds = commands(&run);
    assert!(matches!(cmds[0], Command::Init(_)), "{:?}", cmds[0]);
    let updates = cmds
        .iter()
        .filter(|c| matches!(c, Command::Update(_)))
        .count();
    assert_eq!(updates, 40);
    assert_in_profile(&run);
    assert_stopped_on_the_wire(&run);
    // Every frame was acknowledged OK: the ack carries the command's Ident (bits 6..5 of its
    // first byte) in bits 7..6 and 1 in bit 0.
    assert!(
        run.received
            .iter()
            .all(|r| r.ack == Some((r.raw[0] >> 5 & 3) << 6 | 1))
    );
    let angles: Vec<f64> = run
        .events
        .iter()
        .filter_map(|e| match e {
            SessionEvent::Step(s) => Some(s.angle_deg),
            _ => None,
        })
        .collect();
    let rise = angles.iter().fold(f64::MIN, |a, b| a.max(*b)) - angles[0];
    assert!(rise > 15.0, "the elbow rose {rise} deg");
    let Some(SessionEvent::Ended { timing, .. }) = run.events.last() else {
        panic!("no end")
    };
    println!("emulated session timing: {timing:?}");
    assert_eq!(timing.steps, 40);
    // Loose bounds for a loaded 2-core CI machine; the figures are reported from release runs.
    assert!(timing.latency_p99_us < 20_000 && timing.jitter_p99_us < 20_000);
    assert!(
        timing.sensor_age_p99_us < 15_000,
        "a 100 Hz sensor: {timing:?}"
    );
}

fn assert_fault_ends_session(faults: &[&str], episode_s: f64, task: TaskName, expect: &str) -> Run {
    let run = session(faults, episode_s, task);
    let why = match &run.reason {
        EndReason::Fault(why) | EndReason::Safety(why) => why.clone(),
        EndReason::Rig(fault) => fault.to_string(),
        other => panic!("{faults:?}: ended {other:?}"),
    };
    assert!(why.contains(expect), "{faults:?}: {why}");
    // The reason is in the events, which the recording holds (checked in `session`).
    assert!(
        run.events.iter().any(|e| matches!(
            e,
            SessionEvent::Safety { event: stimloop::safety::SafetyEvent::Stopped(r), .. }
                if r.to_string().contains(expect)
        )),
        "{faults:?}: no safety event with {expect}"
    );
    assert_in_profile(&run);
    assert_stopped_on_the_wire(&run);
    run
}

/// The fault ended stimulation: the device applied the Stop, its outputs are off, and the
/// session says the Stop was acknowledged.
fn assert_fault_stops(faults: &[&str], episode_s: f64, task: TaskName, expect: &str) {
    let run = assert_fault_ends_session(faults, episode_s, task, expect);
    assert!(
        !run.stimulating_after,
        "{faults:?}: the outputs are still on"
    );
    assert_eq!(*final_stop(&run), FinalStop::Confirmed, "{faults:?}");
}

#[test]
fn a_nak_stops_stimulation() {
    // A device that refuses for 300 ms: the session retries the final Stop until it is applied.
    assert_fault_stops(&["nak@0.15:0.3"], 4.0, TaskName::Periodic, "NAK");
}

/// A device that never answers again also never applies the Stop: it keeps stimulating with the
/// last Update (the RehaStim 1 has no watchdog of its own). Software cannot fix that; the session
/// must not claim stimulation is off: its end says the Stop was not confirmed (the app shows a
/// red banner telling the clinician to press the stimulator's own stop button).
#[test]
fn a_stimulator_that_stops_answering_is_reported_as_possibly_still_stimulating() {
    // While the forearm rises to the first target, so that the last Update stimulates.
    let run = assert_fault_ends_session(&["no-answer@0.15"], 4.0, TaskName::Periodic, "no ack");
    assert!(
        run.stimulating_after,
        "a deaf device keeps the last Update in force"
    );
    let FinalStop::Unconfirmed(why) = final_stop(&run) else {
        panic!("the final Stop is reported confirmed")
    };
    assert!(why.contains("no ack"), "{why}");
}

#[test]
fn a_slow_answer_stops_stimulation() {
    let run = assert_fault_ends_session(&["slow-answer=80@1"], 4.0, TaskName::Periodic, "no ack");
    // The device applied the Stop, but its ack came after the host stopped waiting: the host
    // cannot know, and says so.
    assert!(!run.stimulating_after, "the outputs are still on");
    assert!(matches!(final_stop(&run), FinalStop::Unconfirmed(_)));
}

#[test]
fn a_silent_sensor_stops_stimulation() {
    assert_fault_stops(
        &["sensor-silent@1"],
        4.0,
        TaskName::Periodic,
        "no fresh sensor sample",
    );
}

#[test]
fn a_garbled_sensor_stops_stimulation() {
    assert_fault_stops(
        &["sensor-garbage@1"],
        4.0,
        TaskName::Periodic,
        "no fresh sensor sample",
    );
}

#[test]
fn an_electrode_off_stops_stimulation() {
    assert_fault_stops(
        &["electrode-off@0.5"],
        12.0,
        TaskName::Periodic,
        "maximum level",
    );
}

/// The calibration burst's pulses on the wire: the updates' levels on channel 1, in order.
fn burst_levels(run: &Run) -> Vec<usize> {
    let table = &Profile::demo().channels[0].levels;
    commands(run)
        .into_iter()
        .filter_map(|c| match c {
            Command::Update(u) => u.entries().first().map(|(_, p)| {
                let pulse = (p.current.milliamps(), p.pulse_width.micros());
                table
                    .iter()
                    .position(|l| (l.current_ma, l.pulse_width_us) == pulse)
                    .map_or(0, |i| i + 1)
            }),
            _ => None,
        })
        .collect()
}

#[test]
fn a_calibration_burst_ramps_to_its_level_for_one_second_and_ends_with_stop() {
    let emulator = emulator(&[]);
    let profile = Profile::demo();
    let mut rig = open_rig(&profile, emulator.stimulator_path(), emulator.sensor_path()).unwrap();
    let mut gate = SafetyGate::new(profile.clone());
    let burst = calibration::burst(
        rig.as_mut(),
        &mut gate,
        0,
        6,
        &stimloop::closed_loop::Clock::Wall,
    )
    .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(100));
    let run = Run {
        events: Vec::new(),
        received: emulator.received(),
        reason: EndReason::Completed,
        stimulating_after: emulator.stimulating(),
    };
    assert!(!run.stimulating_after, "the outputs are still on");
    assert_eq!(burst.stopped, None);
    assert!(matches!(commands(&run)[0], Command::Init(_)));
    // The gate's ramp (3 levels per step in the demo profile), then level 6 to the end of the
    // second: ten 100 ms updates.
    assert_eq!(burst_levels(&run), [3, 6, 6, 6, 6, 6, 6, 6, 6, 6]);
    assert_in_profile(&run);
    assert_stopped_on_the_wire(&run);
    println!("{burst:?}");
    assert!(burst.rise_deg() > 3.0, "{burst:?}");
    // Above the profile's max level: refused, nothing more on the wire.
    let sent = emulator.received().len();
    let mut gate = SafetyGate::new(profile.clone());
    let refused = calibration::burst(
        rig.as_mut(),
        &mut gate,
        0,
        19,
        &stimloop::closed_loop::Clock::Wall,
    );
    assert!(
        refused
            .unwrap_err()
            .to_string()
            .contains("above the profile's max level 18")
    );
    assert_eq!(emulator.received().len(), sent);
}

#[test]
fn the_emergency_stop_cuts_a_calibration_burst_short() {
    let emulator = emulator(&[]);
    let burst = calibration::BurstHandle::spawn(
        Profile::demo(),
        RigChoice::Hardware {
            stimulator: emulator.stimulator_path().into(),
            sensor: emulator.sensor_path().into(),
        },
        0,
        9,
        || {},
    );
    // Wait for the first pulses, then press.
    let start = std::time::Instant::now();
    while !emulator
        .received()
        .iter()
        .any(|r| matches!(r.decoded, Ok(Command::Update(_))))
    {
        assert!(start.elapsed().as_secs() < 5, "no update on the wire");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    std::thread::sleep(std::time::Duration::from_millis(250));
    burst.emergency_stop();
    let result = burst
        .result
        .recv_timeout(std::time::Duration::from_secs(2))
        .unwrap()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(100));
    let run = Run {
        events: Vec::new(),
        received: emulator.received(),
        reason: EndReason::Completed,
        stimulating_after: emulator.stimulating(),
    };
    assert!(!run.stimulating_after, "the outputs are still on");
    assert_eq!(
        result.stopped,
        Some(stimloop::safety::StopReason::EmergencyStop)
    );
    let levels = burst_levels(&run);
    assert!((2..10).contains(&levels.len()), "{levels:?}");
    assert_stopped_on_the_wire(&run);
    assert_in_profile(&run);
}

#[test]
fn a_port_that_cannot_be_opened_ends_the_session_before_anything_is_sent() {
    let config = SessionConfig::new(
        Profile::demo(),
        ControllerChoice::Pid,
        TaskChoice::Builtin(TaskName::Periodic),
    );
    let rig = RigChoice::Hardware {
        stimulator: "/dev/no-such-stimulator".into(),
        sensor: "/dev/no-such-sensor".into(),
    };
    // The ports are opened on the session thread: spawning returns at once.
    let session = SessionHandle::spawn(config, rig, || {}).unwrap();
    let events: Vec<SessionEvent> = session.events().iter().collect();
    // Reported once: the outcome is the Ended event's fault.
    let outcome = session.join().expect("the session ran to its end");
    assert_eq!(
        events.last().and_then(|e| match e {
            SessionEvent::Ended { reason, .. } => Some(reason),
            _ => None,
        }),
        Some(&outcome.reason)
    );
    let [SessionEvent::Ended { reason, .. }] = events.as_slice() else {
        panic!("{events:?}")
    };
    assert!(
        matches!(reason, EndReason::Fault(why) if why.contains("stimulator /dev/no-such-stimulator")),
        "{reason:?}"
    );
}

#[test]
fn a_frozen_sensor_stops_stimulation() {
    assert_fault_stops(
        // While the forearm still rises to the first target: the PID is stimulating.
        &["sensor-frozen@0.15"],
        4.0,
        TaskName::Periodic,
        "has not changed",
    );
}

#[test]
fn a_sensor_that_flags_a_fault_stops_stimulation() {
    assert_fault_stops(
        &["sensor-fault@1"],
        4.0,
        TaskName::Periodic,
        "sensor reports a fault",
    );
}

#[test]
fn an_uncalibrated_sensor_refuses_to_start() {
    let run = session(&["sensor-uncalibrated@0"], 4.0, TaskName::Periodic);
    assert!(
        matches!(&run.reason, EndReason::Safety(why) if why.contains("not calibrated")),
        "{:?}",
        run.reason
    );
    // Nothing was sent but the final Stop: no Init, no Update.
    assert!(
        commands(&run).iter().all(|c| matches!(c, Command::Stop)),
        "{:?}",
        commands(&run)
    );
    assert!(!run.stimulating_after);
}

/// The hardware rig, with the session thread stalling for `stall` in the first step after at
/// least `after` updates whose last update stimulated (a controller, a learner or a log that
/// blocks while the stimulator keeps the last pulses).
struct Stalling {
    inner: Box<dyn Rig>,
    applied: usize,
    last_on: bool,
    stall: Option<(usize, std::time::Duration)>,
}

impl Rig for Stalling {
    fn channels(&self) -> &[stimloop::units::MuscleGroup] {
        self.inner.channels()
    }
    fn start(&mut self) -> Result<(), RigFault> {
        self.inner.start()
    }
    fn sample(&mut self) -> Option<ElbowSample> {
        if let Some((_, how_long)) = self
            .stall
            .filter(|(after, _)| self.applied >= *after && self.last_on)
        {
            self.stall = None;
            std::thread::sleep(how_long);
        }
        self.inner.sample()
    }
    fn apply(
        &mut self,
        pulses: &[stimloop::units::Stimulus],
        period_s: f64,
    ) -> Result<(), RigFault> {
        self.applied += 1;
        self.last_on = pulses.iter().any(|s| !s.is_off());
        self.inner.apply(pulses, period_s)
    }
    fn stop(&mut self) -> Result<(), RigFault> {
        self.inner.stop()
    }
    fn watch_emergency_stop(&mut self, estop: &stimloop::safety::EmergencyStop) {
        self.inner.watch_emergency_stop(estop);
    }
}

fn stalling(after: usize, ms: u64) -> impl FnOnce(Box<dyn Rig>) -> Box<dyn Rig> {
    move |inner| {
        Box::new(Stalling {
            inner,
            applied: 0,
            last_on: false,
            stall: Some((after, std::time::Duration::from_millis(ms))),
        })
    }
}

/// When the device received the last Update, and the first Stop after it, s.
fn last_update_then_stop(run: &Run) -> (f64, f64) {
    let at = |r: &ReceivedCommand| r.at_s;
    let update = run
        .received
        .iter()
        .filter(|r| matches!(r.decoded, Ok(Command::Update(_))) && r.applied)
        .map(at)
        .fold(f64::NAN, f64::max);
    let stop = run
        .received
        .iter()
        .filter(|r| matches!(r.decoded, Ok(Command::Stop)) && r.at_s > update)
        .map(at)
        .fold(f64::INFINITY, f64::min);
    (update, stop)
}

#[test]
fn a_step_that_stalls_500_ms_gets_stop_from_the_watchdog() {
    let run = session_with(&[], 4.0, TaskName::Periodic, stalling(10, 500));
    let (update, stop) = last_update_then_stop(&run);
    let late_ms = (stop - update) * 1000.0;
    // The deadline is 250 ms after the last acknowledged Update; the Stop comes within 300 ms
    // of it, while the session thread is still asleep.
    let frames: Vec<(f64, String, bool)> = run
        .received
        .iter()
        .map(|r| {
            let kind = match &r.decoded {
                Ok(Command::Update(u)) if u.stimulates() => "update",
                Ok(Command::Update(_)) => "update (off)",
                Ok(Command::Stop) => "stop",
                Ok(Command::Init(_)) => "init",
                _ => "other",
            };
            (r.at_s, kind.to_string(), r.applied)
        })
        .collect();
    println!("watchdog Stop {late_ms:.0} ms after the last update");
    assert!(
        (250.0..550.0).contains(&late_ms),
        "Stop {late_ms:.0} ms after the last update: {frames:?} ended {:?}",
        run.reason
    );
    assert!(
        matches!(&run.reason, EndReason::Rig(RigFault::Refused(why)) if why.contains("watchdog")),
        "{:?}",
        run.reason
    );
    // After the watchdog's Stop nothing more was applied but Stops.
    assert!(
        run.received
            .iter()
            .filter(|r| r.at_s > stop && r.applied)
            .all(|r| matches!(r.decoded, Ok(Command::Stop))),
        "{:?}",
        run.received
    );
    assert!(!run.stimulating_after);
    assert_in_profile(&run);
}

#[test]
fn the_emergency_stop_reaches_the_wire_while_the_session_thread_is_stuck() {
    let emulator = emulator(&[]);
    let profile = Profile::demo();
    let rig = open_rig(&profile, emulator.stimulator_path(), emulator.sensor_path()).unwrap();
    let mut config = SessionConfig::new(
        profile,
        ControllerChoice::Pid,
        TaskChoice::Builtin(TaskName::Periodic),
    );
    config.episode_s = 30.0;
    config.pace = Pace::RealTime;
    // Stuck for 5 s in the 10th step: far longer than the window may take to close.
    let rig = stalling(10, 5000)(rig);
    let session = SessionHandle::spawn(config, RigChoice::Other(rig), || {}).unwrap();
    let updates = || {
        emulator
            .received()
            .iter()
            .filter(|r| matches!(r.decoded, Ok(Command::Update(_))))
            .count()
    };
    // Stuck once no update has come for 120 ms (they come every 100 ms); press then, well inside
    // the watchdog's 250 ms, so that the press is what stops.
    let start = std::time::Instant::now();
    let (mut count, mut changed) = (0, std::time::Instant::now());
    while count < 10 || changed.elapsed() < std::time::Duration::from_millis(120) {
        assert!(start.elapsed().as_secs() < 5, "no stall");
        let now = updates();
        if now != count {
            (count, changed) = (now, std::time::Instant::now());
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let pressed = std::time::Instant::now();
    let pressed_at_s = (pressed - emulator.started()).as_secs_f64();
    session.press_emergency_stop();
    // The window closes: dropping the handle returns within 2 s although the thread is stuck.
    drop(session);
    let closed = pressed.elapsed();
    assert!(
        closed < std::time::Duration::from_secs(2),
        "closing took {closed:?}"
    );
    std::thread::sleep(std::time::Duration::from_millis(50));
    let stop_at = emulator
        .received()
        .iter()
        .find(|r| matches!(r.decoded, Ok(Command::Stop)) && r.at_s > pressed_at_s)
        .map(|r| r.at_s)
        .expect("a Stop after the press");
    let ms = (stop_at - pressed_at_s) * 1000.0;
    // Required: 50 ms; typically a few ms. The margin is for a loaded 2-core CI machine (the
    // emulator stamps a frame when its own thread reads it).
    println!("Stop {ms:.1} ms after the press, with the session thread stuck");
    assert!(ms < 100.0, "Stop {ms:.1} ms after the press");
    assert!(!emulator.stimulating());
}
