//! `stimloop bench personalise`: pre-training around each patient's twin against the
//! population-pretrained policy, on the same patients (`stimloop::adapt::personalise`).

use anyhow::{Result, bail};
use stimloop::adapt::personalise::{
    self, PatientPersonalised, PersonaliseReport, PersonaliseSetup, Start,
};
use stimloop::profile::Profile;

use super::bench_adapt::BenchPatients;

#[derive(clap::Args, Debug)]
pub struct PersonaliseBenchArgs {
    /// Patients and the population policy (`--task` is not used: every patient runs ramps,
    /// periodic and mixed).
    #[command(flatten)]
    pub on: BenchPatients,
    /// Pre-training episodes around each twin (Prepare's default).
    #[arg(long, default_value_t = 30)]
    pub episodes: usize,
    /// Seed of the personalised pre-training.
    #[arg(long, default_value_t = 0)]
    pub training_seed: u64,
    /// Replays the twin's fit may use (Prepare's default).
    #[arg(long, default_value_t = 1500)]
    pub twin_evaluations: usize,
    /// Where the personalised pre-training starts: `scratch` (new networks, as Prepare) or
    /// `population` (the population policy, trained on around the twin).
    #[arg(long, value_enum, default_value_t = Start::Scratch)]
    pub start: Start,
}

pub fn run(args: &PersonaliseBenchArgs) -> Result<()> {
    let on = &args.on;
    if on.patients == 0 || args.episodes == 0 {
        bail!("--patients and --episodes must be at least 1");
    }
    let setup = PersonaliseSetup {
        policy: on.policy.clone(),
        profile: Profile::load(&on.profile)?,
        population: on.population,
        patients: on.patients,
        episodes: args.episodes,
        seed: on.seed,
        training_seed: args.training_seed,
        twin_evaluations: args.twin_evaluations,
        start: args.start,
    };
    let report = personalise::run(&setup, progress)?;
    print_report(&report);
    on.write_json(&report)
}

fn progress(p: &PatientPersonalised) {
    let tasks: Vec<String> = p
        .tasks
        .iter()
        .map(|t| {
            let shown = |e: &stimloop::adapt::headroom::Episode| {
                format!(
                    "{:.2}{}",
                    e.rmse_deg,
                    if e.stopped_by_gate { "*" } else { "" }
                )
            };
            format!(
                "{} {} / {} (pid {})",
                t.task,
                shown(&t.personalised),
                shown(&t.population),
                shown(&t.pid)
            )
        })
        .collect();
    eprintln!(
        "patient {}: twin fitted to {:.2} deg (population mean {:.2}) in {:.1} s, trained in \
         {:.0} s; personalised / population RMSE deg: {}",
        p.patient,
        p.twin_fit_rmse_deg,
        p.population_mean_fit_rmse_deg,
        p.twin_seconds,
        p.training_s,
        tasks.join(", ")
    );
}

fn print_report(r: &PersonaliseReport) {
    println!(
        "{} patients ({} population), seed {}, {} episodes around each twin from {} (training \
         seed {}), against {} (* stopped by the gate)",
        r.patients.len(),
        r.population,
        r.seed,
        r.episodes,
        match r.start {
            Start::Scratch => "scratch",
            Start::Population => "the population policy",
        },
        r.training_seed,
        r.policy
    );
    for t in &r.tasks {
        let stops = format!(
            "gate stops population {} personalised {} (where population ran on: {}) pid {}",
            t.gate_stops[0], t.gate_stops[1], t.stopped_where_population_ran, t.gate_stops[2]
        );
        if t.compared == 0 {
            println!("{}: no pair ran 30 s; {stops}", t.task);
            continue;
        }
        println!(
            "{}: personalised / population RMSE {:.3} over {} patients (each pair over the steps \
             both ran), better on {}, worst {:.3}x; the PID / population {:.3}; {stops}",
            t.task, t.ratio, t.compared, t.better, t.worst_ratio, t.pid_ratio,
        );
    }
}
