//! The controller a session runs: PID, or the learning controller with its trainer (for
//! fine-tuning between episodes) and its fatigue calibration (when its live fatigue estimate may
//! be shown).

use std::path::Path;

use crate::closed_loop::{Controller, Target};
use crate::control::rl::agent::{Agent, AgentController};
use crate::control::rl::fatigue_estimate::{Calibration, recovered};
use crate::control::rl::trainer::{FineTuning, TrainError, Trainer};
use crate::profile::Profile;
use crate::units::CONTROL_PERIOD_S;

use super::fine_tune::FineTuner;
use crate::units::Observation;
use crate::units::PidGains;

pub enum SessionController {
    /// The plant's PID baseline (on the bike, with de Sousa's pattern).
    Pid(Box<dyn Controller + Send>),
    Rl {
        learner: Box<FineTuner>,
        calibration: Option<Calibration>,
        start: StartFatigue,
    },
}

/// What the session knows of the fatigue the next episode starts with, which the policy's
/// known-start head reads (`StateModel::fatigue_from_start`).
#[derive(Debug, Clone, PartialEq)]
pub enum StartFatigue {
    Unknown,
    /// The clinician said the patient starts the session rested: none.
    Rested,
    /// The estimate the last episode ended with (shown, so trusted), less the rest's recovery.
    Carried(Vec<f64>),
}

impl SessionController {
    /// The PID with the profile's own gains (tuned through its table), else those tuned on
    /// continuous stimulation.
    pub fn pid(profile: &Profile) -> Self {
        Self::Pid(crate::control::baseline(profile.plant, pid_gains(profile)))
    }

    /// Loads a policy for `profile`'s arm; its fatigue calibration too, where the folder has
    /// one (without it the estimate is never shown). Fine-tuning rehearses on simulated patients
    /// stimulated through `profile`.
    pub fn rl(policy: &Path, profile: &Profile, seed: u64) -> Result<Self, TrainError> {
        let agent = Agent::load(policy, Some(profile.plant))?;
        let calibration = Calibration::load(policy)?;
        let mut trainer = Trainer::from_agent(agent, seed)?;
        trainer.deliver_through(profile.clone())?;
        Ok(Self::Rl {
            learner: Box::new(FineTuner::new(
                trainer,
                profile.clone(),
                &FineTuning::default(),
            )),
            calibration,
            start: StartFatigue::Unknown,
        })
    }

    /// The patient starts the session rested: the first episode's start is known (no fatigue).
    pub fn patient_rested(&mut self) {
        if let Self::Rl { start, .. } = self {
            *start = StartFatigue::Rested;
        }
    }

    /// An episode ended with this estimate shown last (None: withheld): the next one starts
    /// from it, or from an unknown fatigue.
    pub fn episode_ended(&mut self, last_shown: Option<Vec<f64>>) {
        if let Self::Rl { start, .. } = self {
            *start = last_shown.map_or(StartFatigue::Unknown, StartFatigue::Carried);
        }
    }

    /// The patient rested `rest_s` since: a carried start recovers as the simulation's muscles
    /// do (`fatigue_estimate::recovered`).
    pub fn rested_for(&mut self, rest_s: f64) {
        if let Self::Rl {
            start: StartFatigue::Carried(fatigue),
            ..
        } = self
        {
            *fatigue = recovered(fatigue, rest_s);
        }
    }

    /// What the session knows of the next episode's start (PID: nothing).
    pub fn start_fatigue(&self) -> StartFatigue {
        match self {
            Self::Pid(_) => StartFatigue::Unknown,
            Self::Rl { start, .. } => start.clone(),
        }
    }

    /// Episode time from which the fatigue estimate is shown in the next episode; None where it
    /// never is (PID, a policy without a trained fatigue head, without a calibration, or never
    /// found trustworthy, from the start the session knows or without it).
    pub fn fatigue_estimate_after_s(&self) -> Option<f64> {
        match self {
            Self::Pid(_) => None,
            Self::Rl {
                learner,
                calibration,
                start,
            } => {
                let agent = learner.trainer().agent();
                let general = calibration.as_ref().and_then(|c| c.trusted_after_s);
                let known = known_start(calibration.as_ref(), start)
                    .and_then(|c| c.trusted_after_s)
                    .filter(|_| agent.has_known_start_head());
                [general, known]
                    .into_iter()
                    .flatten()
                    .reduce(f64::min)
                    .filter(|_| agent.has_fatigue_head())
            }
        }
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
                EpisodeController::Pid(pid.as_mut())
            }
            Self::Rl {
                learner,
                calibration,
                start,
            } => {
                let mut controller = learner.trainer().agent().controller(false);
                let channels = learner.trainer().agent().channels().len();
                controller.know_start(match start {
                    StartFatigue::Unknown => None,
                    StartFatigue::Rested => Some(vec![0.0; channels]),
                    StartFatigue::Carried(fatigue) => Some(fatigue.clone()),
                });
                EpisodeController::Rl {
                    controller,
                    calibration: calibration.as_ref(),
                    known_start: known_start(calibration.as_ref(), start),
                    steps: 0,
                }
            }
        }
    }

    /// Fine-tunes on the episodes recorded; None for PID, which does not learn.
    pub fn learner(&mut self) -> Option<&mut FineTuner> {
        match self {
            Self::Pid(_) => None,
            Self::Rl { learner, .. } => Some(learner),
        }
    }
}

/// The calibration of the known-start head for what the session knows of the start.
fn known_start<'a>(
    calibration: Option<&'a Calibration>,
    start: &StartFatigue,
) -> Option<&'a Calibration> {
    let c = calibration?;
    match start {
        StartFatigue::Unknown => None,
        StartFatigue::Rested => c.rested.as_deref(),
        StartFatigue::Carried(_) => c.carried.as_deref(),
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

#[allow(clippy::large_enum_variant)] // one per episode, made once in place: boxing buys nothing
pub enum EpisodeController<'a> {
    Pid(&'a mut (dyn Controller + Send)),
    Rl {
        controller: AgentController<'a>,
        calibration: Option<&'a Calibration>,
        /// The known-start head's calibration for this episode's start; None: its start is
        /// unknown (or the policy has no such calibration).
        known_start: Option<&'a Calibration>,
        /// Steps acted since the GRU's state was reset.
        steps: usize,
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
            Self::Rl {
                controller, steps, ..
            } => {
                controller.reset();
                *steps = 0;
            }
        }
    }

    fn act(&mut self, observation: &Observation, target: &Target) -> Vec<f64> {
        match self {
            Self::Pid(pid) => pid.act(observation, target),
            Self::Rl {
                controller, steps, ..
            } => {
                *steps += 1;
                controller.act(observation, target)
            }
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

    /// Estimated fatigue per channel, 0..1, at the observation the last step acted on: None
    /// for PID, for a policy without a trained fatigue head or a calibration, and while the
    /// estimate is withheld (before the episode time the calibration measured it trustworthy
    /// from; the Run page shows "estimating..."). Where the episode's start is known and the
    /// known-start head is trusted, its estimate; else the fatigue head's.
    pub fn estimated_fatigue(&self) -> Option<Vec<f64>> {
        match self {
            Self::Pid(_) => None,
            Self::Rl {
                controller,
                calibration,
                known_start,
                steps,
            } => {
                let elapsed_s = steps.saturating_sub(1) as f64 * CONTROL_PERIOD_S;
                let from_start = known_start
                    .filter(|c| c.trusted(elapsed_s))
                    .and_then(|_| controller.estimated_fatigue_from_start());
                from_start.or_else(|| {
                    calibration
                        .filter(|c| c.trusted(elapsed_s))
                        .and_then(|_| controller.estimated_fatigue())
                })
            }
        }
    }
}
