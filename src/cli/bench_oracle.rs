//! `stimloop bench oracle`: how close to the best that the plant and the delivery allow the
//! PID (and a policy) come: an oracle that plans on a copy of each simulated patient and knows
//! the whole trajectory (`stimloop::control::oracle`), against the PID from the same start, on
//! the patients and trajectories `stimloop eval --seed N` draws.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use stimloop::closed_loop::Controller;
use stimloop::closed_loop::episode::simulated_episode;
use stimloop::control::baseline;
use stimloop::control::oracle::{Oracle, Planning};
use stimloop::control::rl::agent::Agent;
use stimloop::model::patient::rest_angle;
use stimloop::model::population::Population;
use stimloop::session::controller::pid_gains;
use stimloop::task::builtin::TaskName;
use stimloop::task::metrics::Metrics;
use stimloop::units::{PidGains, Plant};

use super::patient_choice::PatientChoice;

#[derive(clap::Args, Debug)]
pub struct OracleBenchArgs {
    /// An arm (the oracle plans elbow angles).
    #[arg(long, value_enum, default_value = "vertical-arm")]
    pub plant: Plant,
    /// Stimulate through this profile's levels and limits, with its PID's gains (default:
    /// continuous stimulation and the plant's tuned PID).
    #[arg(long, value_name = "PROFILE.toml")]
    pub profile: Option<PathBuf>,
    /// Tasks, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "ramps,periodic,mixed"
    )]
    pub tasks: Vec<TaskName>,
    /// Patients per task: seeds `--seed` on, as `stimloop eval --seed N` draws them.
    #[arg(long, default_value_t = 10)]
    pub patients: u64,
    #[arg(long, default_value_t = 100)]
    pub seed: u64,
    #[arg(long, default_value_t = Population::Training, value_name = "training|clinic")]
    pub population: Population,
    /// Also run this policy on the same patients.
    #[arg(long, value_name = "DIR")]
    pub policy: Option<PathBuf>,
    /// Steps the oracle plans ahead.
    #[arg(long, default_value_t = Planning::default().horizon)]
    pub horizon: usize,
    /// Steps each block of outputs the oracle plans holds.
    #[arg(long, default_value_t = Planning::default().hold)]
    pub hold: usize,
    /// Blocks the oracle plans before its PID takes over (coordinate descent, two passes
    /// where more than one).
    #[arg(long, default_value_t = Planning::default().blocks)]
    pub blocks: usize,
    /// Writes every run's metrics as JSON.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
}

/// One patient and task: each controller's metrics from the same start.
#[derive(Debug, Serialize)]
struct Run {
    task: TaskName,
    seed: u64,
    pid: Metrics,
    oracle: Metrics,
    policy: Option<Metrics>,
    /// How far the oracle's copy of the patient drifted from the patient, deg.
    oracle_divergence_deg: f64,
}

pub fn run(args: &OracleBenchArgs) -> Result<()> {
    if args.plant == Plant::Cycling {
        bail!("bench oracle plans the arms; the bike's six channels are not planned yet");
    }
    if args.patients == 0 {
        bail!("--patients must be at least 1");
    }
    let profile = super::delivery_profile(args.profile.as_ref(), args.plant)?;
    let gains = profile
        .as_ref()
        .map_or(PidGains::tuned(args.plant), pid_gains);
    let agent = match &args.policy {
        Some(dir) => Some(Agent::load(dir, Some(args.plant))?),
        None => None,
    };
    let planning = Planning {
        horizon: args.horizon.max(1),
        hold: args.hold.max(1),
        blocks: args.blocks.max(1),
        passes: if args.blocks > 1 { 2 } else { 1 },
        ..Planning::default()
    };
    let mut runs = Vec::new();
    for &task in &args.tasks {
        if !task.fits(args.plant) {
            bail!(
                "--tasks: {} is not a task for the {}",
                task.name(),
                args.plant
            );
        }
        for seed in args.seed..args.seed + args.patients {
            let choice = PatientChoice {
                patient: None,
                seed,
                population: args.population,
            };
            let mut rng = choice.rng();
            let spec = choice.spec(args.plant, &mut rng)?;
            let trajectory = task.trajectory(args.plant, &mut rng);
            let delivery = profile.as_ref();
            let patient = spec
                .simulate(args.plant, rest_angle(args.plant), true)
                .map_err(anyhow::Error::msg)?;
            // Every controller starts from this same patient.
            let episode = |controller: &mut dyn Controller| -> Result<Metrics> {
                let log = simulated_episode(patient.clone(), delivery, controller, &trajectory)?;
                Ok(log.metrics())
            };
            let pid = episode(baseline(args.plant, gains).as_mut())?;
            let mut oracle = Oracle::for_episode(&patient, delivery, &trajectory, gains, planning);
            let planned = episode(&mut oracle)?;
            let policy = match &agent {
                Some(agent) => Some(episode(&mut agent.controller(false))?),
                None => None,
            };
            eprintln!(
                "{} seed {seed}: pid {:.2}, oracle {:.2}{} deg",
                task.name(),
                pid.rmse_deg,
                planned.rmse_deg,
                policy
                    .as_ref()
                    .map_or(String::new(), |m| format!(", policy {:.2}", m.rmse_deg))
            );
            runs.push(Run {
                task,
                seed,
                pid,
                oracle: planned,
                policy,
                oracle_divergence_deg: oracle.divergence_deg(),
            });
        }
    }
    print_summary(args, &runs);
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&runs).context("runs as JSON")?;
        stimloop::output::replace(path, (text + "\n").as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// Per task, the means of the paired ratios against the PID.
fn print_summary(args: &OracleBenchArgs, runs: &[Run]) {
    let delivery = args
        .profile
        .as_ref()
        .map_or("continuous stimulation".to_owned(), |p| {
            p.display().to_string()
        });
    println!(
        "{} patients per task ({} population, seeds {}..), {delivery}; ratios to the PID, \
         paired, means",
        args.patients,
        args.population.name(),
        args.seed
    );
    for &task in &args.tasks {
        let of: Vec<&Run> = runs.iter().filter(|r| r.task == task).collect();
        let mean = |f: &dyn Fn(&Run) -> f64| of.iter().map(|r| f(r)).sum::<f64>() / of.len() as f64;
        let line = |name: &str, m: &dyn Fn(&Run) -> &Metrics| {
            format!(
                "{name} RMSE {:.3}, second half {:.3}, overshoots {:.1}, change per step {:.3}",
                mean(&|r| m(r).rmse_deg / r.pid.rmse_deg),
                mean(&|r| m(r).rmse_second_half_deg / r.pid.rmse_second_half_deg),
                mean(&|r| m(r).overshoot_count as f64),
                mean(&|r| m(r).mean_stimulation_change),
            )
        };
        println!(
            "{}: pid RMSE {:.2} deg, overshoots {:.1}, change per step {:.3}",
            task.name(),
            mean(&|r| r.pid.rmse_deg),
            mean(&|r| r.pid.overshoot_count as f64),
            mean(&|r| r.pid.mean_stimulation_change)
        );
        println!("  {}", line("oracle", &|r| &r.oracle));
        if of.iter().all(|r| r.policy.is_some()) {
            println!(
                "  {}",
                line("policy", &|r| r.policy.as_ref().unwrap_or(&r.pid))
            );
        }
        println!(
            "  oracle's copy off the patient by at most {:.2e} deg",
            of.iter()
                .map(|r| r.oracle_divergence_deg)
                .fold(0.0, f64::max)
        );
    }
}
