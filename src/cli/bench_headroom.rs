//! `stimloop bench headroom`: how much learning on each patient's own parameters takes off the
//! policy's error (`stimloop::adapt::headroom`), the ceiling for `bench adapt`'s fine-tuning.

use anyhow::{Result, bail};
use stimloop::adapt::headroom::{
    self, Episode, HeadroomReport, HeadroomSetup, LearnAround, PatientHeadroom,
};
use stimloop::profile::Profile;

use super::bench_adapt::BenchPatients;

#[derive(clap::Args, Debug)]
pub struct HeadroomBenchArgs {
    #[command(flatten)]
    pub on: BenchPatients,
    /// Learning episodes per patient (each followed by a rerun of the task).
    #[arg(long, default_value_t = 15)]
    pub episodes: usize,
    /// Whose parameters the learning patients are drawn around: `truth` (the patient's own) or
    /// `twin` (a twin fitted to the patient's first episode, as fine-tuning fits it).
    #[arg(long, value_enum, default_value_t = LearnAround::Truth)]
    pub around: LearnAround,
}

pub fn run(args: &HeadroomBenchArgs) -> Result<()> {
    let on = &args.on;
    if on.patients == 0 || args.episodes == 0 {
        bail!("--patients and --episodes must be at least 1");
    }
    let setup = HeadroomSetup {
        policy: on.policy.clone(),
        profile: Profile::load(&on.profile)?,
        population: on.population,
        patients: on.patients,
        episodes: args.episodes,
        task: on.task,
        seed: on.seed,
        around: args.around,
    };
    let report = headroom::run(&setup, progress)?;
    print_report(&report);
    on.write_json(&report)
}

fn shown(e: &Episode) -> String {
    format!(
        "{:.2}{}",
        e.rmse_deg,
        if e.stopped_by_gate { "*" } else { "" }
    )
}

fn progress(p: &PatientHeadroom) {
    let learnt: Vec<String> = p.learnt.iter().map(shown).collect();
    let twin = p
        .twin_fit_rmse_deg
        .map_or_else(String::new, |r| format!(", twin fitted to {r:.2} deg"));
    eprintln!(
        "patient {}: policy {}, pid {}{twin}; after learning {} deg",
        p.patient,
        shown(&p.policy),
        shown(&p.pid),
        learnt.join(" ")
    );
}

fn print_report(r: &HeadroomReport) {
    println!(
        "{} patients ({} population), {}, seed {}, learning around {}: {} ran through with the \
         policy as it is (* stopped by the gate)",
        r.patients.len(),
        r.population,
        r.task,
        r.seed,
        r.around.described(),
        r.compared
    );
    let after: Vec<String> = r.ratio_after.iter().map(|x| format!("{x:.3}")).collect();
    println!(
        "RMSE after each learning episode / before: {}",
        after.join(" ")
    );
    println!(
        "each patient's best rerun in hindsight / before: {:.3}",
        r.hindsight_ratio
    );
    println!("the profile's PID / the policy before: {:.3}", r.pid_ratio);
}
