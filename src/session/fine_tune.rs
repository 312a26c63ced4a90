//! Fine-tuning between a session's episodes that cannot make the policy worse on what is known
//! of this patient. Each rest, on the learner thread:
//!
//! 1. the patient's twin is refitted to the session's last episode (the recorded pulses
//!    replayed through the simulator, `twin`; the fatigue it started with is fitted too);
//! 2. the twin must be trusted: the current policy rerun on it through that episode's targets
//!    (from the state the twin fitted for its start) must come within [`TRUST_TOLERANCE`] of the
//!    RMSE the real episode had, else the round changes nothing;
//! 3. the learner trains a candidate at fine-tuning's rates ([`FineTuning`]), the actor anchored
//!    to the policy the session started with, on the real episode mixed with simulated episodes
//!    of patients around the twin;
//! 4. the candidate reruns the same episode on the twin; it replaces the policy only if the gate
//!    did not stop it and its RMSE there is lower, else every weight goes back to what it was and
//!    the round says so.
//!
//! The judgement is on the episode the twin reproduces, not on a prediction of the next one: one
//! episode pins the recruitment curve and the fatigue it started with, not the recovery during
//! the rest (judged on its forecast of the next episode, a candidate was kept on a forecast of
//! 11.8 deg for an episode the policy then ran at 6.7: docs/RL.md "Adaptation").

use std::time::Instant;

use crate::closed_loop::episode::simulated_episode;
use crate::control::rl::trainer::{FineTuning, LearnReport, PatientSource, TrainError, Trainer};
use crate::model::patient::{PatientParams, SimulatedPatient};
use crate::profile::Profile;
use crate::task::episode::EpisodeLog;
use crate::task::trajectory::Trajectory;
use crate::twin::{FitData, Replay, ReplayEpisode, fit};
use crate::units::CONTROL_PERIOD_S;

/// Simulated episodes (of patients around the twin) each round adds to the learner's data,
/// beside the real one.
pub const REHEARSAL_EPISODES: usize = 4;

/// Replays the twin fit may spend per round.
pub const TWIN_EVALUATIONS: usize = 300;

/// The twin is fitted to the session's last episode only (the fatigue it started with is
/// a parameter of the fit), so that a round costs the same late in a session as early.
const TWIN_WINDOW_EPISODES: usize = 1;

/// How near the real episode's RMSE the twin's rerun of it must come (a share of it, at least
/// [`TRUST_MIN_DEG`]) for the twin to judge candidates.
pub const TRUST_TOLERANCE: f64 = 0.2;
pub const TRUST_MIN_DEG: f64 = 0.5;

/// The longest a candidate may hold a channel at the top level on the twin, as a share of the
/// gate's `max_saturated_s`.
pub const SATURATION_MARGIN: f64 = 0.5;

/// What a round did.
#[derive(Debug, Clone, Copy)]
pub struct RoundReport {
    pub learn: LearnReport,
    /// Whether the candidate replaced the policy.
    pub accepted: bool,
    /// Whether the twin reproduced the episode just recorded well enough to judge by.
    pub trusted: bool,
    /// RMSE of the episode just recorded, deg: as measured, and the twin's rerun of it.
    pub real_rmse_deg: f64,
    pub twin_rerun_rmse_deg: f64,
    /// Angle RMSE on the twin's rerun of the episode: the policy before the round and the
    /// candidate, deg.
    pub current_twin_rmse_deg: f64,
    pub candidate_twin_rmse_deg: f64,
    /// The twin's angle RMSE on the session's episodes.
    pub twin_fit_rmse_deg: f64,
    /// The twin the round fitted (None: none could be fitted).
    pub twin: Option<PatientParams>,
    /// The whole round, s (twin, rehearsals, learning).
    pub seconds: f64,
}

/// The session's learner: the policy's trainer, what the session recorded so far and the
/// patient's latest twin.
pub struct FineTuner {
    trainer: Trainer,
    profile: Profile,
    /// The session's last episodes as the twin replays them.
    window: Replay,
    /// Episodes of the session so far.
    seen: usize,
    twin: Option<PatientParams>,
}

impl FineTuner {
    pub fn new(mut trainer: Trainer, profile: Profile, settings: &FineTuning) -> Self {
        trainer.fine_tune_with(settings);
        Self {
            window: Replay {
                plant: profile.plant,
                episodes: Vec::new(),
            },
            seen: 0,
            trainer,
            profile,
            twin: None,
        }
    }

    pub fn trainer(&self) -> &Trainer {
        &self.trainer
    }

    /// One round after the episode `log`, which started at session time `started_s`.
    pub fn round(&mut self, log: &EpisodeLog, started_s: f64) -> Result<RoundReport, TrainError> {
        let start = Instant::now();
        let trajectory = &targets_of(log);
        self.remember(log, started_s);
        let fitted = self.has_pulses().then(|| {
            let episodes: Vec<usize> = (0..self.window.episodes.len()).collect();
            fit(
                &FitData {
                    sessions: vec![(&self.window, episodes)],
                },
                TWIN_EVALUATIONS,
            )
        });
        let twin_fit_rmse_deg = fitted.as_ref().map_or(f64::NAN, |f| f.fit_rmse_deg);
        self.twin = fitted.map(|f| f.params);
        let twin_s = start.elapsed().as_secs_f64();
        let real_rmse_deg = log.metrics().rmse_deg;
        let rerun = self.twin.and_then(|twin| self.window_start(&twin));
        let current = self.rehearse(rerun.as_ref(), trajectory)?;
        let twin_rerun_rmse_deg = current.rmse_deg;
        let trusted = (twin_rerun_rmse_deg - real_rmse_deg).abs()
            <= (TRUST_TOLERANCE * real_rmse_deg).max(TRUST_MIN_DEG);
        let report = |learn, accepted, candidate: Rehearsal| RoundReport {
            learn,
            accepted,
            trusted,
            real_rmse_deg,
            twin_rerun_rmse_deg,
            current_twin_rmse_deg: current.rmse_deg,
            candidate_twin_rmse_deg: candidate.rmse_deg,
            twin_fit_rmse_deg,
            twin: self.twin,
            seconds: start.elapsed().as_secs_f64(),
        };
        if !trusted {
            // No candidate could be judged: none is trained.
            return Ok(report(LearnReport::nothing_learnt(), false, current));
        }
        let before = self.trainer.agent().snapshot();
        self.trainer.sample_patients_from(
            self.twin
                .map_or(PatientSource::Population, PatientSource::Around),
        );
        let simulated = Instant::now();
        self.trainer.rehearse(REHEARSAL_EPISODES)?;
        let simulated_s = simulated.elapsed().as_secs_f64();
        let learn = self.trainer.learn_from(log)?;
        let candidate = self.rehearse(rerun.as_ref(), trajectory)?;
        tracing::info!(
            twin_s,
            simulated_s,
            learn_s = learn.learning_s,
            total_s = start.elapsed().as_secs_f64(),
            real_rmse_deg,
            twin_rerun_rmse_deg,
            "fine-tuning round"
        );
        // A candidate the gate stops is never kept; one that runs through must track better
        // than the policy did (before its stop, where the gate stopped it), and may not hold a
        // channel at the profile's top level longer than half the gate's limit, unless the
        // policy already did (the real patient, noisier and tiring, would be stopped).
        let margin = SATURATION_MARGIN * self.profile.limits.max_saturated_s;
        let accepted = candidate.completed
            && candidate.rmse_deg < current.rmse_deg
            && candidate.saturated_s <= current.saturated_s.max(margin);
        if !accepted {
            self.trainer.agent_mut().restore(&before);
        }
        Ok(report(learn, accepted, candidate))
    }

    /// Keeps the episode as the twin replays it: session times, measured angles, charges.
    fn remember(&mut self, log: &EpisodeLog, started_s: f64) {
        self.seen += 1;
        self.window
            .episodes
            .push(ReplayEpisode::of_log(log, self.seen - 1, started_s));
        let extra = self
            .window
            .episodes
            .len()
            .saturating_sub(TWIN_WINDOW_EPISODES);
        self.window.episodes.drain(..extra);
    }

    fn has_pulses(&self) -> bool {
        self.window
            .episodes
            .iter()
            .flat_map(|e| &e.steps)
            .any(|s| s.charge_nc.iter().any(|q| *q > 0.0))
    }

    /// The twin as it was at the start of the episode just recorded (its fitted fatigue then).
    fn window_start(&self, twin: &PatientParams) -> Option<SimulatedPatient> {
        let first = self.window.episodes.first()?.steps.first()?;
        Some(SimulatedPatient::new(
            self.window.plant,
            *twin,
            first.angle_deg.to_radians(),
            true,
        ))
    }

    /// The current policy on `patient` following `trajectory` through the profile (without a
    /// patient: an infinite error, nothing can be accepted).
    fn rehearse(
        &self,
        patient: Option<&SimulatedPatient>,
        trajectory: &Trajectory,
    ) -> Result<Rehearsal, TrainError> {
        let Some(patient) = patient else {
            return Ok(Rehearsal {
                rmse_deg: f64::INFINITY,
                completed: false,
                saturated_s: f64::INFINITY,
            });
        };
        let mut controller = self.trainer.agent().controller(false);
        let log = simulated_episode(
            patient.clone(),
            Some(&self.profile),
            &mut controller,
            trajectory,
        )?;
        let top = self.profile.limits.max_level;
        let (mut run, mut longest) = (0.0, 0.0f64);
        for r in &log.records {
            let saturated = r.levels().iter().any(|l| l.get() >= top);
            run = if saturated {
                run + CONTROL_PERIOD_S
            } else {
                0.0
            };
            longest = longest.max(run);
        }
        Ok(Rehearsal {
            rmse_deg: log.metrics().rmse_deg,
            completed: log.stopped.is_none(),
            saturated_s: longest,
        })
    }
}

/// The targets an episode asked for, step by step, as a trajectory of its length.
fn targets_of(log: &EpisodeLog) -> Trajectory {
    let mut points: Vec<(f64, f64)> = log
        .records
        .iter()
        .map(|r| (r.time_s(), r.target_deg))
        .collect();
    // One more point holding the last target: the rerun lasts as many steps as the episode.
    let (t, target) = points.last().copied().unwrap_or((-CONTROL_PERIOD_S, 0.0));
    points.push((t + CONTROL_PERIOD_S, target));
    Trajectory::from_degrees(&points)
}

/// How a policy did on the twin's rerun of an episode.
#[derive(Debug, Clone, Copy)]
struct Rehearsal {
    /// Angle RMSE up to the end, or up to the gate's stop, deg.
    rmse_deg: f64,
    /// The gate did not stop it.
    completed: bool,
    /// The longest it held a channel at the profile's top level, s.
    saturated_s: f64,
}
