//! `stimloop train`: trains the GRU + SAC controller in simulation.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use stimloop::control::rl::agent::Agent;
use stimloop::control::rl::config::RlConfig;
use stimloop::control::rl::fatigue_estimate;
use stimloop::control::rl::state_model::HeadFit;
use stimloop::control::rl::trainer::{EpisodeReport, Trainer};
use stimloop::model::patient::PatientParams;
use stimloop::session::controller::pid_gains;
use stimloop::task::builtin::TaskName;
use stimloop::units::{PidGains, Plant};

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Which plant to train for.
    #[arg(long, value_enum)]
    pub plant: Plant,
    /// Training episodes (3 min each, a new simulated patient and random targets every time).
    #[arg(long)]
    pub episodes: usize,
    /// Seed of the patients, targets and network initialisation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// SAC gradient steps after each episode (default: the config's 1200).
    #[arg(long)]
    pub gradient_steps: Option<usize>,
    /// SAC's discount per 100 ms step (0..1, default 0.95: a horizon of about 2 s).
    #[arg(long)]
    pub discount: Option<f64>,
    /// SAC's Adam learning rate for the actor, the critics and the entropy weight (default
    /// 1e-3).
    #[arg(long, value_name = "RATE")]
    pub learning_rate: Option<f64>,
    /// SAC's minibatch size per gradient step (default 256).
    #[arg(long, value_name = "N")]
    pub batch_size: Option<i64>,
    /// Width of the two hidden layers of the actor and of each critic (default 64).
    #[arg(long, value_name = "N")]
    pub layer_width: Option<i64>,
    /// Normalise each hidden layer of the critics (layer normalisation; default off).
    #[arg(long)]
    pub critic_layer_norm: bool,
    /// Rewards per critic target, n-step returns (default 1, one-step SAC).
    #[arg(long, value_name = "N")]
    pub n_step: Option<i64>,
    /// Reward cost per unit of mean stimulation (default 0, the paper's reward; 0.5 on the bike).
    #[arg(long)]
    pub effort_penalty: Option<f64>,
    /// Reward cost per unit of stimulation change per step (default 0.05; 0: the paper's reward).
    #[arg(long)]
    pub chatter_penalty: Option<f64>,
    /// Reward cost per unit of co-contraction on a two-channel arm: the stimulation both
    /// antagonists get at once (default 0).
    #[arg(long)]
    pub co_contraction_penalty: Option<f64>,
    /// On an arm, reward cost per radian the elbow moves away from its target while past it by
    /// more than the overshoot band (2 deg): fewer overshoots (default 0).
    #[arg(long)]
    pub overshoot_penalty: Option<f64>,
    /// On an arm, the tracking cost grows with the square of errors beyond DEG (|e| below it),
    /// as the RMSE weighs them, so moving ahead of a coming step pays (default 0: |e|, the
    /// paper's reward).
    #[arg(long, value_name = "DEG")]
    pub quadratic_beyond: Option<f64>,
    /// On an arm, move each training patient's recruitment curve: threshold, midpoint gap and
    /// spread each scaled within 1 +- SHARE (default 0: the typical curve for every patient).
    #[arg(long, value_name = "SHARE")]
    pub recruitment_spread: Option<f64>,
    /// Targets of the training episodes: `mixed` (steps, ramps and sinusoids; the arm's default)
    /// or `random` (the paper's random steps; the bike's default).
    #[arg(long, value_enum)]
    pub targets: Option<TaskName>,
    /// The agent does not observe the target's rate of change (the paper's observation).
    #[arg(long)]
    pub no_target_rate: bool,
    /// The agent does not see the coming targets (0.3 s and 0.6 s ahead).
    #[arg(long)]
    pub no_target_preview: bool,
    /// The agent's preview reaches 1.5 s ahead (targets 0.3, 0.6, 1.0 and 1.5 s ahead) instead
    /// of 0.6 s.
    #[arg(long, conflicts_with = "no_target_preview")]
    pub long_preview: bool,
    /// No hindsight copies of the training series (the paper relabels each with the angles
    /// reached).
    #[arg(long)]
    pub no_hindsight: bool,
    /// Weight of the actor's temporal smoothness term (its mean action's squared change from
    /// one step to the next; default 1, 0.3 for a horizontal residual policy; 0: off, as in the
    /// paper).
    #[arg(long)]
    pub temporal_smoothness: Option<f64>,
    /// Weight of the actor's spatial smoothness term (its mean action's squared change for a
    /// nearby state; default 0.1).
    #[arg(long)]
    pub spatial_smoothness: Option<f64>,
    /// Weight of the fatigue head's loss beside the next-state prediction's (default: the
    /// config's 1; 0: no fatigue estimate).
    #[arg(long)]
    pub fatigue_weight: Option<f64>,
    /// Share of training patients who start rested, without initial fatigue (default 0.5; 0:
    /// every patient as the population draws them, as before).
    #[arg(long, value_parser = share)]
    pub fresh_patients: Option<f64>,
    /// Residual learning: the policy corrects the PID (the profile's gains with --profile, else
    /// the plant's tuned ones) by at most a quarter of full stimulation (a tenth on the
    /// horizontal arm), and sees what it asks. The gains go into the policy's manifest. Arms only.
    #[arg(long)]
    pub residual: bool,
    /// With --residual: the largest correction, as a share of full stimulation (0..1; default
    /// 0.25, on the horizontal arm 0.1).
    #[arg(long, value_name = "SHARE", requires = "residual")]
    pub residual_range: Option<f64>,
    /// Stimulate the training patients through this profile's levels and limits (rounded to its
    /// 20 levels, capped at max_level, ramped by max_rise_per_step, the table's pulses), as a
    /// session delivers them. Default: continuous stimulation.
    #[arg(long, value_name = "PROFILE.toml")]
    pub profile: Option<PathBuf>,
    /// Personalised pre-training: draw every training patient around this patient's twin
    /// (`stimloop twin`'s output; each parameter within 10 %, initial fatigue within 0.1)
    /// instead of from the training population. The manifest names the file.
    #[arg(long, value_name = "PATIENT.toml")]
    pub twin: Option<PathBuf>,
    /// Go on training this saved policy, with its own settings (the learning flags are refused),
    /// instead of new networks; with --twin, what Prepare's personalising does with the policy
    /// in use. The manifest counts its episodes on from the policy's.
    #[arg(long, value_name = "DIR")]
    pub continue_from: Option<PathBuf>,
    /// After training, refit the fatigue head (GRU and actor as they are) to the absolute error
    /// on whole episodes of this many other simulated patients, every other one fresh (0: keep
    /// the head as the joint training left it).
    #[arg(long, default_value_t = fatigue_estimate::REFIT_EPISODES, value_name = "N")]
    pub head_refit_episodes: usize,
    /// Output directory: the policy, learning_curve.csv and learning_curve.png.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

pub fn run(args: &TrainArgs) -> Result<()> {
    let recipe = RlConfig::default().recipe_for(args.plant);
    anyhow::ensure!(
        !args.residual || args.plant != Plant::Cycling,
        "--residual: residual learning is for the arms (the bike's PID switches muscles by the \
         crank's angle)"
    );
    let profile = match &args.profile {
        Some(path) => Some(stimloop::profile::Profile::load(path)?),
        None => None,
    };
    // Residual learning's own settings first, so that the flags below override them.
    let mut config = if args.residual {
        let gains = profile
            .as_ref()
            .map_or(PidGains::tuned(args.plant), pid_gains);
        recipe.clone().residual_on_arms(args.plant, gains)
    } else {
        recipe.clone()
    };
    if let Some(range) = args.residual_range {
        anyhow::ensure!(
            range > 0.0 && range <= 1.0,
            "--residual-range must be more than 0 and at most 1 (a share of full \
             stimulation), not {range}"
        );
        config.residual_range = range;
    }
    if let Some(steps) = args.gradient_steps {
        config.gradient_steps = steps;
    }
    if let Some(gamma) = args.discount {
        anyhow::ensure!(
            gamma > 0.0 && gamma < 1.0,
            "--discount must be more than 0 and less than 1 (per 100 ms step), not {gamma}"
        );
        config.gamma = gamma;
    }
    if let Some(rate) = args.learning_rate {
        anyhow::ensure!(
            rate > 0.0 && rate < 1.0,
            "--learning-rate must be more than 0 and less than 1, not {rate}"
        );
        config.learning_rate = rate;
    }
    if let Some(n) = args.batch_size {
        config.batch_size = super::at_least_one("--batch-size", n)?;
    }
    if let Some(n) = args.layer_width {
        config.layer_width = super::at_least_one("--layer-width", n)?;
    }
    config.critic_layer_norm |= args.critic_layer_norm;
    if let Some(n) = args.n_step {
        config.n_step = super::at_least_one("--n-step", n)?;
    }
    if let Some(p) = args.effort_penalty {
        config.effort_penalty = p;
    }
    if let Some(p) = args.chatter_penalty {
        config.chatter_penalty = p;
    }
    if let Some(p) = args.co_contraction_penalty {
        config.co_contraction_penalty = p;
    }
    if let Some(p) = args.overshoot_penalty {
        anyhow::ensure!(
            args.plant != Plant::Cycling,
            "--overshoot-penalty is for the arms (the bike tracks a cadence, not an angle)"
        );
        config.overshoot_penalty = p;
    }
    if let Some(deg) = args.quadratic_beyond {
        anyhow::ensure!(
            args.plant != Plant::Cycling,
            "--quadratic-beyond is for the arms (the bike tracks a cadence, not an angle)"
        );
        anyhow::ensure!(
            deg.is_finite() && deg >= 0.0,
            "--quadratic-beyond must be 0 or more degrees, not {deg}"
        );
        config.quadratic_beyond_deg = deg;
    }
    if let Some(share) = args.recruitment_spread {
        anyhow::ensure!(
            (0.0..=0.9).contains(&share),
            "--recruitment-spread must be 0..0.9 (a share of each curve's figures), not {share}"
        );
        config.recruitment_spread = share;
    }
    if let Some(task) = args.targets {
        anyhow::ensure!(
            matches!(task, TaskName::Random | TaskName::Mixed),
            "--targets must be random or mixed (the evaluation tasks are not for training)"
        );
        config.training_task = task;
    }
    config.target_rate_input &= !args.no_target_rate;
    config.target_preview &= !args.no_target_preview;
    config.long_preview |= args.long_preview;
    config.hindsight &= !args.no_hindsight;
    if let Some(w) = args.temporal_smoothness {
        config.temporal_smoothness = w;
    }
    if let Some(w) = args.spatial_smoothness {
        config.spatial_smoothness = w;
    }
    if let Some(w) = args.fatigue_weight {
        config.fatigue_weight = w;
    }
    if let Some(share) = args.fresh_patients {
        config.fresh_patients = share;
    }
    // Bad input is refused before anything is written.
    anyhow::ensure!(
        args.continue_from.is_none() || (config == recipe && !args.residual),
        "--continue-from trains with the saved policy's own settings: leave out the learning flags"
    );
    let continued = match &args.continue_from {
        Some(dir) => Some(Agent::load(dir, Some(args.plant))?),
        None => None,
    };
    anyhow::ensure!(
        args.twin.is_none() || args.plant != Plant::Cycling,
        "--twin: a twin is an arm's (`stimloop twin` fits arm recordings); the bike has none yet"
    );
    let twin = match &args.twin {
        Some(path) => Some((PatientParams::load(path)?, path.display().to_string())),
        None => None,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut trainer = match continued {
        Some(agent) => Trainer::from_agent(agent, args.seed)?,
        None => Trainer::new(args.plant, config, args.seed)?,
    };
    if let Some((twin, name)) = twin {
        trainer.personalise(twin, name);
    }
    if let Some(profile) = profile {
        trainer.deliver_through(profile)?;
    }
    let progress = indicatif::ProgressBar::new(args.episodes as u64);
    progress.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} episodes, {elapsed} ({eta} left)",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let unit = args.plant.tracking().unit();
    let mut reports: Vec<EpisodeReport> = Vec::with_capacity(args.episodes);
    for _ in 0..args.episodes {
        let r = trainer.run_episode()?;
        let line = format!(
            "episode {:3}  mean abs error {:6.2} {unit}  GRU loss {:.5}  critic loss {:.5}  alpha {:.4}  learning {:5.2} s",
            r.episode + 1,
            r.mean_abs_error_deg,
            r.learn.model_loss,
            r.learn.sac.critic_loss,
            r.learn.sac.alpha,
            r.learn.learning_s
        );
        // A hidden bar (output not a terminal) drops its println: print plainly then.
        if progress.is_hidden() {
            println!("{line}");
        } else {
            progress.println(line);
        }
        progress.inc(1);
        reports.push(r);
    }
    progress.finish_and_clear();
    if args.head_refit_episodes > 0 && trainer.agent().has_fatigue_head() {
        let delivery = trainer.delivery().cloned();
        let (before, after) = fatigue_estimate::refit_head(
            trainer.agent_mut(),
            args.head_refit_episodes,
            fatigue_estimate::REFIT_SEED,
            delivery.as_ref(),
            &HeadFit::default(),
        )?;
        println!(
            "refitted the fatigue head on {} patients: mean |estimate - true| {before:.3} -> \
             {after:.3} on them",
            args.head_refit_episodes
        );
    }
    trainer.agent().save(&args.out)?;
    write_curve(&args.out.join("learning_curve.csv"), unit, &reports)?;
    let errors: Vec<f64> = reports.iter().map(|r| r.mean_abs_error_deg).collect();
    stimloop::report::plot_learning_curves(
        &args.out.join("learning_curve.png"),
        &format!("Training on the {} (seed {})", args.plant, args.seed),
        unit,
        &[errors],
    )?;
    println!(
        "wrote the policy and its learning curve to {}",
        args.out.display()
    );
    Ok(())
}

/// `episode,mean_abs_error_<unit>,...`: the unit of the plant's tracked value (deg, or rpm).
fn write_curve(path: &std::path::Path, unit: &str, reports: &[EpisodeReport]) -> Result<()> {
    let mut out = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("writing {}", path.display()))?,
    );
    writeln!(
        out,
        "episode,mean_abs_error_{unit},gru_loss,critic_loss,alpha,learning_s"
    )?;
    for r in reports {
        writeln!(
            out,
            "{},{:.4},{:.6},{:.6},{:.5},{:.3}",
            r.episode + 1,
            r.mean_abs_error_deg,
            r.learn.model_loss,
            r.learn.sac.critic_loss,
            r.learn.sac.alpha,
            r.learn.learning_s
        )?;
    }
    out.flush()?;
    Ok(())
}

/// A share, 0..=1.
fn share(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if (0.0..=1.0).contains(&x) => Ok(x),
        _ => Err(format!("expected a share from 0 to 1, got {text}")),
    }
}
