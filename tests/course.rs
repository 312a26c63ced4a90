//! The therapy course on the Patients page, driven through the app's accessibility tree
//! (egui_kittest): a recordings folder of two patients' real recordings (the simulated patient
//! and PID through the recorder), one cut off, one that is no recording. And, ignored by default,
//! the figure for a folder of 1,000 recordings.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] functions

mod common;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use common::wait_until;
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use stimloop::profile::Profile;
use stimloop::session::events::SessionEvent;
use stimloop::session::format::utc;
use stimloop::session::recorder::Recorder;
use stimloop::session::review::Recording;
use stimloop::session::review::index::RecordingsIndex;
use stimloop::session::synthetic::pid_session;
use stimloop::ui::app::Page;
use stimloop::ui::{AppPaths, StimLoopApp};

/// 2026-12-01 09:00 UTC, Unix ns; sessions are days apart.
const DAY0_NS: u64 = 1_796_115_600_000_000_000;
const DAY_NS: u64 = 86_400_000_000_000;

fn demo() -> Profile {
    Profile::load(Path::new("profiles/demo.toml")).unwrap()
}

/// A profiles folder with `demo` and `ben` (the demo profile under another id), recordings and
/// policies beside it.
fn workspace() -> (tempfile::TempDir, AppPaths) {
    let dir = tempfile::tempdir().unwrap();
    let profiles = dir.path().join("profiles");
    std::fs::create_dir_all(&profiles).unwrap();
    std::fs::copy("profiles/demo.toml", profiles.join("demo.toml")).unwrap();
    let mut ben = demo();
    ben.id = "ben".into();
    ben.name = "Ben".into();
    ben.save(&profiles.join("ben.toml")).unwrap();
    let mut paths = AppPaths::beside(profiles);
    paths.shipped_policies = PathBuf::from("assets/pretrained");
    std::fs::create_dir_all(&paths.recordings).unwrap();
    (dir, paths)
}

/// A short session of the PID on the simulated patient (`steps` steps, episodes of 6 s; the
/// target steps from 20 to 45 deg at 10 s) as `patient`'s.
fn session_of(patient: &str, steps: usize) -> Vec<SessionEvent> {
    let mut profile = demo();
    profile.id = patient.into();
    pid_session(&profile, steps, 60)
}

/// Writes `events` (started on day `day`) with the recorder.
fn record(path: &Path, events: &[SessionEvent], day: u64) {
    let mut events = events.to_vec();
    let SessionEvent::Started(info) = &mut events[0] else {
        panic!("a session starts with Started");
    };
    info.started_unix_ns = DAY0_NS + day * DAY_NS;
    let info = info.clone();
    let mut recorder = Recorder::create(path, &info, &[]).unwrap();
    for e in &events {
        recorder.record(e).unwrap();
    }
    recorder.finish().unwrap();
}

/// demo: days 0, 2 and 1 (names out of date order), and one cut off on day 3; ben: days 4 and 5;
/// a file that is no recording.
fn recordings(folder: &Path) {
    let demo = session_of("demo", 110);
    record(&folder.join("demo-a.mcap"), &demo, 0);
    record(&folder.join("demo-b.mcap"), &session_of("demo", 120), 2);
    record(&folder.join("demo-c.mcap"), &demo, 1);
    let ben = session_of("ben", 110);
    record(&folder.join("ben-a.mcap"), &ben, 4);
    record(&folder.join("ben-b.mcap"), &ben, 5);
    let whole = folder.join("whole.mcap");
    record(&whole, &demo, 3);
    let bytes = std::fs::read(&whole).unwrap();
    std::fs::write(folder.join("demo-cut.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    std::fs::remove_file(&whole).unwrap();
    std::fs::write(folder.join("garbage.mcap"), b"PK\x03\x04 not a recording").unwrap();
}

fn app(paths: AppPaths) -> Harness<'static, StimLoopApp> {
    common::app_sized(paths, [1280.0, 900.0])
}

/// Opens `patient`'s course and waits for the index.
fn open_course(h: &mut Harness<'_, StimLoopApp>, patient: &str) {
    h.get_by_label(patient).click();
    h.run_ok();
    h.get_by_label("Therapy course").click();
    h.run_ok();
    wait_until(h, "the recordings to be indexed", |a| {
        !a.patients.course.indexing() && a.patients.course.index.is_some()
    });
}

fn names(app: &StimLoopApp, patient: &str) -> Vec<String> {
    app.patients
        .course
        .recordings(patient)
        .iter()
        .map(|e| e.file_name())
        .collect()
}

/// The y of each label, top to bottom order of `labels`, or None where one is not shown.
fn rows_y(h: &Harness<'_, StimLoopApp>, labels: &[String]) -> Vec<Option<f32>> {
    labels
        .iter()
        .map(|l| h.query_by_label(l).map(|n| n.rect().center().y))
        .collect()
}

#[test]
fn the_course_lists_the_chosen_patients_recordings_newest_first_and_the_bad_files() {
    let (_dir, paths) = workspace();
    recordings(&paths.recordings);
    let folder = paths.recordings.clone();
    let mut h = app(paths);
    open_course(&mut h, "demo — Demo patient");

    assert_eq!(
        names(h.state(), "demo"),
        ["demo-cut.mcap", "demo-b.mcap", "demo-c.mcap", "demo-a.mcap"]
    );
    // On screen: demo's sessions by date, newest on top; none of ben's.
    let dates: Vec<String> = [3, 2, 1, 0].map(|d| utc(DAY0_NS + d * DAY_NS)).to_vec();
    let ys = rows_y(&h, &dates);
    assert!(ys.iter().all(Option::is_some), "{dates:?}: {ys:?}");
    assert!(ys.windows(2).all(|w| w[0] < w[1]), "newest first: {ys:?}");
    let bens: Vec<String> = [4, 5].map(|d| utc(DAY0_NS + d * DAY_NS)).to_vec();
    assert_eq!(rows_y(&h, &bens), [None, None], "only the chosen patient's");

    // The cut-off file is listed as such with the --recover command; the garbage too.
    assert!(h.query_by_label("demo-cut.mcap: cut off").is_some());
    let cut = Recording::open(&folder.join("demo-cut.mcap"))
        .unwrap_err()
        .to_string();
    assert!(cut.contains("stimloop review --recover"), "{cut}");
    assert!(
        h.query_by_label(&cut).is_some(),
        "the reader's words, with the hint"
    );
    let garbage = Recording::open(&folder.join("garbage.mcap"))
        .unwrap_err()
        .to_string();
    assert!(h.query_by_label(&garbage).is_some(), "{garbage} shown");

    // One fact, one number: the RMSE Review computes for the whole session.
    let b = Recording::open(&folder.join("demo-b.mcap")).unwrap();
    let rmse = format!("{:.2}", b.session_metrics().rmse_deg);
    assert!(h.query_all_by_label(&rmse).next().is_some(), "{rmse} shown");

    // The trends plot the same sessions, oldest first.
    let trends = h.state().patients.course.trends("demo");
    let expected: Vec<[f64; 2]> = ["demo-a.mcap", "demo-c.mcap", "demo-b.mcap"]
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let r = Recording::open(&folder.join(f)).unwrap();
            [(k + 1) as f64, r.session_metrics().rmse_deg]
        })
        .collect();
    assert_eq!(trends.rmse, expected);
    assert_eq!(trends.stimulated.len(), 3);
    assert!(
        trends.highest_level[0].iter().all(|p| p[1] > 0.0),
        "{trends:?}"
    );
    assert!(trends.stimulated.iter().all(|p| p[1] > 0.0), "{trends:?}");

    // Ben's course holds only ben's.
    h.get_by_label("Profile").click();
    h.run_ok();
    open_course(&mut h, "ben — Ben");
    assert_eq!(names(h.state(), "ben"), ["ben-b.mcap", "ben-a.mcap"]);
    assert_eq!(rows_y(&h, &dates[1..]), [None, None, None]);
    assert!(
        h.query_by_label(&garbage).is_some(),
        "shown on every course"
    );
}

/// The "Open in Review" buttons, top to bottom.
fn buttons<'a>(h: &'a Harness<'_, StimLoopApp>, label: &'a str) -> Vec<egui_kittest::Node<'a>> {
    let mut all: Vec<_> = h.query_all_by_label(label).collect();
    all.sort_by(|a, b| a.rect().center().y.total_cmp(&b.rect().center().y));
    all
}

#[test]
fn open_in_review_and_compare_open_the_right_recordings() {
    let (_dir, paths) = workspace();
    recordings(&paths.recordings);
    let folder = paths.recordings.clone();
    let mut h = app(paths);
    open_course(&mut h, "demo — Demo patient");

    // The second readable row from the top: demo-c (day 1).
    buttons(&h, "Open in Review")[1].click();
    h.run_ok();
    wait_until(&mut h, "the recording to open in Review", |a| {
        a.review.a.is_some()
    });
    assert_eq!(h.state().shared.page, Page::Review);
    let opened = h.state().review.a.as_ref().unwrap();
    assert_eq!(
        opened.path.as_deref(),
        Some(folder.join("demo-c.mcap").as_path())
    );

    h.get_by_label("Patients").click();
    h.run_ok();
    let boxes = buttons(&h, "compare");
    assert_eq!(boxes.len(), 3, "one per readable recording");
    boxes[0].click(); // demo-b, day 2: session 3
    h.run_ok();
    buttons(&h, "compare")[2].click(); // demo-a, day 0: session 1
    h.run_ok();
    assert!(
        h.query_by_label("Comparing session 1 and session 3")
            .is_some()
    );
    h.get_by_label("Open both in Review").click();
    h.run_ok();
    wait_until(&mut h, "both recordings in Review", |a| {
        a.review.a.as_ref().is_some_and(|o| o.name == "demo-a.mcap") && a.review.b.is_some()
    });
    let b = h.state().review.b.as_ref().unwrap();
    assert_eq!(
        b.path.as_deref(),
        Some(folder.join("demo-b.mcap").as_path())
    );
}

/// README's figure: 1,000 recordings (2 s sessions, 800 of the chosen patient). Run with
/// `cargo test --test course thousand -- --ignored --nocapture`.
#[test]
#[ignore = "writes 1,000 recordings (about a minute); prints the README's figure"]
fn a_thousand_recordings_index_once_then_the_course_opens_within_a_second() {
    let (_dir, paths) = workspace();
    let (demo, ben) = (session_of("demo", 20), session_of("ben", 20));
    let written = Instant::now();
    for k in 0..1000u64 {
        let (events, who) = if k % 5 == 4 {
            (&ben, "ben")
        } else {
            (&demo, "demo")
        };
        record(
            &paths.recordings.join(format!("{who}-{k:04}.mcap")),
            events,
            k,
        );
    }
    let written = written.elapsed();
    let first = Instant::now();
    let index = RecordingsIndex::build(&paths.recordings, &mut |_| {}, &AtomicBool::new(false));
    let first = first.elapsed();
    assert_eq!((index.read, index.entries.len()), (1000, 1000));
    let cached = Instant::now();
    let again = RecordingsIndex::build(&paths.recordings, &mut |_| {}, &AtomicBool::new(false));
    let cached = cached.elapsed();
    assert_eq!(again.reused, 1000);

    // The app opened afresh: choose the patient, open the course, until its rows are drawn.
    let mut h = app(paths);
    h.get_by_label("demo — Demo patient").click();
    h.run_ok();
    let opened = Instant::now();
    h.get_by_label("Therapy course").click();
    wait_until(&mut h, "the course", |a| a.patients.course.index.is_some());
    let newest = utc(DAY0_NS + 998 * DAY_NS);
    assert!(
        h.query_by_label(&newest).is_some(),
        "the newest row is drawn"
    );
    let opened = opened.elapsed();
    assert_eq!(names(h.state(), "demo").len(), 800);
    println!(
        "1,000 recordings written in {:.1} s; first index {:.2} s; index from the cache {:.0} ms; \
         course view opened from the cache (click to rows drawn) {:.0} ms",
        written.as_secs_f64(),
        first.as_secs_f64(),
        cached.as_secs_f64() * 1e3,
        opened.as_secs_f64() * 1e3
    );
    assert!(opened < Duration::from_secs(1), "{opened:?}");
}
