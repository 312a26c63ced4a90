//! `stimloop bench adapt`: frozen, fine-tuned and PID sessions on the same simulated patients
//! (`stimloop::adapt::bench`), paired per episode.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use stimloop::adapt::bench::{self, AdaptReport, AdaptSetup, SessionRun, Way};
use stimloop::model::population::Population;
use stimloop::profile::Profile;
use stimloop::task::builtin::TaskName;

/// Who is measured, with what, and where the report goes: shared by `bench adapt` and `bench
/// headroom`, so that the same seed measures the same patients.
#[derive(clap::Args, Debug)]
pub struct BenchPatients {
    /// The pre-trained policy folder.
    #[arg(long, value_name = "DIR")]
    pub policy: PathBuf,
    /// The profile the patients are stimulated through (its levels, limits and PID gains).
    #[arg(long, value_name = "FILE", default_value = "profiles/demo.toml")]
    pub profile: PathBuf,
    /// Whom the patients are drawn from: `training` (the pre-training population) or `clinic`
    /// (unlike it in every respect: docs/RL.md, "Adaptation").
    #[arg(long, default_value = "clinic")]
    pub population: Population,
    #[arg(long, default_value_t = 20)]
    pub patients: usize,
    #[arg(long, value_enum, default_value_t = TaskName::Periodic)]
    pub task: TaskName,
    /// Seeds the patients, their sensors' noise, the targets and the learner.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Writes the whole report (every patient too) as JSON.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
}

impl BenchPatients {
    /// Writes `report` where `--json` says, if it says.
    pub fn write_json(&self, report: &impl serde::Serialize) -> Result<()> {
        if let Some(path) = &self.json {
            let text = serde_json::to_string_pretty(report).context("report as JSON")?;
            stimloop::output::replace(path, (text + "\n").as_bytes())
                .with_context(|| format!("writing {}", path.display()))?;
            eprintln!("wrote {}", path.display());
        }
        Ok(())
    }
}

#[derive(clap::Args, Debug)]
pub struct AdaptBenchArgs {
    #[command(flatten)]
    pub on: BenchPatients,
    /// Episodes per session.
    #[arg(long, default_value_t = 5)]
    pub episodes: usize,
    /// Length of each episode, s.
    #[arg(long, default_value_t = 180.0)]
    pub episode_s: f64,
    /// Rest between episodes, s (fine-tuning runs then).
    #[arg(long, default_value_t = 60.0)]
    pub rest_s: f64,
    /// Draws the mean RMSE per episode of the three ways.
    #[arg(long, value_name = "OUT.png")]
    pub plot: Option<PathBuf>,
}

pub fn run(args: &AdaptBenchArgs) -> Result<()> {
    let on = &args.on;
    if on.patients == 0 || args.episodes == 0 {
        bail!("--patients and --episodes must be at least 1");
    }
    if !(args.episode_s > 0.0 && args.rest_s >= 0.0) {
        bail!("--episode-s must be positive and --rest-s not negative");
    }
    let profile = Profile::load(&on.profile)?;
    let setup = AdaptSetup {
        policy: on.policy.clone(),
        profile,
        population: on.population,
        patients: on.patients,
        episodes: args.episodes,
        episode_s: args.episode_s,
        rest_s: args.rest_s,
        task: on.task,
        seed: on.seed,
    };
    let report = bench::run(&setup, progress)?;
    print_report(&report);
    on.write_json(&report)?;
    if let Some(path) = &args.plot {
        let series: Vec<(&str, Vec<f64>)> = [
            (
                "frozen",
                report.episodes.iter().map(|e| e.frozen_rmse_deg).collect(),
            ),
            (
                "fine-tuned",
                report
                    .episodes
                    .iter()
                    .map(|e| e.fine_tuned_rmse_deg)
                    .collect(),
            ),
            (
                "PID",
                report.episodes.iter().map(|e| e.pid_rmse_deg).collect(),
            ),
        ]
        .into_iter()
        .collect();
        let title = format!(
            "{} patients ({}), {}: mean RMSE per episode",
            report.patients.len(),
            report.population,
            report.task
        );
        stimloop::report::plot_episode_means(path, &title, "angle RMSE (deg)", &series)?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

fn progress(patient: usize, way: Way, run: &SessionRun) {
    let rmse: Vec<String> = run.rmse_deg.iter().map(|r| format!("{r:.2}")).collect();
    let rmse = if rmse.is_empty() {
        "no episode completed".to_owned()
    } else {
        format!("RMSE {} deg", rmse.join(" "))
    };
    eprintln!(
        "patient {patient} {:>10}: {rmse}; {}{}",
        way.name(),
        run.end,
        if run.learner.is_empty() {
            String::new()
        } else {
            let rounds: Vec<String> = run
                .learner
                .iter()
                .map(|r| {
                    let verdict = match (r.trusted, r.accepted) {
                        (false, _) => "twin not trusted",
                        (true, true) => "kept",
                        (true, false) => "rejected",
                    };
                    format!(
                        "{:.2} -> {:.2} {verdict}",
                        r.current_twin_rmse_deg, r.candidate_twin_rmse_deg
                    )
                })
                .collect();
            format!("; twin: {}", rounds.join(", "))
        }
    );
}

fn print_report(r: &AdaptReport) {
    println!(
        "{} patients ({} population), {} x {:.0} s episodes of {}, {:.0} s rests, seed {}",
        r.patients.len(),
        r.population,
        r.episodes_per_session,
        r.episode_s,
        r.task,
        r.rest_s,
        r.seed
    );
    println!("episode  frozen  fine-tuned  pid     fine-tuned - frozen (95 % CI)  worst ratio");
    for e in &r.episodes {
        let d = e.difference_deg;
        println!(
            "{:>7}  {:>6.2}  {:>10.2}  {:>6.2}  {:>+6.2} ({:+.2} .. {:+.2}){:>16.2}",
            e.episode,
            e.frozen_rmse_deg,
            e.fine_tuned_rmse_deg,
            e.pid_rmse_deg,
            d.mean,
            d.low,
            d.high,
            e.worst_ratio
        );
    }
    println!("fine-tuned / frozen, episodes 3 on: {:.3}", r.later_ratio);
    if let Some(w) = &r.worst_patient {
        println!("worst patient: {} ({:.3}x frozen)", w.patient, w.ratio);
    }
    let g = &r.gate_stops;
    println!(
        "stopped by the gate: frozen {}, fine-tuned {} ({} where frozen was not), pid {}",
        g.frozen, g.fine_tuned, g.fine_tuned_only, g.pid
    );
    for ran in &g.fine_tuned_ran_on {
        let episodes: Vec<String> = ran
            .episodes
            .iter()
            .map(|(e, rmse)| format!("{e}: {rmse:.2}"))
            .collect();
        let frozen = ran
            .frozen_last_rmse_deg
            .map_or_else(|| "none completed".to_owned(), |r| format!("{r:.2} deg"));
        println!(
            "fine-tuned ran on where the gate stopped frozen: patient {}, episodes {} deg \
             (frozen's last: {frozen})",
            ran.patient,
            episodes.join(", ")
        );
    }
    println!(
        "learner: {} of {} rounds kept; {:.1} s per rest on average, {:.1} s at most",
        r.learner_accepted, r.learner_rounds, r.learner_mean_s, r.learner_max_s
    );
}
