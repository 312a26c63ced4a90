//! Pre-training a controller in simulation on its own thread (tch tensors stay on it): one
//! message per episode, cancel between episodes, the policy saved at the end. No egui.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};

use crate::control::rl::config::RlConfig;
use crate::control::rl::fatigue_probe::{self, FatigueProbe};
use crate::control::rl::trainer::{Trainer, use_one_torch_thread};
use crate::profile::Profile;
use crate::units::Plant;

/// Ridge penalty of the fatigue estimate (as `stimloop fatigue-probe`'s default).
const PROBE_RIDGE: f64 = 1e-3;

/// What to train.
#[derive(Debug, Clone)]
pub struct TrainJob {
    pub plant: Plant,
    pub config: RlConfig,
    pub episodes: usize,
    pub seed: u64,
    /// Where the policy is saved when training completes.
    pub out_dir: PathBuf,
    /// The patient's profile: training stimulates through its levels and limits, as the
    /// sessions will.
    pub profile: Profile,
    /// Random-target episodes (new simulated patients) the fatigue estimate is fitted on after
    /// training; 0: no estimate.
    pub probe_episodes: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub enum TrainMsg {
    Episode {
        episode: usize,
        mean_abs_error_deg: f64,
        learning_s: f64,
    },
    Saved(PathBuf),
    Cancelled,
    Failed(String),
}

pub struct Training {
    pub rx: Receiver<TrainMsg>,
    cancel: Arc<AtomicBool>,
    pub job: TrainJob,
}

impl Training {
    pub fn spawn(job: TrainJob, wake: impl Fn() + Send + 'static) -> Self {
        let (tx, rx) = channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let stop = cancel.clone();
        let work = job.clone();
        std::thread::Builder::new()
            .name("learner".into())
            .spawn(move || {
                let end = match train(&work, &tx, &stop, &wake) {
                    Ok(Some(dir)) => TrainMsg::Saved(dir),
                    Ok(None) => TrainMsg::Cancelled,
                    Err(e) => TrainMsg::Failed(e),
                };
                let _ = tx.send(end);
                wake();
            })
            .ok();
        Self { rx, cancel, job }
    }

    /// Stops after the episode under way (an episode is not cut short).
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::SeqCst);
    }
}

impl Drop for Training {
    fn drop(&mut self) {
        self.cancel();
    }
}

fn train(
    job: &TrainJob,
    tx: &Sender<TrainMsg>,
    stop: &AtomicBool,
    wake: &dyn Fn(),
) -> Result<Option<PathBuf>, String> {
    use_one_torch_thread();
    let mut trainer =
        Trainer::new(job.plant, job.config.clone(), job.seed).map_err(|e| e.to_string())?;
    trainer
        .deliver_through(job.profile.clone())
        .map_err(|e| e.to_string())?;
    for _ in 0..job.episodes {
        if stop.load(Ordering::SeqCst) {
            return Ok(None);
        }
        let report = trainer.run_episode().map_err(|e| e.to_string())?;
        let msg = TrainMsg::Episode {
            episode: report.episode,
            mean_abs_error_deg: report.mean_abs_error_deg,
            learning_s: report.learn.learning_s,
        };
        if tx.send(msg).is_err() {
            return Ok(None);
        }
        wake();
    }
    if stop.load(Ordering::SeqCst) {
        return Ok(None);
    }
    let agent = trainer.into_agent();
    agent.save(&job.out_dir).map_err(|e| e.to_string())?;
    if job.probe_episodes > 0 {
        // The live fatigue estimate: fitted where the true fatigue is known.
        let samples = fatigue_probe::collect(
            &agent,
            job.probe_episodes,
            job.seed.wrapping_add(1),
            Some(&job.profile),
        )
        .map_err(|e| e.to_string())?;
        let probe = FatigueProbe::fit(&samples, PROBE_RIDGE)
            .ok_or("the fatigue estimate could not be fitted")?;
        let text = serde_json::to_string_pretty(&probe).map_err(|e| e.to_string())?;
        let path = job.out_dir.join("fatigue_probe.json");
        std::fs::write(&path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(Some(job.out_dir.clone()))
}
