//! The index over real files: recordings written by the recorder from hand-made steps (their
//! figures worked out by hand), a file cut off, a file that is no recording, the cache.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, SystemTime};

use super::*;
use crate::profile::Profile;
use crate::session::events::{EndReason, FinalStop, SessionEvent, SessionInfo, StepSample, Timing};
use crate::session::recorder::Recorder;
use crate::session::review::summary::FatigueSource;
use crate::units::{ControllerKind, Intensity, Level, Plant};

/// 2026-12-01 09:00 UTC, Unix ns; the sessions are a day apart.
const DAY0_NS: u64 = 1_796_115_600_000_000_000;
const DAY_NS: u64 = 86_400_000_000_000;

/// One step: (angle, target, level) on the one channel, deg.
type Step = (f64, f64, u8);

/// A session of `patient` on day `day` whose episodes have these steps; the true fatigue rises
/// 0.1 a step; with `estimate` the controller's estimate is 0.05 a step.
fn session(patient: &str, day: u64, episodes: &[&[Step]], estimate: bool) -> Vec<SessionEvent> {
    let mut profile =
        Profile::load(Path::new("profiles/demo.toml")).expect("the demo profile loads");
    profile.id = patient.to_owned();
    let info = SessionInfo {
        profile,
        plant: Plant::VerticalArm,
        channels: Plant::VerticalArm.channels().to_vec(),
        controller: ControllerKind::Pid,
        policy: None,
        simulated: true,
        task: "periodic".into(),
        episodes: episodes.len(),
        episode_s: 0.3,
        rest_s: 0.0,
        software_version: env!("CARGO_PKG_VERSION").into(),
        started_unix_ns: DAY0_NS + day * DAY_NS,
        fatigue_estimate_after_s: None,
        profile_version: None,
    };
    let mut events = vec![SessionEvent::Started(Box::new(info))];
    let mut k = 0;
    for (episode, steps) in episodes.iter().enumerate() {
        let time_s = k as f64 * 0.1;
        events.push(SessionEvent::EpisodeStarted { time_s, episode });
        for &(angle_deg, target_deg, level) in *steps {
            k += 1;
            let level = Level::new(level).expect("a level");
            events.push(SessionEvent::Step(StepSample {
                time_s: k as f64 * 0.1,
                episode,
                angle_deg,
                velocity_deg_s: 0.0,
                target_deg,
                action: vec![level.fraction()],
                levels: vec![level],
                intensities: vec![(!level.is_off()).then_some(Intensity {
                    current_ma: 20,
                    pulse_width_us: 200,
                })],
                sublevels: Vec::new(),
                estimated_fatigue: estimate.then(|| vec![0.05 * k as f64]),
                true_fatigue: Some(vec![0.1 * k as f64]),
                hidden: None,
                latency_us: 100,
                sensor_age_us: 1000,
                jitter_us: 0,
            }));
        }
        events.push(SessionEvent::EpisodeEnded {
            time_s: k as f64 * 0.1,
            episode,
            metrics: crate::task::metrics::Metrics::of_steps(
                &[],
                crate::units::Tracking::ElbowAngle,
            ),
            limits: Default::default(),
        });
    }
    events.push(SessionEvent::Ended {
        time_s: k as f64 * 0.1 + 0.05,
        reason: EndReason::StoppedByUser,
        timing: Timing::default(),
        stop: FinalStop::Confirmed,
    });
    events
}

fn record(dir: &Path, name: &str, events: &[SessionEvent]) -> PathBuf {
    let SessionEvent::Started(info) = &events[0] else {
        panic!("a session starts with Started");
    };
    let path = dir.join(name);
    let mut recorder = Recorder::create(&path, info, &[]).expect("create");
    for e in events {
        recorder.record(e).expect("record");
    }
    recorder.finish().expect("finish");
    path
}

fn build(dir: &Path) -> RecordingsIndex {
    RecordingsIndex::build(dir, &mut |_| {}, &AtomicBool::new(false))
}

/// Episode 1: errors 3 and 4 (the angle reached at each next step against the target before),
/// RMSE sqrt(12.5); episode 2: errors 1 and -1, RMSE 1; both: sqrt(27 / 4).
const TWO_EPISODES: [&[Step]; 2] = [
    &[(30.0, 30.0, 0), (33.0, 30.0, 5), (34.0, 30.0, 3)],
    &[(40.0, 40.0, 7), (41.0, 40.0, 0), (39.0, 40.0, 0)],
];

/// Two patients' recordings, one of them cut off, and a file that is no recording.
fn folder() -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    record(d, "a-first.mcap", &session("anna", 0, &TWO_EPISODES, false));
    record(
        d,
        "a-third.mcap",
        &session("anna", 2, &TWO_EPISODES[..1], true),
    );
    record(
        d,
        "b-second.mcap",
        &session("ben", 1, &TWO_EPISODES[1..], false),
    );
    let whole = record(d, "whole.mcap", &session("anna", 3, &TWO_EPISODES, false));
    let bytes = std::fs::read(&whole).expect("read");
    std::fs::write(d.join("a-cut.mcap"), &bytes[..bytes.len() * 2 / 3]).expect("write");
    std::fs::remove_file(&whole).expect("remove");
    std::fs::write(d.join("garbage.mcap"), "not a recording at all").expect("write");
    std::fs::write(d.join("notes.txt"), "not even named like one").expect("write");
    dir
}

fn close(a: Option<f64>, b: f64) -> bool {
    a.is_some_and(|a| (a - b).abs() < 1e-9)
}

#[test]
fn every_recording_is_listed_by_patient_newest_first_and_bad_files_say_why() {
    let dir = folder();
    let index = build(dir.path());
    assert_eq!(index.entries.len(), 5, "every *.mcap file, nothing else");
    assert_eq!((index.read, index.reused), (5, 0));
    assert_eq!(index.cache_problem, None);

    let anna: Vec<String> = index
        .of_patient("anna")
        .iter()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(anna, ["a-cut.mcap", "a-third.mcap", "a-first.mcap"]);
    let ben: Vec<String> = index
        .of_patient("ben")
        .iter()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(ben, ["b-second.mcap"]);

    let first = index.of_patient("anna")[2].session().expect("read");
    let rmse: Vec<Option<f64>> = first.episodes.iter().map(|e| e.rmse_deg).collect();
    assert!(
        close(rmse[0], 12.5f64.sqrt()) && close(rmse[1], 1.0),
        "{rmse:?}"
    );
    assert!(
        close(first.rmse_deg, (27.0f64 / 4.0).sqrt()),
        "{:?}",
        first.rmse_deg
    );
    assert_eq!(first.highest_level, [7]);
    assert!(
        (first.stimulated_s - 0.3).abs() < 1e-9,
        "3 steps stimulated"
    );
    assert!(
        (first.duration_s - 0.65).abs() < 1e-9,
        "{}",
        first.duration_s
    );
    assert_eq!(first.ended, Some(EndReason::StoppedByUser));
    assert_eq!(first.ended_text(), "stopped by the clinician");
    assert_eq!(first.started_unix_ns, DAY0_NS);
    let fatigue = first.fatigue_at_end.as_ref().expect("simulated");
    assert_eq!(fatigue.source, FatigueSource::True);
    assert!(close(fatigue.per_channel[0], 0.6), "{fatigue:?}");
    // The estimate wins where the session recorded one.
    let third = index.of_patient("anna")[1].session().expect("read");
    let fatigue = third.fatigue_at_end.as_ref().expect("estimated");
    assert_eq!(fatigue.source, FatigueSource::Estimated);
    assert!(close(fatigue.per_channel[0], 0.15), "{fatigue:?}");

    // The same numbers as Review and `stimloop review` compute from the file.
    let path = dir.path().join("a-first.mcap");
    let recording = Recording::open(&path).expect("opens");
    assert_eq!(first.rmse_deg, Some(recording.session_metrics().rmse_deg));
    assert_eq!(rmse[0], Some(recording.episodes()[0].metrics.rmse_deg));

    let Content::Unreadable(cut) = &index.of_patient("anna")[0].content else {
        panic!("the cut-off file cannot be read whole");
    };
    assert!(cut.cut_off);
    assert_eq!(
        cut.started_unix_ns,
        Some(DAY0_NS + 3 * DAY_NS),
        "from its metadata"
    );
    let hint = format!(
        "stimloop review --recover {}",
        dir.path().join("a-cut.mcap").display()
    );
    assert!(cut.error.contains(&hint), "{}", cut.error);

    let garbage: Vec<&IndexEntry> = index.unattributed().collect();
    assert_eq!(garbage.len(), 1);
    let Content::Unreadable(g) = &garbage[0].content else {
        panic!("garbage is not a recording");
    };
    assert!(
        !g.cut_off && g.error.contains("not an MCAP file"),
        "{}",
        g.error
    );
}

#[test]
fn the_cache_is_reused_and_a_changed_file_is_read_again() {
    let dir = folder();
    let d = dir.path();
    let first = build(d);
    assert!(d.join(CACHE_FILE).is_file(), "the cache is written");
    let mut seen = Vec::new();
    let again = RecordingsIndex::build(d, &mut |p| seen.push(p), &AtomicBool::new(false));
    assert_eq!((again.read, again.reused), (0, 5));
    assert_eq!(
        again.entries, first.entries,
        "the cache gives back what was read"
    );
    assert_eq!(
        seen,
        [Progress {
            files: 5,
            to_read: 0,
            read: 0
        }]
    );

    // Another recording under the same name (another size); one only touched (same size).
    std::fs::remove_file(d.join("b-second.mcap")).expect("remove");
    record(d, "b-second.mcap", &session("ben", 5, &TWO_EPISODES, false));
    let touched = std::fs::File::options()
        .write(true)
        .open(d.join("a-first.mcap"))
        .expect("open");
    touched
        .set_modified(SystemTime::now() + Duration::from_secs(60))
        .expect("set mtime");
    let changed = build(d);
    assert_eq!((changed.read, changed.reused), (2, 3));
    let ben = changed.of_patient("ben")[0].session().expect("read");
    assert_eq!(
        ben.started_unix_ns,
        DAY0_NS + 5 * DAY_NS,
        "the new file's session"
    );

    // A file removed leaves the index and the cache.
    std::fs::remove_file(d.join("garbage.mcap")).expect("remove");
    assert_eq!(build(d).entries.len(), 4);
    let cached = std::fs::read_to_string(d.join(CACHE_FILE)).expect("cache");
    assert!(!cached.contains("garbage.mcap"), "the cache forgets it");
    assert_eq!(build(d).reused, 4);

    // A damaged cache is reported, ignored and written anew.
    std::fs::write(d.join(CACHE_FILE), "{ torn").expect("write");
    let rebuilt = build(d);
    assert_eq!(rebuilt.read, 4);
    assert!(
        rebuilt
            .cache_problem
            .as_deref()
            .is_some_and(|p| p.contains(CACHE_FILE))
    );
    assert_eq!(build(d).reused, 4);
}

#[test]
fn a_cancelled_build_keeps_what_it_read_and_a_missing_folder_is_empty() {
    let dir = folder();
    let cancel = AtomicBool::new(false);
    let mut reads = 0;
    let index = RecordingsIndex::build(
        dir.path(),
        &mut |p| {
            reads = p.read;
            if p.read == 2 {
                cancel.store(true, std::sync::atomic::Ordering::Relaxed);
            }
        },
        &cancel,
    );
    assert!(index.cancelled);
    assert_eq!((index.read, index.entries.len(), reads), (2, 2, 2));
    assert_eq!(build(dir.path()).reused, 2, "what was read is cached");

    let missing = build(&dir.path().join("not-yet"));
    assert!(missing.entries.is_empty());
    assert_eq!(
        (missing.folder_problem, missing.cache_problem),
        (None, None)
    );
}
