//! The simulator against OpenSim 4.6, fatigue off, same excitations: arm26 with Millard muscles,
//! and the closed FES-cycling model.
//!
//! tests/data/opensim/ is made by tests/reference/opensim_runs.py and tests/data/opensim_cycling/
//! by tests/reference/opensim_cycling.py (`make opensim-data`): each run has its excitation file
//! and OpenSim's result every 10 ms; runs.json lists them.

use std::path::{Path, PathBuf};

use stimloop::model::cycling::patient::CyclistParams;
use stimloop::model::cycling::{CyclingParams, stimulated_names};
use stimloop::model::patient::PatientParams;
use stimloop::task::open_loop::{self, ExcitationSchedule};
use stimloop::units::Plant;

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/opensim")
}

#[derive(serde::Deserialize)]
struct Run {
    name: String,
    plant: Plant,
    q0_rad: f64,
    duration_s: f64,
}

fn runs() -> Vec<Run> {
    let text = std::fs::read_to_string(data_dir().join("runs.json")).expect("runs.json");
    serde_json::from_str(&text).expect("runs.json lists runs")
}

/// Column `name` of an OpenSim result CSV.
fn column(path: &Path, name: &str) -> Vec<f64> {
    let mut reader = csv::Reader::from_path(path).expect("reference CSV");
    let index = reader
        .headers()
        .expect("header")
        .iter()
        .position(|h| h == name)
        .expect("column present");
    reader
        .records()
        .map(|r| r.expect("row")[index].parse().expect("number"))
        .collect()
}

/// Elbow-angle RMSE (deg) of our simulation of `run` against OpenSim's.
fn elbow_rmse_deg(run: &Run) -> f64 {
    let schedule = ExcitationSchedule::load_csv(
        &data_dir().join(format!("{}.excitation.csv", run.name)),
        &open_loop::muscle_names(),
    )
    .expect("excitation file");
    let mut arm = PatientParams::typical().build_arm(run.plant, run.q0_rad, false);
    let ours = open_loop::run(&mut arm, &schedule, run.duration_s, 0.01);
    let reference = column(&data_dir().join(format!("{}.csv", run.name)), "elbow_rad");
    assert_eq!(
        ours.len(),
        reference.len(),
        "{}: one row per 10 ms",
        run.name
    );
    let sum: f64 = ours
        .iter()
        .zip(&reference)
        .map(|(s, r)| (s.angle - r).to_degrees().powi(2))
        .sum();
    (sum / reference.len() as f64).sqrt()
}

#[test]
fn elbow_angle_within_two_degrees_rmse_of_opensim() {
    let runs = runs();
    assert!(runs.len() >= 2);
    let mut failures = Vec::new();
    for plant in [Plant::VerticalArm, Plant::HorizontalArm] {
        assert!(runs.iter().any(|r| r.plant == plant), "runs for {plant}");
    }
    for run in &runs {
        let rmse = elbow_rmse_deg(run);
        println!(
            "{:40} {:15} RMSE {rmse:6.3} deg",
            run.name,
            run.plant.name()
        );
        if rmse.is_nan() || rmse > 2.0 {
            failures.push(format!("{}: {rmse:.3} deg", run.name));
        }
    }
    assert!(failures.is_empty(), "over 2 deg RMSE: {failures:?}");
}

#[test]
fn muscle_geometry_within_a_millimetre_of_opensim() {
    let path = data_dir().join("arm26_geometry_1deg.csv");
    let angles = column(&path, "elbow_deg");
    let paths = stimloop::model::geometry::arm26_paths();
    for (m, name) in open_loop::muscle_names().iter().enumerate() {
        let lengths = column(&path, &format!("{name}_Lmtu"));
        let arms = column(&path, &format!("{name}_momarm"));
        for (i, deg) in angles.iter().enumerate() {
            let (l, r) = paths[m].length_and_moment_arm(deg.to_radians());
            assert!(
                (l - lengths[i]).abs() <= 1e-3,
                "{name} length at {deg} deg: {l} vs {}",
                lengths[i]
            );
            assert!(
                (r - arms[i]).abs() <= 1e-3,
                "{name} moment arm at {deg} deg: {r} vs {}",
                arms[i]
            );
        }
    }
}

fn cycling_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/opensim_cycling")
}

#[derive(serde::Deserialize)]
struct CyclingRun {
    name: String,
    duration_s: f64,
}

/// Crank angle RMSE (rad) and cadence RMSE (rpm) of our simulation of `run` against OpenSim's.
fn crank_rmse(run: &CyclingRun) -> (f64, f64) {
    let dir = cycling_dir();
    let schedule = ExcitationSchedule::load_csv(
        &dir.join(format!("{}.excitation.csv", run.name)),
        &stimulated_names(),
    )
    .expect("excitation file");
    let mut bike = CyclistParams::typical().build(CyclingParams::default(), false);
    let ours = open_loop::run_cycling(&mut bike, &schedule, run.duration_s, 0.01);
    let reference = dir.join(format!("{}.csv", run.name));
    let (angle, speed) = (
        column(&reference, "crank_rad"),
        column(&reference, "crank_rad_s"),
    );
    assert_eq!(ours.len(), angle.len(), "{}: one row per 10 ms", run.name);
    let rms =
        |errors: Vec<f64>| (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let rpm = 60.0 / std::f64::consts::TAU;
    (
        rms(ours
            .iter()
            .zip(&angle)
            .map(|(s, r)| s.state.crank_rad - r)
            .collect()),
        rms(ours
            .iter()
            .zip(&speed)
            .map(|(s, r)| (s.state.crank_rad_s - r) * rpm)
            .collect()),
    )
}

#[test]
fn crank_within_a_tenth_of_a_radian_and_two_rpm_of_opensim() {
    let text = std::fs::read_to_string(cycling_dir().join("runs.json")).expect("runs.json");
    let runs: Vec<CyclingRun> = serde_json::from_str(&text).expect("runs.json lists runs");
    for shipped in ["opensim_shared_1", "opensim_shared_2"] {
        assert!(
            runs.iter().any(|r| r.name == shipped),
            "{shipped} is tested"
        );
    }
    assert!(runs.iter().filter(|r| r.duration_s >= 10.0).count() >= 5);
    let mut failures = Vec::new();
    for run in &runs {
        let (angle, cadence) = crank_rmse(run);
        println!(
            "{:24} {:4.0} s  crank RMSE {angle:.4} rad  cadence RMSE {cadence:.3} rpm",
            run.name, run.duration_s
        );
        if !(angle <= 0.1 && cadence <= 2.0) {
            failures.push(format!("{}: {angle:.3} rad, {cadence:.2} rpm", run.name));
        }
    }
    assert!(
        failures.is_empty(),
        "beyond 0.1 rad or 2 rpm RMSE: {failures:?}"
    );
}
