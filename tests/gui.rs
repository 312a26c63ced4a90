//! The desktop app driven through its accessibility tree (egui_kittest), as a clinician would:
//! by the labels of its controls. Real profiles on disk, the real session runner against the
//! simulated patient, the real recording read back on the Review page.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] functions

mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::wait_until;
use egui_kittest::Harness;
use egui_kittest::kittest::{NodeT, Queryable};
use stimloop::profile::Profile;
use stimloop::session::events::EndReason;
use stimloop::session::notes::{Comfort, SessionNotes, SkinCheck};
use stimloop::session::review::Recording;
use stimloop::ui::anonymise_panel::{ANONYMISE, OUTPUT, WRITE, default_output};
use stimloop::ui::app::Page;
use stimloop::ui::notes_form::{COMFORT, SAVE_NOTES};
use stimloop::ui::prepare::PERSONALISE;
use stimloop::ui::widgets::EMERGENCY_STOP;
use stimloop::ui::{AppPaths, StimLoopApp};

/// A profiles folder holding the demo profile, with recordings and policies beside it.
fn workspace() -> (tempfile::TempDir, AppPaths) {
    let dir = tempfile::tempdir().unwrap();
    let profiles = dir.path().join("profiles");
    std::fs::create_dir_all(&profiles).unwrap();
    std::fs::copy("profiles/demo.toml", profiles.join("demo.toml")).unwrap();
    let mut paths = AppPaths::beside(profiles);
    paths.shipped_policies = PathBuf::from("assets/pretrained");
    (dir, paths)
}

fn app(paths: AppPaths) -> Harness<'static, StimLoopApp> {
    common::app_sized(paths, [1280.0, 1200.0])
}

/// `name` is `demo YYYY-MM-DD HH-MM` (local time) and then `suffix`.
fn assert_named_for_people(name: &str, suffix: &str) {
    let time = name
        .strip_prefix("demo ")
        .and_then(|n| n.strip_suffix(suffix));
    assert!(
        time.is_some_and(|t| chrono::NaiveDateTime::parse_from_str(t, "%Y-%m-%d %H-%M").is_ok()),
        "{name}"
    );
}

fn set_number(h: &mut Harness<'_, StimLoopApp>, label: &str, value: f64) {
    h.get_by_label(label).set_value_accesskit(value);
    h.run();
}

fn read_profile(path: &Path) -> Profile {
    Profile::load(path).unwrap()
}

#[test]
fn create_and_edit_a_profile_with_a_validation_error() {
    let (_dir, paths) = workspace();
    let profiles = paths.profiles.clone();
    let mut h = app(paths);
    h.get_by_label("New patient").click();
    h.run();
    h.get_by_label("Pseudonymous id")
        .set_text_value_accesskit("p-0042");
    h.run();
    set_number(&mut h, "Max level", 9.0);
    h.get_by_label("Lower level's current, pulse width in 1 us steps")
        .click();
    h.run();
    // Elbow min above max: refused, with the reason beside the field, Save disabled.
    set_number(&mut h, "Elbow min", 125.0);
    h.get_by_label_contains("⚠ limits.elbow_min_deg/elbow_max_deg");
    assert!(h.get_by_label("Save").accesskit_node().is_disabled());
    assert!(!profiles.join("p-0042.toml").exists());
    set_number(&mut h, "Elbow min", 10.0);
    assert!(
        h.query_by_label_contains("⚠ limits.elbow_min_deg")
            .is_none()
    );
    h.get_by_label("Save").click();
    h.run();
    let saved = read_profile(&profiles.join("p-0042.toml"));
    assert_eq!(saved.limits.max_level, 9);
    assert_eq!(saved.limits.elbow_min_deg, Some(10.0));
    assert_eq!(saved.resolution, stimloop::profile::Resolution::PulseWidth);
    assert!(!h.state().patients.dirty());

    // Edit again, try to leave: the unsaved-changes question; discard keeps the file as saved.
    set_number(&mut h, "Max level", 11.0);
    assert!(h.state().patients.dirty());
    h.get_by_label("Connect").click();
    h.run();
    h.get_by_label("Save changes to this profile?");
    assert_eq!(h.state().shared.page, Page::Patients);
    h.get_by_label("Discard and continue").click();
    h.run();
    assert_eq!(h.state().shared.page, Page::Connect);
    assert_eq!(
        read_profile(&profiles.join("p-0042.toml")).limits.max_level,
        9
    );

    // Search, duplicate, archive.
    h.get_by_label("Patients").click();
    h.run();
    h.get_by_label("Duplicate").click();
    h.run();
    assert_eq!(
        read_profile(&profiles.join("p-0042-copy.toml"))
            .limits
            .max_level,
        9
    );
    h.get_by_label("Archive").click();
    h.run();
    assert!(!profiles.join("p-0042-copy.toml").exists());
    assert!(profiles.join("archive/p-0042-copy.toml").exists());
    h.get_by_label("Search").set_text_value_accesskit("0042");
    h.run();
    assert!(h.query_by_label("demo — Demo patient").is_none());
    h.get_by_label("p-0042");
}

#[test]
fn a_simulated_session_runs_and_the_emergency_stop_stops_it() {
    let (dir, paths) = workspace();
    let recordings = paths.recordings.clone();
    // Its history holds the demo profile as version 1: the session records that version.
    let demo = paths.profiles.join("demo.toml");
    let now = std::time::SystemTime::now();
    let version = stimloop::profile::history::save(&read_profile(&demo), &demo, None, now);
    assert_eq!(version.unwrap(), 1);
    let mut h = app(paths);
    h.get_by_label("demo — Demo patient").click();
    h.run();
    h.get_by_label("Use this patient ▶").click();
    h.run();
    assert_eq!(h.state().shared.page, Page::Connect);
    h.get_by_label("Check connection").click();
    // The check runs on its own thread, repainting: step, then wait for it.
    h.step();
    wait_until(&mut h, "the connection check", |a| {
        a.connect.check.as_ref().is_some_and(|c| c.passed())
    });
    h.get_by_label_contains("Stimulator: ✔ simulated stimulator ready");
    h.get_by_label_contains("Sensor: ✔ elbow");
    h.get_by_label("Use this connection ▶").click();
    h.run();
    assert_eq!(h.state().shared.page, Page::Prepare);
    h.get_by_label("Continue to Run ▶").click();
    h.run();
    set_number(&mut h, "Episode length", 30.0);
    h.get_by_label("▶ Start session").click();
    h.run();
    assert!(h.state().run.session_live(), "{:?}", h.state().run.message);
    // The periodic task asks for 70 deg first: the PID lifts the forearm.
    wait_until(&mut h, "the elbow to rise by 10 deg", |a| {
        let view = &a.run.live.as_ref().unwrap().view;
        let first = view.angle_deg.value.first().copied().unwrap_or(0.0);
        view.angle_deg.last().is_some_and(|now| now - first > 10.0)
    });
    assert!(h.state().run.live.as_ref().unwrap().view.stimulating());
    h.get_by_label(EMERGENCY_STOP).click();
    // Events may still be arriving: step, as `wait_until` does, rather than run to a settle.
    h.step();
    wait_until(&mut h, "the session to end", |a| !a.run.session_live());
    let view = &h.state().run.live.as_ref().unwrap().view;
    assert!(!view.stimulating());
    assert_eq!(
        view.ended(),
        Some(&EndReason::Safety("emergency stop".into()))
    );
    let stop = view
        .safety
        .iter()
        .find(|n| n.stop && n.text.contains("emergency stop"))
        .unwrap_or_else(|| panic!("{:?}", view.safety));
    let levels = &view.levels[0];
    let after: Vec<_> = (0..levels.len())
        .filter(|&i| levels.time_s[i] > stop.time_s && levels.value[i] > 0.0)
        .collect();
    assert!(after.is_empty(), "pulses after the stop at steps {after:?}");
    h.get_by_label_contains("stimulation stopped: emergency stop");
    h.get_by_label("○ stimulation off");
    h.get_by_label("ended: stopped by the safety gate: emergency stop");
    assert!(
        h.query_by_label(EMERGENCY_STOP).is_none(),
        "no session left to stop"
    );
    let recording = h.state().run.live.as_ref().unwrap().recording.clone();
    assert!(
        recording.is_some_and(|r| r.starts_with(&recordings)),
        "recording on by default"
    );

    // Review the session: its metrics and plots, and its steps exported as CSV.
    let steps = h.state().run.live.as_ref().unwrap().view.steps;
    h.get_by_label("Review this session").click();
    h.run();
    assert_eq!(h.state().shared.page, Page::Review);
    h.get_by_label("whole session");
    assert_eq!(h.state().review.a.as_ref().unwrap().view.steps, steps);
    h.get_by_label("Export CSV").click();
    h.run();
    let csv = recording_path(&h).with_extension("csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(
        text.lines().count(),
        steps + 1,
        "a header and one row per step"
    );
    assert!(text.starts_with(
        "time_s,episode,angle_deg,velocity_deg_s,target_deg,error_deg,action_biceps,\
         stimulation_biceps,level_biceps,current_ma_biceps,pulse_width_us_biceps,"
    ));

    // The same session opened from its MCAP file: the recording holds what was shown live.
    let live = h
        .state()
        .review
        .a
        .as_ref()
        .unwrap()
        .view
        .angle_deg
        .value
        .clone();
    h.state_mut().review.a = None;
    h.state_mut().review.open_field.text = recording_path(&h).display().to_string();
    h.get_by_label("Open").click();
    h.step();
    wait_until(&mut h, "the recording to load", |a| a.review.a.is_some());
    let opened = h.state().review.a.as_ref().unwrap();
    assert_eq!(opened.view.steps, steps);
    assert_eq!(opened.view.info.as_ref().unwrap().profile_version, Some(1));
    h.get_by_label_contains("patient demo · profile version 1 · ");
    assert_eq!(opened.view.angle_deg.value, live);
    assert_eq!(
        opened.view.ended(),
        Some(&EndReason::Safety("emergency stop".into()))
    );

    // One truth: the page shows the metrics `stimloop review` computes for the same file, and
    // its Export CSV writes the same bytes as `stimloop review --csv`.
    let file = Recording::open(&recording_path(&h)).expect("the recording reads back");
    let reviewed = file.episodes();
    assert!(!reviewed.is_empty());
    let shown = opened.view.episode_metrics();
    assert_eq!(shown.len(), reviewed.len());
    for ((episode, metrics), review) in shown.iter().zip(&reviewed) {
        assert_eq!((*episode, *metrics), (review.episode, review.metrics));
        let rmse = format!("{:.2} deg", review.metrics.rmse_deg);
        assert!(h.query_all_by_label(&rmse).next().is_some(), "{rmse} shown");
    }
    let from_cli = dir.path().join("review.csv");
    file.write_csv(&from_cli).unwrap();
    h.get_by_label("Export CSV").click();
    h.run();
    assert_eq!(
        std::fs::read_to_string(&csv).unwrap(),
        std::fs::read_to_string(&from_cli).unwrap(),
        "the app's CSV is the review command's"
    );
    drop(dir);
}

fn recording_path(h: &Harness<'_, StimLoopApp>) -> PathBuf {
    h.state()
        .run
        .live
        .as_ref()
        .unwrap()
        .recording
        .clone()
        .unwrap()
}

/// Frame time with a 30-minute session (18,000 steps) plotted: the Run page's sliding window and
/// the Review page's whole-session view, UI pass plus tessellation (what the GPU then draws is a
/// few thousand vertices). Printed for the README; asserted with room for a loaded CI machine.
#[test]
fn plots_of_a_30_minute_session_draw_within_a_frame() {
    use stimloop::session::view::SessionView;
    use stimloop::ui::plots::{TimeWindow, session_plots};
    let profile = Profile::load(Path::new("profiles/demo.toml")).unwrap();
    let events = stimloop::session::synthetic::pid_session(&profile, 18_000, 1_800);
    let view = SessionView::from_events(&events);
    assert_eq!(view.steps, 18_000);
    for (name, window) in [
        ("live, 60 s window", TimeWindow::Live { seconds: 60.0 }),
        ("live, 10 min window", TimeWindow::Live { seconds: 600.0 }),
        ("review, whole session", TimeWindow::Review),
    ] {
        let mut h = Harness::builder()
            .with_size([1280.0, 860.0])
            .build_ui_state(
                move |ui, view: &mut SessionView| {
                    session_plots(ui, view, "bench", window, 240.0);
                },
                view.clone(),
            );
        h.run_steps(5);
        let frames = 60;
        let start = Instant::now();
        for _ in 0..frames {
            h.step();
            let out = h.output();
            let _ = h.ctx.tessellate(out.shapes.clone(), out.pixels_per_point);
        }
        let ms = start.elapsed().as_secs_f64() * 1e3 / f64::from(frames);
        eprintln!("{name}: {ms:.2} ms per frame (18,000 steps)");
        assert!(ms < 50.0, "{name}: {ms:.1} ms per frame");
    }
}

/// Issue 11's figure: the learner's time per rest while the app's UI thread draws the Run page
/// about 60 times a second (each frame tessellated, as the window's are) and the session runs:
/// the demo patient, the shipped demo policy fine-tuned between four 180 s episodes.
#[test]
#[ignore = "four 180 s episodes with fine-tuning (a minute or two); prints the learner's time per rest"]
fn learner_time_per_rest_while_the_app_draws() {
    let (_dir, paths) = workspace();
    let mut h = app(paths);
    choose_and_check_simulated(&mut h, "demo — Demo patient");
    h.get_by_label("Use this connection ▶").click();
    h.run();
    h.get_by_label("Continue to Run ▶").click();
    h.run();
    h.get_by_label("Fine-tune the policy between episodes")
        .click();
    set_number(&mut h, "Episodes", 4.0);
    set_number(&mut h, "Episode length", 180.0);
    h.get_by_label("Simulated patient: run faster than real time")
        .click();
    h.run();
    h.get_by_label("▶ Start session").click();
    h.step();
    let start = Instant::now();
    let mut frames = 0u32;
    while h.state().run.session_live() {
        assert!(
            start.elapsed() < Duration::from_secs(900),
            "the session never ended"
        );
        let frame = Instant::now();
        h.step();
        let out = h.output();
        let _ = h.ctx.tessellate(out.shapes.clone(), out.pixels_per_point);
        frames += 1;
        if let Some(rest) = Duration::from_millis(16).checked_sub(frame.elapsed()) {
            std::thread::sleep(rest);
        }
    }
    let view = &h.state().run.live.as_ref().unwrap().view;
    let times: Vec<f64> = view.learner.iter().map(|(_, u)| u.learning_s).collect();
    let fps = f64::from(frames) / start.elapsed().as_secs_f64();
    eprintln!(
        "learner per rest with the UI drawing ({fps:.0} frames/s): {}; ended: {:?}",
        times
            .iter()
            .map(|t| format!("{t:.1} s"))
            .collect::<Vec<_>>()
            .join(", "),
        view.ended()
    );
    assert!(!times.is_empty(), "no fine-tuning round ran");
}

/// The emulated RehaStim 1 and elbow sensor (real pseudo-terminals), the demo patient behind
/// them.
fn emulator() -> stimloop::hw::emulator::EmulatorHandle {
    use stimloop::hw::emulator::{Emulator, EmulatorConfig};
    let profile = Profile::load(Path::new("profiles/demo.toml")).unwrap();
    let mut config =
        EmulatorConfig::new(profile, stimloop::model::patient::PatientParams::typical());
    config.initial_angle_deg = 20.0;
    Emulator::start(config).unwrap()
}

/// What the emulated stimulator received, decoded.
fn wire(
    emulator: &stimloop::hw::emulator::EmulatorHandle,
) -> Vec<stimloop::hw::sciencemode::Command> {
    emulator
        .received()
        .into_iter()
        .filter_map(|r| r.decoded.ok())
        .collect()
}

/// Every pulse on the wire is one the profile allows on channel 1 (a level up to the max level,
/// or with pulse-width resolution a level's current with a pulse below the next level's charge),
/// and a Stop follows the last update.
fn assert_safe_and_stopped(commands: &[stimloop::hw::sciencemode::Command]) {
    use stimloop::hw::sciencemode::Command;
    let profile = Profile::load(Path::new("profiles/demo.toml")).unwrap();
    let allowed = profile.allowed_pulses(0);
    for c in commands {
        if let Command::Update(u) = c {
            for (_, p) in u.entries() {
                let pulse = (p.current.milliamps(), p.pulse_width.micros());
                assert!(
                    pulse == (0, 0)
                        || allowed.iter().any(|a| a.current_ma == pulse.0
                            && a.pulse_width_us.contains(&pulse.1)),
                    "{pulse:?} is not a pulse of the profile"
                );
            }
        }
    }
    let last_update = commands
        .iter()
        .rposition(|c| matches!(c, Command::Update(_)));
    let last_stop = commands.iter().rposition(|c| matches!(c, Command::Stop));
    assert!(
        last_update.is_some() && last_stop > last_update,
        "no Stop after the last update: {commands:?}"
    );
}

/// Chooses the demo patient and the emulator's ports on Connect, and waits for the connection
/// check to pass, as a clinician would.
fn check_connection_to(
    h: &mut Harness<'_, StimLoopApp>,
    emulator: &stimloop::hw::emulator::EmulatorHandle,
) {
    start_connection_check(h, emulator, "demo — Demo patient");
    wait_until(h, "the connection check", |a| {
        a.connect.check.as_ref().is_some_and(|c| c.passed())
    });
}

/// Chooses the patient `label`, types the emulator's ports on Connect and starts the check.
fn start_connection_check(
    h: &mut Harness<'_, StimLoopApp>,
    emulator: &stimloop::hw::emulator::EmulatorHandle,
    label: &str,
) {
    h.get_by_label(label).click();
    h.run();
    h.get_by_label("Use this patient ▶").click();
    h.run();
    h.get_by_label("RehaStim 1 stimulator and elbow sensor")
        .click();
    h.run();
    h.get_by_label("Stimulator port path")
        .set_text_value_accesskit(&emulator.stimulator_path().display().to_string());
    h.get_by_label("Sensor port path")
        .set_text_value_accesskit(&emulator.sensor_path().display().to_string());
    h.run();
    h.get_by_label("Check connection").click();
    // The check runs on its own thread, repainting: step.
    h.step();
}

/// A stimulator that stops answering mid-session never confirms the final Stop: the Run page
/// must not say "stimulation off" but tell the clinician to press the stimulator's own button.
/// At the first hardware connection the app says once what software cannot catch.
#[test]
fn an_unconfirmed_final_stop_shows_the_red_banner_not_stimulation_off() {
    use stimloop::hw::emulator::{Emulator, EmulatorConfig, Fault};
    use stimloop::session::events::UNCONFIRMED_STOP_ADVICE;
    use stimloop::ui::app::HARDWARE_LIMITS_NOTICE;
    let (_dir, paths) = workspace();
    let profile = Profile::load(Path::new("profiles/demo.toml")).unwrap();
    let mut config =
        EmulatorConfig::new(profile, stimloop::model::patient::PatientParams::typical());
    config.initial_angle_deg = 20.0;
    // Deaf from 5 s on: time enough to connect and start stimulating.
    config.faults = vec!["no-answer@5".parse::<Fault>().unwrap()];
    let emulator = Emulator::start(config).unwrap();
    let mut h = app(paths);
    check_connection_to(&mut h, &emulator);
    h.get_by_label("Use this connection ▶").click();
    h.run();
    h.get_by_label(HARDWARE_LIMITS_NOTICE);
    h.get_by_label("I understand").click();
    h.run();
    assert!(h.state().shared.settings.hardware_limits_acknowledged);
    assert!(h.query_by_label("I understand").is_none(), "said once");
    h.get_by_label("Run").click();
    h.run();
    set_number(&mut h, "Episode length", 30.0);
    h.get_by_label("▶ Start session").click();
    h.step();
    assert!(
        emulator.started().elapsed() < Duration::from_secs(4),
        "too slow to reach the session before the fault"
    );
    wait_until(&mut h, "the session to end by the fault", |a| {
        !a.run.session_live()
    });
    let view = &h.state().run.live.as_ref().unwrap().view;
    assert!(
        matches!(
            view.ended(),
            Some(EndReason::Rig(stimloop::closed_loop::RigFault::Link(why))) if why.contains("no ack")
        ),
        "{:?}",
        view.ended()
    );
    assert!(view.stop_unconfirmed().is_some());
    h.get_by_label(UNCONFIRMED_STOP_ADVICE);
    assert!(
        h.query_by_label("○ stimulation off").is_none(),
        "\"off\" shown without an acknowledged Stop"
    );
    assert!(emulator.stimulating(), "the deaf device kept stimulating");
}

#[test]
fn the_app_calibrates_and_runs_a_session_on_the_emulated_stimulator() {
    use stimloop::hw::sciencemode::Command;
    let (_dir, paths) = workspace();
    let recordings = paths.recordings.clone();
    let emulator = emulator();
    let mut h = app(paths);
    check_connection_to(&mut h, &emulator);
    h.get_by_label_contains("Stop acknowledged");
    h.get_by_label_contains("Sensor: ✔ elbow");
    assert_eq!(
        wire(&emulator),
        [Command::Stop],
        "the check stimulates nothing"
    );
    h.get_by_label("Use this connection ▶").click();
    h.run();

    // Guided calibration on the stimulator: one burst at level 4, the emergency stop armed
    // while it runs, then Stop on the wire.
    h.get_by_label("Patients").click();
    h.run();
    h.get_by_label("Calibrate channel 1").click();
    h.run();
    h.get_by_label_contains("Bursts go to the stimulator");
    set_number(&mut h, "Channel 1 level to try", 4.0);
    h.get_by_label("Stimulate level 4 for 1 s").click();
    h.step();
    wait_until(&mut h, "the burst to start", |a| a.patients.burst_running());
    h.get_by_label(EMERGENCY_STOP);
    wait_until(&mut h, "the burst to end", |a| !a.patients.burst_running());
    h.get_by_label_contains("level 4: elbow rose");
    let burst = wire(&emulator);
    assert!(
        matches!(burst[1], Command::Init(_)),
        "after the check's Stop: {burst:?}"
    );
    assert_eq!(
        burst
            .iter()
            .filter(|c| matches!(c, Command::Update(_)))
            .count(),
        10,
        "one second of 100 ms updates"
    );
    assert_safe_and_stopped(&burst);
    // The burst is kept beside the patient's recordings for their twin: what was sent (level
    // 4's charge at most, reached through the ramp) and the elbow that followed.
    let kept: Vec<_> = std::fs::read_dir(&recordings)
        .expect("the recordings folder")
        .map(|e| e.expect("entry").path())
        .collect();
    assert_eq!(kept.len(), 1, "{kept:?}");
    let name = kept[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(
        name.starts_with("calibration demo ") && name.ends_with(".json"),
        "{name}"
    );
    let record = stimloop::session::calibration_record::CalibrationRecord::load(&kept[0])
        .expect("a calibration record");
    assert_eq!(record.bursts.len(), 1);
    let b = &record.bursts[0];
    assert_eq!((b.channel, b.level, b.stopped.as_deref()), (1, 4, None));
    let level_4 = f64::from(stimloop::profile::Profile::demo().channels[0].levels[3].charge_nc());
    let charges: Vec<f64> = b.steps.iter().map(|s| s.charge_nc[0]).collect();
    assert_eq!(
        charges.iter().filter(|q| **q > 0.0).count(),
        10,
        "{charges:?}"
    );
    assert!(charges.iter().all(|q| *q <= level_4), "{charges:?}");
    assert_eq!(charges[9], level_4, "{charges:?}");
    assert!(b.steps.len() > 10, "the watch after the burst is kept too");
    // Prepare can personalise from it before any session.
    h.get_by_label("Prepare").click();
    h.run();
    h.get_by_label(PERSONALISE).click();
    wait_until(&mut h, "the recordings to be indexed", |a| {
        a.prepare.personalise && !a.prepare.indexing()
    });
    h.get_by_label_contains("fitted to their newest calibration's bursts");
    assert_eq!(h.state().prepare.calibration.as_ref(), Some(&kept[0]));
    h.get_by_label(PERSONALISE).click();
    h.run();

    // A session on the stimulator: the PID lifts the forearm; the emergency stop ends it.
    h.get_by_label("Run").click();
    h.run();
    set_number(&mut h, "Episode length", 30.0);
    h.get_by_label("▶ Start session").click();
    h.step();
    assert!(h.state().run.session_live(), "{:?}", h.state().run.message);
    wait_until(&mut h, "the elbow to rise by 10 deg", |a| {
        let view = &a.run.live.as_ref().unwrap().view;
        let first = view.angle_deg.value.first().copied().unwrap_or(0.0);
        view.angle_deg.last().is_some_and(|now| now - first > 10.0)
    });
    let sent = wire(&emulator).len();
    h.get_by_label(EMERGENCY_STOP).click();
    h.step();
    wait_until(&mut h, "the session to end", |a| !a.run.session_live());
    std::thread::sleep(Duration::from_millis(100));
    let all = wire(&emulator);
    assert!(all.len() > sent);
    assert_safe_and_stopped(&all);
    assert_eq!(all.last(), Some(&Command::Stop));
    let view = &h.state().run.live.as_ref().unwrap().view;
    assert_eq!(
        view.ended(),
        Some(&EndReason::Safety("emergency stop".into()))
    );
    assert!(
        view.true_fatigue.iter().all(|s| s.is_empty()),
        "no true fatigue from hardware"
    );
    assert!(!view.info.as_ref().unwrap().simulated);
}

#[test]
fn the_connect_page_calibrates_the_emulated_sensor() {
    use stimloop::ui::connect::{CLEAR_CALIBRATION, SET_ZERO};
    let (_dir, paths) = workspace();
    let emulator = emulator();
    let mut h = app(paths);
    check_connection_to(&mut h, &emulator);
    h.get_by_label("Calibration: ✔ calibrated");
    let angle = |a: &StimLoopApp| {
        a.connect
            .check
            .as_ref()
            .and_then(|c| c.last_angle_deg)
            .unwrap()
    };
    assert!(
        (angle(h.state()) - 20.0).abs() < 3.0,
        "offset 0 at the start"
    );

    // Cleared: the check no longer passes, and says what to do.
    h.get_by_label(CLEAR_CALIBRATION).click();
    h.run();
    wait_until(&mut h, "the calibration to clear", |a| {
        a.connect.check.as_ref().is_some_and(|c| !c.passed())
    });
    h.get_by_label_contains("not calibrated: straighten the arm and press Set zero");
    assert!(
        h.get_by_label("Use this connection ▶")
            .accesskit_node()
            .is_disabled()
    );

    // Set zero with the arm at rest: calibrated again, the angle about 0.
    h.get_by_label(SET_ZERO).click();
    h.run();
    wait_until(&mut h, "the angle to be re-zeroed", |a| {
        a.connect.check.as_ref().is_some_and(|c| c.passed()) && angle(a).abs() < 0.5
    });
    h.get_by_label("Calibration: ✔ calibrated");
    h.get_by_label_contains("Sent set zero");
    assert_eq!(emulator.stats().sensor_commands, 2);
    assert!(!emulator.stimulating(), "calibrating stimulates nothing");
}

#[test]
fn a_policy_pretrained_in_the_app_runs_a_session() {
    let (_dir, paths) = workspace();
    let policies = paths.policies.clone();
    let mut h = app(paths);
    choose_and_check_simulated(&mut h, "demo — Demo patient");
    h.get_by_label("Use this connection ▶").click();
    h.run();
    assert_eq!(h.state().shared.page, Page::Prepare);
    // CI-sized learning; the clicks are the clinician's.
    let config = &mut h.state_mut().prepare.config;
    config.gradient_steps = 40;
    config.model_steps = 3;
    h.state_mut().prepare.probe_episodes = 1;
    h.state_mut().prepare.head_refit_episodes = 1;
    // Nothing recorded yet: nothing to personalise from, and personalised training cannot start.
    h.get_by_label(PERSONALISE).click();
    wait_until(&mut h, "the recordings to be indexed", |a| {
        a.prepare.personalise && !a.prepare.indexing()
    });
    h.get_by_label_contains("none of this patient's recordings has stimulation yet");
    assert!(
        h.get_by_label("Start pre-training")
            .accesskit_node()
            .is_disabled()
    );
    h.get_by_label(PERSONALISE).click();
    h.run();
    set_number(&mut h, "Training episodes", 2.0);
    h.get_by_label("Start pre-training").click();
    h.step();
    h.step();
    h.get_by_label("Cancel training");
    await_training(&mut h);
    assert_eq!(h.state().prepare.curve.len(), 2, "one point per episode");
    let stimloop::ui::prepare::ControllerPick::Policy(dir) = h.state().shared.controller.clone()
    else {
        panic!("{:?}", h.state().prepare.message)
    };
    assert!(dir.starts_with(&policies), "{}", dir.display());
    // Named for people: `demo YYYY-MM-DD HH-MM (2 episodes)`.
    let name = dir.file_name().unwrap().to_string_lossy().into_owned();
    assert_named_for_people(&name, " (2 episodes)");
    let manifest = std::fs::read_to_string(dir.join("manifest.json")).unwrap();
    assert!(
        manifest.contains("\"delivery\": \"profile demo: levels up to 18 of 20, rise 3 per step, pulse-width resolution\""),
        "trained through the patient's levels: {manifest}"
    );
    // Residual learning on the patient's own PID, which the policy carries.
    let manifest: serde_json::Value = serde_json::from_str(&manifest).unwrap();
    let profile = h
        .state()
        .shared
        .profile
        .clone()
        .expect("the patient's profile");
    let gains = stimloop::session::controller::pid_gains(&profile);
    assert_eq!(manifest["config"]["residual_on"]["kp"], gains.kp);
    assert_eq!(manifest["config"]["residual_on"]["ki"], gains.ki);
    h.get_by_label("Continue to Run ▶").click();
    h.run();
    run_fast_on_the_simulated_patient(&mut h, 1, 10.0);
    let view = &h.state().run.live.as_ref().unwrap().view;
    // Two tiny episodes teach little: the gate may end the session (elbow out of range); the
    // point is that the session ran the new policy, which stimulated.
    assert!(view.ended().is_some());
    assert!(view.steps > 0 && view.levels[0].value.iter().any(|&l| l > 0.0));
    // The fatigue estimate is calibrated after training, the patient's start known too (the
    // Run page's "Patient rested at start" is ticked by default); the session shows it from the
    // time either calibration trusts it (two tiny episodes: most likely never).
    let calibration = stimloop::control::rl::fatigue_estimate::Calibration::load(&dir)
        .unwrap()
        .expect("the fatigue estimate is calibrated");
    let rested = calibration
        .rested
        .as_deref()
        .expect("and from a known start");
    let info = view.info.as_ref().unwrap();
    let earliest = [calibration.trusted_after_s, rested.trusted_after_s]
        .into_iter()
        .flatten()
        .reduce(f64::min);
    assert_eq!(info.fatigue_estimate_after_s, earliest);
    assert!(view.samples.iter().all(|s| s.estimated_fatigue.is_none()
        || calibration.trusted(s.time_s)
        || rested.trusted(s.time_s)));
    assert_eq!(
        view.info.as_ref().unwrap().policy.as_ref(),
        Some(&dir),
        "the session ran the new policy"
    );

    // Personalised: a twin fitted to the session just recorded, and the policy in use (the one
    // just trained) goes on training on patients drawn around it.
    h.get_by_label("Prepare").click();
    h.run();
    h.state_mut().prepare.twin_evaluations = 60;
    h.get_by_label(PERSONALISE).click();
    wait_until(&mut h, "the patient's recordings to be indexed", |a| {
        !a.prepare.twin_recordings("demo").is_empty()
    });
    h.get_by_label_contains("fitted to their one recording with stimulation");
    h.get_by_label_contains(&format!(
        "the policy in use ({}) goes on training on patients drawn around it",
        dir.file_name().unwrap().to_string_lossy()
    ));
    set_number(&mut h, "Training episodes", 1.0);
    h.get_by_label("Start pre-training").click();
    h.step();
    await_training(&mut h);
    h.get_by_label_contains("twin fitted to 1 recording in");
    let stimloop::ui::prepare::ControllerPick::Policy(personal) =
        h.state().shared.controller.clone()
    else {
        panic!("{:?}", h.state().prepare.message)
    };
    assert_ne!(personal, dir, "a new policy");
    let twin = personal.join("twin.toml");
    stimloop::model::patient::PatientParams::load(&twin).expect("the twin is saved with it");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(personal.join("manifest.json")).unwrap())
            .unwrap();
    assert_eq!(
        manifest["training"]["around_twin"],
        twin.display().to_string(),
        "trained around the twin"
    );
    assert_eq!(
        manifest["training"]["episodes"], 3,
        "the policy in use, 2 episodes, then 1 around the twin"
    );
}

/// Steps the app until Prepare's pre-training has ended (saved, cancelled or failed).
fn await_training(h: &mut Harness<'_, StimLoopApp>) {
    let start = Instant::now();
    while h.state().prepare.training.is_some() {
        assert!(start.elapsed() < Duration::from_secs(240), "training");
        h.step();
        std::thread::sleep(Duration::from_millis(20));
    }
    h.run();
}

/// A patient whose table can be re-spaced between nearby levels (20 mA, 100..480 us): the
/// demo's 2 mA steps at one pulse width are too coarse for calibrating between levels 1 and 6.
fn fine_table_workspace() -> (tempfile::TempDir, AppPaths) {
    let (dir, paths) = workspace();
    let mut p = Profile::demo();
    p.id = "fine".into();
    p.name = "Fine table".into();
    p.limits.max_pulse_width_us = 500;
    for (i, level) in p.channels[0].levels.iter_mut().enumerate() {
        (level.current_ma, level.pulse_width_us) = (20, 100 + 20 * i as u16);
    }
    p.save(&paths.profiles.join("fine.toml")).unwrap();
    (dir, paths)
}

/// Scrolls the control into view and clicks it, as a clinician would.
fn press(h: &mut Harness<'_, StimLoopApp>, label: &str) {
    h.get_by_label(label).scroll_to_me();
    h.run();
    h.get_by_label(label).click();
}

fn burst(h: &mut Harness<'_, StimLoopApp>, level: u8, emergency_stop: bool) {
    press(h, &format!("Stimulate level {level} for 1 s"));
    h.step();
    wait_until(h, "the burst to start", |a| a.patients.burst_running());
    if emergency_stop {
        h.get_by_label(EMERGENCY_STOP).click();
        h.step();
    }
    wait_until(h, "the burst to end", |a| !a.patients.burst_running());
}

/// Marks `level` of channel 1 as the maximum tolerated through the page's action, as the button
/// would, bypassing the button: refused, with `why` in the page's message.
fn mark_max_is_refused(h: &mut Harness<'_, StimLoopApp>, level: u8, why: &str) {
    use stimloop::ui::patients::Action;
    let app = h.state_mut();
    app.patients
        .apply(Action::MarkMax { channel: 0, level }, &mut app.shared);
    assert_eq!(app.patients.calibration[0].max, None);
    let message = app.patients.message.clone().unwrap_or_default();
    assert!(message.contains(why), "{message}");
    h.run();
}

/// Why the button is disabled (its accessible description, also its tooltip), or None when it
/// is enabled.
fn disabled_because(h: &Harness<'_, StimLoopApp>, label: &str) -> Option<String> {
    let button = h.get_by_label(label);
    let node = button.accesskit_node();
    node.is_disabled()
        .then(|| node.description().unwrap_or_default())
}

#[test]
fn only_a_level_stimulated_to_the_end_of_its_burst_can_be_marked_as_tolerated() {
    let (_dir, paths) = fine_table_workspace();
    let mut h = app(paths);
    h.get_by_label("fine — Fine table").click();
    h.run();
    h.get_by_label("Calibrate channel 1").click();
    h.run();
    h.get_by_label_contains("Bursts go to the simulated patient");
    set_number(&mut h, "Channel 1 level to try", 6.0);
    let mark = "Mark level 6 as maximum tolerated";

    // Untried: refused, and saying why; pressing it anyway marks nothing.
    assert_eq!(
        disabled_because(&h, mark).as_deref(),
        Some("stimulate level 6 first")
    );
    press(&mut h, mark);
    h.run();
    assert_eq!(h.state().patients.calibration[0].max, None);
    mark_max_is_refused(&mut h, 6, "stimulate level 6 first");

    // Emergency-stopped: not tolerated.
    burst(&mut h, 6, true);
    h.get_by_label_contains("level 6: stopped (emergency stop)");
    assert_eq!(
        disabled_because(&h, mark).as_deref(),
        Some("the burst at level 6 was stopped: emergency stop")
    );
    mark_max_is_refused(
        &mut h,
        6,
        "the burst at level 6 was stopped: emergency stop",
    );

    // Started over, a burst that runs to its end: marked, and applied.
    press(&mut h, "Start channel 1 calibration over");
    h.run();
    assert!(h.query_by_label_contains("level 6: stopped").is_none());
    assert_eq!(
        h.state().patients.calibration[0].level,
        1,
        "from level 1 up again"
    );
    set_number(&mut h, "Channel 1 level to try", 6.0);
    burst(&mut h, 6, false);
    h.get_by_label_contains("level 6: elbow rose");
    assert_eq!(disabled_because(&h, mark), None);
    let tolerated = h.state().patients.editor.as_ref().unwrap().draft.channels[0].levels[5];
    press(&mut h, mark);
    h.run();
    set_number(&mut h, "Channel 1 level to try", 1.0);
    press(&mut h, "Mark level 1 as first visible contraction");
    h.run();
    h.get_by_label_contains("maximum tolerated: level 6");
    press(&mut h, "Apply to the table");
    h.run();
    h.get_by_label_contains("table re-spaced from level 1 to 6");
    let draft = &h.state().patients.editor.as_ref().unwrap().draft;
    assert_eq!(draft.problem(), None);
    // Re-spaced, the old level 6 is the new table's top: max_level counts levels of the new
    // table (20 here), none stronger than what the patient tolerated.
    assert_eq!(draft.limits.max_level, 20);
    let allowed = &draft.channels[0].levels[..usize::from(draft.limits.max_level)];
    assert!(
        allowed.iter().all(|l| l.current_ma <= tolerated.current_ma
            && l.pulse_width_us <= tolerated.pulse_width_us),
        "{allowed:?} above {tolerated:?}"
    );
    assert_eq!(allowed.last(), Some(&tolerated));
}

/// The audit trail: a change saved with its reason shows in the history with the old and new
/// values, an older version is restored as a new version (the file as it was, the history
/// grown), and a history that does not read stops saving and is left byte for byte.
#[test]
fn a_saved_change_shows_in_the_history_and_an_older_version_is_restored() {
    use stimloop::profile::history::{self, History};
    use stimloop::ui::patients::PROFILE_HISTORY;
    let (_dir, paths) = workspace();
    let path = paths.profiles.join("demo.toml");
    let original = read_profile(&path);
    let mut h = app(paths);
    h.get_by_label("demo — Demo patient").click();
    h.run();
    h.get_by_label_contains(&format!("{PROFILE_HISTORY} (none saved yet)"));
    set_number(&mut h, "Max level", 16.0);
    set_number(&mut h, "Channel 1 level 20 pulse width", 210.0);
    h.get_by_label("Reason for the change (optional)")
        .set_text_value_accesskit("skin redness at level 18");
    h.run();
    h.get_by_label("Save").click();
    h.run();
    assert_eq!(read_profile(&path).limits.max_level, 16);
    h.get_by_label_contains("(version 2)");

    h.get_by_label_contains(&format!("{PROFILE_HISTORY} (2 versions)"))
        .click();
    h.run();
    h.get_by_label_contains("Version 2 · ");
    h.get_by_label("Reason: skin redness at level 18");
    h.get_by_label("• limits: max level: 18 -> 16");
    h.get_by_label("• biceps: level 20 pulse width: 200 us -> 210 us");
    h.get_by_label(&format!("Reason: {}", history::FIRST_SEEN));
    h.get_by_label("Restore version 1").click_accesskit();
    h.run();
    assert_eq!(read_profile(&path), original, "the file is version 1 again");
    let trail = History::load(&path).unwrap();
    assert_eq!(trail.versions.len(), 3, "restoring added a version");
    let restored = trail.latest().unwrap();
    assert_eq!(restored.reason.as_deref(), Some("restored version 1"));
    assert_eq!(restored.profile, original);
    h.get_by_label_contains(&format!("{PROFILE_HISTORY} (3 versions)"));
    h.get_by_label("Reason: restored version 1");
    h.get_by_label("• limits: max level: 16 -> 18");
    assert!(
        h.get_by_label("Restore version 1")
            .accesskit_node()
            .is_disabled(),
        "version 1 is what is saved now"
    );

    // A history that does not read: shown, saving refused, both files left as they were.
    let trail_path = history::path_of(&path);
    let mut spoiled = std::fs::read(&trail_path).unwrap();
    spoiled.extend_from_slice(b"{\"version\": 4, cut off");
    std::fs::write(&trail_path, &spoiled).unwrap();
    let profile_bytes = std::fs::read(&path).unwrap();
    h.get_by_label("Refresh list").click();
    h.run();
    h.get_by_label("demo — Demo patient").click();
    h.run();
    // Shown in the history section and where Save says why it cannot.
    assert_eq!(
        h.get_all_by_label_contains("demo.history.jsonl: line 4")
            .count(),
        2
    );
    set_number(&mut h, "Max level", 15.0);
    assert!(h.get_by_label("Save").accesskit_node().is_disabled());
    assert_eq!(std::fs::read(&trail_path).unwrap(), spoiled);
    assert_eq!(std::fs::read(&path).unwrap(), profile_bytes);
}

/// Chooses the demo patient and the simulated patient, and runs a short session as fast as the
/// computer can; returns its recording.
/// Chooses the patient `label` on Patients and checks the simulated patient's connection, until
/// the check passed.
fn choose_and_check_simulated(h: &mut Harness<'_, StimLoopApp>, label: &str) {
    h.get_by_label(label).click();
    h.run();
    h.get_by_label("Use this patient ▶").click();
    h.run();
    h.get_by_label("Check connection").click();
    // The check runs on its own thread, repainting: step, then wait for it.
    h.step();
    wait_until(h, "the connection check", |a| {
        a.connect.check.as_ref().is_some_and(|c| c.passed())
    });
}

fn run_a_short_session(h: &mut Harness<'_, StimLoopApp>) -> PathBuf {
    choose_and_check_simulated(h, "demo — Demo patient");
    h.get_by_label("Use this connection ▶").click();
    h.run();
    h.get_by_label("Continue to Run ▶").click();
    h.run();
    run_fast_on_the_simulated_patient(h, 1, 10.0);
    recording_path(h)
}

/// On Run: `episodes` episodes of `episode_s`, faster than real time, started and run to their
/// end.
fn run_fast_on_the_simulated_patient(
    h: &mut Harness<'_, StimLoopApp>,
    episodes: usize,
    episode_s: f64,
) {
    set_number(h, "Episodes", episodes as f64);
    set_number(h, "Episode length", episode_s);
    h.get_by_label("Simulated patient: run faster than real time")
        .click();
    h.run();
    h.get_by_label("▶ Start session").click();
    h.step();
    wait_until(h, "the session to end", |a| !a.run.session_live());
}

/// Chooses `option` in the combo box labelled `label`.
fn choose(h: &mut Harness<'_, StimLoopApp>, label: &str, option: &str) {
    h.get_by_label(label).click();
    h.run();
    h.get_by_label(option).click();
    h.run();
}

fn open_in_review(h: &mut Harness<'_, StimLoopApp>, recording: &Path) {
    h.state_mut().review.a = None;
    h.state_mut().review.open_field.text = recording.display().to_string();
    h.get_by_label("Open").click();
    h.step();
    wait_until(h, "the recording to load", |a| a.review.a.is_some());
}

fn shown_notes(h: &Harness<'_, StimLoopApp>) -> SessionNotes {
    let a = h.state().review.a.as_ref().unwrap();
    a.notes.as_ref().expect("a notes form").notes.clone()
}

/// The notes form after a session: filled in as a clinician would, saved beside the recording
/// (named for people), shown in Review, edited there, shown again after reopening the file.
#[test]
fn session_notes_are_written_after_a_session_and_kept_in_review() {
    let (_dir, paths) = workspace();
    let recordings = paths.recordings.clone();
    let mut h = app(paths);
    let recording = run_a_short_session(&mut h);
    // `demo YYYY-MM-DD HH-MM.mcap` in the recordings folder.
    assert_eq!(recording.parent(), Some(recordings.as_path()));
    let name = recording
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    assert_named_for_people(&name, ".mcap");

    h.get_by_label("Session notes");
    choose(&mut h, COMFORT, "7 of 10");
    choose(&mut h, "Skin check", "redness");
    h.get_by_label("Skin: where, how much")
        .set_text_value_accesskit("faint, under the distal electrode");
    h.get_by_label("Electrode changes")
        .set_text_value_accesskit("new electrodes");
    h.get_by_label("Comment")
        .set_text_value_accesskit("Tired at the end.");
    h.run();
    h.get_by_label("unsaved changes");
    h.get_by_label(SAVE_NOTES).click();
    h.run();
    h.get_by_label_contains("notes saved at");
    let saved = SessionNotes::load(&recording)
        .unwrap()
        .expect("saved beside it");
    assert_eq!(saved.comfort, Comfort::new(7));
    assert_eq!(saved.skin, SkinCheck::Redness);
    assert_eq!(saved.skin_detail, "faint, under the distal electrode");
    assert_eq!(saved.electrode_changes, "new electrodes");
    assert_eq!(saved.comment, "Tired at the end.");
    assert!(saved.saved_at.is_some());
    assert!(
        Recording::open(&recording).is_ok(),
        "the recording is as recorded"
    );

    // Review this session: the same notes; edited there and saved.
    h.get_by_label("Review this session").click();
    h.run();
    assert_eq!(h.state().shared.page, Page::Review);
    assert_eq!(shown_notes(&h), saved);
    h.get_by_label("Comment")
        .set_text_value_accesskit("Tired at the end. Skin fine the next day.");
    h.run();
    h.get_by_label(SAVE_NOTES).click();
    h.run();
    let edited = SessionNotes::load(&recording).unwrap().unwrap();
    assert_eq!(edited.comment, "Tired at the end. Skin fine the next day.");
    assert_eq!(edited.comfort, Comfort::new(7));

    // Opened again from the file: the notes as saved.
    open_in_review(&mut h, &recording);
    assert_eq!(shown_notes(&h), edited);
    h.get_by_label("Session notes");
    assert_eq!(
        h.get_by_label("Comment")
            .accesskit_node()
            .value()
            .as_deref(),
        Some("Tired at the end. Skin fine the next day.")
    );
}

/// A notes file that does not read: reported in Review, saving over it refused with the reason,
/// the file left byte for byte; and the anonymised copy written from Review.
#[test]
fn review_reports_unreadable_notes_and_writes_the_anonymised_copy() {
    let (_dir, paths) = workspace();
    let mut h = app(paths);
    let recording = run_a_short_session(&mut h);
    let notes = SessionNotes::path_for(&recording);
    let broken = b"comment = \"Tired\ncomfort = 7\n".to_vec();
    std::fs::write(&notes, &broken).unwrap();
    // The Run page's form read the notes before the file was spoiled: saving there is refused
    // all the same, since the file on disk does not read.
    h.get_by_label("Comment")
        .set_text_value_accesskit("new text");
    h.run();
    h.get_by_label(SAVE_NOTES).click();
    h.run();
    h.get_by_label_contains("never overwritten");
    assert_eq!(std::fs::read(&notes).unwrap(), broken);
    // Opened in Review: reported above the form; saving refused with the reason.
    h.get_by_label("Review").click();
    h.run();
    open_in_review(&mut h, &recording);
    h.get_by_label_contains("the notes do not read");
    h.get_by_label("Comment")
        .set_text_value_accesskit("newer text");
    h.run();
    h.get_by_label(SAVE_NOTES).click();
    h.run();
    h.get_by_label_contains("never overwritten");
    assert_eq!(std::fs::read(&notes).unwrap(), broken);

    h.get_by_label(ANONYMISE).click();
    h.run();
    let out = default_output(&recording);
    assert_eq!(
        h.get_by_label(OUTPUT).accesskit_node().value().as_deref(),
        Some(out.display().to_string().as_str())
    );
    h.get_by_label(WRITE).click();
    h.step();
    wait_until(&mut h, "the copy to be written", |a| {
        !a.review.a.as_ref().unwrap().share.running()
    });
    h.get_by_label_contains("wrote ");
    let copy = Recording::open(&out).expect("the copy reads");
    let original = Recording::open(&recording).unwrap();
    assert_eq!(copy.info.profile.id, "demo");
    assert_eq!(copy.info.profile.name, "");
    assert_eq!(copy.events.len(), original.events.len());
    assert_eq!(copy.events[1..], original.events[1..]);
    // Again: the copy is there, so nothing is written and the page says why.
    h.get_by_label(WRITE).click();
    h.step();
    wait_until(&mut h, "the refusal", |a| {
        !a.review.a.as_ref().unwrap().share.running()
    });
    h.get_by_label_contains("exists already");
}

/// The stacked plots (angle, levels, fatigue) share their time axis to the pixel, live and in
/// review: the value axes, whatever their ticks, take one width.
#[test]
fn stacked_plots_line_up_their_time_axes_to_the_pixel() {
    use stimloop::session::view::SessionView;
    use stimloop::ui::plots::{TimeWindow, session_plots};
    let profile = Profile::load(Path::new("profiles/demo.toml")).unwrap();
    let view = SessionView::from_events(&stimloop::session::synthetic::pid_session(
        &profile, 600, 300,
    ));
    for window in [TimeWindow::Live { seconds: 30.0 }, TimeWindow::Review] {
        let mut h = Harness::builder()
            .with_size([1000.0, 900.0])
            .build_ui_state(
                move |ui, (view, frames): &mut (SessionView, Vec<eframe::egui::Rect>)| {
                    *frames = session_plots(ui, view, "align", window, 200.0);
                },
                (view.clone(), Vec::new()),
            );
        h.run_steps(3);
        let frames = &h.state().1;
        assert_eq!(frames.len(), 3, "angle, levels and fatigue");
        for f in frames {
            assert_eq!(
                (f.left(), f.right()),
                (frames[0].left(), frames[0].right()),
                "{window:?}: {frames:?}"
            );
        }
    }
}

/// Without a desktop dialog (as under Xvfb) every "Browse..." is off and says why, and the path
/// fields do the work: a recording opened by typing its path, the report exported into a folder
/// typed in. The theme follows the desktop until the clinician picks light or dark.
#[test]
fn path_fields_without_desktop_dialogs_and_the_theme_toggle() {
    use eframe::egui::Theme as EguiTheme;
    use stimloop::ui::file_dialog::{BROWSE, NO_DIALOG};
    use stimloop::ui::review::{EXPORT_FOLDER, EXPORT_REPORT, RECORDING_PATH};
    use stimloop::ui::settings::Theme;
    let (dir, paths) = workspace();
    let mut h = app(paths);
    h.state_mut().shared.native_dialogs = false;
    assert_eq!(h.state().shared.settings.theme, Theme::FollowDesktop);
    for (label, theme, egui_theme) in [
        ("Light", Theme::Light, Some(EguiTheme::Light)),
        ("Dark", Theme::Dark, Some(EguiTheme::Dark)),
        ("Follow desktop", Theme::FollowDesktop, None),
    ] {
        h.get_by_label(label).click();
        h.run();
        assert_eq!(h.state().shared.settings.theme, theme);
        if let Some(t) = egui_theme {
            assert_eq!(h.ctx.theme(), t);
        }
    }
    let recording = run_a_short_session(&mut h);
    h.get_by_label("Review").click();
    h.run();
    let field = h.get_by_label(RECORDING_PATH);
    field.focus();
    h.run();
    h.get_by_label(RECORDING_PATH)
        .type_text(&recording.display().to_string());
    h.run();
    h.get_by_label("Open").click();
    h.step();
    wait_until(&mut h, "the recording to load", |a| {
        a.review
            .a
            .as_ref()
            .is_some_and(|o| o.path.as_deref() == Some(recording.as_path()))
    });
    let browse: Vec<_> = h.query_all_by_label(BROWSE).collect();
    assert_eq!(browse.len(), 2, "the recording's and the export folder's");
    for b in browse {
        let node = b.accesskit_node();
        assert!(node.is_disabled());
        assert_eq!(node.description().as_deref(), Some(NO_DIALOG));
    }
    let exports = dir.path().join("for the GP");
    std::fs::create_dir(&exports).unwrap();
    h.get_by_label(EXPORT_FOLDER)
        .set_text_value_accesskit(&exports.display().to_string());
    h.run();
    h.get_by_label(EXPORT_REPORT).click();
    h.run();
    let pdf = exports.join(recording.with_extension("pdf").file_name().unwrap());
    let bytes = std::fs::read(&pdf).expect("the report in the folder typed in");
    assert!(bytes.starts_with(b"%PDF-") && String::from_utf8_lossy(&bytes).contains("/Count 2"));
    h.get_by_label_contains("(2 pages)");
}

/// A cyclist in the app: a new cyclist has the bike's six channels and crank limits; the demo
/// cyclist is connected (the simulated sensor in crank mode), rides a short session on the
/// simulated legs with the cadence and the crank on the Run page, and Review shows its metrics in
/// rpm, the same as `stimloop review`.
#[test]
fn a_cyclist_rides_in_the_app_and_review_shows_the_cadence_in_rpm() {
    let (dir, paths) = workspace();
    std::fs::copy(
        "profiles/demo-cycling.toml",
        paths.profiles.join("demo-cycling.toml"),
    )
    .unwrap();
    let mut h = app(paths.clone());
    h.get_by_label("New cyclist").click();
    h.run();
    h.get_by_label_contains("Task: cycling");
    h.get_by_label("Max cadence");
    h.get_by_label("Max stall while stimulating");
    assert!(h.query_by_label("Elbow min").is_none());
    h.get_by_label_contains("Channel 6 — HamstringsL");
    drop(h);

    let mut h = app(paths);
    choose_and_check_simulated(&mut h, "demo-cycling — Demo cyclist");
    h.get_by_label_contains("Sensor: ✔ crank");
    h.get_by_label("Use this connection ▶").click();
    h.run();
    h.get_by_label("Continue to Run ▶").click();
    h.run();
    // The Run page offers the bike's tasks: its default task is a cadence task.
    assert_eq!(
        h.state().run.settings.task,
        stimloop::task::builtin::TaskName::CadenceSteps
    );
    run_fast_on_the_simulated_patient(&mut h, 1, 20.0);
    let view = &h.state().run.live.as_ref().unwrap().view;
    assert_eq!(view.ended(), Some(&EndReason::Completed));
    assert_eq!(view.levels.len(), 6);
    let rpm = view.tracked.last().unwrap();
    assert!(rpm > 10.0, "the crank turns at {rpm} rpm");
    h.get_by_label_contains("cadence ");
    h.get_by_label_contains(" rpm, crank ");
    h.get_by_label("Review this session").click();
    h.run();
    let recording = recording_path(&h);
    let file = Recording::open(&recording).expect("the recording reads back");
    let reviewed = &file.episodes()[0];
    let rmse = format!("{:.2} rpm", reviewed.metrics.rmse_deg);
    assert!(h.query_all_by_label(&rmse).next().is_some(), "{rmse} shown");
    drop(dir);
}

/// A cyclist's Connect page with a sensor in elbow mode (an arm's emulator): the check says the
/// mode is wrong and does not pass; `Switch the sensor to crank mode` sends `k` (the crank's
/// samples arrive, not calibrated), and the crank's zero makes it pass.
#[test]
fn the_connect_page_puts_the_sensor_in_crank_mode_for_a_cyclist() {
    use stimloop::ui::connect::{CRANK_MODE, SET_CRANK_ZERO};
    let (_dir, paths) = workspace();
    std::fs::copy(
        "profiles/demo-cycling.toml",
        paths.profiles.join("demo-cycling.toml"),
    )
    .unwrap();
    let emulator = emulator();
    let mut h = app(paths);
    start_connection_check(&mut h, &emulator, "demo-cycling — Demo cyclist");
    wait_until(&mut h, "a sample", |a| {
        a.connect.check.as_ref().is_some_and(|c| c.samples > 0)
    });
    h.get_by_label_contains("Sensor mode: ✘ the sensor sends elbow angles");
    assert!(!h.state().connect.check.as_ref().unwrap().passed());
    h.get_by_label(CRANK_MODE).click();
    h.run();
    wait_until(&mut h, "crank samples", |a| {
        let flags = a.connect.check.as_ref().and_then(|c| c.last_flags);
        flags.is_some_and(|f| f.crank() && !f.calibrated())
    });
    h.get_by_label_contains("not calibrated: turn the right crank arm straight up");
    h.get_by_label(SET_CRANK_ZERO).click();
    h.run();
    wait_until(&mut h, "the crank calibrated", |a| {
        a.connect.check.as_ref().is_some_and(|c| c.passed())
    });
    h.get_by_label_contains("Sensor: ✔ crank");
    assert_eq!(emulator.stats().sensor_commands, 2);
    assert!(!emulator.stimulating());
}
