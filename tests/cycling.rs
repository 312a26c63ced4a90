//! The cycling plant in the one loop: the PID with de Sousa's pattern pedals sampled cyclists
//! at the target cadence through the same step and gate as the arm, legs that lock the crank
//! are stopped by the gate, and `stimloop eval`, `tune-pid` and `train` run the bike end to end.

use std::path::Path;
use std::process::Command;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use stimloop::closed_loop::episode::simulated_episode;
use stimloop::closed_loop::{Controller, Target};
use stimloop::control::baseline;
use stimloop::control::pattern::PatternPid;
use stimloop::model::cycling::patient::CyclistParams;
use stimloop::model::patient::{PUSH_OFF_RPM, SimulatedPatient};
use stimloop::safety::STALL_RPM;
use stimloop::task::builtin::TaskName;
use stimloop::units::{Observation, PidGains, Plant, Tracking};

fn cyclist(seed: u64) -> (SimulatedPatient, ChaCha8Rng) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let params = CyclistParams::sample(&mut rng);
    (SimulatedPatient::cyclist(params, true), rng)
}

#[test]
fn the_pid_with_the_pattern_pedals_sampled_cyclists_at_the_target_cadence() {
    let trajectory =
        TaskName::CadenceSteps.trajectory(Plant::Cycling, &mut ChaCha8Rng::seed_from_u64(0));
    for seed in [1, 2, 3] {
        let (patient, _) = cyclist(seed);
        let patient = patient.pushed_off(PUSH_OFF_RPM);
        let mut pid = baseline(Plant::Cycling, PidGains::tuned(Plant::Cycling));
        let log = simulated_episode(patient, None, pid.as_mut(), &trajectory).expect("runs");
        assert_eq!(log.stopped, None, "seed {seed}");
        assert_eq!(log.records.len(), 1800);
        let m = log.metrics();
        // The crank starts from rest; after the spin-up it follows the steps, within the
        // ripple of a crank pushed by one muscle group at a time.
        assert!(m.rmse_second_half_deg < 8.0, "seed {seed}: {m:?}");
        let late: Vec<f64> = log.records[1500..]
            .iter()
            .map(|r| r.tracked(Tracking::Cadence))
            .collect();
        let mean = late.iter().sum::<f64>() / late.len() as f64;
        assert!((mean - 35.0).abs() < 4.0, "seed {seed}: {mean} rpm for 35");
        // Only the muscles whose window the crank is in are stimulated.
        for r in &log.records {
            let ahead = r.angle_deg.to_radians()
                + r.velocity_deg_s.to_radians() * 0.5 * stimloop::units::CONTROL_PERIOD_S;
            let allowed = PatternPid::pattern(ahead, 1.0);
            for (c, u) in r.delivered().iter().enumerate() {
                assert!(
                    *u == 0.0 || allowed[c] == 1.0,
                    "step {} channel {c}",
                    r.step
                );
            }
        }
    }
}

/// Every leg muscle at once: the two legs push against each other.
struct CoContraction;

impl Controller for CoContraction {
    fn name(&self) -> &str {
        "co-contraction"
    }
    fn reset(&mut self) {}
    fn act(&mut self, _: &Observation, _: &Target) -> Vec<f64> {
        vec![0.8; 6]
    }
}

#[test]
fn a_crank_the_legs_lock_stalls_and_the_gate_stops_it() {
    let (patient, mut rng) = cyclist(4);
    let trajectory = TaskName::Random.trajectory(Plant::Cycling, &mut rng);
    let log = simulated_episode(
        patient.pushed_off(PUSH_OFF_RPM),
        None,
        &mut CoContraction,
        &trajectory,
    )
    .expect("runs");
    let stopped = log.stopped.as_deref().expect("the gate stops it");
    assert!(stopped.starts_with("crank stalled for 3.1 s"), "{stopped}");
    // Pushed off, braked to a stand (the legs against each other), then the stall's 3 s.
    let n = log.records.len();
    assert!((32..600).contains(&n), "stopped after {n} steps");
    let last = log
        .records
        .last()
        .expect("steps")
        .tracked(Tracking::Cadence);
    assert!(last.abs() < STALL_RPM, "{last} rpm");
}

fn stimloop(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_stimloop"))
        .args(args)
        .output()
        .expect("stimloop runs")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

#[test]
fn eval_runs_the_bike_in_rpm_and_refuses_what_does_not_pedal() {
    let dir = tempfile::tempdir().expect("temp dir");
    let trajectory = dir.path().join("cadence.csv");
    std::fs::write(&trajectory, "t,target_rpm\n0,30\n20,30\n20,40\n40,40\n").expect("write");
    let (json, series) = (dir.path().join("m.json"), dir.path().join("s.csv"));
    let out = stimloop(&[
        "eval",
        "--plant",
        "cycling",
        "--trajectory",
        s(&trajectory),
        "--seed",
        "2",
        "--json",
        s(&json),
        "--out",
        s(&series),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains(" rpm"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("valid");
    for key in [
        "rmse_rpm",
        "mae_rpm",
        "rmse_first_half_rpm",
        "rmse_second_half_rpm",
    ] {
        assert!(
            report[key].as_f64().is_some_and(f64::is_finite),
            "{key}: {report}"
        );
    }
    assert!(report.get("rmse_deg").is_none());
    assert!(report["mean_stimulation"].as_f64().is_some());
    assert!(report["mean_stimulation_change"].as_f64().is_some());
    assert!(
        report["settings"]["patient"]["glut_max_l"].is_object(),
        "{report}"
    );
    // The series: cadence columns, six channels, and the error its columns say.
    let text = std::fs::read_to_string(&series).expect("series");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(
        header[..6],
        [
            "time_s",
            "episode",
            "crank_deg",
            "cadence_rpm",
            "target_rpm",
            "error_rpm"
        ]
    );
    assert!(header.contains(&"stimulation_hamstrings_l"), "{header:?}");
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|c| c.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 400);
    for r in &rows {
        assert!((0.0..360.0).contains(&r[2]), "crank angle {}", r[2]);
        assert!((r[5] - (r[3] - r[4])).abs() < 1e-9);
    }
    assert!((rows[250][4] - 40.0).abs() < 1e-9);
    let mean_late = rows[300..].iter().map(|r| r[3]).sum::<f64>() / 100.0;
    assert!((mean_late - 40.0).abs() < 5.0, "{mean_late} rpm for 40");

    for (args, why) in [
        (vec!["--task", "ramps"], "not a task for the cycling"),
        (vec!["--q0", "0.5"], "--q0"),
        (
            vec!["--profile", "profiles/demo.toml"],
            "profile demo is for the vertical-arm, not the cycling",
        ),
        (vec!["--trajectory", s(&json)], "target_rpm"),
    ] {
        let out = stimloop(&[["eval", "--plant", "cycling"].as_slice(), &args].concat());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains(why),
            "{args:?}: {stderr}"
        );
    }
    // An arm's trajectory file, or a cadence task on an arm, is refused too.
    let out = stimloop(&[
        "eval",
        "--plant",
        "vertical-arm",
        "--trajectory",
        s(&trajectory),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("target_deg"));
    let out = stimloop(&["eval", "--plant", "vertical-arm", "--task", "cadence-steps"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a task for the vertical-arm"));
}

/// The learning controller pedals too: `train --plant cycling` writes a six-channel policy whose
/// curve is in rpm, `eval` runs it against the PID with the pattern on the same cyclist, and
/// the arm refuses it.
#[test]
fn a_cycling_policy_trains_and_is_evaluated_against_the_pattern_pid() {
    let dir = tempfile::tempdir().expect("temp dir");
    let policy = dir.path().join("policy");
    let out = stimloop(&[
        "train",
        "--plant",
        "cycling",
        "--episodes",
        "1",
        "--gradient-steps",
        "20",
        "--targets",
        "random",
        "--seed",
        "5",
        "--head-refit-episodes",
        "0",
        "--out",
        s(&policy),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("rpm"), "{stdout}");
    let curve = std::fs::read_to_string(policy.join("learning_curve.csv")).expect("curve");
    assert!(curve.starts_with("episode,mean_abs_error_rpm,"), "{curve}");
    let manifest = std::fs::read_to_string(policy.join("manifest.json")).expect("manifest");
    assert!(manifest.contains("\"cycling\""), "{manifest}");

    let json = dir.path().join("cmp.json");
    let out = stimloop(&[
        "eval",
        "--plant",
        "cycling",
        "--controller",
        "rl",
        "--policy",
        s(&policy),
        "--compare",
        "pid",
        "--task",
        "cadence-ramps",
        "--seed",
        "7",
        "--json",
        s(&json),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("valid");
    for controller in ["rl", "pid"] {
        let rmse = report[controller]["rmse_rpm"].as_f64();
        assert!(rmse.is_some_and(f64::is_finite), "{controller}: {report}");
    }
    let out = stimloop(&[
        "eval",
        "--plant",
        "vertical-arm",
        "--controller",
        "rl",
        "--policy",
        s(&policy),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("cycling"),
        "{stderr}"
    );
}

#[test]
fn tune_pid_ranks_cadence_gains_in_rpm() {
    let out = stimloop(&[
        "tune-pid",
        "--plant",
        "cycling",
        "--episodes",
        "1",
        "--episode-s",
        "20",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("RMSE rpm"), "{stdout}");
    assert!(stdout.contains("episodes of 20 s"), "{stdout}");
    // Ten rows ranked by RMSE, best first, and the shipped gains scored on the same episodes.
    let ranked: Vec<f64> = stdout
        .lines()
        .skip(2)
        .take(10)
        .map(|l| {
            l.split_whitespace()
                .nth(4)
                .and_then(|v| v.parse().ok())
                .expect("a row")
        })
        .collect();
    assert!(ranked.windows(2).all(|w| w[0] <= w[1]), "{stdout}");
    let best = ranked[0];
    assert!(
        stdout.contains("gains tuned on continuous stimulation, kp 1.5 ki 0.003 kd 0 lead 0.45 s"),
        "{stdout}"
    );
    assert!(best < 15.0, "{stdout}");
}

/// Fine-tuning judges each candidate on a twin fitted to an arm: a cycling session with a
/// learning policy refuses it before anything runs, with the reason.
#[test]
fn a_cycling_session_refuses_to_fine_tune() {
    use stimloop::model::patient::PatientSpec;
    use stimloop::profile::Profile;
    use stimloop::session::runner::{
        ControllerChoice, RigChoice, SessionConfig, SessionHandle, TaskChoice,
    };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/demo-cycling.toml");
    let profile = Profile::load(&path).unwrap();
    let policy = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/pretrained/cycling");
    let mut config = SessionConfig::new(
        profile,
        ControllerChoice::Rl { policy },
        TaskChoice::Builtin(stimloop::task::builtin::TaskName::CadenceSteps),
    );
    config.fine_tune = true;
    let rig = RigChoice::Simulated {
        patient: PatientSpec::typical(Plant::Cycling),
    };
    let Err(e) = SessionHandle::spawn(config, rig, || {}) else {
        panic!("a cycling session fine-tuned")
    };
    assert!(
        e.to_string()
            .contains("fine-tuning between episodes is not available on the bike"),
        "{e}"
    );
}
