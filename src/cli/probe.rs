//! `stimloop fatigue-probe`: scores the fatigue estimate of a policy (its state model's fatigue
//! head) on new simulated patients, half of them fresh, and stores when to trust it.

use std::path::PathBuf;

use anyhow::{Result, bail};
use stimloop::control::rl::agent::Agent;
use stimloop::control::rl::fatigue_estimate::{
    self, CALIBRATION_FILE, Calibration, DEFAULT_TOLERANCE, InSessions, Shown,
};
use stimloop::control::rl::state_model::HeadFit;
use stimloop::report::{CalibrationPoint, plot_fatigue_calibration};
use stimloop::session::fatigue_shown;

#[derive(clap::Args, Debug)]
pub struct ProbeArgs {
    /// Policy directory; the calibration is saved there as fatigue_estimate.json.
    #[arg(long, value_name = "DIR")]
    pub policy: PathBuf,
    /// Random-target episodes on unseen simulated patients (every other one fresh: no initial
    /// fatigue) to score on.
    #[arg(long, default_value_t = 40)]
    pub test_episodes: usize,
    /// Seed of the test patients.
    #[arg(long, default_value_t = 6000)]
    pub seed: u64,
    /// Stimulate through this profile's levels and limits (for a policy trained with
    /// `train --profile`, the same profile).
    #[arg(long, value_name = "PROFILE.toml")]
    pub profile: Option<PathBuf>,
    /// Mean absolute error (fatigue 0..1) a shown estimate must keep to, in every 10 s of
    /// episode time, on fresh and on other patients alike.
    #[arg(long, default_value_t = DEFAULT_TOLERANCE)]
    pub tolerance: f64,
    /// First refit the fatigue head (the GRU and the actor as they are) on this many other
    /// simulated patients, every other one fresh, and save it into the policy.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub refit_episodes: usize,
    /// Seed of the refit's patients (never the test's).
    #[arg(long, default_value_t = fatigue_estimate::REFIT_SEED)]
    pub refit_seed: u64,
    /// Then run this many whole sessions through --profile (its episodes and rests, random
    /// targets, the policy frozen; patients from seed + 1, every other one rested at the start
    /// and said to be so) and score what they show, starts carried over included (0: none).
    #[arg(long, default_value_t = 40, value_name = "N")]
    pub sessions: usize,
    /// Writes a calibration plot (estimate against truth) here.
    #[arg(long, value_name = "OUT.png")]
    pub plot: Option<PathBuf>,
}

pub fn run(args: &ProbeArgs) -> Result<()> {
    let mut agent = Agent::load(&args.policy, None)?;
    if !agent.has_fatigue_head() {
        bail!(
            "{}: the policy has no trained fatigue head (saved before it existed, or trained \
             with fatigue_weight 0): retrain it to estimate fatigue",
            args.policy.display()
        );
    }
    let profile = args
        .profile
        .as_ref()
        .map(|p| stimloop::profile::Profile::load(p))
        .transpose()?;
    if args.refit_episodes > 0 {
        if args.refit_seed == args.seed {
            bail!(
                "--refit-seed {} is the test patients' seed: choose another",
                args.seed
            );
        }
        let (before, after) = fatigue_estimate::refit_head(
            &mut agent,
            args.refit_episodes,
            args.refit_seed,
            profile.as_ref(),
            &HeadFit::default(),
        )?;
        println!(
            "refitted the fatigue head on {} patients (seed {}): mean |estimate - true| {before:.3} \
             -> {after:.3} on them",
            args.refit_episodes, args.refit_seed
        );
        agent.save_state_model(&args.policy)?;
    }
    let samples =
        fatigue_estimate::collect(&agent, args.test_episodes, args.seed, profile.as_ref())?;
    let Some(calibration) = Calibration::measure(
        &samples,
        args.tolerance,
        args.test_episodes,
        args.seed,
        profile.as_ref().map(|p| p.delivery_summary()),
    ) else {
        bail!("no samples: no test episode ran");
    };
    let c = &calibration;
    println!(
        "{} unseen patients ({} fresh), seed {}: mean |estimate - true| {:.3} overall, {:.3} on \
         the fresh patients",
        args.test_episodes,
        args.test_episodes.div_ceil(2),
        args.seed,
        c.mae,
        c.mae_fresh
    );
    for (group, r2) in agent.channels().iter().zip(&c.r_squared) {
        println!("{}: R^2 {r2:.3}", group.name());
    }
    println!(
        "{}, fresh and other patients alike: sessions show \"estimating...\" outside that",
        trust(c)
    );
    let worst: Vec<String> = c
        .bins
        .iter()
        .map(|b| format!("{:.0}:{:.3}", b.start_s, b.worst()))
        .collect();
    println!(
        "worse group's error per 10 s (start s:error): {}",
        worst.join(" ")
    );
    for (known, group) in [
        (&c.rested, "rested patients' first episodes (start 0 given)"),
        (
            &c.carried,
            "rested patients' later episodes (start carried over from the last one's estimate)",
        ),
    ] {
        let Some(k) = known else { continue };
        println!(
            "start known, {} {group}: mean |estimate - true| {:.3}, R^2 {}; {}",
            k.patients,
            k.mae,
            r_squared(&k.r_squared),
            trust(k)
        );
    }
    let known = fatigue_estimate::from_start(&samples, |_| true);
    if let Some(k) = Calibration::score(&known, args.tolerance, args.test_episodes, args.seed, None)
    {
        println!(
            "start known, all {} patients, every episode: mean |estimate - true| {:.3} ({:.3} \
             on the fresh ones), R^2 {}",
            args.test_episodes,
            k.mae,
            k.mae_fresh,
            r_squared(&k.r_squared)
        );
    }
    if let Some(path) = &args.plot {
        let points: Vec<CalibrationPoint> = samples
            .iter()
            .filter(|s| s.episode == 0)
            .flat_map(|s| {
                let trusted = c.trusted(s.time_s);
                s.truth
                    .iter()
                    .zip(&s.estimate)
                    .map(move |(&truth, &estimate)| CalibrationPoint {
                        truth,
                        estimate,
                        trusted,
                    })
            })
            .collect();
        let title = format!(
            "fatigue estimate, {} unseen patients: MAE {:.3} (fresh {:.3})",
            args.test_episodes, c.mae, c.mae_fresh
        );
        plot_fatigue_calibration(path, &title, &points, c.tolerance)?;
        println!("wrote {}", path.display());
    }
    calibration.save(&args.policy)?;
    match (&profile, args.sessions) {
        (_, 0) => {}
        (None, _) => println!(
            "sessions: not run (they deliver through a profile: give --profile, or --sessions 0)"
        ),
        (Some(profile), n) => {
            let mut calibration = calibration;
            let shown = fatigue_shown::measure(&args.policy, profile, n, args.seed + 1)?;
            print_in_sessions(&shown);
            calibration.in_sessions = Some(Box::new(shown));
            calibration.save(&args.policy)?;
        }
    }
    println!("wrote {}", args.policy.join(CALIBRATION_FILE).display());
    Ok(())
}

/// What the sessions showed, episode by episode, as printed.
fn print_in_sessions(s: &InSessions) {
    println!(
        "{} sessions ({} rested at the start), {} x {:.0} s episodes, {:.0} s rests, seed {}: \
         estimate shown at {:.0} % of the steps, mean |estimate - true| {:.3} while shown",
        s.sessions,
        s.sessions.div_ceil(2),
        s.episodes_per_session,
        s.episode_s,
        s.rest_s,
        s.seed,
        100.0 * s.shown_share,
        s.mae
    );
    for e in &s.episodes {
        let group = |g: &Shown| {
            format!(
                "shown {:.0} %, error {:.3} (worst {:.3})",
                100.0 * g.shown_share,
                g.mae,
                g.worst
            )
        };
        println!(
            "  episode {}: rested at the start: {}; not rested: {}",
            e.episode,
            group(&e.rested),
            group(&e.fatigued)
        );
    }
}

/// R^2 per channel, as printed.
fn r_squared(values: &[f64]) -> String {
    let each: Vec<String> = values.iter().map(|r| format!("{r:.3}")).collect();
    each.join(" ")
}

/// When a calibration trusts its estimate, as printed.
fn trust(c: &Calibration) -> String {
    match (c.trusted_after_s, c.trusted_until_s) {
        (None, _) => format!(
            "never trusted (no {:.0} s of the {:.0} s episodes within {})",
            fatigue_estimate::MIN_TRUSTED_S,
            c.measured_s,
            c.tolerance
        ),
        (Some(a), None) => format!(
            "trusted from {a:.0} s on ({:.3} while shown)",
            c.mae_trusted
        ),
        (Some(a), Some(u)) => format!(
            "trusted from {a:.0} s to {u:.0} s ({:.3} while shown)",
            c.mae_trusted
        ),
    }
}
