//! `stimloop eval`: a controller on a simulated patient along a task, with metrics and plots.

use std::path::PathBuf;

use anyhow::{Context, Result};
use serde::Serialize;
use stimloop::control::Controller;
use stimloop::control::pid::{Pid, PidGains};
use stimloop::model::arm::Plant;
use stimloop::model::patient::{PatientParams, SimulatedPatient, plant_channels};
use stimloop::task::builtin::TaskName;
use stimloop::task::episode::{self, EpisodeLog};
use stimloop::task::metrics::Metrics;
use stimloop::task::trajectory::Trajectory;

use super::patient_choice::PatientChoice;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// The PID baseline with the tuned gains for the plant.
    Pid,
}

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Which arm to control.
    #[arg(long, value_enum)]
    pub plant: Plant,
    /// Which controller.
    #[arg(long, value_enum, default_value = "pid")]
    pub controller: ControllerKind,
    /// Built-in task (default: ramps on the vertical arm, horizontal-6min on the horizontal arm).
    #[arg(long, value_enum, conflicts_with = "trajectory")]
    pub task: Option<TaskName>,
    /// Target trajectory CSV `t,target_deg` (s from the start, linear between rows); the run lasts
    /// until its last row.
    #[arg(long, value_name = "FILE.csv")]
    pub trajectory: Option<PathBuf>,
    #[command(flatten)]
    pub patient: PatientChoice,
    /// Initial elbow angle, rad (default: 0 on the vertical arm, 1 on the horizontal arm).
    #[arg(long, allow_negative_numbers = true)]
    pub q0: Option<f64>,
    /// Switch muscle fatigue off.
    #[arg(long)]
    pub no_fatigue: bool,
    /// Write the settings and metrics as JSON.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// Draw angle and target, stimulation and %max force over time as PNG.
    #[arg(long, value_name = "OUT.png")]
    pub plot: Option<PathBuf>,
    /// Write the time series as CSV.
    #[arg(long, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
}

/// Everything a run used, so it can be reproduced from its JSON.
#[derive(Debug, Serialize)]
struct Settings {
    plant: Plant,
    controller: ControllerKind,
    pid_gains: Option<PidGains>,
    task: Option<TaskName>,
    trajectory: Option<PathBuf>,
    seed: u64,
    patient_file: Option<PathBuf>,
    patient: PatientParams,
    q0_rad: f64,
    fatigue: bool,
    software_version: &'static str,
}

#[derive(Debug, Serialize)]
struct Report {
    settings: Settings,
    #[serde(flatten)]
    metrics: Metrics,
}

pub fn default_q0(plant: Plant) -> f64 {
    match plant {
        Plant::VerticalArm => 0.0,
        Plant::HorizontalArm => 1.0,
    }
}

pub fn run(args: &EvalArgs) -> Result<()> {
    let mut rng = args.patient.rng();
    let patient = args.patient.params(&mut rng)?;
    let (task, trajectory) = match &args.trajectory {
        Some(path) => (None, Trajectory::load_csv(path)?),
        None => {
            let task = args.task.unwrap_or(match args.plant {
                Plant::VerticalArm => TaskName::Ramps,
                Plant::HorizontalArm => TaskName::Horizontal6Min,
            });
            (Some(task), task.trajectory(args.plant, &mut rng))
        }
    };
    let q0 = args.q0.unwrap_or(default_q0(args.plant));
    tracing::info!(
        ?patient,
        duration_s = trajectory.duration(),
        q0,
        "simulated patient"
    );
    let mut limb = SimulatedPatient::new(args.plant, patient, q0, !args.no_fatigue);
    let channels = plant_channels(args.plant).len();
    let gains = PidGains::tuned(args.plant);
    let mut controller: Box<dyn Controller> = match args.controller {
        ControllerKind::Pid => Box::new(Pid::new(gains, channels)),
    };
    let log = episode::run(&mut limb, controller.as_mut(), &trajectory)?;
    let metrics = log.metrics();
    let what = task.map_or_else(
        || {
            args.trajectory
                .as_ref()
                .map_or(String::new(), |p| p.display().to_string())
        },
        |t| t.name().to_owned(),
    );
    print_metrics(controller.name(), args.plant, &what, &metrics);
    let report = Report {
        settings: Settings {
            plant: args.plant,
            controller: args.controller,
            pid_gains: matches!(args.controller, ControllerKind::Pid).then_some(gains),
            task,
            trajectory: args.trajectory.clone(),
            seed: args.patient.seed,
            patient_file: args.patient.patient.clone(),
            patient,
            q0_rad: q0,
            fatigue: !args.no_fatigue,
            software_version: env!("CARGO_PKG_VERSION"),
        },
        metrics,
    };
    write_outputs(args, &report, &log, controller.name(), &what)
}

fn write_outputs(
    args: &EvalArgs,
    report: &Report,
    log: &EpisodeLog,
    name: &str,
    what: &str,
) -> Result<()> {
    for path in [&args.json, &args.plot, &args.out].into_iter().flatten() {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(report)?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.out {
        log.write_csv(path)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.plot {
        let title = format!("{name} on the {}: {what}", args.plant);
        stimloop::report::plot_runs(path, &title, &[(name, log)])?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

pub fn print_metrics(controller: &str, plant: Plant, what: &str, m: &Metrics) {
    println!(
        "{controller} on the {plant}, {what} ({} steps of 100 ms)",
        m.steps
    );
    println!("  RMSE                {:8.3} deg", m.rmse_deg);
    println!("  MAE                 {:8.3} deg", m.mae_deg);
    println!("  RMSE first half     {:8.3} deg", m.rmse_first_half_deg);
    println!("  RMSE second half    {:8.3} deg", m.rmse_second_half_deg);
    println!("  overshoots          {:8}", m.overshoot_count);
    println!("  overshoot mean      {:8.3} deg", m.overshoot_mean_deg);
    println!("  overshoot max       {:8.3} deg", m.overshoot_max_deg);
}
