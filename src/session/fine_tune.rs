//! Fine-tuning between a session's episodes that cannot make the policy worse on what is known
//! of this patient. Each rest, on the learner thread:
//!
//! 1. the patient's twin is refitted to every episode of the session so far (the recorded
//!    pulses replayed through the simulator, `twin`);
//! 2. the policy's next episode is rehearsed on the twin: from the state the twin says the
//!    patient will be in after the rest, on the targets the next episode will ask for;
//! 3. the learner trains a candidate at fine-tuning's rates ([`FineTuning`]), the actor anchored
//!    to the policy the round started from, on the real episode mixed with simulated episodes of
//!    patients around the twin (the training population's while no twin is fitted);
//! 4. the candidate runs the same rehearsal; it replaces the policy only if its RMSE there is
//!    lower, else every weight goes back to what it was and the round says so.

use std::time::Instant;

use crate::closed_loop::episode::simulated_episode;
use crate::control::rl::trainer::{FineTuning, LearnReport, PatientSource, TrainError, Trainer};
use crate::model::patient::{PatientParams, SimulatedPatient};
use crate::profile::Profile;
use crate::task::episode::EpisodeLog;
use crate::task::trajectory::Trajectory;
use crate::twin::{FitData, Replay, ReplayEpisode, ReplayStep, fit};
use crate::units::{CONTROL_PERIOD_S, Stimulus};

/// Simulated episodes (of patients around the twin) each round adds to the learner's data,
/// beside the real one.
pub const REHEARSAL_EPISODES: usize = 4;

/// Replays the twin fit may spend per round (about 1-3 s in a release build for a 3-minute
/// episode; the fit grows with the session, so it is capped).
const TWIN_EVALUATIONS: usize = 300;

/// What a round did.
#[derive(Debug, Clone, Copy)]
pub struct RoundReport {
    pub learn: LearnReport,
    /// Whether the candidate replaced the policy.
    pub accepted: bool,
    /// Angle RMSE on the twin's rehearsal of the next episode: the policy before the round and
    /// the candidate, deg.
    pub current_twin_rmse_deg: f64,
    pub candidate_twin_rmse_deg: f64,
    /// The twin's angle RMSE on the session's episodes.
    pub twin_fit_rmse_deg: f64,
    /// The whole round, s (twin, rehearsals, learning).
    pub seconds: f64,
}

/// The session's learner: the policy's trainer, what the session recorded so far and the
/// patient's latest twin.
pub struct FineTuner {
    trainer: Trainer,
    profile: Profile,
    replay: Replay,
    twin: Option<PatientParams>,
}

impl FineTuner {
    pub fn new(mut trainer: Trainer, profile: Profile, settings: &FineTuning) -> Self {
        trainer.fine_tune_with(settings);
        Self {
            replay: Replay {
                plant: profile.plant,
                episodes: Vec::new(),
            },
            trainer,
            profile,
            twin: None,
        }
    }

    pub fn trainer(&self) -> &Trainer {
        &self.trainer
    }

    /// One round after the episode `log` (which started at session time `started_s`): the
    /// next episode follows `next` after a rest of `rest_s`.
    pub fn round(
        &mut self,
        log: &EpisodeLog,
        started_s: f64,
        next: &Trajectory,
        rest_s: f64,
    ) -> Result<RoundReport, TrainError> {
        let start = Instant::now();
        self.remember(log, started_s);
        let fitted = (self.has_pulses()).then(|| {
            let episodes: Vec<usize> = (0..self.replay.episodes.len()).collect();
            fit(
                &FitData {
                    sessions: vec![(&self.replay, episodes)],
                },
                TWIN_EVALUATIONS,
            )
        });
        let twin_fit_rmse_deg = fitted.as_ref().map_or(f64::NAN, |f| f.fit_rmse_deg);
        self.twin = fitted.map(|f| f.params);
        let rehearsal = self.twin.and_then(|twin| self.after_rest(&twin, rest_s));
        let current = self.rehearse(rehearsal.as_ref(), next)?;
        let before = self.trainer.agent().snapshot();
        self.trainer.sample_patients_from(
            self.twin
                .map_or(PatientSource::Population, PatientSource::Around),
        );
        self.trainer.rehearse(REHEARSAL_EPISODES)?;
        let learn = self.trainer.learn_from(log)?;
        let candidate = self.rehearse(rehearsal.as_ref(), next)?;
        // Without a twin there is nothing to judge by: the policy stays as it was.
        let accepted = candidate < current;
        if !accepted {
            self.trainer.agent_mut().restore(&before);
        }
        Ok(RoundReport {
            learn,
            accepted,
            current_twin_rmse_deg: current,
            candidate_twin_rmse_deg: candidate,
            twin_fit_rmse_deg,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// Keeps the episode as the twin replays it: session times, measured angles, charges.
    fn remember(&mut self, log: &EpisodeLog, started_s: f64) {
        let steps = log
            .records
            .iter()
            .map(|r| ReplayStep {
                time_s: started_s + r.step as f64 * CONTROL_PERIOD_S,
                angle_deg: r.angle_deg,
                charge_nc: r
                    .stimulus
                    .iter()
                    .map(|s| match s {
                        Stimulus::Pulse { intensity, .. } => f64::from(intensity.charge_nc()),
                        Stimulus::Off | Stimulus::Continuous(_) => 0.0,
                    })
                    .collect(),
            })
            .collect();
        let episode = self.replay.episodes.len();
        self.replay.episodes.push(ReplayEpisode { episode, steps });
    }

    fn has_pulses(&self) -> bool {
        self.replay
            .episodes
            .iter()
            .flat_map(|e| &e.steps)
            .any(|s| s.charge_nc.iter().any(|q| *q > 0.0))
    }

    /// The twin as it will be at the next episode's start: the session replayed, then the rest.
    fn after_rest(&self, twin: &PatientParams, rest_s: f64) -> Option<SimulatedPatient> {
        let mut patient = self.replay.patient_after(twin)?;
        let off = vec![0.0; patient.channels().len()];
        let mut left = rest_s;
        while left > 1e-9 {
            let dt = left.min(1.0);
            let _ = patient.advance(&off, dt);
            left -= dt;
        }
        Some(patient)
    }

    /// Angle RMSE of the current policy on `patient` following `next` through the profile, deg
    /// (infinite without a patient: nothing can be accepted).
    fn rehearse(
        &self,
        patient: Option<&SimulatedPatient>,
        next: &Trajectory,
    ) -> Result<f64, TrainError> {
        let Some(patient) = patient else {
            return Ok(f64::INFINITY);
        };
        let mut controller = self.trainer.agent().controller(false);
        let log = simulated_episode(patient.clone(), Some(&self.profile), &mut controller, next)?;
        Ok(log.metrics().rmse_deg)
    }
}
