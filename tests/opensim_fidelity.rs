//! The simulator against OpenSim 4.6 (arm26 with Millard muscles), fatigue off, same excitations.
//!
//! tests/data/opensim/ is made by tests/reference/opensim_runs.py (`make opensim-data`): each run
//! has its excitation file and OpenSim's result every 10 ms; runs.json lists them.

use std::path::{Path, PathBuf};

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
    let schedule =
        ExcitationSchedule::load_csv(&data_dir().join(format!("{}.excitation.csv", run.name)))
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
