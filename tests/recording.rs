//! Session recordings: a realistic event stream (simulated patient, PID, safety gate with the demo
//! profile) recorded to MCAP, read back exactly, read by the reference Python reader, and
//! recovered after the recording process is killed with SIGKILL.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use rand::SeedableRng;

use stimloop::closed_loop::Controller;
use stimloop::closed_loop::step::{StepInput, step};
use stimloop::closed_loop::{Clock, Rig, SimulatedRig, Target};
use stimloop::control::pid::Pid;
use stimloop::model::patient::{PatientParams, SimulatedPatient};
use stimloop::profile::Profile;
use stimloop::safety::{LimitCounts, SafetyEvent, SafetyGate, StopReason};
use stimloop::session::events::{
    EndReason, FinalStop, LearnerUpdate, SessionEvent, SessionInfo, StepExtras, StepSample,
};
use stimloop::session::format;
use stimloop::session::recorder::{Attachment, FLUSH_INTERVAL, Recorder, spawn_recorder};
use stimloop::session::review::{self, Recording, ReviewError};
use stimloop::task::builtin::TaskName;
use stimloop::task::metrics::Metrics;
use stimloop::task::trajectory::Trajectory;
use stimloop::units::CONTROL_PERIOD_S;
use stimloop::units::PidGains;
use stimloop::units::{LEVELS, Level};
use stimloop::units::{Plant, Tracking};

const PLANT: Plant = Plant::VerticalArm;

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn demo_profile() -> Profile {
    Profile::load(&repo("profiles/demo.toml")).expect("demo profile")
}

fn session_info(episodes: usize, episode_s: f64, rest_s: f64) -> SessionInfo {
    SessionInfo {
        profile: demo_profile(),
        plant: PLANT,
        channels: PLANT.channels().to_vec(),
        controller: stimloop::units::ControllerKind::Pid,
        policy: None,
        simulated: true,
        task: "periodic".into(),
        episodes,
        episode_s,
        rest_s,
        software_version: env!("CARGO_PKG_VERSION").into(),
        started_unix_ns: 1_765_000_000_123_456_789,
        fatigue_estimate_after_s: None,
        profile_version: Some(4),
    }
}

/// The policy folder's files, as the recorder attaches them.
fn policy_attachments() -> Vec<Attachment> {
    Attachment::read_folder(&repo("assets/pretrained/vertical-arm")).expect("policy folder")
}

/// A simulated session: the patient driven by the PID through the safety gate, step by step as
/// a session loop does, the events handed to `emit` as they happen. `pace` sleeps each step to
/// its wall-clock time (real time). Returns the reference metrics per episode: the error of each
/// period whose end the next step saw (the angle reached against the period's target), computed
/// here from the patient's own state.
struct Simulation {
    rig: SimulatedRig,
    clock: Clock,
    pid: Pid,
    gate: SafetyGate,
    trajectory: Trajectory,
    time_s: f64,
    step: u64,
    /// Limits applied in the episode so far.
    limits: LimitCounts,
}

impl Simulation {
    fn new() -> Self {
        let profile = demo_profile();
        let clock = Clock::simulated();
        Self {
            // Start bent at 40 deg, inside the profile's 5..120 deg range.
            rig: SimulatedRig::new(
                SimulatedPatient::new(PLANT, PatientParams::typical(), 40f64.to_radians(), true),
                clock.clone(),
            ),
            clock,
            pid: Pid::new(PidGains::tuned(PLANT), 1),
            gate: SafetyGate::new(profile),
            trajectory: TaskName::Periodic
                .trajectory(PLANT, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1)),
            time_s: 0.0,
            step: 0,
            limits: LimitCounts::default(),
        }
    }

    /// One control step of `episode` at `t_episode` (the one step every loop runs); returns
    /// (step, safety events, the angle reached at the end of the period, deg, read from the
    /// patient's own state).
    fn step(&mut self, episode: usize, t_episode: f64) -> (StepSample, Vec<SafetyEvent>, f64) {
        let input = StepInput {
            step: (t_episode / CONTROL_PERIOD_S).round() as usize,
            target: Target::hold(self.trajectory.target_at(t_episode)),
            dt_s: CONTROL_PERIOD_S,
            now: self.clock.now(),
        };
        let done = match step(&mut self.rig, &mut self.pid, &mut self.gate, input) {
            Ok(done) => done,
            Err(end) => panic!("the demo session stopped: {end:?}"),
        };
        let extras = StepExtras {
            latency_us: 180 + self.step % 7,
            sensor_age_us: 1500,
            ..StepExtras::default()
        };
        let sample = StepSample::new(self.time_s, episode, &done.record, extras);
        self.clock
            .advance(Duration::from_secs_f64(CONTROL_PERIOD_S));
        let after = self.rig.patient().observe().angle_rad.to_degrees();
        self.time_s = ((self.step + 1) as f64 * CONTROL_PERIOD_S * 1e6).round() / 1e6;
        self.step += 1;
        self.limits.add(done.limited);
        (sample, Vec::new(), after)
    }

    /// Rest: the patient relaxes with no stimulation (the gate ramps from 0 after it).
    fn rest(&mut self, seconds: f64) {
        self.gate.delivered_off();
        let steps = (seconds / CONTROL_PERIOD_S).round() as u64;
        for _ in 0..steps {
            self.rig.idle(CONTROL_PERIOD_S);
            self.step += 1;
        }
        self.time_s = (self.step as f64 * CONTROL_PERIOD_S * 1e6).round() / 1e6;
    }
}

/// A whole session of `episodes` x `episode_s` with rests: every event, and the reference
/// metrics of each episode over the periods the recording can see (all but the last).
fn simulate_session(
    episodes: usize,
    episode_s: f64,
    rest_s: f64,
) -> (Vec<SessionEvent>, Vec<Metrics>) {
    let info = session_info(episodes, episode_s, rest_s);
    let mut sim = Simulation::new();
    let mut events = vec![SessionEvent::Started(Box::new(info))];
    let mut reference = Vec::new();
    let steps = (episode_s / CONTROL_PERIOD_S).round() as usize;
    for episode in 0..episodes {
        sim.pid.reset();
        events.push(SessionEvent::EpisodeStarted {
            time_s: sim.time_s,
            episode,
        });
        let (mut targets, mut reached, mut stimulation) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..steps {
            let (sample, safety, angle_after) = sim.step(episode, k as f64 * CONTROL_PERIOD_S);
            for event in safety {
                events.push(SessionEvent::Safety {
                    time_s: sample.time_s,
                    event,
                });
            }
            targets.push(sample.target_deg);
            reached.push(angle_after);
            // What was sent: the level and, with pulse-width resolution, the way to the next.
            stimulation.push(
                sample
                    .levels
                    .iter()
                    .enumerate()
                    .map(|(c, l)| {
                        let sublevel = sample.sublevels.get(c).copied().unwrap_or(0.0);
                        (f64::from(l.get()) + sublevel) / LEVELS as f64
                    })
                    .collect::<Vec<f64>>(),
            );
            events.push(SessionEvent::Step(sample));
        }
        // What the session reports and the recording recomputes (one definition): the periods
        // whose end a later step saw, here from the patient's own state.
        let n = steps - 1;
        let metrics = Metrics {
            steps,
            ..Metrics::compute(&targets[..n], &reached[..n], &stimulation)
        };
        reference.push(metrics);
        events.push(SessionEvent::EpisodeEnded {
            time_s: sim.time_s,
            episode,
            metrics,
            limits: std::mem::take(&mut sim.limits),
        });
        if episode + 1 < episodes {
            events.push(SessionEvent::RestStarted {
                time_s: sim.time_s,
                seconds: rest_s,
            });
            sim.rest(rest_s);
        }
    }
    let stop = sim.gate.stop(StopReason::SessionEnded);
    for event in stop.events {
        events.push(SessionEvent::Safety {
            time_s: sim.time_s,
            event,
        });
    }
    events.push(SessionEvent::Ended {
        time_s: sim.time_s,
        reason: EndReason::Completed,
        timing: Default::default(),
        stop: FinalStop::Confirmed,
    });
    (events, reference)
}

/// The steps among `events`, in order.
fn steps_of(events: &[SessionEvent]) -> Vec<&StepSample> {
    events.iter().filter_map(SessionEvent::step).collect()
}

fn record_all(path: &Path, events: &[SessionEvent], attachments: &[Attachment]) {
    let SessionEvent::Started(info) = &events[0] else {
        panic!("a session starts with Started");
    };
    let mut recorder = Recorder::create(path, info, attachments).expect("create");
    for event in events {
        recorder.record(event).expect("record");
    }
    recorder.finish().expect("finish");
}

fn unix_now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Every message's log time and publish time are the session's wall-clock start plus the session
/// time in its payload (Started: at the start), so all lie in the session's wall-clock span.
fn assert_log_times_are_wall_clock(path: &Path, info: &SessionInfo, duration_s: f64) {
    let bytes = std::fs::read(path).expect("read");
    let start = info.started_unix_ns;
    let end = format::log_time_ns(start, duration_s);
    let mut n = 0;
    for m in mcap::MessageStream::new(&bytes).expect("MCAP") {
        let m = m.expect("message");
        assert_eq!(m.publish_time, m.log_time, "{}", m.channel.topic);
        assert!(
            (start..=end).contains(&m.log_time),
            "{}: log time {} outside {start}..={end}",
            m.channel.topic,
            m.log_time
        );
        let payload: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON");
        let time_s = payload["time_s"].as_f64().unwrap_or(0.0);
        assert_eq!(m.log_time, format::log_time_ns(start, time_s), "{payload}");
        n += 1;
    }
    assert!(n > 0);
}

#[test]
fn a_session_round_trips_exactly_with_metadata_attachments_and_metrics() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("session.mcap");
    let (events, reference) = simulate_session(2, 25.0, 5.0);
    let attachments = policy_attachments();
    assert!(attachments.iter().any(|a| a.name == "actor.safetensors"));
    record_all(&path, &events, &attachments);

    let r = Recording::open(&path).expect("open");
    assert!(r.problems.is_empty(), "{:?}", r.problems);
    assert_eq!(r.events.len(), events.len());
    for (i, (a, b)) in r.events.iter().zip(&events).enumerate() {
        assert_eq!(a, b, "event {i}");
    }
    let SessionEvent::Started(info) = &events[0] else {
        unreachable!()
    };
    assert_eq!(&r.info, info.as_ref());
    assert_eq!(r.software_version, env!("CARGO_PKG_VERSION"));
    assert_eq!(r.format_version, 1);
    let profile = Profile::from_toml(Path::new("recorded.toml"), &r.profile_toml)
        .expect("the recorded profile is a valid profile");
    assert_eq!(profile, demo_profile());
    assert_eq!(r.attachments, attachments);
    assert!(r.recovered.is_none());
    assert_log_times_are_wall_clock(&path, info, r.duration_s());

    // The stream is realistic: the gate limited the PID's rises (counted per episode) and
    // stopped at the end.
    assert!(r.limits().rise > 0, "{:?}", r.limits());
    assert_eq!(r.final_stop(), Some(&FinalStop::Confirmed));
    let safety = r.safety_events();
    assert!(matches!(
        safety.last(),
        Some((_, SafetyEvent::Stopped(StopReason::SessionEnded)))
    ));

    let episodes = r.episodes();
    assert_eq!(episodes.len(), 2);
    for (e, reference) in episodes.iter().zip(&reference) {
        assert_eq!(e.steps, 250);
        assert_eq!(&e.metrics, reference, "episode {}", e.episode);
        let recorded = e.recorded.expect("episode ended");
        assert_eq!(recorded, e.metrics, "the session's summary is the review's");
        assert!(
            e.metrics.rmse_deg > 1.0 && e.metrics.rmse_deg < 30.0,
            "{:?}",
            e.metrics
        );
    }
    assert_eq!(r.end().map(|(_, e)| e.clone()), Some(EndReason::Completed));
    assert!((r.duration_s() - 55.0).abs() < 1e-9, "{}", r.duration_s());

    let csv = dir.path().join("steps.csv");
    r.write_csv(&csv).expect("csv");
    let text = std::fs::read_to_string(&csv).expect("csv written");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some(
            "time_s,episode,angle_deg,velocity_deg_s,target_deg,error_deg,action_biceps,\
             stimulation_biceps,level_biceps,current_ma_biceps,pulse_width_us_biceps,\
             true_fatigue_biceps,latency_us,jitter_us"
        )
    );
    assert_eq!(lines.count(), 500);
}

#[test]
fn every_event_kind_round_trips() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("all.mcap");
    let mut info = session_info(1, 1.0, 0.0);
    info.controller = stimloop::units::ControllerKind::Rl;
    info.policy = Some("assets/pretrained/vertical-arm".into());
    let profile = info.profile.clone();
    let step = |t: f64, action: f64| StepSample {
        time_s: t,
        episode: 0,
        angle_deg: 33.25,
        velocity_deg_s: -1.0 / 3.0,
        target_deg: 70.0,
        action: vec![action],
        levels: vec![Level::new(4).unwrap()],
        intensities: vec![profile.intensity(0, Level::new(4).unwrap())],
        sublevels: Vec::new(),
        estimated_fatigue: Some(vec![0.125]),
        true_fatigue: Some(vec![0.1 + 0.2]),
        hidden: Some(vec![0.1, -2.5e-8, 3.0]),
        latency_us: 1234,
        sensor_age_us: 1500,
        jitter_us: 56,
    };
    let events = vec![
        SessionEvent::Started(Box::new(info.clone())),
        SessionEvent::EpisodeStarted {
            time_s: 0.0,
            episode: 0,
        },
        SessionEvent::Step(step(0.0, 0.2)),
        SessionEvent::Paused { time_s: 0.1 },
        SessionEvent::Resumed { time_s: 0.5 },
        SessionEvent::Step(step(0.5, 0.2)),
        SessionEvent::Step(StepSample {
            estimated_fatigue: Some(vec![]),
            true_fatigue: None,
            hidden: None,
            levels: vec![Level::OFF],
            intensities: vec![None],
            ..step(0.6, 0.0)
        }),
        SessionEvent::Safety {
            time_s: 0.7,
            event: SafetyEvent::Stopped(StopReason::ContinuousStimulation {
                channel: 0,
                seconds: 180.1,
            }),
        },
        // As files written before limits were counted per episode hold them.
        SessionEvent::Safety {
            time_s: 0.8,
            event: SafetyEvent::Limited {
                channel: 0,
                requested: 9,
                sent: 6,
                why: "rise per step above max_rise_per_step".into(),
            },
        },
        SessionEvent::EpisodeEnded {
            time_s: 1.0,
            episode: 0,
            metrics: Metrics::compute(&[70.0, 70.0], &[60.0, 72.5], &[vec![0.2], vec![0.0]]),
            limits: LimitCounts {
                rise: 4,
                max_level: 1,
            },
        },
        SessionEvent::Learner {
            time_s: 1.0,
            update: LearnerUpdate {
                after_episode: 0,
                model_loss: 0.0123,
                critic_loss: 4.5,
                alpha: 0.2,
                transitions: 9000,
                learning_s: 2.25,
                accepted: false,
                trusted: true,
                current_twin_rmse_deg: 3.5,
                candidate_twin_rmse_deg: 3.75,
                twin: Some(stimloop::model::patient::PatientParams::typical()),
            },
        },
        SessionEvent::RestStarted {
            time_s: 1.0,
            seconds: 60.0,
        },
        SessionEvent::Ended {
            time_s: 61.0,
            reason: EndReason::Safety("emergency stop".into()),
            timing: Default::default(),
            stop: FinalStop::Unconfirmed("no ack within 50 ms".into()),
        },
    ];
    let mut recorder = Recorder::create(&path, &info, &[]).expect("create");
    for e in &events {
        recorder.record(e).expect("record");
    }
    let summary = recorder.finish().expect("finish");
    assert_eq!(summary.events, events.len() as u64);
    assert_eq!(summary.steps, 3);
    let r = Recording::open(&path).expect("open");
    assert!(r.problems.is_empty(), "{:?}", r.problems);
    assert_eq!(r.events, events);
    // Review names the twin each fine-tuning round judged on.
    let notes = Ok(None);
    let digest = stimloop::session::review::Digest::of(&r, &notes);
    let text = digest.text();
    assert!(
        text.contains(
            "learner    Fine-tuning after episode 1: candidate rejected (3.75 deg on the twin, \
             the policy 3.50): policy unchanged (2.2 s)\n  twin     biceps threshold 2.00 uC, \
             midpoint 5.00 uC"
        ),
        "{text}"
    );
    let json = digest.to_json();
    assert_eq!(
        json["learner"][0]["twin"]["biceps"]["recruitment"]["half_nc"],
        5000.0
    );

    // A controller that outputs NaN is recorded (the gate stops on it) and reads back as NaN.
    let nan = dir.path().join("nan.mcap");
    let mut recorder = Recorder::create(&nan, &info, &[]).expect("create");
    recorder
        .record(&SessionEvent::Step(step(0.0, f64::NAN)))
        .expect("record");
    recorder.finish().expect("finish");
    let r = Recording::open(&nan).expect("open");
    assert!(r.problems.is_empty(), "{:?}", r.problems);
    assert!(r.steps().next().is_some_and(|s| s.action[0].is_nan()));
    // A recording is never overwritten.
    assert!(Recorder::create(&nan, &info, &[]).is_err());
}

#[test]
fn clear_errors_for_files_that_are_not_recordings() {
    let dir = tempfile::tempdir().expect("temp dir");
    let text = dir.path().join("notes.mcap");
    std::fs::write(&text, "not a recording").expect("write");
    let e = Recording::open(&text).expect_err("not MCAP");
    assert!(matches!(e, ReviewError::NotMcap(_)), "{e}");
    assert!(e.to_string().contains("not an MCAP file"), "{e}");

    // Another program's MCAP: valid, but no /session channel.
    let other = dir.path().join("other.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&other).expect("create"),
        ))
        .expect("writer");
        let ch = w
            .add_channel(0, "/camera", "json", &Default::default())
            .expect("channel");
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 1,
                log_time: 5,
                publish_time: 5,
            },
            b"{}",
        )
        .expect("message");
        w.finish().expect("finish");
    }
    let e = Recording::open(&other).expect_err("other program");
    assert!(
        e.to_string().contains("no /session channel") && e.to_string().contains("/camera"),
        "{e}"
    );

    // A newer format version.
    let newer = dir.path().join("newer.mcap");
    let info = session_info(1, 1.0, 0.0);
    Recorder::create(&newer, &info, &[])
        .expect("create")
        .finish()
        .expect("finish");
    let mut bytes = std::fs::read(&newer).expect("read");
    let key = b"format_version";
    let at = bytes
        .windows(key.len())
        .position(|w| w == key)
        .expect("format_version in the file");
    // The value follows: u32 length (1) and the digit "1".
    assert_eq!(&bytes[at + key.len()..at + key.len() + 5], b"\x01\0\0\x001");
    bytes[at + key.len() + 4] = b'7';
    std::fs::write(&newer, &bytes).expect("write");
    let e = Recording::open(&newer).expect_err("newer format");
    assert!(
        matches!(
            e,
            ReviewError::NewerFormat {
                found: 7,
                supported: 1,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("newer StimLoop"), "{e}");

    // A newer MCAP major version.
    let mut bytes = std::fs::read(&other).expect("read");
    bytes[5] = b'1';
    std::fs::write(&other, &bytes).expect("write");
    let e = Recording::open(&other).expect_err("newer MCAP");
    assert!(
        matches!(e, ReviewError::McapVersion { found: '1', .. }),
        "{e}"
    );
}

/// Cuts a recording at every kind of place and recovers each cut.
#[test]
fn recover_keeps_every_whole_message_wherever_the_file_is_cut() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("full.mcap");
    let (events, _) = simulate_session(1, 20.0, 0.0);
    record_all(&path, &events, &policy_attachments());
    let complete = Recording::open(&path).expect("open");

    // The complete file recovers to the same events.
    let same = dir.path().join("same.mcap");
    let report = review::recover(&path, &same).expect("recover");
    assert!(report.was_complete);
    let r = Recording::open(&same).expect("open recovered");
    assert_eq!(r.events, complete.events);
    assert!(r.recovered.is_some());
    assert!(review::recover(&path, &same).is_err(), "never overwrites");

    // Without attachments most of the file is messages; ~800 cuts from the magic to the end.
    let bare = dir.path().join("bare.mcap");
    record_all(&bare, &events, &[]);
    let full = std::fs::read(&bare).expect("read");
    let complete = Recording::open(&bare).expect("open");
    let mut previous = 0u64;
    for cut in (9..full.len()).step_by((full.len() / 800).max(1)) {
        let damaged = dir.path().join(format!("cut{cut}.mcap"));
        std::fs::write(&damaged, &full[..cut]).expect("write");
        assert!(
            matches!(Recording::open(&damaged), Err(ReviewError::Incomplete(_))),
            "cut at {cut}"
        );
        let out = dir.path().join(format!("cut{cut}.recovered.mcap"));
        let report = review::recover(&damaged, &out).expect("recover");
        assert!(report.stopped_at.is_none(), "{report:?}");
        assert!(report.messages >= previous, "more file, no fewer messages");
        previous = report.messages;
        match Recording::open(&out) {
            Ok(r) => {
                // Whole events are a prefix of what was recorded; at most one step is partial.
                assert!(r.problems.len() <= 1, "{:?}", r.problems);
                assert_eq!(
                    &complete.events[..r.events.len()],
                    &r.events[..],
                    "cut {cut}"
                );
            }
            // Cut inside the metadata at the start: nothing to say it is a recording.
            Err(ReviewError::NotStimloop { .. }) if report.messages == 0 => {}
            Err(e) => panic!("cut at {cut}: {e}"),
        }
        std::fs::remove_file(&damaged).ok();
        std::fs::remove_file(&out).ok();
    }
    assert_eq!(
        previous as usize,
        count_messages(&complete.events),
        "the last cut is in the summary"
    );
}

/// Any MCAP file: the whole messages of a chunk that was cut off are kept too (uncompressed
/// chunks; the recorder's chunks are small zstd frames, which decompress only whole).
#[test]
fn recover_reads_into_a_cut_uncompressed_chunk() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("one-chunk.mcap");
    {
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .create(std::io::BufWriter::new(
                std::fs::File::create(&path).expect("create"),
            ))
            .expect("writer");
        let ch = w
            .add_channel(0, "/counter", "json", &Default::default())
            .expect("channel");
        for k in 0..1000u64 {
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: k as u32,
                    log_time: k * 1_000_000,
                    publish_time: k * 1_000_000,
                },
                format!("{{\"k\":{k}}}").as_bytes(),
            )
            .expect("message");
        }
        w.finish().expect("finish");
    }
    let full = std::fs::read(&path).expect("read");
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &full[..full.len() / 2]).expect("write");
    let out = dir.path().join("cut.recovered.mcap");
    let report = review::recover(&cut, &out).expect("recover");
    assert!(report.from_cut_chunk > 300, "{report:?}");
    assert_eq!(report.messages, report.from_cut_chunk);
    let bytes = std::fs::read(&out).expect("read");
    let messages: Vec<mcap::Message> = mcap::MessageStream::new(&bytes)
        .expect("a complete MCAP")
        .collect::<Result<_, _>>()
        .expect("messages");
    assert_eq!(messages.len() as u64, report.messages);
    for (k, m) in messages.iter().enumerate() {
        assert_eq!(m.sequence as usize, k);
        assert_eq!(m.data.as_ref(), format!("{{\"k\":{k}}}").as_bytes());
    }
    assert_eq!(
        report.last_log_time_ns,
        Some((report.messages - 1) * 1_000_000)
    );
    assert_eq!(
        report.last_time_s,
        Some((report.messages - 1) as f64 * 1e-3),
        "no session info: log time from 0"
    );
    // Not an MCAP file at all.
    std::fs::write(&cut, b"hello").expect("write");
    let e = review::recover(&cut, &dir.path().join("x.mcap")).expect_err("not MCAP");
    assert!(matches!(e, ReviewError::NotMcap(_)), "{e}");
}

/// A recording as written before log times were wall-clock: the same layout, with log and
/// publish times the session time in ns from 0.
fn record_with_log_times_from_zero(path: &Path, events: &[SessionEvent]) {
    use std::collections::BTreeMap;
    let SessionEvent::Started(info) = &events[0] else {
        panic!("a session starts with Started");
    };
    let file = std::fs::File::create_new(path).expect("create");
    let mut w = mcap::WriteOptions::new()
        .create(std::io::BufWriter::new(file))
        .expect("writer");
    w.write_metadata(&mcap::records::Metadata {
        name: format::METADATA_RECORDING.into(),
        metadata: BTreeMap::from([
            ("format_version".into(), format::FORMAT_VERSION.to_string()),
            ("software_version".into(), info.software_version.clone()),
            (
                "session_info".into(),
                serde_json::to_string(info).expect("JSON"),
            ),
        ]),
    })
    .expect("metadata");
    let mut channels = BTreeMap::new();
    for topic in format::Topic::ALL {
        let schema = w
            .add_schema(
                topic.schema_name(),
                format::SCHEMA_ENCODING,
                topic.schema().as_bytes(),
            )
            .expect("schema");
        let id = w
            .add_channel(schema, topic.name(), "json", &BTreeMap::new())
            .expect("channel");
        channels.insert(topic, id);
    }
    let mut steps = 0u32;
    for event in events {
        let time_s = format::event_time_s(event).unwrap_or(0.0);
        let log_time = format::log_time_ns(0, time_s);
        let step = matches!(event, SessionEvent::Step(_));
        for (topic, data) in format::encode(event, Tracking::ElbowAngle).expect("encode") {
            let header = mcap::records::MessageHeader {
                channel_id: channels[&topic],
                sequence: steps,
                log_time,
                publish_time: log_time,
            };
            w.write_to_known_channel(&header, &data).expect("message");
        }
        steps += u32::from(step);
    }
    w.finish().expect("finish");
}

/// Files written before log times were wall-clock still read, and recover with their session
/// times.
#[test]
fn a_recording_with_log_times_from_zero_reads_and_recovers() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("old.mcap");
    let (events, _) = simulate_session(1, 5.0, 0.0);
    record_with_log_times_from_zero(&path, &events);
    let r = Recording::open(&path).expect("open");
    assert!(r.problems.is_empty(), "{:?}", r.problems);
    assert_eq!(r.events, events);

    let report = review::recover(&path, &dir.path().join("old.recovered.mcap")).expect("recover");
    assert!(report.was_complete);
    assert_eq!(report.last_log_time_ns, Some(5_000_000_000));
    assert_eq!(report.last_time_s, Some(5.0));

    let bytes = std::fs::read(&path).expect("read");
    let cut = dir.path().join("old-cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).expect("write");
    let out = dir.path().join("old-cut.recovered.mcap");
    let report = review::recover(&cut, &out).expect("recover");
    let r = Recording::open(&out).expect("the recovered file opens");
    assert!(r.problems.len() <= 1, "{:?}", r.problems);
    assert_eq!(&r.events[..], &events[..r.events.len()]);
    let last = r
        .events
        .iter()
        .filter_map(format::event_time_s)
        .fold(0.0, f64::max);
    let last_time_s = report.last_time_s.expect("messages kept");
    assert!(
        last_time_s > 0.0 && (last_time_s - last).abs() < 0.2,
        "{last_time_s} vs {last}"
    );
}

/// MCAP messages the recorder writes for these events.
fn count_messages(events: &[SessionEvent]) -> usize {
    events
        .iter()
        .map(|e| match e {
            SessionEvent::Step(s) => {
                4 + usize::from(s.estimated_fatigue.is_some())
                    + usize::from(s.true_fatigue.is_some())
            }
            _ => 1,
        })
        .sum()
}

/// The reference reader (Python `mcap` from PyPI) reads what the recorder wrote.
#[test]
fn python_mcap_reads_the_recording() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("session.mcap");
    let (events, _) = simulate_session(1, 20.0, 0.0);
    let attachments = policy_attachments();
    record_all(&path, &events, &attachments);
    let out = python_read(&path);

    let steps = steps_of(&events);
    let safety = events
        .iter()
        .filter(|e| matches!(e, SessionEvent::Safety { .. }))
        .count();
    let topics = &out["topics"];
    for (topic, count) in [
        ("/session", 2),
        ("/elbow", steps.len()),
        ("/target", steps.len()),
        ("/stimulation", steps.len()),
        ("/fatigue/true", steps.len()),
        ("/controller", steps.len()),
        ("/safety", safety),
        ("/episode", 2),
    ] {
        assert_eq!(topics[topic]["count"], count, "{topic}: {out}");
        assert_eq!(topics[topic]["message_encoding"], "json");
        assert_eq!(topics[topic]["schema_encoding"], "jsonschema");
    }
    assert_eq!(topics["/fatigue/true"]["schema"], "stimloop.Fatigue");
    assert!(
        topics.get("/fatigue/estimated").is_none(),
        "PID has no estimate"
    );
    assert_eq!(out["missing_required"], 0);
    let angles: Vec<f64> = serde_json::from_value(out["elbow_angle_deg"].clone()).expect("angles");
    let expected: Vec<f64> = steps.iter().map(|s| s.angle_deg).collect();
    assert_eq!(angles, expected);
    let levels: Vec<Vec<u8>> = serde_json::from_value(out["levels"].clone()).expect("levels");
    assert_eq!(
        levels,
        steps
            .iter()
            .map(|s| s.levels.iter().map(|l| l.get()).collect())
            .collect::<Vec<Vec<u8>>>()
    );
    assert_eq!(
        out["session_kinds"],
        serde_json::json!(["started", "ended"])
    );
    // Limits applied as designed are counted per episode: the one safety event is the stop.
    assert!(
        out["safety_texts"][0]
            .as_str()
            .is_some_and(|t| t == "stimulation stopped: session ended"),
        "{}",
        out["safety_texts"]
    );
    // Log times are wall-clock Unix ns: the session's start plus its session time.
    let started = session_info(1, 20.0, 0.0).started_unix_ns;
    assert_eq!(out["first_log_time"], started);
    assert_eq!(out["last_log_time"], started + 20_000_000_000);
    assert_eq!(out["format_version"], "1");
    assert_eq!(
        out["metadata"]["stimloop.recording"],
        serde_json::json!(["format_version", "session_info", "software_version"])
    );
    let toml = out["profile_toml"].as_str().expect("profile toml");
    assert_eq!(
        Profile::from_toml(Path::new("p.toml"), toml).expect("valid"),
        demo_profile()
    );
    for a in &attachments {
        assert_eq!(
            out["attachments"][&a.name],
            serde_json::json!([a.data.len(), fnv1a64(&a.data)]),
            "{}",
            a.name
        );
    }
}

fn fnv1a64(data: &[u8]) -> u64 {
    data.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The venv `make setup` installs torch and the pinned `mcap` into (see the Makefile).
fn setup_python() -> PathBuf {
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".cache")))
        .expect("HOME or XDG_CACHE_HOME");
    cache.join("stimloop/torch-2.13.0/bin/python")
}

fn python_read(path: &Path) -> serde_json::Value {
    python_read_with(path, &[])
}

fn python_read_with(path: &Path, flags: &[&str]) -> serde_json::Value {
    let python = setup_python();
    let out = Command::new(&python)
        .arg(repo("tests/reference/read_mcap.py"))
        .arg(path)
        .args(flags)
        .output()
        .unwrap_or_else(|e| panic!("{}: {e} (run `make setup`)", python.display()));
    assert!(
        out.status.success(),
        "read_mcap.py failed (run `make setup` to install the pinned mcap): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("read_mcap.py prints JSON")
}

// ---- Killed while recording ---------------------------------------------------------------------

const CHILD_ENV: &str = "STIMLOOP_TEST_RECORD_FOREVER";

/// Not a test by itself: with `STIMLOOP_TEST_RECORD_FOREVER=FILE` set, records a real-time
/// simulated session into FILE until killed, printing `sent <session time>` after each step
/// handed to the recorder thread. Without it, returns at once.
#[test]
fn record_forever_child() {
    let Some(path) = std::env::var_os(CHILD_ENV) else {
        return;
    };
    let info = SessionInfo {
        started_unix_ns: unix_now_ns(),
        ..session_info(1, 1e6, 0.0)
    };
    let (tx, rx) = crossbeam_channel::unbounded();
    let recorder = spawn_recorder(PathBuf::from(path), info.clone(), policy_attachments(), rx);
    let mut sim = Simulation::new();
    tx.send(SessionEvent::Started(Box::new(info)))
        .expect("send");
    tx.send(SessionEvent::EpisodeStarted {
        time_s: 0.0,
        episode: 0,
    })
    .expect("send");
    let start = Instant::now();
    for k in 0u64.. {
        let due = start + Duration::from_secs_f64(k as f64 * CONTROL_PERIOD_S);
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
        let (sample, safety, _) = sim.step(0, k as f64 * CONTROL_PERIOD_S);
        let time_s = sample.time_s;
        for event in safety {
            tx.send(SessionEvent::Safety { time_s, event })
                .expect("send");
        }
        tx.send(SessionEvent::Step(sample)).expect("recorder alive");
        println!("sent {time_s}");
    }
    drop(recorder);
}

/// While no event arrives (a pause), what was sent still reaches the disk within the interval.
#[test]
fn an_idle_recorder_flushes_on_time() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("idle.mcap");
    let info = session_info(1, 10.0, 0.0);
    let (tx, rx) = crossbeam_channel::unbounded();
    let recorder = spawn_recorder(path.clone(), info.clone(), Vec::new(), rx);
    let mut sim = Simulation::new();
    tx.send(SessionEvent::Started(Box::new(info)))
        .expect("send");
    for k in 0..2 {
        let (sample, _, _) = sim.step(0, k as f64 * CONTROL_PERIOD_S);
        tx.send(SessionEvent::Step(sample)).expect("send");
    }
    tx.send(SessionEvent::Paused { time_s: 0.2 }).expect("send");
    std::thread::sleep(FLUSH_INTERVAL + Duration::from_millis(300));
    // A copy of the file as it is on disk now, while the recorder still runs.
    let copy = dir.path().join("copy.mcap");
    std::fs::copy(&path, &copy).expect("copy");
    let out = dir.path().join("copy.recovered.mcap");
    review::recover(&copy, &out).expect("recover");
    let r = Recording::open(&out).expect("open");
    assert_eq!(r.steps().count(), 2);
    assert_eq!(r.events.last(), Some(&SessionEvent::Paused { time_s: 0.2 }));
    drop(tx);
    let summary = recorder.join().expect("thread").expect("recorded");
    assert_eq!((summary.events, summary.steps), (4, 2));
    assert!(
        Recording::open(&path).is_ok(),
        "finished when the channel closed"
    );
}

#[test]
fn a_recording_killed_with_sigkill_is_recovered_losing_under_a_second() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("killed.mcap");
    let spawned_ns = unix_now_ns();
    let mut child = Command::new(std::env::current_exe().expect("test binary"))
        .args([
            "--exact",
            "record_forever_child",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, &path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("child starts");
    let last_sent = Arc::new(Mutex::new(None::<f64>));
    let reader = {
        let stdout = child.stdout.take().expect("stdout");
        let last_sent = last_sent.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Some(t) = line.strip_prefix("sent ").and_then(|t| t.parse().ok()) {
                    *last_sent.lock().expect("lock") = Some(t);
                }
            }
        })
    };
    // Wait for the first step, then let it record ~2.5 s.
    let deadline = Instant::now() + Duration::from_secs(60);
    while last_sent.lock().expect("lock").is_none() {
        assert!(Instant::now() < deadline, "the child never recorded");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(2500));
    child.kill().expect("SIGKILL");
    child.wait().expect("reaped");
    reader.join().expect("reader");
    let last_sent = last_sent.lock().expect("lock").expect("some step was sent");
    assert!(last_sent >= 2.0, "{last_sent}");

    let e = Recording::open(&path).expect_err("cut off");
    assert!(e.to_string().contains("--recover"), "{e}");
    let out = dir.path().join("killed.recovered.mcap");
    let report = review::recover(&path, &out).expect("recover");
    assert!(
        !report.was_complete && report.stopped_at.is_none(),
        "{report:?}"
    );
    let last_kept = report.last_time_s.expect("messages kept");
    // Its log times are the wall clock of the child's session: after it was spawned, before now,
    // and its start plus the session time.
    let last_log_time = report.last_log_time_ns.expect("messages kept");
    assert!(
        spawned_ns <= last_log_time && last_log_time <= unix_now_ns(),
        "{spawned_ns} <= {last_log_time} <= now"
    );
    println!(
        "killed after sending {last_sent:.1} s; recovered {} messages up to {last_kept:.1} s \
         (flush interval {FLUSH_INTERVAL:?}, {} bytes dropped)",
        report.messages, report.bytes_dropped
    );
    assert!(
        last_sent - last_kept <= 1.0 + 1e-9,
        "lost {:.2} s (sent {last_sent}, kept {last_kept})",
        last_sent - last_kept
    );
    let r = Recording::open(&out).expect("the recovered file opens with the normal reader");
    assert!(r.problems.len() <= 1, "{:?}", r.problems);
    assert!(matches!(r.events[0], SessionEvent::Started(_)));
    assert!(
        spawned_ns <= r.info.started_unix_ns,
        "started after the spawn"
    );
    assert_eq!(
        last_kept,
        format::session_time_s(last_log_time, Some(r.info.started_unix_ns))
    );
    let last_step = r.steps().last().expect("steps").time_s;
    assert!(last_sent - last_step <= 1.0 + 1e-9, "{last_step}");
    assert_eq!(r.attachments, policy_attachments());
    assert!(r.recovered.is_some());
    // And the reference reader reads it too.
    let py = python_read(&out);
    assert_eq!(py["topics"]["/elbow"]["count"], r.steps().count());
}

/// `stimloop review` on a recording, a cut-off one and its recovery.
#[test]
fn review_command_summarises_exports_and_recovers() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("s.mcap");
    let (events, _) = simulate_session(2, 10.0, 2.0);
    record_all(&path, &events, &policy_attachments());
    let stimloop = |args: &[&std::ffi::OsStr]| {
        Command::new(env!("CARGO_BIN_EXE_stimloop"))
            .arg("review")
            .args(args)
            .output()
            .expect("stimloop runs")
    };
    let csv = dir.path().join("s.csv");
    let out = stimloop(&[path.as_os_str(), "--csv".as_ref(), csv.as_os_str()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    for expected in [
        "patient    demo (Demo patient), vertical-arm, channels biceps",
        "profile    version 4",
        "controller pid, task periodic, simulated patient",
        "ended: completed",
        "episodes   2",
        "limits     applied as designed: rise limit",
        "final stop confirmed",
        "stimulation stopped: session ended",
        "actor.safetensors",
    ] {
        assert!(text.contains(expected), "{expected:?} in\n{text}");
    }
    assert_eq!(
        std::fs::read_to_string(&csv).expect("csv").lines().count(),
        201
    );
    let out = stimloop(&[path.as_os_str(), "--json".as_ref()]);
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON summary");
    let r = Recording::open(&path).expect("open");
    let episodes = r.episodes();
    assert_eq!(json["patient_id"], "demo");
    assert_eq!(json["duration_s"], 22.0);
    assert_eq!(
        json["episodes"][1]["metrics"]["rmse_deg"],
        episodes[1].metrics.rmse_deg
    );
    assert_eq!(
        json["safety_events"].as_array().map(Vec::len),
        Some(r.safety_events().len())
    );

    // Cut off: review refuses and points at --recover; --recover writes FILE.recovered.mcap.
    let bytes = std::fs::read(&path).expect("read");
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 9 / 10]).expect("write");
    let out = stimloop(&[cut.as_os_str()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--recover"));
    let out = stimloop(&["--recover".as_ref(), cut.as_os_str()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fixed = dir.path().join("cut.recovered.mcap");
    assert!(Recording::open(&fixed).is_ok());
    assert!(String::from_utf8_lossy(&out.stdout).contains("messages kept"));
    // Never over the input, nor over an earlier recovery.
    let out = stimloop(&["--recover".as_ref(), cut.as_os_str()]);
    assert!(!out.status.success());
    let out = stimloop(&[
        "--recover".as_ref(),
        cut.as_os_str(),
        "--out".as_ref(),
        cut.as_os_str(),
    ]);
    assert!(!out.status.success());
    assert_eq!(
        std::fs::read(&cut).expect("input").len(),
        bytes.len() * 9 / 10
    );
}

/// Figures for the report: file size per minute of session and recording cost per step.
#[test]
fn size_per_minute_and_cost_per_step() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("minute.mcap");
    let (events, _) = simulate_session(1, 60.0, 0.0);
    let SessionEvent::Started(info) = &events[0] else {
        unreachable!()
    };
    let mut recorder = Recorder::create(&path, info, &[]).expect("create");
    // Per step: writing alone, and the steps whose record() also flushed and synced.
    let (mut plain, mut flushing) = (Vec::new(), Vec::new());
    let mut flushes = 0;
    for event in &events {
        let start = Instant::now();
        recorder.record(event).expect("record");
        let spent = start.elapsed().as_secs_f64() * 1e6;
        if matches!(event, SessionEvent::Step(_)) {
            if recorder.flushes() > flushes {
                flushing.push(spent);
            } else {
                plain.push(spent);
            }
        }
        flushes = recorder.flushes();
    }
    let summary = recorder.finish().expect("finish");
    let bytes = summary.bytes;
    let steps = plain.len() + flushing.len();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let total: f64 = plain.iter().chain(&flushing).sum();
    println!(
        "one minute of session (PID, simulated, {steps} steps, {} events): {:.0} kB in {} chunks; \
         per step {:.1} us median without a flush, {:.0} us median with a flush + sync \
         ({} such steps, every {FLUSH_INTERVAL:?}), {:.1} us mean",
        summary.events,
        bytes as f64 / 1e3,
        summary.flushes,
        median(&mut plain),
        median(&mut flushing),
        flushing.len(),
        total / steps as f64
    );
    assert!(bytes < 2_000_000, "{bytes} bytes per minute");
}

// ---- Anonymised copies for research -------------------------------------------------------------

/// Free text that identifies the patient, in the three fields the copy must empty.
const NAME: &str = "Ann Example-Marker";
const NOTES: &str = "Lives at 12 Marker Street; daughter drives her";
const ELECTRODES: &str = "Marker: left biceps, scar 2 cm above the crease";

/// A recording of a session of a patient with a name and free text, by the project's recorder.
fn identifiable_recording(path: &Path) -> Vec<SessionEvent> {
    let (mut events, _) = simulate_session(2, 10.0, 2.0);
    let SessionEvent::Started(info) = &mut events[0] else {
        panic!("a session starts with Started");
    };
    info.profile.name = NAME.into();
    info.profile.notes = NOTES.into();
    info.profile.channels[0].electrodes = ELECTRODES.into();
    record_all(path, &events, &policy_attachments());
    events
}

/// Every byte a reader can get out of an MCAP file: the file itself (metadata and attachments
/// are stored uncompressed) and every record inside its compressed chunks.
fn every_byte_inside(path: &Path) -> Vec<u8> {
    use mcap::records::Record;
    let bytes = std::fs::read(path).expect("read");
    let mut all = bytes.clone();
    for record in mcap::read::ChunkFlattener::new(&bytes).expect("MCAP") {
        match record.expect("record") {
            Record::Message { data, .. } | Record::Attachment { data, .. } => {
                all.extend_from_slice(&data);
            }
            Record::Schema { data, .. } => all.extend_from_slice(&data),
            Record::Metadata(m) => {
                for (k, v) in m.metadata {
                    all.extend(k.bytes().chain(v.bytes()));
                }
            }
            Record::Channel(c) => all.extend(c.topic.bytes()),
            _ => {}
        }
    }
    all
}

fn contains(haystack: &[u8], needle: &str) -> bool {
    haystack
        .windows(needle.len())
        .any(|w| w == needle.as_bytes())
}

/// (topic, schema name and data, sequence, log time, publish time, data) of every message.
type MessageBytes = (String, String, Vec<u8>, u32, u64, u64, Vec<u8>);

fn messages_of(path: &Path) -> Vec<MessageBytes> {
    let bytes = std::fs::read(path).expect("read");
    mcap::MessageStream::new(&bytes)
        .expect("MCAP")
        .map(|m| {
            let m = m.expect("message");
            let schema = m.channel.schema.as_ref().expect("schema");
            (
                m.channel.topic.clone(),
                schema.name.clone(),
                schema.data.to_vec(),
                m.sequence,
                m.log_time,
                m.publish_time,
                m.data.to_vec(),
            )
        })
        .collect()
}

/// The copy for research: read back by the project's reader with the same events, the profile
/// without name, notes and electrode placement, every other message byte for byte as recorded,
/// and none of the free text anywhere in the file, compressed chunks included.
#[test]
fn an_anonymised_copy_keeps_every_message_but_no_name_or_free_text() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("demo 2026-12-15 15-15.mcap");
    let events = identifiable_recording(&path);
    let before = std::fs::read(&path).expect("read");
    let inside = every_byte_inside(&path);
    for text in [NAME, NOTES, ELECTRODES] {
        assert!(contains(&inside, text), "the recording holds {text:?}");
    }

    let out = dir.path().join("research.mcap");
    let report = review::anonymise(&path, &out).expect("anonymise");
    assert_eq!(report.out, out);
    assert_eq!(report.attachments, policy_attachments().len());
    assert_eq!(
        std::fs::read(&path).expect("read"),
        before,
        "input untouched"
    );

    let original = Recording::open(&path).expect("open");
    let copy = Recording::open(&out).expect("the copy reads");
    let SessionEvent::Started(info) = &events[0] else {
        panic!("Started");
    };
    let mut expected = (**info).clone();
    expected.profile.name.clear();
    expected.profile.notes.clear();
    expected.profile.channels[0].electrodes.clear();
    assert_eq!(copy.info, expected, "only the three fields differ");
    assert_eq!(copy.info, review::anonymised_info(&original.info));
    assert_eq!(copy.info.profile.id, "demo", "the pseudonymous id stays");
    assert_eq!(
        copy.events[0],
        SessionEvent::Started(Box::new(expected.clone()))
    );
    assert_eq!(copy.events[1..], original.events[1..]);
    assert_eq!(copy.attachments, original.attachments);
    assert_eq!(
        Profile::from_toml(Path::new("p.toml"), &copy.profile_toml).expect("valid"),
        expected.profile
    );
    assert_eq!(copy.software_version, original.software_version);

    // Byte for byte: every message but the session's start, with its schema, sequence and times.
    let (a, b) = (messages_of(&path), messages_of(&out));
    assert_eq!(a.len(), b.len());
    assert_eq!(report.messages as usize, a.len());
    let mut differing = Vec::new();
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x.0, y.0);
        assert_eq!(
            (&x.1, &x.2, x.3, x.4, x.5),
            (&y.1, &y.2, y.3, y.4, y.5),
            "{}",
            x.0
        );
        if x.6 != y.6 {
            differing.push((i, x.0.clone()));
        }
    }
    assert_eq!(differing, [(0, "/session".to_owned())], "only the start");

    let inside = every_byte_inside(&out);
    for text in [NAME, NOTES, ELECTRODES] {
        assert!(!contains(&inside, text), "{text:?} left in the copy");
    }
    assert!(contains(&inside, "stimloop.anonymised"));

    // The reference reader (Python `mcap`) sees the same messages, but the start, in both.
    let (pa, pb) = (python_read_digests(&path), python_read_digests(&out));
    let (ma, mb) = (
        pa["messages"].as_array().expect("a"),
        pb["messages"].as_array().expect("b"),
    );
    assert_eq!(ma.len(), a.len());
    assert_eq!(ma.len(), mb.len());
    let differ: Vec<usize> = (0..ma.len()).filter(|&i| ma[i] != mb[i]).collect();
    assert_eq!(differ, [0], "{:?}", ma.first());
    assert_eq!(pa["attachments"], pb["attachments"]);
    let meta = pb["metadata"].as_object().expect("metadata");
    assert_eq!(
        meta["stimloop.anonymised"],
        serde_json::json!(["removed", "software_version"])
    );
    for field in ["profile_toml", "session_info", "started"] {
        let text = pb[field].to_string();
        assert!(text.contains("demo"), "{field}: {text}");
        for secret in [NAME, NOTES, ELECTRODES] {
            assert!(!text.contains(secret), "{field}: {text}");
            assert!(
                pa[field].to_string().contains(secret),
                "{field} in the input"
            );
        }
    }
}

/// No file over the input or any other; nothing left behind when the input does not read.
#[test]
fn anonymise_refuses_to_overwrite_and_leaves_nothing_on_error() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("s.mcap");
    identifiable_recording(&path);
    let before = std::fs::read(&path).expect("read");
    let e = review::anonymise(&path, &path).expect_err("over the input");
    assert!(matches!(e, ReviewError::OutputIsInput(_)), "{e}");
    assert!(e.to_string().contains("the recording itself"), "{e}");
    let other = dir.path().join("taken.mcap");
    std::fs::write(&other, "someone's file").expect("write");
    let e = review::anonymise(&path, &other).expect_err("over another file");
    assert!(matches!(e, ReviewError::OutputExists(_)), "{e}");
    assert_eq!(
        std::fs::read_to_string(&other).expect("read"),
        "someone's file"
    );
    assert_eq!(std::fs::read(&path).expect("read"), before);

    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &before[..before.len() / 2]).expect("write");
    let e = review::anonymise(&cut, &dir.path().join("cut-copy.mcap")).expect_err("cut off");
    assert!(e.to_string().contains("--recover"), "{e}");
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .expect("dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["cut.mcap", "s.mcap", "taken.mcap"],
        "no output, no temporary file"
    );
}

/// `read_mcap.py --digests`: the reference reader's digest of every message, and the texts
/// that hold the profile.
fn python_read_digests(path: &Path) -> serde_json::Value {
    python_read_with(path, &["--digests"])
}

/// The Foxglove layout shipped in assets/ plots what recordings hold: every plotted path names a
/// topic and a field of its schema, and on a recorded session (read with the `mcap` crate, not
/// StimLoop's reader) the first channel's value there is a number.
#[test]
fn the_foxglove_layout_plots_fields_of_the_recording() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("session.mcap");
    let (events, _) = simulate_session(1, 5.0, 0.0);
    record_all(&path, &events, &[]);
    // Angle, target, the level and the true fatigue of the first channel.
    assert_eq!(
        plotted_by_layout("assets/foxglove/stimloop-session.json", &path),
        4
    );
}

/// How many of a Foxglove layout's plot paths hold a number in `recording`'s first message of
/// their topic (index 0 of an array); every path must be a field of its topic's schema.
fn plotted_by_layout(layout: &str, recording: &Path) -> usize {
    use std::collections::BTreeMap;
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(repo(layout)).expect("layout"))
            .expect("the layout is JSON");
    let bytes = std::fs::read(recording).expect("read");
    let mut first: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).expect("MCAP") {
        let m = message.expect("message");
        first
            .entry(m.channel.topic.clone())
            .or_insert_with(|| serde_json::from_slice(&m.data).expect("JSON message"));
    }
    let mut plotted = 0;
    for (id, panel) in layout["configById"].as_object().expect("panels") {
        if let Some(topic) = panel["topicPath"].as_str() {
            assert!(format::Topic::from_name(topic).is_some(), "{id}: {topic}");
        }
        for p in panel["paths"].as_array().into_iter().flatten() {
            let value = p["value"].as_str().expect("a path");
            let (topic, field) = value.split_once('.').expect("topic.field");
            let (field, index) = match field.split_once('[') {
                Some((f, i)) => (f, i.trim_end_matches(']').parse::<usize>().expect("index")),
                None => (field, 0),
            };
            let t = format::Topic::from_name(topic).unwrap_or_else(|| panic!("{id}: {topic}"));
            let schema: serde_json::Value = serde_json::from_str(t.schema()).expect("schema");
            assert!(
                schema["properties"].get(field).is_some(),
                "{id}: {value}: no field {field} in {topic}'s schema"
            );
            if let Some(m) = first.get(topic).filter(|_| index == 0) {
                let v = if m[field].is_array() {
                    &m[field][index]
                } else {
                    &m[field]
                };
                assert!(v.is_number(), "{id}: {value} is {v} in {m}");
                plotted += 1;
            }
        }
    }
    plotted
}

/// A cycling session through the one loop writes the crank's topics (`/crank`, `/crank/target`,
/// in rpm, with their schemas) and no elbow's; the reference reader reads them; the review reads
/// them back as the session published them, and its figures are the session's, in rpm.
#[test]
fn a_cycling_session_records_the_crank_and_review_reads_it_in_rpm() {
    use stimloop::model::patient::PatientSpec;
    use stimloop::session::clock::Pace;
    use stimloop::session::runner::{
        ControllerChoice, RigChoice, SessionConfig, SessionHandle, TaskChoice,
    };
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("ride.mcap");
    let profile = Profile::load(&repo("profiles/demo-cycling.toml")).expect("the demo cyclist");
    let mut config = SessionConfig::new(
        profile,
        ControllerChoice::Pid,
        TaskChoice::Builtin(TaskName::CadenceSteps),
    );
    (config.episodes, config.episode_s, config.rest_s) = (2, 20.0, 5.0);
    config.pace = Pace::AsFastAsPossible;
    config.record = Some(path.clone());
    let rig = RigChoice::Simulated {
        patient: PatientSpec::typical(Plant::Cycling),
    };
    let session = SessionHandle::spawn(config, rig, || {}).expect("starts");
    let events: Vec<SessionEvent> = session.events().iter().collect();
    let outcome = session.join().expect("joins");
    assert_eq!(outcome.reason, EndReason::Completed);
    let steps = steps_of(&events);
    assert_eq!(steps.len(), 400);
    // The second episode starts from a crank stopped by the rest: pushed off again, it pedals.
    let late: Vec<f64> = steps[300..]
        .iter()
        .map(|s| s.velocity_deg_s / 6.0)
        .collect();
    assert!(late.iter().all(|rpm| *rpm > 10.0), "{late:?}");

    let read = python_read(&path);
    let topics = read["topics"].as_object().expect("topics");
    assert_eq!(topics["/crank"]["schema"], "stimloop.Crank");
    assert_eq!(topics["/crank/target"]["schema"], "stimloop.CrankTarget");
    assert_eq!(topics["/crank"]["count"], 400);
    assert!(!topics.contains_key("/elbow") && !topics.contains_key("/target"));
    assert_eq!(read["missing_required"], 0);
    let cadence: Vec<f64> = serde_json::from_value(read["cadence_rpm"].clone()).expect("rpm");
    let target: Vec<f64> = serde_json::from_value(read["target_rpm"].clone()).expect("rpm");
    for ((s, rpm), target) in steps.iter().zip(&cadence).zip(&target) {
        assert!((s.velocity_deg_s / 6.0 - rpm).abs() < 1e-9);
        assert!((s.target_deg / 6.0 - target).abs() < 1e-9);
        assert!((20.0..=45.0).contains(target));
    }

    let recording = Recording::open(&path).expect("reads");
    assert_eq!(recording.events.len(), events.len());
    for (got, sent) in recording.events.iter().zip(&events) {
        match (got, sent) {
            (SessionEvent::Step(got), SessionEvent::Step(sent)) => {
                assert_eq!((got.angle_deg, &got.levels), (sent.angle_deg, &sent.levels));
                assert!((got.velocity_deg_s - sent.velocity_deg_s).abs() < 1e-9);
                assert!((got.target_deg - sent.target_deg).abs() < 1e-9);
            }
            (got, sent) => assert_eq!(got, sent),
        }
    }
    let session_rmse: Vec<f64> = events
        .iter()
        .filter_map(|e| match e {
            SessionEvent::EpisodeEnded { metrics, .. } => Some(metrics.rmse_deg),
            _ => None,
        })
        .collect();
    let review = |args: &[&std::ffi::OsStr]| {
        let out = Command::new(env!("CARGO_BIN_EXE_stimloop"))
            .arg("review")
            .arg(&path)
            .args(args)
            .output()
            .expect("stimloop runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).expect("UTF-8")
    };
    let json: serde_json::Value =
        serde_json::from_str(&review(&["--json".as_ref()])).expect("JSON");
    for (e, rmse) in session_rmse.iter().enumerate() {
        assert_eq!(json["episodes"][e]["metrics"]["rmse_rpm"], *rmse);
        assert_eq!(json["episodes"][e]["recorded"]["rmse_rpm"], *rmse);
        assert!(json["episodes"][e]["metrics"].get("rmse_deg").is_none());
    }
    assert!(review(&[]).contains("(rpm; errors of the cadence reached"));
    let csv = dir.path().join("ride.csv");
    review(&["--csv".as_ref(), csv.as_os_str()]);
    let header = std::fs::read_to_string(&csv).expect("CSV");
    let header = header.lines().next().expect("a header");
    assert!(
        header.contains("crank_deg,cadence_rpm,target_rpm,error_rpm"),
        "{header}"
    );
    assert!(
        header.contains("rect_fem_r") && header.contains("hamstrings_l"),
        "{header}"
    );
    // The PDF report speaks of the crank and the cadence, in rpm.
    let pdf = dir.path().join("ride.pdf");
    review(&["--report".as_ref(), pdf.as_os_str()]);
    let out = Command::new("pdftotext")
        .args(["-layout".as_ref(), pdf.as_os_str(), "-".as_ref()])
        .output()
        .expect("pdftotext (Debian's poppler-utils, which .ci/run installs)");
    let text = String::from_utf8_lossy(&out.stdout);
    for expected in [
        "at most 60 rpm; stalled while stimulated at most 3.0 s",
        "Errors in rpm, of the cadence reached",
        "cadence, rpm",
        "ch6 hamstrings_l",
    ] {
        assert!(text.contains(expected), "{expected:?} in\n{text}");
    }
    assert!(!text.contains("Elbow range"), "{text}");
    // The ride's Foxglove layout plots the cadence, its target, a level and the true fatigue.
    assert_eq!(
        plotted_by_layout("assets/foxglove/stimloop-ride.json", &path),
        4
    );
}
