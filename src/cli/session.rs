//! `stimloop session`: a therapy session on the stimulator (real or emulated) or on the built-in
//! simulated patient, recorded to MCAP.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use std::io::Write;
use stimloop::hw::shutdown;
use stimloop::profile::{Profile, history};
use stimloop::session::clock::Pace;

use stimloop::session::events::{EndReason, FinalStop, SessionEvent, UNCONFIRMED_STOP_ADVICE};
use stimloop::session::hardware::open_rig;
use stimloop::session::naming;
use stimloop::session::runner::{
    ControllerChoice, RigChoice, SessionConfig, SessionHandle, TaskChoice,
};
use stimloop::task::builtin::TaskName;

use super::eval::ControllerKind;
use super::patient_choice::PatientChoice;

#[derive(clap::Args, Debug)]
pub struct SessionArgs {
    /// Patient profile (TOML, see profiles/demo.toml).
    #[arg(long, value_name = "FILE.toml")]
    pub profile: PathBuf,
    /// Stimulator serial port (RehaStim 1, or the path `stimloop emulate` prints).
    #[arg(
        long,
        value_name = "PORT",
        requires = "sensor",
        conflicts_with = "simulate"
    )]
    pub stimulator: Option<PathBuf>,
    /// Elbow sensor serial port (the StimLoop IMU, or the emulator's).
    #[arg(long, value_name = "PORT", requires = "stimulator")]
    pub sensor: Option<PathBuf>,
    /// Run on the built-in simulated patient instead of hardware.
    #[arg(long, required_unless_present = "stimulator")]
    pub simulate: bool,
    #[command(flatten)]
    pub patient: PatientChoice,
    /// Which controller (default: the profile's `controller.kind`).
    #[arg(long, value_enum)]
    pub controller: Option<ControllerKind>,
    /// Policy directory (from `stimloop train`), for rl (default: the profile's).
    #[arg(long, value_name = "DIR")]
    pub policy: Option<PathBuf>,
    /// Built-in task (default: random targets).
    #[arg(long, value_enum, conflicts_with = "trajectory")]
    pub task: Option<TaskName>,
    /// Target trajectory CSV `t,target_deg`, repeated if shorter than an episode.
    #[arg(long, value_name = "FILE.csv")]
    pub trajectory: Option<PathBuf>,
    /// Number of episodes (default: the profile's).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Length of each episode, s (default: the profile's).
    #[arg(long)]
    pub episode_s: Option<f64>,
    /// Rest between episodes, s; stimulation is off and the learning controller fine-tunes
    /// (default: the profile's).
    #[arg(long)]
    pub rest_s: Option<f64>,
    /// Keep the learning controller's weights fixed.
    #[arg(long)]
    pub no_fine_tune: bool,
    /// The patient's muscles were stimulated or exercised shortly before: the fatigue estimate
    /// does not start the first episode from none (by default the patient starts rested).
    #[arg(long)]
    pub not_rested: bool,
    /// Run a simulated session in wall-clock time (hardware sessions always are).
    #[arg(long)]
    pub realtime: bool,
    /// Record the session to this MCAP file (never overwritten), or into this existing folder as
    /// `<profile id> YYYY-MM-DD HH-MM.mcap` (local time).
    #[arg(long, value_name = "FILE.mcap|DIR")]
    pub record: Option<PathBuf>,
    /// Print the outcome as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &SessionArgs) -> Result<()> {
    let profile = Profile::load(&args.profile)?;
    let defaults = profile.controller.clone();
    let controller = match args.controller.unwrap_or(defaults.kind) {
        ControllerKind::Pid => ControllerChoice::Pid,
        ControllerKind::Rl => ControllerChoice::Rl {
            policy: args.policy.clone().or(defaults.policy).context(
                "the rl controller needs --policy DIR (or controller.policy in the profile)",
            )?,
        },
    };
    let episodes = args.episodes.unwrap_or(defaults.episodes);
    let episode_s = args.episode_s.unwrap_or(defaults.episode_s);
    let rest_s = args.rest_s.unwrap_or(defaults.rest_s);
    let task = match (&args.trajectory, args.task) {
        (Some(path), _) => TaskChoice::Trajectory(path.clone()),
        (None, task) => TaskChoice::Builtin(task.unwrap_or(TaskName::Random)),
    };
    if !(episode_s > 0.0 && rest_s >= 0.0 && episodes > 0) {
        bail!("--episodes, --episode-s must be > 0 and --rest-s >= 0");
    }
    let hardware = args.stimulator.is_some();
    // Recorded with the session: the version of the profile its history holds.
    let profile_version = history::version_of(&args.profile, &profile).unwrap_or_else(|e| {
        eprintln!("warning: {e}; the session records no profile version");
        None
    });
    let mut config = SessionConfig::new(profile, controller, task);
    config.profile_version = profile_version;
    config.episodes = episodes;
    config.episode_s = episode_s;
    config.rest_s = rest_s;
    config.fine_tune = defaults.fine_tune && !args.no_fine_tune;
    config.rested_at_start = !args.not_rested;
    config.pace = if hardware || args.realtime {
        Pace::RealTime
    } else {
        Pace::AsFastAsPossible
    };
    config.record = args.record.as_ref().map(|r| {
        if r.is_dir() {
            naming::new_recording(r, &config.profile.id, &chrono::Local::now())
        } else {
            r.clone()
        }
    });
    config.seed = args.patient.seed;
    let rig = match (&args.stimulator, &args.sensor) {
        (Some(stimulator), Some(sensor)) => {
            RigChoice::Other(open_rig(&config.profile, stimulator, sensor)?)
        }
        _ => {
            let mut rng = args.patient.rng();
            RigChoice::Simulated {
                patient: args.patient.spec(config.profile.plant, &mut rng)?,
            }
        }
    };
    // Ctrl-C / SIGTERM press the session's emergency stop: it stops, records its end and exits.
    shutdown::install(shutdown::DEFAULT_GRACE)?;
    let unit = config.profile.plant.tracking().unit();
    let session = SessionHandle::spawn(config, rig, || {})?;
    let mut stdout = std::io::stdout();
    let mut final_stop = FinalStop::Confirmed;
    for event in session.events() {
        if let SessionEvent::Ended { stop, .. } = &event {
            final_stop = stop.clone();
        }
        // A closed stdout (SIGPIPE is ignored) must not end a session that stimulates: the
        // session goes on, and ends as it would have.
        if let Some(line) = describe(&event, unit).filter(|_| !args.json) {
            let _ = writeln!(stdout, "{line}");
        }
    }
    let outcome = session.join()?;
    if let FinalStop::Unconfirmed(why) = &final_stop {
        eprintln!("{UNCONFIRMED_STOP_ADVICE} ({why})");
    }
    match &outcome.recorded {
        Some(Ok(summary)) => eprintln!(
            "recorded {} ({} steps, {} messages)",
            summary.path.display(),
            summary.steps,
            summary.messages
        ),
        Some(Err(why)) => eprintln!("recording failed: {why}"),
        None => {}
    }
    if args.json {
        let json = serde_json::to_string_pretty(&serde_json::json!({
            "reason": outcome.reason,
            "final_stop": final_stop,
            "episodes": outcome.episodes,
            "timing": outcome.timing,
        }))?;
        let _ = writeln!(stdout, "{json}");
    }
    if !final_stop.confirmed() {
        bail!("the stimulator did not confirm the final Stop");
    }
    match outcome.reason {
        EndReason::Completed | EndReason::StoppedByUser => Ok(()),
        reason => bail!("session {reason}"),
    }
}

/// The line `stimloop session` prints for an event, if any; errors in `unit` (deg, or rpm on
/// the bike).
fn describe(event: &SessionEvent, unit: &str) -> Option<String> {
    Some(match event {
        SessionEvent::Started(info) => format!(
            "session: patient {}, {} controller, {} x {:.0} s episodes, task {}{}",
            info.profile.id,
            info.controller,
            info.episodes,
            info.episode_s,
            info.task,
            if info.simulated {
                ", simulated patient"
            } else {
                ""
            }
        ),
        SessionEvent::EpisodeEnded {
            episode,
            metrics,
            limits,
            ..
        } => format!(
            "episode {}: RMSE {:.2} {unit} (first half {:.2}, second half {:.2}), {} overshoots, mean stimulation {:.3}; limits applied: {limits}",
            episode + 1,
            metrics.rmse_deg,
            metrics.rmse_first_half_deg,
            metrics.rmse_second_half_deg,
            metrics.overshoot_count,
            metrics.mean_stimulation
        ),
        SessionEvent::RestStarted { seconds, .. } => format!("rest: {seconds:.0} s"),
        SessionEvent::Learner { update, .. } if update.learnt() => format!(
            "{}; GRU loss {:.4}, critic loss {:.4}, alpha {:.4}",
            update.describe(),
            update.model_loss,
            update.critic_loss,
            update.alpha,
        ),
        SessionEvent::Learner { update, .. } => update.describe(),
        SessionEvent::Safety { time_s, event } => format!("safety at {time_s:.1} s: {event}"),
        SessionEvent::Paused { time_s } => format!("paused at {time_s:.1} s"),
        SessionEvent::Resumed { time_s } => format!("resumed at {time_s:.1} s"),
        SessionEvent::Ended {
            time_s,
            reason,
            timing,
            stop,
        } => format!(
            "ended at {time_s:.1} s: {reason}; {}\nstep latency p50 {} us, p99 {} us; jitter p50 {} us, p99 {} us; sensor age p50 {} us, p99 {} us ({} steps, {} deadlines missed)",
            match stop {
                FinalStop::Confirmed => "stimulation off (Stop acknowledged)".to_string(),
                FinalStop::Unconfirmed(why) => format!("STOP NOT CONFIRMED ({why})"),
            },
            timing.latency_p50_us,
            timing.latency_p99_us,
            timing.jitter_p50_us,
            timing.jitter_p99_us,
            timing.sensor_age_p50_us,
            timing.sensor_age_p99_us,
            timing.steps,
            timing.missed_ticks
        ),
        SessionEvent::EpisodeStarted { .. } | SessionEvent::Step(_) => return None,
    })
}
