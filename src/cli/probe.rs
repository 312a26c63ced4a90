//! `stimloop fatigue-probe`: fits the fatigue estimate of a policy and scores it on new patients.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use stimloop::control::rl::agent::Agent;
use stimloop::control::rl::fatigue_probe::{self, FatigueProbe};

#[derive(clap::Args, Debug)]
pub struct ProbeArgs {
    /// Policy directory; the probe is saved there as fatigue_probe.json.
    #[arg(long, value_name = "DIR")]
    pub policy: PathBuf,
    /// Random-target episodes (sampled patients) to fit on.
    #[arg(long, default_value_t = 10)]
    pub fit_episodes: usize,
    /// Episodes on other patients to score on.
    #[arg(long, default_value_t = 5)]
    pub test_episodes: usize,
    /// Seed of the fitting patients; the test patients use seed + 1000.
    #[arg(long, default_value_t = 5000)]
    pub seed: u64,
    /// Stimulate through this profile's levels and limits (for a policy trained with
    /// `train --profile`, the same profile).
    #[arg(long, value_name = "PROFILE.toml")]
    pub profile: Option<PathBuf>,
    /// Ridge penalty.
    #[arg(long, default_value_t = 1e-3)]
    pub lambda: f64,
}

pub fn run(args: &ProbeArgs) -> Result<()> {
    let agent = Agent::load(&args.policy, None)?;
    let profile = args
        .profile
        .as_ref()
        .map(|p| stimloop::profile::Profile::load(p))
        .transpose()?;
    let fit = fatigue_probe::collect(&agent, args.fit_episodes, args.seed, profile.as_ref())?;
    let test = fatigue_probe::collect(
        &agent,
        args.test_episodes,
        args.seed + 1000,
        profile.as_ref(),
    )?;
    let Some(probe) = FatigueProbe::fit(&fit, args.lambda) else {
        bail!("the probe could not be fitted (no samples, or a singular system)");
    };
    for (group, (fit_r2, test_r2)) in agent.channels().iter().zip(
        probe
            .r_squared(&fit)
            .into_iter()
            .zip(probe.r_squared(&test)),
    ) {
        println!(
            "{}: R^2 {fit_r2:.3} on the {} fitting patients, {test_r2:.3} on {} unseen patients",
            group.name(),
            args.fit_episodes,
            args.test_episodes
        );
    }
    let (fit_t, test_t) = (
        fatigue_probe::time_only(&fit),
        fatigue_probe::time_only(&test),
    );
    if let Some(baseline) = FatigueProbe::fit(&fit_t, args.lambda) {
        let r2: Vec<String> = baseline
            .r_squared(&test_t)
            .iter()
            .map(|r| format!("{r:.3}"))
            .collect();
        println!(
            "baseline from elapsed time alone: R^2 {} on the unseen patients",
            r2.join(", ")
        );
    }
    let path = args.policy.join("fatigue_probe.json");
    std::fs::write(&path, serde_json::to_string_pretty(&probe)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}
