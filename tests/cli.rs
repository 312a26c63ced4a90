//! The `stimloop` binary end to end: real files in, real files out.

use std::path::Path;
use std::process::{Command, Output};

fn stimloop(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_stimloop"))
        .args(args)
        .output()
        .expect("stimloop runs")
}

fn ok(args: &[&str]) -> String {
    let out = stimloop(args);
    assert!(
        out.status.success(),
        "stimloop {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `fatigue-probe --refit-episodes` rewrites the state model and the manifest (which says how the
/// head was refitted), nothing else, then scores the policy and saves its calibration.
fn the_probe_refits_the_fatigue_head_alone(policy: &Path) {
    let bytes = |name: &str| std::fs::read(policy.join(name)).expect(name);
    let before: Vec<Vec<u8>> = [
        "actor.safetensors",
        "critics.safetensors",
        "state_model.safetensors",
    ]
    .map(bytes)
    .into();
    fails_with(
        &[
            "fatigue-probe",
            "--policy",
            s(policy),
            "--refit-episodes",
            "1",
            "--refit-seed",
            "6000",
        ],
        "--refit-seed 6000 is the test patients' seed: choose another",
    );
    assert_eq!(
        bytes("state_model.safetensors"),
        before[2],
        "a refused refit writes nothing"
    );
    let stdout = ok(&[
        "fatigue-probe",
        "--policy",
        s(policy),
        "--refit-episodes",
        "2",
        "--test-episodes",
        "2",
    ]);
    assert!(
        stdout.contains("refitted the fatigue head on 2 patients (seed 7000)"),
        "{stdout}"
    );
    assert!(
        stdout.contains("2 unseen patients (1 fresh), seed 6000"),
        "{stdout}"
    );
    assert_eq!(bytes("actor.safetensors"), before[0]);
    assert_eq!(bytes("critics.safetensors"), before[1]);
    assert_ne!(bytes("state_model.safetensors"), before[2]);
    let manifest = read_json(policy.join("manifest.json"));
    let refit = manifest["training"]["fatigue_head_refit"]
        .as_str()
        .expect("the manifest says how the head was refitted");
    assert!(
        refit.starts_with("to the absolute error on 2 simulated patients (seed 7000): "),
        "{refit}"
    );
    // The known-start head is fitted with it, and calibrated per start.
    assert!(
        manifest["training"]["known_start_head_fit"]
            .as_str()
            .is_some_and(|f| f.starts_with("to the absolute error on the same patients")),
        "{manifest}"
    );
    assert!(
        stdout.contains("start known, 1 rested patients' first episodes (start 0 given)"),
        "{stdout}"
    );
    let calibration = read_json(policy.join("fatigue_estimate.json"));
    assert_eq!(calibration["patients"], 2);
    assert_eq!(calibration["rested"]["patients"], 1);
    assert_eq!(calibration["carried"]["patients"], 1);
    assert!(
        stdout.contains("sessions: not run (they deliver through a profile"),
        "{stdout}"
    );
    assert!(calibration.get("in_sessions").is_none(), "{calibration}");
    // Through a profile, whole sessions (its 3 episodes and rests) score what they show.
    let stdout = ok(&[
        "fatigue-probe",
        "--policy",
        s(policy),
        "--test-episodes",
        "2",
        "--profile",
        "profiles/demo.toml",
        "--sessions",
        "2",
    ]);
    assert!(
        stdout.contains(
            "2 sessions (1 rested at the start), 3 x 180 s episodes, 60 s rests, seed 6001"
        ),
        "{stdout}"
    );
    assert!(
        stdout.contains("  episode 3: rested at the start: shown"),
        "{stdout}"
    );
    let shown = &read_json(policy.join("fatigue_estimate.json"))["in_sessions"];
    assert_eq!(shown["sessions"], 2);
    let episodes = shown["episodes"].as_array().expect("episodes");
    assert_eq!(episodes.len(), 3, "{shown}");
    // Each session ran its first episode; a barely trained policy's may stop at the gate later.
    for (k, e) in episodes.iter().enumerate() {
        for group in ["rested", "fatigued"] {
            let ran = e[group]["sessions"].as_u64().expect("a count");
            assert!(ran == 1 || (k > 0 && ran == 0), "{e}");
        }
    }
}

/// Runs stimloop expecting failure with `expected` in its error output.
fn fails_with(args: &[&str], expected: &str) {
    let out = stimloop(args);
    assert!(!out.status.success(), "stimloop {args:?} should fail");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains(expected), "{stderr}");
}

fn read_json(path: impl AsRef<Path>) -> serde_json::Value {
    let text = std::fs::read_to_string(path).expect("JSON file written");
    serde_json::from_str(&text).expect("valid JSON")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

#[test]
fn every_subcommand_has_help() {
    for args in [
        vec!["--help"],
        vec!["sim", "--help"],
        vec!["eval", "--help"],
        vec!["tune-pid", "--help"],
        vec!["train", "--help"],
        vec!["bench", "learner", "--help"],
        vec!["bench", "--help"],
        vec!["bench", "sim", "--help"],
        vec!["bench", "adapt", "--help"],
        vec!["bench", "headroom", "--help"],
        vec!["bench", "personalise", "--help"],
        vec!["bench", "oracle", "--help"],
        vec!["emulate", "--help"],
        vec!["review", "--help"],
        vec!["twin", "--help"],
        vec!["calibrate", "--help"],
    ] {
        let text = ok(&args);
        assert!(text.contains("Usage"), "{args:?}: {text}");
    }
}

/// The learner benchmark times the networks at the width it is given, and a control step of them.
#[test]
fn bench_learner_times_the_width_it_is_given() {
    let text = ok(&["bench", "learner", "--steps", "5", "--layer-width", "32"]);
    assert!(text.contains("two hidden layers of 32"), "{text}");
    assert!(text.contains("control step"), "{text}");
    let default = ok(&["bench", "learner", "--steps", "5"]);
    assert!(default.contains("two hidden layers of 64"), "{default}");
    let refused = stimloop(&["bench", "learner", "--layer-width", "0"]);
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("--layer-width"),
        "{refused:?}"
    );
}

#[test]
fn sim_writes_rows_every_10_ms_with_all_columns() {
    let dir = tempfile::tempdir().expect("temp dir");
    let excitation = dir.path().join("e.csv");
    std::fs::write(
        &excitation,
        "t,TRIlong,TRIlat,TRImed,BIClong,BICshort,BRA\n0,0.01,0.01,0.01,0.3,0.3,0.3\n0.5,0.01,0.01,0.01,0,0,0\n1.0,0,0,0,0,0,0\n",
    )
    .expect("write");
    let out = dir.path().join("out.csv");
    let stdout = ok(&[
        "sim",
        "--plant",
        "vertical-arm",
        "--excitation",
        s(&excitation),
        "--out",
        s(&out),
    ]);
    assert!(stdout.contains("simulated 1.00 s"), "{stdout}");
    let text = std::fs::read_to_string(&out).expect("output");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(&header[..3], ["t", "elbow_rad", "elbow_rad_s"]);
    for prefix in ["a_", "F_", "fatigue_"] {
        for m in ["TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA"] {
            assert!(
                header.contains(&format!("{prefix}{m}").as_str()),
                "{prefix}{m}"
            );
        }
    }
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
        .collect();
    assert_eq!(rows.len(), 100);
    assert!((rows[0][0] - 0.01).abs() < 1e-9 && (rows[99][0] - 1.0).abs() < 1e-9);
    // The biceps pulse lifts the forearm, which then falls back.
    let peak = rows.iter().map(|r| r[1]).fold(f64::MIN, f64::max);
    assert!(peak > 0.3, "peak {peak}");
    assert!(rows[99][1] < peak);
}

#[test]
fn sim_reports_bad_input_with_file_and_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let excitation = dir.path().join("bad.csv");
    std::fs::write(
        &excitation,
        "t,TRIlong,TRIlat,TRImed,BIClong,BICshort,BRA\n0,0,0,0,0,0,0\n0.5,0,0,0,x,0,0\n",
    )
    .expect("write");
    fails_with(
        &[
            "sim",
            "--plant",
            "vertical-arm",
            "--excitation",
            s(&excitation),
            "--out",
            s(&dir.path().join("o.csv")),
        ],
        "bad.csv:3: column `BIClong`: expected a finite number, found `x`",
    );
    assert!(
        !dir.path().join("o.csv").exists(),
        "nothing written on bad input"
    );
}

#[test]
fn sim_cycling_runs_a_cyclist_from_a_file_and_refuses_the_arms_inputs() {
    let dir = tempfile::tempdir().expect("temp dir");
    let excitation = dir.path().join("legs.csv");
    // The right quadriceps then the left, half a second each, then nothing.
    std::fs::write(
        &excitation,
        "t,rect_fem_r,glut_max_r,hamstrings_r,rect_fem_l,glut_max_l,hamstrings_l\n\
         0,0.6,0.01,0.01,0.01,0.01,0.01\n0.5,0.01,0.01,0.01,0.6,0.01,0.01\n1,0,0,0,0,0,0\n",
    )
    .expect("write");
    // A cyclist whose right quadriceps starts half fatigued.
    let patient = dir.path().join("cyclist.toml");
    let mut toml = String::new();
    for m in [
        "rect_fem_r",
        "glut_max_r",
        "hamstrings_r",
        "rect_fem_l",
        "glut_max_l",
        "hamstrings_l",
    ] {
        let fatigue = if m == "rect_fem_r" { 0.5 } else { 0.0 };
        toml += &format!("[{m}]\ninitial_fatigue = {fatigue}\nfatigue_rate = 0.01\n\n");
    }
    std::fs::write(&patient, toml).expect("write");
    let out = dir.path().join("out.csv");
    let stdout = ok(&[
        "sim",
        "--plant",
        "cycling",
        "--excitation",
        s(&excitation),
        "--duration",
        "2",
        "--patient",
        s(&patient),
        "--out",
        s(&out),
    ]);
    assert!(stdout.contains("simulated 2.00 s of cycling"), "{stdout}");
    let text = std::fs::read_to_string(&out).expect("output");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(
        &header[..7],
        [
            "t",
            "crank_rad",
            "crank_rad_s",
            "hip_flexion_r",
            "knee_angle_r",
            "hip_flexion_l",
            "knee_angle_l"
        ]
    );
    assert_eq!(header.len(), 7 + 3 * 6);
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
        .collect();
    assert_eq!(rows.len(), 201, "t = 0 and every 10 ms to 2 s");
    let column = |name: &str| header.iter().position(|h| *h == name).expect(name);
    // The model's pose at the start, and the crank moves under the quadriceps.
    assert!((rows[0][column("knee_angle_r")] + 1.4216).abs() < 1e-3);
    assert!(rows.iter().any(|r| r[column("crank_rad")].abs() > 0.05));
    // The half-fatigued quadriceps starts at half and tires further while it works.
    let fatigue = column("fatigue_rect_fem_r");
    assert!((rows[0][fatigue] - 0.5).abs() < 1e-9);
    assert!(rows[50][fatigue] > 0.5);
    assert_eq!(rows[200][column("fatigue_glut_max_r")], 0.0);

    fails_with(
        &[
            "sim",
            "--plant",
            "cycling",
            "--excitation",
            s(&excitation),
            "--q0",
            "1",
            "--out",
            s(&dir.path().join("o.csv")),
        ],
        "--q0 is the elbow's start",
    );
    let arm_file = dir.path().join("arm.csv");
    std::fs::write(
        &arm_file,
        "t,TRIlong,TRIlat,TRImed,BIClong,BICshort,BRA\n0,0,0,0,0,0,0\n1,0,0,0,0,0,0\n",
    )
    .expect("write");
    fails_with(
        &[
            "sim",
            "--plant",
            "cycling",
            "--excitation",
            s(&arm_file),
            "--out",
            s(&dir.path().join("o.csv")),
        ],
        "rect_fem_r",
    );
    assert!(
        !dir.path().join("o.csv").exists(),
        "nothing written on bad input"
    );
}

#[test]
fn eval_pid_writes_json_plot_and_series() {
    let dir = tempfile::tempdir().expect("temp dir");
    let json = dir.path().join("m.json");
    let plot = dir.path().join("p.png");
    let series = dir.path().join("s.csv");
    let stdout = ok(&[
        "eval",
        "--plant",
        "vertical-arm",
        "--controller",
        "pid",
        "--task",
        "periodic",
        "--seed",
        "3",
        "--json",
        s(&json),
        "--plot",
        s(&plot),
        "--out",
        s(&series),
    ]);
    assert!(stdout.contains("RMSE"), "{stdout}");
    let report = read_json(&json);
    for key in [
        "rmse_deg",
        "mae_deg",
        "rmse_first_half_deg",
        "rmse_second_half_deg",
        "overshoot_count",
        "overshoot_mean_deg",
    ] {
        assert!(report[key].is_number(), "{key} in {report}");
    }
    assert_eq!(report["settings"]["seed"], 3);
    assert_eq!(report["settings"]["task"], "periodic");
    assert!(report["settings"]["patient"]["biceps"]["initial_fatigue"].is_number());
    let png = std::fs::read(&plot).expect("png");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        png.len() > 20_000,
        "a real figure, not a blank: {} bytes",
        png.len()
    );
    let rows = std::fs::read_to_string(&series)
        .expect("csv")
        .lines()
        .count();
    assert_eq!(rows, 1 + 1800);
}

#[test]
fn eval_reproduces_a_patient_file_exactly() {
    let dir = tempfile::tempdir().expect("temp dir");
    let patient = dir.path().join("p.toml");
    std::fs::write(
        &patient,
        "[biceps]\ninitial_fatigue = 0.2\nfatigue_rate = 0.01\nstrength = 0.9\n\n[triceps]\ninitial_fatigue = 0.0\nfatigue_rate = 0.008\n",
    )
    .expect("write");
    let trajectory = dir.path().join("t.csv");
    std::fs::write(&trajectory, "t,target_deg\n0,30\n10,30\n10,80\n20,80\n").expect("write");
    let run = |name: &str| {
        let json = dir.path().join(name);
        ok(&[
            "eval",
            "--plant",
            "horizontal-arm",
            "--trajectory",
            s(&trajectory),
            "--patient",
            s(&patient),
            "--json",
            s(&json),
        ]);
        read_json(json)
    };
    let (a, b) = (run("a.json"), run("b.json"));
    assert_eq!(a["rmse_deg"], b["rmse_deg"]);
    assert_eq!(a["steps"], 200);
    assert_eq!(a["settings"]["patient"]["biceps"]["strength"], 0.9);
}

/// `--population clinic` draws the patient beyond the training population (another recruitment
/// curve), records where it came from, and the patient it drew replays exactly from its file.
#[test]
fn eval_draws_a_clinic_patient_and_its_file_replays_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let trajectory = dir.path().join("t.csv");
    std::fs::write(&trajectory, "t,target_deg\n0,40\n10,40\n10,90\n20,90\n").expect("write");
    let run = |name: &str, patient: &[&str]| {
        let json = dir.path().join(name);
        let mut args = vec![
            "eval",
            "--plant",
            "horizontal-arm",
            "--trajectory",
            s(&trajectory),
            "--json",
            s(&json),
        ];
        args.extend_from_slice(patient);
        ok(&args);
        read_json(json)
    };
    let training = run("training.json", &["--seed", "4"]);
    let clinic = run("clinic.json", &["--seed", "4", "--population", "clinic"]);
    assert_eq!(training["settings"]["population"], "training");
    assert_eq!(clinic["settings"]["population"], "clinic");
    let threshold = |r: &serde_json::Value| {
        r["settings"]["patient"]["biceps"]["recruitment"]["threshold_nc"]
            .as_f64()
            .expect("threshold")
    };
    assert_eq!(threshold(&training), 2000.0, "the training curve");
    assert_ne!(threshold(&clinic), 2000.0, "another curve");
    let file = dir.path().join("clinic.toml");
    let toml = toml::to_string(&clinic["settings"]["patient"]).expect("patient as TOML");
    std::fs::write(&file, toml).expect("write");
    let replayed = run("replayed.json", &["--patient", s(&file)]);
    assert_eq!(replayed["rmse_deg"], clinic["rmse_deg"]);
    assert!(replayed["settings"]["population"].is_null());
    fails_with(
        &["eval", "--plant", "cycling", "--population", "clinic"],
        "--population clinic: the clinic population is of arms (the bike has none)",
    );
}

#[test]
fn bad_patient_file_names_the_field() {
    let dir = tempfile::tempdir().expect("temp dir");
    let patient = dir.path().join("p.toml");
    std::fs::write(&patient, "[biceps]\ninitial_fatigue = 0.2\nfatigue_rate = -1\n\n[triceps]\ninitial_fatigue = 0.0\nfatigue_rate = 0.008\n").expect("write");
    fails_with(
        &["eval", "--plant", "vertical-arm", "--patient", s(&patient)],
        "p.toml: biceps.fatigue_rate must be in 0..1 (1/s), got -1",
    );
}

#[test]
fn train_writes_a_policy_that_eval_runs_against_pid() {
    let dir = tempfile::tempdir().expect("temp dir");
    let policy = dir.path().join("policy");
    let stdout = ok(&[
        "train",
        "--plant",
        "vertical-arm",
        "--episodes",
        "1",
        "--gradient-steps",
        "50",
        "--seed",
        "4",
        "--head-refit-episodes",
        "1",
        "--out",
        s(&policy),
    ]);
    assert!(stdout.contains("episode   1  mean abs error"), "{stdout}");
    assert!(
        stdout.contains("refitted the fatigue head on 1 patients: mean |estimate - true|"),
        "{stdout}"
    );
    for file in [
        "manifest.json",
        "state_model.safetensors",
        "actor.safetensors",
        "critics.safetensors",
        "learning_curve.csv",
    ] {
        assert!(policy.join(file).exists(), "{file}");
    }
    let curve = std::fs::read_to_string(policy.join("learning_curve.csv")).expect("curve");
    assert!(
        curve.starts_with("episode,mean_abs_error_deg,gru_loss,critic_loss,alpha,learning_s\n1,"),
        "{curve}"
    );

    the_probe_refits_the_fatigue_head_alone(&policy);

    let json = dir.path().join("cmp.json");
    let plot = dir.path().join("cmp.png");
    let stdout = ok(&[
        "eval",
        "--plant",
        "vertical-arm",
        "--controller",
        "rl",
        "--policy",
        s(&policy),
        "--compare",
        "pid",
        "--task",
        "periodic",
        "--json",
        s(&json),
        "--plot",
        s(&plot),
    ]);
    assert!(stdout.contains("rl       pid"), "{stdout}");
    let report = read_json(&json);
    for controller in ["rl", "pid"] {
        for key in [
            "rmse_deg",
            "mae_deg",
            "rmse_first_half_deg",
            "rmse_second_half_deg",
            "overshoot_count",
            "overshoot_mean_deg",
        ] {
            assert!(report[controller][key].is_number(), "{controller}.{key}");
        }
    }
    assert_eq!(
        report["settings"]["policy_manifest"]["plant"],
        "vertical-arm"
    );
    assert!(std::fs::metadata(&plot).expect("png").len() > 20_000);

    assert!(
        report["settings"]["policy_manifest"]["training"]
            .get("around_twin")
            .is_none(),
        "pre-trained on the training population"
    );

    // Personalised pre-training: around a twin, named in the manifest; a bad twin file is
    // refused before anything is written.
    let twin =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/patient_outside_population.toml");
    let personal = dir.path().join("personal");
    ok(&[
        "train",
        "--plant",
        "vertical-arm",
        "--episodes",
        "1",
        "--gradient-steps",
        "20",
        "--twin",
        s(&twin),
        "--head-refit-episodes",
        "0",
        "--out",
        s(&personal),
    ]);
    let manifest = read_json(personal.join("manifest.json"));
    assert_eq!(manifest["training"]["around_twin"], s(&twin));
    // Going on from that policy around the twin, as Prepare personalises the policy in use:
    // its settings and episodes carry on; learning flags beside it are refused.
    let continued = dir.path().join("continued");
    ok(&[
        "train",
        "--plant",
        "vertical-arm",
        "--episodes",
        "1",
        "--continue-from",
        s(&personal),
        "--twin",
        s(&twin),
        "--head-refit-episodes",
        "0",
        "--out",
        s(&continued),
    ]);
    let manifest = read_json(continued.join("manifest.json"));
    assert_eq!(manifest["training"]["episodes"], 2, "1, then 1 more");
    assert_eq!(manifest["config"]["gradient_steps"], 20);
    assert_eq!(manifest["training"]["around_twin"], s(&twin));
    fails_with(
        &[
            "train",
            "--plant",
            "vertical-arm",
            "--episodes",
            "1",
            "--continue-from",
            s(&personal),
            "--gradient-steps",
            "5",
            "--out",
            s(&dir.path().join("never-continued")),
        ],
        "--continue-from trains with the saved policy's own settings",
    );
    assert!(!dir.path().join("never-continued").exists());
    let bad = dir.path().join("bad-twin.toml");
    std::fs::write(&bad, "[biceps]\ninitial_fatigue = 2\n").expect("write");
    fails_with(
        &[
            "train",
            "--plant",
            "vertical-arm",
            "--episodes",
            "1",
            "--twin",
            s(&bad),
            "--out",
            s(&dir.path().join("never")),
        ],
        "bad-twin.toml",
    );
    assert!(
        !dir.path().join("never").exists(),
        "nothing written on bad input"
    );

    // Residual learning on the profile's PID: its gains go into the manifest with the policy,
    // so every session of it runs the same PID; the bike's pattern PID takes none.
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/demo.toml");
    let residual = dir.path().join("residual");
    ok(&[
        "train",
        "--plant",
        "vertical-arm",
        "--episodes",
        "1",
        "--gradient-steps",
        "20",
        "--residual",
        "--residual-range",
        "0.15",
        "--fresh-patients",
        "1",
        "--profile",
        s(&demo),
        "--head-refit-episodes",
        "0",
        "--out",
        s(&residual),
    ]);
    let manifest = read_json(residual.join("manifest.json"));
    let profile = stimloop::profile::Profile::load(&demo).expect("demo profile");
    let gains = stimloop::session::controller::pid_gains(&profile);
    assert_eq!(manifest["config"]["residual_on"]["kp"], gains.kp);
    assert_eq!(manifest["config"]["residual_on"]["lead_s"], gains.lead_s);
    assert_eq!(manifest["config"]["residual_range"], 0.15);
    assert_eq!(manifest["config"]["fresh_patients"], 1.0);
    assert_eq!(manifest["config"]["fatigue_dose"], true);
    assert!(
        manifest["config"].get("residual_on").is_some()
            && read_json(policy.join("manifest.json"))["config"]
                .get("residual_on")
                .is_none(),
        "only a residual policy names a PID"
    );
    assert_eq!(
        manifest["config"]["net_drive"], false,
        "the vertical arm's one muscle is corrected itself"
    );
    // The horizontal arm's residual recipe, under the flags: a flag given wins over it.
    let horizontal = dir.path().join("residual-horizontal");
    ok(&[
        "train",
        "--plant",
        "horizontal-arm",
        "--episodes",
        "1",
        "--gradient-steps",
        "20",
        "--residual",
        "--temporal-smoothness",
        "0.5",
        "--discount",
        "0.98",
        "--learning-rate",
        "0.0005",
        "--batch-size",
        "64",
        "--layer-width",
        "32",
        "--n-step",
        "3",
        "--critic-layer-norm",
        "--no-hindsight",
        "--long-preview",
        "--head-refit-episodes",
        "0",
        "--out",
        s(&horizontal),
    ]);
    let config = &read_json(horizontal.join("manifest.json"))["config"];
    assert_eq!(config["net_drive"], true);
    assert_eq!(config["residual_range"], 0.1);
    assert_eq!(
        config["temporal_smoothness"], 0.5,
        "the flag, not the recipe's 0.3"
    );
    assert_eq!(config["gamma"], 0.98);
    assert_eq!(config["learning_rate"], 0.0005);
    assert_eq!(config["batch_size"], 64);
    assert_eq!(config["layer_width"], 32);
    assert_eq!(config["n_step"], 3);
    assert_eq!(config["critic_layer_norm"], true);
    // The safetensors header names every tensor: the critics' normalisations are saved.
    let critics = std::fs::read(horizontal.join("critics.safetensors")).unwrap();
    let has = |name: &str| critics.windows(name.len()).any(|w| w == name.as_bytes());
    assert!(has("q1.norm2.weight") && has("q2.norm1.bias"));
    assert_eq!(config["hindsight"], false);
    assert_eq!(config["long_preview"], true);
    assert_eq!(
        manifest["config"]["long_preview"], false,
        "the preview reaches 0.6 s by default"
    );
    assert_eq!(
        manifest["config"]["hindsight"], true,
        "hindsight is on by default"
    );
    assert_eq!(manifest["config"]["layer_width"], 64);
    assert_eq!(manifest["config"]["n_step"], 1, "one-step SAC by default");
    assert_eq!(manifest["config"]["critic_layer_norm"], false);
    let plain = std::fs::read(residual.join("critics.safetensors")).unwrap();
    assert!(
        !plain.windows(5).any(|w| w == b"norm1"),
        "no normalisation by default"
    );
    assert_eq!(
        manifest["config"]["temporal_smoothness"], 1.0,
        "the vertical arm keeps the default weight"
    );
    fails_with(
        &[
            "train",
            "--plant",
            "cycling",
            "--episodes",
            "1",
            "--residual",
            "--out",
            s(&dir.path().join("never")),
        ],
        "residual learning is for the arms",
    );
    let never = dir.path().join("never");
    // One training flag's bad value, refused before anything is written.
    let train_fails_with = |flags: &[&str], message: &str| {
        let mut args = vec!["train", "--plant", "vertical-arm", "--episodes", "1"];
        args.extend(flags);
        args.extend(["--out", s(&never)]);
        fails_with(&args, message);
    };
    train_fails_with(
        &["--residual-range", "0", "--residual"],
        "--residual-range must be more than 0 and at most 1 (a share of full stimulation), not 0",
    );
    train_fails_with(
        &["--residual-range", "0.1"],
        "required arguments were not provided:\n  --residual",
    );
    train_fails_with(
        &["--discount", "1"],
        "--discount must be more than 0 and less than 1 (per 100 ms step), not 1",
    );
    train_fails_with(
        &["--learning-rate", "0"],
        "--learning-rate must be more than 0 and less than 1, not 0",
    );
    train_fails_with(
        &["--batch-size", "0"],
        "--batch-size must be 1 or more, not 0",
    );
    train_fails_with(
        &["--layer-width", "0"],
        "--layer-width must be 1 or more, not 0",
    );
    train_fails_with(&["--n-step", "0"], "--n-step must be 1 or more, not 0");
    train_fails_with(
        &["--recruitment-spread", "1.5"],
        "--recruitment-spread must be 0..0.9 (a share of each curve's figures), not 1.5",
    );
    train_fails_with(
        &["--fresh-patients", "2"],
        "expected a share from 0 to 1, got 2",
    );
    assert!(!dir.path().join("never").exists());

    // The vertical-arm policy refuses the horizontal arm, with the reason.
    fails_with(
        &[
            "eval",
            "--plant",
            "horizontal-arm",
            "--controller",
            "rl",
            "--policy",
            s(&policy),
        ],
        "the policy is for vertical-arm, not horizontal-arm",
    );
}

#[test]
fn rl_needs_a_policy() {
    fails_with(
        &["eval", "--plant", "vertical-arm", "--controller", "rl"],
        "--policy",
    );
}

#[test]
fn bad_profile_file_names_the_field() {
    let dir = tempfile::tempdir().expect("temp dir");
    let profile = dir.path().join("bad.toml");
    let demo = std::fs::read_to_string("profiles/demo.toml").expect("demo profile");
    // Accepted before the limits had upper bounds: a second without a fresh sensor sample.
    let bad = demo.replace("sensor_timeout_ms = 300", "sensor_timeout_ms = 1000");
    assert_ne!(bad, demo);
    std::fs::write(&profile, bad).expect("write");
    fails_with(
        &["eval", "--plant", "vertical-arm", "--profile", s(&profile)],
        "bad.toml: limits.sensor_timeout_ms: must be within 50..500 ms, got 1000",
    );
}

/// Rows of a step CSV as maps from column to cell, without the columns only a session has
/// (session time, latency, jitter, the fatigue probe's estimate).
fn step_rows(path: &Path) -> Vec<std::collections::BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).expect("step CSV written");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    lines
        .map(|line| {
            header
                .iter()
                .zip(line.split(','))
                .filter(|(h, _)| {
                    !matches!(**h, "time_s" | "latency_us" | "jitter_us")
                        && !h.starts_with("estimated_fatigue")
                })
                .map(|(h, v)| (h.to_string(), v.to_string()))
                .collect()
        })
        .collect()
}

/// One loop, one truth: a simulated session and `stimloop eval --profile` on the same patient,
/// trajectory and controller run the same steps, bit for bit (the CSV cells are shortest
/// round-trip decimals), and the session's summary, `stimloop review` and `stimloop eval` give
/// the same metrics.
#[test]
fn a_session_its_review_and_eval_tell_one_truth() {
    let dir = tempfile::tempdir().expect("temp dir");
    let patient = dir.path().join("patient.toml");
    std::fs::write(
        &patient,
        stimloop::model::patient::PatientParams::typical().to_toml(),
    )
    .expect("write");
    let trajectory = dir.path().join("t.csv");
    std::fs::write(
        &trajectory,
        "t,target_deg\n0,20\n8,20\n8,60\n16,60\n16,40\n24,40\n",
    )
    .expect("write");
    for (controller, policy) in [
        ("pid", None),
        ("rl", Some("assets/pretrained/vertical-arm-demo")),
    ] {
        let record = dir.path().join(format!("{controller}.mcap"));
        let mut session = vec![
            "session",
            "--profile",
            "profiles/demo.toml",
            "--simulate",
            "--patient",
            s(&patient),
            "--trajectory",
            s(&trajectory),
            "--controller",
            controller,
            "--episodes",
            "1",
            "--episode-s",
            "24",
            "--no-fine-tune",
            "--record",
            s(&record),
            "--json",
        ];
        if let Some(policy) = policy {
            session.extend(["--policy", policy]);
        }
        let summary: serde_json::Value = serde_json::from_str(&ok(&session)).expect("session JSON");
        let reviewed: serde_json::Value =
            serde_json::from_str(&ok(&["review", s(&record), "--json"])).expect("review JSON");
        let review_csv = dir.path().join(format!("{controller}-review.csv"));
        ok(&["review", s(&record), "--csv", s(&review_csv)]);

        let eval_json = dir.path().join(format!("{controller}-eval.json"));
        let eval_csv = dir.path().join(format!("{controller}-eval.csv"));
        let mut eval = vec![
            "eval",
            "--plant",
            "vertical-arm",
            "--profile",
            "profiles/demo.toml",
            "--patient",
            s(&patient),
            "--trajectory",
            s(&trajectory),
            "--controller",
            controller,
            "--json",
            s(&eval_json),
            "--out",
            s(&eval_csv),
        ];
        if let Some(policy) = policy {
            eval.extend(["--policy", policy]);
        }
        ok(&eval);

        let session_steps = step_rows(&review_csv);
        assert_eq!(session_steps.len(), 240, "{controller}");
        assert_eq!(
            session_steps,
            step_rows(&eval_csv),
            "{controller}: the same steps"
        );
        let evaluated = read_json(&eval_json);
        let from_session = &summary["episodes"][0];
        let from_review = &reviewed["episodes"][0]["metrics"];
        for metric in ["rmse_deg", "overshoot_count", "mean_stimulation", "steps"] {
            assert_eq!(
                from_session[metric], from_review[metric],
                "{controller} {metric}"
            );
            assert_eq!(
                from_session[metric], evaluated[metric],
                "{controller} {metric}"
            );
        }
        assert_eq!(from_session, &evaluated_metrics(&evaluated), "{controller}");
    }
}

/// The metrics of an eval JSON (its settings left out).
fn evaluated_metrics(eval: &serde_json::Value) -> serde_json::Value {
    let mut metrics = eval.clone();
    metrics.as_object_mut().expect("object").remove("settings");
    metrics
}

/// `tune-pid --profile` searches gains and lead through the profile's table and prints the
/// `[controller.pid]` table to put in it; the profile with it loads and its sessions' PID uses it.
#[test]
fn tune_pid_through_a_profile_prints_gains_the_profile_takes() {
    let out = ok(&[
        "tune-pid",
        "--plant",
        "vertical-arm",
        "--profile",
        "profiles/demo.toml",
        "--episodes",
        "1",
    ]);
    assert!(out.contains("through profile demo"), "{out}");
    let table = out
        .split("for the profile:\n")
        .nth(1)
        .expect("the [controller.pid] table is printed");
    let gains: toml::Value = toml::from_str(table).expect("valid TOML");
    let dir = tempfile::tempdir().expect("temp dir");
    let profile = dir.path().join("tuned.toml");
    let demo = std::fs::read_to_string("profiles/demo.toml").expect("demo profile");
    let without = demo.split("[controller.pid]").next().unwrap();
    std::fs::write(&profile, format!("{without}{table}")).expect("write");
    let loaded = stimloop::profile::Profile::load(&profile).expect("the tuned profile loads");
    let pid = loaded.controller.pid.expect("gains");
    let printed = &gains["controller"]["pid"];
    assert_eq!(toml::Value::Float(pid.kp), printed["kp"]);
    assert_eq!(toml::Value::Float(pid.lead_s), printed["lead_s"], "{out}");
    assert!((0.0..=0.6).contains(&pid.lead_s), "{out}");
    assert!(out.contains("lead s"), "the ranking shows the lead: {out}");
    assert!(
        out.contains("the profile's gains, kp 0.3 ki 0.8 kd 0.04 lead 0.2 s"),
        "the demo's own gains and lead are scored beside the search: {out}"
    );
}

/// `curves` draws runs whose first episode was too short to train the GRU on (its loss NaN, as
/// `train` writes it), and refuses a run whose error column is not a number, naming the line.
#[test]
fn curves_take_runs_with_an_untrained_first_episode() {
    let dir = tempfile::tempdir().unwrap();
    let header = "episode,mean_abs_error_deg,gru_loss,critic_loss,alpha,learning_s\n";
    for (name, rows) in [
        (
            "a",
            "1,30.1,NaN,0.003,0.04,4.4\n2,12.0,0.01,0.01,0.02,4.1\n",
        ),
        (
            "b",
            "1,25.0,0.02,0.003,0.04,4.4\n2,9.5,0.01,0.01,0.02,4.1\n",
        ),
    ] {
        std::fs::create_dir(dir.path().join(name)).unwrap();
        std::fs::write(
            dir.path().join(name).join("learning_curve.csv"),
            format!("{header}{rows}"),
        )
        .unwrap();
    }
    let out = dir.path().join("curves.png");
    let printed = ok(&[
        "curves",
        "--runs",
        s(&dir.path().join("a")),
        s(&dir.path().join("b")),
        "--out",
        s(&out),
    ]);
    assert!(
        printed.contains("final mean abs error per run (deg): 12.00, 9.50"),
        "{printed}"
    );
    assert!(std::fs::metadata(&out).unwrap().len() > 1000);
    std::fs::write(
        dir.path().join("b").join("learning_curve.csv"),
        format!("{header}1,NaN,0.02,0,0,0\n"),
    )
    .unwrap();
    fails_with(
        &[
            "curves",
            "--runs",
            s(&dir.path().join("b")),
            "--out",
            s(&out),
        ],
        "learning_curve.csv:2: column `mean_abs_error_deg`: expected a finite number, found `NaN`",
    );
}

#[test]
fn profile_history_prints_each_version_newest_first() {
    use stimloop::profile::{Profile, history};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("demo.toml");
    Profile::demo().save(&path).unwrap();
    assert!(ok(&["profile", "history", s(&path)]).contains("no history yet"));
    let mut changed = Profile::demo();
    changed.limits.max_level = 16;
    let time = std::time::SystemTime::UNIX_EPOCH + std::time::Duration::from_secs(1_797_516_185);
    history::save(&changed, &path, Some("lower cap"), time).unwrap();
    let out = ok(&["profile", "history", s(&path)]);
    let expected = format!(
        "version 2  2026-12-17 14:03:05 UTC\n  reason: lower cap\n  limits: max level: 18 -> 16\n\
         version 1  2026-12-17 14:03:05 UTC\n  reason: {}\n",
        history::FIRST_SEEN
    );
    assert_eq!(out, expected);
    std::fs::write(history::path_of(&path), "not json\n").unwrap();
    fails_with(&["profile", "history", s(&path)], "line 1");
}

/// A recorded session named for people (`--record DIR`), its notes in the review summary and
/// beside the CSV, an unreadable notes file reported and left alone, and `--anonymise`.
#[test]
fn review_shows_the_notes_and_anonymise_writes_a_copy_without_the_name() {
    use stimloop::session::notes::{Comfort, SessionNotes, SkinCheck};
    let dir = tempfile::tempdir().expect("temp dir");
    let recordings = dir.path().join("recordings");
    std::fs::create_dir(&recordings).expect("mkdir");
    let session = [
        "session",
        "--profile",
        "profiles/demo.toml",
        "--simulate",
        "--controller",
        "pid",
        "--episodes",
        "1",
        "--episode-s",
        "5",
        "--record",
        s(&recordings),
    ];
    ok(&session);
    ok(&session);
    let mut names: Vec<String> = std::fs::read_dir(&recordings)
        .expect("dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    // `demo YYYY-MM-DD HH-MM.mcap`, and ` (2)` when both fell in the same minute.
    let stem = names[0].strip_suffix(".mcap").expect("an MCAP file");
    let (id, time) = stem.split_at(5);
    assert_eq!(id, "demo ", "{names:?}");
    assert!(
        chrono::NaiveDateTime::parse_from_str(&time[..16], "%Y-%m-%d %H-%M").is_ok(),
        "{names:?}"
    );
    assert_eq!(names.len(), 2, "two recordings, neither overwritten");
    let file = recordings.join(&names[0]);

    let review = |extra: &[&str]| ok(&[&["review", s(&file)][..], extra].concat());
    assert!(review(&[]).contains("notes      none"));
    let notes = SessionNotes {
        comfort: Comfort::new(8),
        skin: SkinCheck::Redness,
        skin_detail: "faint, proximal electrode".into(),
        comment: "Good session.\nAsked for a longer rest next time.".into(),
        ..SessionNotes::default()
    };
    notes.save(&file).expect("save notes");
    let text = review(&[]);
    for line in [
        "  comfort      8 of 10",
        "  skin         redness: faint, proximal electrode",
        "  comment      Good session.",
        "               Asked for a longer rest next time.",
    ] {
        assert!(text.lines().any(|l| l == line), "{line:?} in\n{text}");
    }
    let json: serde_json::Value = serde_json::from_str(&review(&["--json"])).expect("JSON summary");
    assert_eq!(json["notes"]["comfort"], 8);
    assert_eq!(json["notes"]["skin"], "redness");
    // The CSV exported elsewhere takes the notes along.
    let csv = dir.path().join("export/s.csv");
    std::fs::create_dir_all(csv.parent().expect("dir")).expect("mkdir");
    review(&["--csv", s(&csv)]);
    assert_eq!(
        std::fs::read(dir.path().join("export/s.notes.toml")).expect("notes beside the CSV"),
        std::fs::read(SessionNotes::path_for(&file)).expect("notes")
    );

    // Anonymised: the copy reads, without the demo profile's name and free text.
    let out = dir.path().join("research.mcap");
    let printed = ok(&["review", s(&file), "--anonymise", s(&out)]);
    assert!(printed.contains("removed: profile name"), "{printed}");
    assert!(
        printed.contains("the session notes were not copied"),
        "{printed}"
    );
    let copy = review_of(&out);
    assert!(copy.contains("patient    demo, vertical-arm"), "{copy}");
    assert!(copy.contains("notes      none"), "{copy}");
    let info = stimloop::session::review::Recording::open(&out)
        .expect("the copy reads")
        .info;
    assert_eq!(
        (info.profile.name.as_str(), info.profile.notes.as_str()),
        ("", "")
    );
    assert!(
        info.profile
            .channels
            .iter()
            .all(|c| c.electrodes.is_empty())
    );
    fails_with(
        &["review", s(&file), "--anonymise", s(&out)],
        "exists already",
    );
    fails_with(
        &["review", s(&file), "--anonymise", s(&file)],
        "the recording itself",
    );

    // A notes file that does not read: reported, never rewritten.
    let broken = b"comment = \"no end\ncomfort = 99\n";
    std::fs::write(SessionNotes::path_for(&file), broken).expect("write");
    let text = review(&[]);
    assert!(text.contains("notes      NOT READ:"), "{text}");
    assert!(text.contains("left as it is"), "{text}");
    assert!(notes.save(&file).is_err());
    assert_eq!(
        std::fs::read(SessionNotes::path_for(&file)).expect("read"),
        broken
    );
}

fn review_of(file: &Path) -> String {
    ok(&["review", s(file)])
}

/// `review --report`: a PDF whose pages, rendered by poppler (`pdftoppm`, `pdftotext`; CI
/// installs poppler-utils), hold the session's facts as `review --json` gives them, the notes,
/// not the patient's name, and the plots drawn in their colours.
#[test]
fn review_report_is_a_pdf_with_the_facts_the_notes_and_the_plots() {
    use stimloop::session::notes::{Comfort, SessionNotes};
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("s.mcap");
    record_pid_session(&file, None, 2, 20.0, 5.0);
    let notes = SessionNotes {
        comfort: Comfort::new(7),
        comment: "Tolerated well; proximal electrode moved 1 cm.".into(),
        ..SessionNotes::default()
    };
    notes.save(&file).expect("save notes");
    let pdf = dir.path().join("report.pdf");
    let summary: serde_json::Value =
        serde_json::from_str(&ok(&["review", s(&file), "--json", "--report", s(&pdf)]))
            .expect("JSON summary");

    let poppler = |tool: &str, args: &[&str]| {
        let out = Command::new(tool).args(args).output().unwrap_or_else(|e| {
            panic!("{tool} (Debian's poppler-utils, which .ci/run installs) does not run: {e}")
        });
        assert!(out.status.success(), "{tool} {args:?}: {out:?}");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let info = poppler("pdfinfo", &[s(&pdf)]);
    assert!(info.lines().any(|l| l == "Pages:           2"), "{info}");
    assert!(info.contains("595 x 842 pts (A4)"), "{info}");
    let text = poppler("pdftotext", &["-layout", s(&pdf), "-"]);
    let pages: Vec<&str> = text.split('\u{c}').collect();
    let on_page = |page: usize, expected: &[&str]| {
        for e in expected {
            assert!(
                pages[page].contains(e),
                "{e:?} on page {}:\n{}",
                page + 1,
                pages[page]
            );
        }
    };
    on_page(
        0,
        &[
            "Session report",
            "demo (pseudonymous id)",
            "Profile limits",
            "18 of 20",
            "-5 to 120 deg",
            "Metrics per episode",
            "Safety events (1)",
            "stimulation stopped: session ended",
            "Tolerated well; proximal electrode moved 1 cm.",
            "7 of 10",
            "page 1 of 2",
        ],
    );
    assert!(
        !text.contains("Demo patient"),
        "the name is left out:\n{text}"
    );
    // Each episode's row: its RMSE and halves as `review` computes them.
    let episodes = summary["episodes"].as_array().expect("episodes");
    assert_eq!(episodes.len(), 2);
    for e in episodes {
        let m = &e["metrics"];
        let row = format!(
            "{:.2} {:.2} {:.2}",
            m["rmse_deg"].as_f64().expect("rmse"),
            m["rmse_first_half_deg"].as_f64().expect("first"),
            m["rmse_second_half_deg"].as_f64().expect("second")
        );
        let squeezed: Vec<String> = pages[0]
            .lines()
            .map(|l| l.split_whitespace().collect::<Vec<_>>().join(" "))
            .collect();
        assert!(
            squeezed.iter().any(|l| l.contains(&row)),
            "{row:?} in\n{}",
            pages[0]
        );
    }
    on_page(
        1,
        &[
            "Plots",
            "elbow, deg",
            "level",
            "fatigue",
            "time, s",
            "page 2 of 2",
        ],
    );
    assert_eq!(
        pages[1].matches("time, s").count(),
        3,
        "every time axis labelled"
    );

    // The plot page drawn: the elbow angle's blue and the biceps level's red, each a line across
    // the session (in most of the plots' pixel columns, however steady the line is).
    let prefix = dir.path().join("page");
    poppler("pdftoppm", &["-r", "150", "-png", s(&pdf), s(&prefix)]);
    let image = image::open(dir.path().join("page-2.png"))
        .expect("page 2 rendered")
        .to_rgb8();
    let columns = |want: [u8; 3]| {
        (0..image.width())
            .filter(|&x| {
                (0..image.height()).any(|y| {
                    let p = image.get_pixel(x, y);
                    p.0.iter().zip(want).all(|(a, b)| a.abs_diff(b) < 40)
                })
            })
            .count()
    };
    let (blue, red) = (columns([41, 110, 219]), columns([219, 61, 61]));
    // The plots are about 950 of the page's 1240 columns wide (at 150 dpi), the 45 s session
    // with a 5 s rest across them.
    assert!(
        blue > 700 && red > 700,
        "angle in {blue} and level in {red} pixel columns"
    );
    // The report is rewritten in place, and never over the recording.
    ok(&["review", s(&file), "--report", s(&pdf)]);
    fails_with(
        &["review", s(&file), "--report", s(&file)],
        "the recording itself",
    );
}

/// Records a simulated PID session of the demo profile to `record` (file or folder): `episodes`
/// periodic episodes of `episode_s` with `rest_s` rests, on `patient` (a patient file) if given.
fn record_pid_session(
    record: &Path,
    patient: Option<&str>,
    episodes: usize,
    episode_s: f64,
    rest_s: f64,
) {
    let (episodes, episode_s, rest_s) = (
        episodes.to_string(),
        episode_s.to_string(),
        rest_s.to_string(),
    );
    let mut args = vec![
        "session",
        "--profile",
        "profiles/demo.toml",
        "--simulate",
        "--controller",
        "pid",
        "--task",
        "periodic",
        "--episodes",
        &episodes,
        "--episode-s",
        &episode_s,
        "--rest-s",
        &rest_s,
        "--record",
        s(record),
    ];
    if let Some(p) = patient {
        args.extend(["--patient", p]);
    }
    ok(&args);
}

// ---- stimloop twin ------------------------------------------------------------------------------

/// A simulated patient outside the training population (its file says how).
const OUTSIDE_POPULATION: &str = "tests/data/patient_outside_population.toml";

/// `stimloop twin`: a session recorded from a patient outside the training population, its twin
/// fitted on one episode and judged on the episode it did not see, against the population-mean
/// patient; and bad input refused with nothing written.
#[test]
fn a_twin_fitted_on_one_episode_predicts_the_next_better_than_the_population() {
    let dir = tempfile::tempdir().expect("temp dir");
    let recording = dir.path().join("s.mcap");
    record_pid_session(&recording, Some(OUTSIDE_POPULATION), 2, 40.0, 20.0);
    let twin = dir.path().join("twin.toml");
    let out = ok(&[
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
    let report: serde_json::Value = serde_json::from_str(&out).expect("JSON");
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
    ok(&[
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

    // Not a recording: a clear error, nothing written.
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"not an mcap").expect("write");
    let other = dir.path().join("other.toml");
    fails_with(
        &["twin", "--recording", s(&bad), "--out", s(&other)],
        "not an MCAP file",
    );
    assert!(!other.exists());
}

/// `stimloop calibrate` sweeps the levels as the app's calibration does; a twin fitted to the
/// bursts alone (no session yet) predicts a session of the patient it never saw far better than
/// the population-mean patient; the patient that made the bursts replays them; a file that is
/// not a calibration record is refused with nothing written.
#[test]
fn a_twin_fitted_to_calibration_bursts_alone_predicts_a_session() {
    use stimloop::model::patient::PatientParams;
    use stimloop::session::calibration_record::CalibrationRecord;
    use stimloop::session::review::Recording;
    use stimloop::session::review::twin::{replay_of, replay_of_calibration};
    use stimloop::twin::population_mean;
    let dir = tempfile::tempdir().expect("temp dir");
    let calibration = dir.path().join("calibration.json");
    let text = ok(&[
        "calibrate",
        "--profile",
        "profiles/demo.toml",
        "--patient",
        OUTSIDE_POPULATION,
        "--out",
        s(&calibration),
    ]);
    let record = CalibrationRecord::load(&calibration).expect("a calibration record");
    assert_eq!(record.patient_id, "demo");
    let rise = |b: &stimloop::session::calibration_record::RecordedBurst| {
        let start = b.steps[0].angle_deg;
        b.steps
            .iter()
            .map(|s| s.angle_deg - start)
            .fold(0.0, f64::max)
    };
    // Level 1 is under this patient's threshold (3.5 uC); the sweep climbs until the gate
    // stops a burst that lifts the forearm out of the profile's range, and goes no higher.
    let (first, last) = (&record.bursts[0], record.bursts.last().expect("bursts"));
    assert_eq!(first.level, 1);
    assert!(rise(first) < 0.5, "{text}");
    assert!(last.stopped.is_some() && rise(last) > 60.0, "{text}");
    let replay = replay_of_calibration(&record, "calibration").expect("pulses");
    let patient = PatientParams::load(Path::new(OUTSIDE_POPULATION)).expect("patient");
    let all: Vec<usize> = (0..replay.episodes.len()).collect();
    let replayed = replay.rmse_deg(&patient, &all);
    assert!(
        replayed < 0.5,
        "the patient replays its bursts to {replayed} deg"
    );

    let twin = dir.path().join("twin.toml");
    ok(&[
        "twin",
        "--calibration",
        s(&calibration),
        "--out",
        s(&twin),
        "--evaluations",
        "600",
    ]);
    let session = dir.path().join("s.mcap");
    record_pid_session(&session, Some(OUTSIDE_POPULATION), 1, 40.0, 0.0);
    let replay = replay_of(&Recording::open(&session).expect("reads")).expect("pulses");
    let twin = PatientParams::load(&twin).expect("the twin is a patient file");
    let (twin_rmse, population_rmse) = (
        replay.rmse_deg(&twin, &[0]),
        replay.rmse_deg(&population_mean(), &[0]),
    );
    assert!(
        twin_rmse < 0.3 * population_rmse,
        "the session: twin {twin_rmse} deg, population-mean patient {population_rmse} deg"
    );

    let nothing = dir.path().join("nothing.json");
    for (flag, value, why) in [
        ("--levels", "5-3", "the first level is above the last"),
        ("--levels", "0-4", "levels are 1..=20"),
        ("--channel", "2", "--channel 2: the profile has 1"),
    ] {
        fails_with(
            &[
                "calibrate",
                "--profile",
                "profiles/demo.toml",
                flag,
                value,
                "--out",
                s(&nothing),
            ],
            why,
        );
    }
    assert!(!nothing.exists());
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, b"{\"format\": 1}").expect("write");
    let other = dir.path().join("other.toml");
    fails_with(
        &["twin", "--calibration", s(&bad), "--out", s(&other)],
        "not a calibration record",
    );
    assert!(!other.exists());
}

/// The replay is the simulator the session ran: the patient that made a recording, replayed
/// under its recorded pulses, shows the recorded angles again (rests included).
#[test]
fn the_patient_that_made_a_recording_replays_its_angles() {
    use stimloop::model::patient::PatientParams;
    use stimloop::session::review::Recording;
    use stimloop::session::review::twin::replay_of;
    let dir = tempfile::tempdir().expect("temp dir");
    let recording = dir.path().join("s.mcap");
    record_pid_session(&recording, Some(OUTSIDE_POPULATION), 2, 30.0, 15.0);
    let replay = replay_of(&Recording::open(&recording).expect("reads")).expect("pulses");
    let params = PatientParams::load(Path::new(OUTSIDE_POPULATION)).expect("patient");
    let rmse = replay.rmse_deg(&params, &[0, 1]);
    assert!(rmse < 0.05, "replay RMSE {rmse} deg");
}

/// The headroom measurement scores the patient it learns on with the very episode `eval` runs
/// for that patient (one number, not two), then learns on it and scores again.
#[test]
fn bench_headroom_learns_on_the_patient_eval_scores_the_same() {
    let dir = tempfile::tempdir().expect("temp dir");
    let policy = "assets/pretrained/vertical-arm-demo";
    // One patient, one learning episode, around `around`; the report and what was printed.
    let headroom = |around: &str| {
        let json = dir.path().join(format!("headroom-{around}.json"));
        let text = ok(&[
            "bench",
            "headroom",
            "--policy",
            policy,
            "--patients",
            "1",
            "--episodes",
            "1",
            "--seed",
            "31",
            "--around",
            around,
            "--json",
            s(&json),
        ]);
        (read_json(&json), text)
    };
    let (r, text) = headroom("truth");
    assert!(
        text.contains("RMSE after each learning episode / before"),
        "{text}"
    );
    let p = &r["patients"][0];
    let before = p["policy"]["rmse_deg"].as_f64().expect("scored");
    let learnt = p["learnt"].as_array().expect("reruns");
    assert_eq!(learnt.len(), 1);
    let after = learnt[0]["rmse_deg"].as_f64().expect("rescored");
    assert_ne!(after, before, "learning moved the policy");
    if r["compared"] == 1 && learnt[0]["stopped_by_gate"] == false {
        let ratio = r["ratio_after"][0].as_f64().expect("ratio");
        assert!((ratio - after / before).abs() < 1e-12, "{r}");
    }
    // The same patient through `eval`: the same episodes, to the last digit.
    let e = eval_on_subject(dir.path(), policy, "periodic", &p["subject"]);
    assert_eq!(e["rl"]["rmse_deg"].as_f64(), Some(before));
    assert_eq!(e["pid"]["rmse_deg"], p["pid"]["rmse_deg"]);
    assert!(p["twin_fit_rmse_deg"].is_null(), "learnt around the truth");
    // Around a twin fitted to that first episode: the same episode, then the twin's fit.
    let (t, _) = headroom("twin");
    assert_eq!(t["around"], "twin");
    let q = &t["patients"][0];
    assert_eq!(q["policy"], p["policy"]);
    let fit = q["twin_fit_rmse_deg"].as_f64().expect("a twin was fitted");
    assert!(fit > 0.0 && fit < 10.0, "{q}");
    fails_with(
        &["bench", "headroom", "--policy", policy, "--episodes", "0"],
        "at least 1",
    );
}

/// `bench oracle` runs its PID on the very patient and trajectory `eval --seed N` draws (one
/// number, not two); its oracle's copy is the patient and plans better than the PID.
#[test]
fn bench_oracle_pairs_with_eval_and_plans_better_than_the_pid() {
    let dir = tempfile::tempdir().expect("temp dir");
    let json = dir.path().join("oracle.json");
    let text = ok(&[
        "bench",
        "oracle",
        "--profile",
        "profiles/demo.toml",
        "--tasks",
        "periodic",
        "--patients",
        "1",
        "--seed",
        "105",
        "--horizon",
        "8",
        "--json",
        s(&json),
    ]);
    assert!(text.contains("oracle RMSE"), "{text}");
    let runs = read_json(&json);
    let run = &runs[0];
    let scores = dir.path().join("eval.json");
    ok(&[
        "eval",
        "--plant",
        "vertical-arm",
        "--task",
        "periodic",
        "--seed",
        "105",
        "--profile",
        "profiles/demo.toml",
        "--json",
        s(&scores),
    ]);
    let pid = read_json(&scores)["rmse_deg"].as_f64().expect("scored");
    assert_eq!(run["pid"]["rmse_deg"].as_f64(), Some(pid), "{run}");
    let planned = run["oracle"]["rmse_deg"].as_f64().expect("planned");
    assert!(planned < pid, "oracle {planned} pid {pid}");
    let off = run["oracle_divergence_deg"].as_f64().expect("divergence");
    assert!(off < 1e-9, "{off}");
    fails_with(&["bench", "oracle", "--plant", "cycling"], "plans the arms");
}

/// `eval`'s report of `policy` against the demo profile's PID on a benchmark's subject (its
/// `params` written as a patient file in `dir`), task `task`.
fn eval_on_subject(
    dir: &Path,
    policy: &str,
    task: &str,
    subject: &serde_json::Value,
) -> serde_json::Value {
    let patient = dir.join("patient.toml");
    let patient_toml = toml::to_string(&subject["params"]).expect("patient as TOML");
    std::fs::write(&patient, patient_toml).expect("write");
    let scores = dir.join(format!("eval-{task}.json"));
    ok(&[
        "eval",
        "--plant",
        "vertical-arm",
        "--task",
        task,
        "--controller",
        "rl",
        "--policy",
        policy,
        "--compare",
        "pid",
        "--profile",
        "profiles/demo.toml",
        "--patient",
        s(&patient),
        "--json",
        s(&scores),
    ]);
    read_json(&scores)
}

/// Personalised pre-training's benchmark scores the population policy and the PID with the very
/// episodes `eval` runs for the patient, fits a twin to the first session and trains a new policy
/// around it that tracks differently.
#[test]
fn bench_personalise_trains_around_a_twin_and_eval_scores_the_baseline_the_same() {
    let dir = tempfile::tempdir().expect("temp dir");
    let policy = "assets/pretrained/vertical-arm-demo";
    let json = dir.path().join("personalise.json");
    let text = ok(&[
        "bench",
        "personalise",
        "--policy",
        policy,
        "--patients",
        "1",
        "--episodes",
        "1",
        "--twin-evaluations",
        "200",
        "--seed",
        "32",
        "--json",
        s(&json),
    ]);
    assert!(
        text.contains("periodic: personalised / population RMSE"),
        "{text}"
    );
    let r = read_json(&json);
    let p = &r["patients"][0];
    let fit = p["twin_fit_rmse_deg"].as_f64().expect("a twin was fitted");
    let mean = p["population_mean_fit_rmse_deg"].as_f64().expect("fitted");
    assert!(fit > 0.0 && fit < mean, "{p}");
    let tasks = p["tasks"].as_array().expect("tasks");
    let names: Vec<&str> = tasks.iter().filter_map(|t| t["task"].as_str()).collect();
    assert_eq!(names, ["ramps", "periodic", "mixed"]);
    assert_ne!(tasks[1]["personalised"], tasks[1]["population"], "{p}");
    for (k, task) in [(0, "ramps"), (1, "periodic")] {
        let e = eval_on_subject(dir.path(), policy, task, &p["subject"]);
        assert_eq!(
            e["rl"]["rmse_deg"], tasks[k]["population"]["rmse_deg"],
            "{task}"
        );
        assert_eq!(e["pid"]["rmse_deg"], tasks[k]["pid"]["rmse_deg"], "{task}");
    }
    assert_eq!(r["tasks"].as_array().map(Vec::len), Some(3));
    fails_with(
        &[
            "bench",
            "personalise",
            "--policy",
            policy,
            "--episodes",
            "0",
        ],
        "at least 1",
    );
}

/// The adaptation benchmark runs each patient three ways from the same start: until the
/// learner's first round, frozen and fine-tuned are the same session to the last digit.
#[test]
fn bench_adapt_pairs_frozen_fine_tuned_and_pid_sessions_from_one_start() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (json, plot) = (dir.path().join("adapt.json"), dir.path().join("adapt.png"));
    let text = ok(&[
        "bench",
        "adapt",
        "--policy",
        "assets/pretrained/vertical-arm-demo",
        "--patients",
        "2",
        "--episodes",
        "2",
        "--episode-s",
        "20",
        "--rest-s",
        "2",
        "--seed",
        "4",
        "--json",
        s(&json),
        "--plot",
        s(&plot),
    ]);
    assert!(
        text.contains("fine-tuned / frozen, episodes 3 on"),
        "{text}"
    );
    let r = read_json(&json);
    assert_eq!(r["population"], "clinic");
    let patients = r["patients"].as_array().expect("patients");
    assert_eq!(patients.len(), 2);
    let rmse = |p: &serde_json::Value, way: &str, e: usize| p[way]["rmse_deg"][e].as_f64();
    for p in patients {
        let first = rmse(p, "frozen", 0).expect("an episode ran");
        assert_eq!(rmse(p, "fine_tuned", 0), Some(first), "{p}");
        assert_ne!(rmse(p, "pid", 0), Some(first), "{p}");
        assert!(p["frozen"]["learner"].as_array().expect("list").is_empty());
        // Who the patient was: enough to run them again.
        let strength = &p["subject"]["params"]["biceps"]["strength"];
        assert!(
            (0.7..=1.3).contains(&strength.as_f64().expect("strength")),
            "{p}"
        );
        assert!(p["subject"]["sensor"]["noise_deg"].as_f64().expect("noise") >= 0.2);
        if p["fine_tuned"]["rmse_deg"].as_array().expect("list").len() == 2 {
            let rounds = p["fine_tuned"]["learner"].as_array().expect("list");
            assert_eq!(rounds.len(), 1);
            let (now, next) = (
                rounds[0]["current_twin_rmse_deg"].as_f64().expect("judged"),
                rounds[0]["candidate_twin_rmse_deg"]
                    .as_f64()
                    .expect("judged"),
            );
            if rounds[0]["accepted"] == true {
                assert!(next < now, "{p}");
            }
        }
    }
    let episodes = r["episodes"].as_array().expect("episodes");
    assert_eq!(episodes.len(), 2);
    let d = &episodes[0]["difference_deg"];
    assert_eq!(
        (d["mean"].as_f64(), d["low"].as_f64()),
        (Some(0.0), Some(0.0))
    );
    let png = std::fs::read(&plot).expect("plot written");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    fails_with(
        &["bench", "adapt", "--policy", "x", "--population", "ward"],
        "unknown population \"ward\" (training or clinic)",
    );
}
