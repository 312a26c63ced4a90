//! `stimloop twin` end to end: a session recorded from a simulated patient outside the training
//! population, its twin fitted on one episode and judged on the episode it did not see, against
//! the population-mean patient; and bad input refused with nothing written.

use std::path::Path;
use std::process::{Command, Output};

fn stimloop(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_stimloop"))
        .args(args)
        .output()
        .expect("stimloop runs")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

#[test]
fn a_twin_fitted_on_one_episode_predicts_the_next_better_than_the_population() {
    let dir = tempfile::tempdir().expect("temp dir");
    let recording = dir.path().join("s.mcap");
    let session = stimloop(&[
        "session",
        "--profile",
        "profiles/demo.toml",
        "--simulate",
        "--patient",
        "tests/data/patient_outside_population.toml",
        "--controller",
        "pid",
        "--task",
        "periodic",
        "--episodes",
        "2",
        "--episode-s",
        "40",
        "--rest-s",
        "20",
        "--record",
        s(&recording),
    ]);
    assert!(session.status.success(), "{session:?}");
    let twin = dir.path().join("twin.toml");
    let out = stimloop(&[
        "twin",
        "--recording",
        s(&recording),
        "--out",
        s(&twin),
        "--hold-out",
        "--evaluations",
        "500",
        "--json",
    ]);
    assert!(out.status.success(), "{out:?}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let fit = report["fit_rmse_deg"].as_f64().expect("fit");
    let population = report["population_fit_rmse_deg"]
        .as_f64()
        .expect("population");
    assert!(
        fit < 0.2 * population,
        "fit {fit} vs population {population}"
    );
    let held = &report["held_out"];
    let (twin_rmse, population_rmse) = (
        held["twin_rmse_deg"].as_f64().expect("twin"),
        held["population_rmse_deg"].as_f64().expect("population"),
    );
    assert_eq!(held["episode"], 1);
    assert!(
        twin_rmse < 0.5 * population_rmse,
        "held-out episode: twin {twin_rmse} vs population {population_rmse}"
    );
    let names: Vec<&str> = report["parameters"]
        .as_array()
        .expect("parameters")
        .iter()
        .map(|p| p["name"].as_str().expect("name"))
        .collect();
    assert!(
        names.contains(&"biceps.recruitment.threshold_nc"),
        "{names:?}"
    );
    // The twin is a patient file the simulator takes.
    let eval = stimloop(&[
        "eval",
        "--plant",
        "vertical-arm",
        "--controller",
        "pid",
        "--task",
        "ramps",
        "--patient",
        s(&twin),
        "--json",
        s(&dir.path().join("eval.json")),
    ]);
    assert!(eval.status.success(), "{eval:?}");

    // Not a recording: a clear error, nothing written.
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"not an mcap").expect("write");
    let other = dir.path().join("other.toml");
    let out = stimloop(&["twin", "--recording", s(&bad), "--out", s(&other)]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not an MCAP file"));
    assert!(!other.exists());
}

/// The replay is the simulator the session ran: the patient that made a recording, replayed
/// under its recorded pulses, shows the recorded angles again (rests included).
#[test]
fn the_patient_that_made_a_recording_replays_its_angles() {
    use stimloop::model::patient::PatientParams;
    use stimloop::session::review::Recording;
    use stimloop::twin::Replay;
    let dir = tempfile::tempdir().expect("temp dir");
    let recording = dir.path().join("s.mcap");
    let patient = "tests/data/patient_outside_population.toml";
    let session = stimloop(&[
        "session",
        "--profile",
        "profiles/demo.toml",
        "--simulate",
        "--patient",
        patient,
        "--controller",
        "pid",
        "--task",
        "periodic",
        "--episodes",
        "2",
        "--episode-s",
        "30",
        "--rest-s",
        "15",
        "--record",
        s(&recording),
    ]);
    assert!(session.status.success(), "{session:?}");
    let replay = Replay::of(&Recording::open(&recording).expect("reads")).expect("pulses");
    let params = PatientParams::load(Path::new(patient)).expect("patient");
    let rmse = replay.rmse_deg(&params, &[0, 1]);
    assert!(rmse < 0.05, "replay RMSE {rmse} deg");
}
