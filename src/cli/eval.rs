//! `stimloop eval`: a controller on a simulated patient along a task, with metrics and plots.

use std::path::PathBuf;

use anyhow::{Context, Result};
use serde::Serialize;
use stimloop::closed_loop::episode::simulated_episode;
use stimloop::control::baseline;
use stimloop::control::rl::agent::{Agent, Manifest};
use stimloop::model::patient::{PatientSpec, rest_angle};
use stimloop::profile::Profile;
use stimloop::session::controller::pid_gains;
use stimloop::task::builtin::TaskName;
use stimloop::task::episode::EpisodeLog;
use stimloop::task::metrics::Metrics;
use stimloop::task::trajectory::Trajectory;
use stimloop::units::{PidGains, Plant, Tracking};

use super::patient_choice::PatientChoice;

pub use stimloop::units::ControllerKind;

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Which plant to control (an arm, or the legs on the bike).
    #[arg(long, value_enum)]
    pub plant: Plant,
    /// Which controller.
    #[arg(long, value_enum, default_value = "pid")]
    pub controller: ControllerKind,
    /// Policy directory (from `stimloop train`), for --controller rl.
    #[arg(long, value_name = "DIR", required_if_eq("controller", "rl"))]
    pub policy: Option<PathBuf>,
    /// Also run this controller on the same patient and trajectory and print both.
    #[arg(long, value_enum)]
    pub compare: Option<ControllerKind>,
    /// Built-in task (default: ramps on the vertical arm, horizontal-6min on the horizontal arm,
    /// cadence-steps on the bike).
    #[arg(long, value_enum, conflicts_with = "trajectory")]
    pub task: Option<TaskName>,
    /// Target trajectory CSV `t,target_deg` (`t,target_rpm` for cycling; s from the start, linear
    /// between rows); the run lasts until its last row.
    #[arg(long, value_name = "FILE.csv")]
    pub trajectory: Option<PathBuf>,
    #[command(flatten)]
    pub patient: PatientChoice,
    /// Initial elbow angle, rad (default: 0 on the vertical arm, 1 on the horizontal arm; a
    /// cyclist starts in the model's pose).
    #[arg(long, allow_negative_numbers = true)]
    pub q0: Option<f64>,
    /// Switch muscle fatigue off.
    #[arg(long)]
    pub no_fatigue: bool,
    /// Stimulate through this profile's levels and limits, as a session delivers them (every
    /// controller compared). Default: continuous stimulation.
    #[arg(long, value_name = "PROFILE.toml")]
    pub profile: Option<PathBuf>,
    /// Write the settings and metrics as JSON.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// Draw angle and target, stimulation and %max force over time as PNG.
    #[arg(long, value_name = "OUT.png")]
    pub plot: Option<PathBuf>,
    /// Write the time series as CSV (with --compare: one file per controller, `<stem>-<name>.csv`).
    #[arg(long, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
}

/// Everything a run used, so it can be reproduced from its JSON.
#[derive(Debug, Serialize)]
struct Settings {
    plant: Plant,
    controllers: Vec<ControllerKind>,
    pid_gains: PidGains,
    policy: Option<PathBuf>,
    policy_manifest: Option<Manifest>,
    task: Option<TaskName>,
    trajectory: Option<PathBuf>,
    seed: u64,
    /// The population the patient was drawn from (none with a patient file).
    population: Option<&'static str>,
    patient_file: Option<PathBuf>,
    patient: PatientSpec,
    q0_rad: f64,
    fatigue: bool,
    delivery: Option<String>,
    software_version: &'static str,
}

pub fn run(args: &EvalArgs) -> Result<()> {
    let tracking = args.plant.tracking();
    if tracking == Tracking::Cadence && args.q0.is_some() {
        anyhow::bail!("--q0 sets an elbow angle: a cyclist starts in the model's pose");
    }
    let mut rng = args.patient.rng();
    let patient = args.patient.spec(args.plant, &mut rng)?;
    let (task, trajectory) = match &args.trajectory {
        Some(path) => (None, Trajectory::load_csv(path, tracking)?),
        None => {
            let task = args.task.unwrap_or(TaskName::default_for(args.plant));
            if !task.fits(args.plant) {
                anyhow::bail!(
                    "--task {} is not a task for the {}",
                    task.name(),
                    args.plant
                );
            }
            (Some(task), task.trajectory(args.plant, &mut rng))
        }
    };
    let q0 = args.q0.unwrap_or(rest_angle(args.plant));
    tracing::info!(
        ?patient,
        duration_s = trajectory.duration(),
        q0,
        "simulated patient"
    );
    let mut kinds = vec![args.controller];
    if let Some(other) = args.compare.filter(|c| *c != args.controller) {
        kinds.push(other);
    }

    let agent = if kinds.contains(&ControllerKind::Rl) {
        let dir = args
            .policy
            .as_ref()
            .context("--policy DIR is needed to run the rl controller")?;
        Some(Agent::load(dir, Some(args.plant))?)
    } else {
        None
    };
    let profile = super::delivery_profile(args.profile.as_ref(), args.plant)?;
    // Through a profile, the PID a session of it runs: its own gains where it has them.
    let gains = profile
        .as_ref()
        .map_or(PidGains::tuned(args.plant), pid_gains);
    let what = task.map_or_else(
        || {
            args.trajectory
                .as_ref()
                .map_or(String::new(), |p| p.display().to_string())
        },
        |t| t.name().to_owned(),
    );
    let mut runs: Vec<(ControllerKind, EpisodeLog)> = Vec::new();
    for kind in &kinds {
        let patient = patient
            .simulate(args.plant, q0, !args.no_fatigue)
            .map_err(anyhow::Error::msg)?;
        let delivery = profile.as_ref();
        let log = match (kind, &agent) {
            (ControllerKind::Rl, Some(agent)) => {
                let mut controller = agent.controller(false);
                simulated_episode(patient, delivery, &mut controller, &trajectory)?
            }
            _ => {
                let mut pid = baseline(args.plant, gains);
                simulated_episode(patient, delivery, pid.as_mut(), &trajectory)?
            }
        };
        if let Some(why) = &log.stopped {
            println!(
                "{}: the safety gate stopped the run after {} steps: {why}",
                kind.name(),
                log.records.len()
            );
        }
        runs.push((*kind, log));
    }
    let metrics: Vec<(ControllerKind, Metrics)> =
        runs.iter().map(|(k, log)| (*k, log.metrics())).collect();
    if let [(kind, m)] = metrics.as_slice() {
        print_metrics(kind.name(), args.plant, &what, m);
    } else {
        print_comparison(args.plant, &what, &metrics);
    }
    let settings = Settings {
        plant: args.plant,
        controllers: kinds.clone(),
        pid_gains: gains,
        policy: args.policy.clone().filter(|_| agent.is_some()),
        policy_manifest: agent.as_ref().map(Agent::manifest),
        task,
        trajectory: args.trajectory.clone(),
        seed: args.patient.seed,
        population: match args.patient.patient {
            Some(_) => None,
            None => Some(args.patient.population.name()),
        },
        patient_file: args.patient.patient.clone(),
        patient,
        q0_rad: q0,
        fatigue: !args.no_fatigue,
        delivery: profile.as_ref().map(Profile::delivery_summary),
        software_version: env!("CARGO_PKG_VERSION"),
    };
    write_outputs(args, settings, &metrics, &runs, &what)
}

fn write_outputs(
    args: &EvalArgs,
    settings: Settings,
    metrics: &[(ControllerKind, Metrics)],
    runs: &[(ControllerKind, EpisodeLog)],
    what: &str,
) -> Result<()> {
    for path in [&args.json, &args.plot, &args.out].into_iter().flatten() {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
    }
    if let Some(path) = &args.json {
        // One run: the metrics at the top level; a comparison: one object per controller.
        let tracking = args.plant.tracking();
        let mut report = match metrics {
            [(_, m)] => m.to_json(tracking),
            _ => serde_json::Value::Object(
                metrics
                    .iter()
                    .map(|(k, m)| (k.name().to_owned(), m.to_json(tracking)))
                    .collect(),
            ),
        };
        report["settings"] = serde_json::to_value(settings)?;
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.out {
        for (kind, log) in runs {
            let path = if runs.len() == 1 {
                path.clone()
            } else {
                let stem = path
                    .file_stem()
                    .map_or("series".into(), |s| s.to_string_lossy());
                path.with_file_name(format!("{stem}-{}.csv", kind.name()))
            };
            log.write_csv(&path)
                .with_context(|| format!("writing {}", path.display()))?;
            println!("wrote {}", path.display());
        }
    }
    if let Some(path) = &args.plot {
        let names: Vec<&str> = runs.iter().map(|(k, _)| k.name()).collect();
        let title = format!("{} on the {}: {what}", names.join(" vs "), args.plant);
        let panels: Vec<(&str, &EpisodeLog)> =
            runs.iter().map(|(k, log)| (k.name(), log)).collect();
        stimloop::report::plot_runs(path, &title, &panels)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn print_comparison(plant: Plant, what: &str, metrics: &[(ControllerKind, Metrics)]) {
    let steps = metrics.first().map_or(0, |(_, m)| m.steps);
    println!("on the {plant}, {what} ({steps} steps of 100 ms)");
    let header: Vec<String> = metrics
        .iter()
        .map(|(k, _)| format!("{:>10}", k.name()))
        .collect();
    println!("  {:20}{}", "", header.join(""));
    let row = |label: &str, f: &dyn Fn(&Metrics) -> String| {
        let cells: Vec<String> = metrics
            .iter()
            .map(|(_, m)| format!("{:>10}", f(m)))
            .collect();
        println!("  {label:20}{}", cells.join(""));
    };
    let unit = plant.tracking().unit();
    row(&format!("RMSE {unit}"), &|m| format!("{:.3}", m.rmse_deg));
    row(&format!("MAE {unit}"), &|m| format!("{:.3}", m.mae_deg));
    row(&format!("RMSE 1st half {unit}"), &|m| {
        format!("{:.3}", m.rmse_first_half_deg)
    });
    row(&format!("RMSE 2nd half {unit}"), &|m| {
        format!("{:.3}", m.rmse_second_half_deg)
    });
    row("overshoots", &|m| format!("{}", m.overshoot_count));
    row(&format!("overshoot mean {unit}"), &|m| {
        format!("{:.3}", m.overshoot_mean_deg)
    });
    row(&format!("overshoot max {unit}"), &|m| {
        format!("{:.3}", m.overshoot_max_deg)
    });
    row("mean stimulation", &|m| {
        format!("{:.3}", m.mean_stimulation)
    });
    row("stim. change/step", &|m| {
        format!("{:.3}", m.mean_stimulation_change)
    });
}

pub fn print_metrics(controller: &str, plant: Plant, what: &str, m: &Metrics) {
    println!(
        "{controller} on the {plant}, {what} ({} steps of 100 ms)",
        m.steps
    );
    let unit = plant.tracking().unit();
    println!("  RMSE                {:8.3} {unit}", m.rmse_deg);
    println!("  MAE                 {:8.3} {unit}", m.mae_deg);
    println!("  RMSE first half     {:8.3} {unit}", m.rmse_first_half_deg);
    println!(
        "  RMSE second half    {:8.3} {unit}",
        m.rmse_second_half_deg
    );
    println!("  overshoots          {:8}", m.overshoot_count);
    println!("  overshoot mean      {:8.3} {unit}", m.overshoot_mean_deg);
    println!("  overshoot max       {:8.3} {unit}", m.overshoot_max_deg);
    println!("  mean stimulation    {:8.3}", m.mean_stimulation);
    println!(
        "  stimulation change  {:8.3} per step",
        m.mean_stimulation_change
    );
}
