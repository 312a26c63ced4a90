//! The controller a session runs: PID, or the learning controller with its trainer (for
//! fine-tuning between episodes) and its fatigue probe (for the live fatigue estimate).

use std::path::Path;

use crate::closed_loop::Controller;
use crate::control::pid::Pid;
use crate::control::rl::agent::{Agent, AgentController, PolicyError};
use crate::control::rl::fatigue_probe::FatigueProbe;
use crate::control::rl::trainer::{LearnReport, TrainError, Trainer};
use crate::profile::Profile;
use crate::task::episode::EpisodeLog;
use crate::units::Observation;
use crate::units::PidGains;

/// File of a policy folder holding its fatigue probe (written by `stimloop fatigue-probe`).
pub const PROBE_FILE: &str = "fatigue_probe.json";

pub enum SessionController {
    Pid(Pid),
    Rl {
        trainer: Box<Trainer>,
        probe: Option<FatigueProbe>,
    },
}

impl SessionController {
    /// The PID with the profile's own gains (tuned through its table), else those tuned on
    /// continuous stimulation.
    pub fn pid(profile: &Profile) -> Self {
        Self::Pid(Pid::new(pid_gains(profile), profile.channels.len()))
    }

    /// Loads a policy for `profile`'s arm; its fatigue probe too, where the folder has one.
    /// Fine-tuning rehearses on simulated patients stimulated through `profile`.
    pub fn rl(policy: &Path, profile: &Profile, seed: u64) -> Result<Self, TrainError> {
        let agent = Agent::load(policy, Some(profile.plant))?;
        let path = policy.join(PROBE_FILE);
        let probe = match std::fs::read_to_string(&path) {
            Ok(text) => Some(
                serde_json::from_str(&text).map_err(|e| PolicyError::Manifest {
                    path,
                    message: e.to_string(),
                })?,
            ),
            Err(_) => None,
        };
        let mut trainer = Trainer::from_agent(agent, seed)?;
        trainer.deliver_through(profile.clone())?;
        Ok(Self::Rl {
            trainer: Box::new(trainer),
            probe,
        })
    }

    pub fn name(&self) -> &'static str {
        match self {
            Self::Pid(_) => "pid",
            Self::Rl { .. } => "rl",
        }
    }

    /// A controller for one episode (borrowing the policy's current weights).
    pub fn episode(&mut self) -> EpisodeController<'_> {
        match self {
            Self::Pid(pid) => {
                pid.reset();
                EpisodeController::Pid(pid)
            }
            Self::Rl { trainer, probe } => EpisodeController::Rl {
                controller: trainer.agent().controller(false),
                probe: probe.as_ref(),
            },
        }
    }

    /// Fine-tunes on an episode just recorded; None for PID, which does not learn.
    pub fn learner(&mut self) -> Option<&mut Trainer> {
        match self {
            Self::Pid(_) => None,
            Self::Rl { trainer, .. } => Some(trainer),
        }
    }
}

/// The PID gains a profile's sessions and evaluations use: its own, else the plant's tuned on
/// continuous stimulation.
pub fn pid_gains(profile: &Profile) -> PidGains {
    profile
        .controller
        .pid
        .unwrap_or_else(|| PidGains::tuned(profile.plant))
}

/// Simulated episodes the first fine-tuning round starts from (see [`Trainer::rehearse`]).
pub const REHEARSAL_EPISODES: usize = 8;

/// Runs one round of fine-tuning (on the learner thread).
pub fn fine_tune(trainer: &mut Trainer, log: &EpisodeLog) -> Result<LearnReport, TrainError> {
    if trainer.kept_episodes() == 0 {
        trainer.rehearse(REHEARSAL_EPISODES)?;
    }
    trainer.learn_from(log)
}

pub enum EpisodeController<'a> {
    Pid(&'a mut Pid),
    Rl {
        controller: AgentController<'a>,
        probe: Option<&'a FatigueProbe>,
    },
}

impl Controller for EpisodeController<'_> {
    fn name(&self) -> &str {
        match self {
            Self::Pid(pid) => pid.name(),
            Self::Rl { controller, .. } => controller.name(),
        }
    }

    fn reset(&mut self) {
        match self {
            Self::Pid(pid) => pid.reset(),
            Self::Rl { controller, .. } => controller.reset(),
        }
    }

    fn act(&mut self, observation: &Observation, target_rad: f64) -> Vec<f64> {
        match self {
            Self::Pid(pid) => pid.act(observation, target_rad),
            Self::Rl { controller, .. } => controller.act(observation, target_rad),
        }
    }

    fn delivered(&mut self, stimulation: &[f64]) {
        match self {
            Self::Pid(pid) => pid.delivered(stimulation),
            Self::Rl { controller, .. } => controller.delivered(stimulation),
        }
    }
}

impl EpisodeController<'_> {
    /// The GRU's hidden state after the last step (learning controller only).
    pub fn hidden(&self) -> Option<Vec<f32>> {
        match self {
            Self::Pid(_) => None,
            Self::Rl { controller, .. } => Some(controller.hidden()),
        }
    }

    /// Estimated fatigue per channel, 0..1, where the policy has a probe.
    pub fn estimated_fatigue(&self) -> Option<Vec<f64>> {
        match self {
            Self::Pid(_) => None,
            Self::Rl { controller, probe } => probe.map(|p| p.estimate(&controller.hidden())),
        }
    }
}
