//! Fatigue estimate: the state model's fatigue head (trained with the GRU where simulation knows
//! the true fatigue, see `state_model`) read live, and how far to trust it, measured on
//! simulated patients the policy has not seen, half of them fresh (no initial fatigue).
//!
//! The GRU starts every episode from a zero state, so at first it knows nothing of the patient:
//! its estimate is about the mean over training patients. A session withholds the estimate
//! ("estimating...") outside the episode time it was measured to be within a tolerance of
//! the truth ([`Calibration::trusted_after_s`] to [`Calibration::trusted_until_s`], stored in
//! the policy directory as [`CALIBRATION_FILE`] by `stimloop fatigue-probe` and by
//! pre-training in the app).
//!
//! Within one episode a patient who starts fatigued looks like a weaker rested one. Where the
//! session knows the start (a rested patient: none; a later episode: the last one's estimate,
//! [`recovered`] over the rest), the known-start head reads it too, calibrated apart for rested
//! and carried starts ([`Calibration::rested`], [`Calibration::carried`]).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::agent::{Agent, AgentController};
use tch::Tensor;

use super::state_model::HeadFit;
use crate::closed_loop::episode::SimulatedSession;
use crate::closed_loop::{Controller, RigFault, Target};
use crate::model::patient::{PatientSpec, rest_angle};
use crate::profile::Profile;
use crate::task::builtin::TaskName;
use crate::units::Observation;

/// File of a policy directory holding its fatigue calibration.
pub const CALIBRATION_FILE: &str = "fatigue_estimate.json";

/// Default tolerance of a trusted estimate: mean absolute error, fatigue 0..1.
pub const DEFAULT_TOLERANCE: f64 = 0.05;

/// Seed of the patients the fatigue head is refitted on after training ([`refit_head`]); the
/// probe's test patients (`stimloop fatigue-probe --seed`, default 6000) are others.
pub const REFIT_SEED: u64 = 7000;

/// Episodes the fatigue head is refitted on after training: more changed the error on unseen
/// patients by less than its spread between test sets.
pub const REFIT_EPISODES: usize = 100;

/// Width of the episode-time bins the error is measured over, s.
pub const BIN_S: f64 = 10.0;

/// How far off the start the known-start head is given, in its fit, for a patient who did not
/// start rested (standing in for a start carried over from another session): uniform, this
/// standard deviation. A rested patient's start (0) is exact; a later episode's is carried
/// over from the last one's estimate, as in a session.
pub const CARRIED_START_ERROR: f64 = 0.05;

/// Seeds the errors of the carried starts apart from the patients (who stay those `seed` drew).
const START_ERROR_SEED: u64 = 0x0057_4741_5254;

/// The fatigue `fatigue` (per channel) recovers to over `rest_s` without stimulation, as the
/// simulation's muscles recover at the population's recovery rate (plain three-compartment
/// model: the patient's own rate is not known).
pub fn recovered(fatigue: &[f64], rest_s: f64) -> Vec<f64> {
    use crate::model::fatigue::{ELBOW_RECOVERY_RATE, FatigueRates, FatigueState};
    let rates = FatigueRates::new(0.0, ELBOW_RECOVERY_RATE);
    let dt = 0.1;
    fatigue
        .iter()
        .map(|&f| {
            let mut state = FatigueState::with_fatigue(f);
            for _ in 0..(rest_s / dt).round() as usize {
                state.step(&rates, 0.0, dt);
            }
            state.fatigued
        })
        .collect()
}

/// Estimate and true fatigue per channel at one step.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Episode time of the step (since the GRU's state was reset), s.
    pub time_s: f64,
    pub estimate: Vec<f64>,
    pub truth: Vec<f64>,
    /// The patient started the episode without fatigue.
    pub fresh: bool,
    /// Which episode of its patient's chain (0: the first; later ones follow a rest, their start
    /// carried over from the last one's estimate, as a session's later episodes).
    pub episode: usize,
    /// What the head read for the estimate: the GRU's hidden state and the dose so far.
    pub hidden: Vec<f32>,
    pub dose: Vec<f64>,
    /// The start the known-start head was given (0 for a fresh patient; else the true start
    /// off by [`CARRIED_START_ERROR`], or in a later episode the start carried over) and its
    /// estimate (None: the policy has no such head).
    pub start: Vec<f64>,
    pub estimate_from_start: Option<Vec<f64>>,
}

/// How the fresh patients' chains of episodes run: the sessions of `delivery`'s profile (its
/// episodes and rests), or without one the demo profile's three 3-minute episodes, 60 s apart.
fn chain_of(delivery: Option<&Profile>) -> (usize, f64) {
    delivery.map_or((3, 60.0), |p| (p.controller.episodes, p.controller.rest_s))
}

/// Seeds the chains' later trajectories apart from the patients and first episodes.
const CHAIN_SEED: u64 = 0x0043_4841_494E;

/// Runs the agent (mean actions) on `episodes` simulated patients with random targets, every
/// other one fresh (initial fatigue 0 on every group; the others as `PatientParams::sample`
/// draws them, 0..30 %), and records its estimates (the known-start head given the start as
/// [`Sample::start`] says) and the true fatigue at every step. A fresh patient then goes on as
/// a session of a patient rested at its start does ([`chain_of`]): after each rest the next
/// episode starts from the last one's final estimate (the known-start head's), [`recovered`]
/// over the rest. Patients come from `seed`; with `delivery`, they are stimulated through that
/// profile's levels (as the policy was trained and will be used). Empty where the policy has no
/// fatigue head.
pub fn collect(
    agent: &Agent,
    episodes: usize,
    seed: u64,
    delivery: Option<&Profile>,
) -> Result<Vec<Sample>, RigFault> {
    let plant = agent.plant;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut start_errors = ChaCha8Rng::seed_from_u64(seed ^ START_ERROR_SEED);
    let mut chain_targets = ChaCha8Rng::seed_from_u64(seed ^ CHAIN_SEED);
    let (chain, rest_s) = chain_of(delivery);
    let mut samples = Vec::new();
    if !agent.has_fatigue_head() {
        return Ok(samples);
    }
    for patient_index in 0..episodes {
        let mut params = PatientSpec::sample(plant, &mut rng);
        let fresh = patient_index % 2 == 0;
        if fresh {
            params = params.fresh();
        }
        let trajectory = TaskName::Random.trajectory(plant, &mut rng);
        let patient = params
            .simulate(plant, rest_angle(plant), true)
            .map_err(RigFault::Refused)?;
        let spread = CARRIED_START_ERROR * 3f64.sqrt();
        let mut start: Vec<f64> = (patient.true_capacity().unwrap_or_default().iter())
            .map(|&capacity| match fresh {
                true => 0.0,
                false => {
                    let error = start_errors.random_range(-spread..spread);
                    (1.0 - capacity + error).clamp(0.0, 1.0)
                }
            })
            .collect();
        let mut session = SimulatedSession::new(patient, delivery)?;
        let chained = if fresh { chain.max(1) } else { 1 };
        for episode in 0..chained {
            if episode > 0 {
                session.rest(rest_s);
            }
            let trajectory = match episode {
                0 => trajectory.clone(),
                _ => TaskName::Random.trajectory(plant, &mut chain_targets),
            };
            let mut controller = Estimates {
                controller: agent.controller(false),
                estimates: Vec::new(),
            };
            controller.controller.know_start(Some(start.clone()));
            let log = session.episode(&mut controller, &trajectory)?;
            let last = controller
                .estimates
                .last()
                .and_then(|r| r.from_start.clone().or_else(|| r.estimate.clone()));
            for (read, record) in controller.estimates.into_iter().zip(&log.records) {
                if let (Some(estimate), Some(truth)) = (read.estimate, record.true_fatigue.clone())
                {
                    samples.push(Sample {
                        time_s: record.time_s(),
                        estimate,
                        truth,
                        fresh: fresh && episode == 0,
                        episode,
                        hidden: read.hidden,
                        dose: read.dose,
                        start: start.clone(),
                        estimate_from_start: read.from_start,
                    });
                }
            }
            // A chain goes on as far as its sessions would: not past a gate stop.
            match last {
                Some(last) if log.stopped.is_none() => start = recovered(&last, rest_s),
                _ => break,
            }
        }
    }
    Ok(samples)
}

/// Refits the agent's fatigue head ([`super::state_model::StateModel::refit_fatigue_head`]) on the hidden states
/// of `episodes` simulated patients (every other one fresh, from `seed`: choose one no probe
/// uses), run as [`collect`] runs them, then fits its known-start head
/// ([`super::state_model::StateModel::refit_known_start_head`]) on the same steps. Returns the
/// fatigue head's mean absolute error on them before and after, and notes both fits in the
/// agent's training record; an agent without a fatigue head is left as it is (NaN, NaN).
pub fn refit_head(
    agent: &mut Agent,
    episodes: usize,
    seed: u64,
    delivery: Option<&Profile>,
    fit: &HeadFit,
) -> Result<(f64, f64), RefitError> {
    let samples = collect(agent, episodes, seed, delivery)?;
    if samples.is_empty() {
        return Ok((f64::NAN, f64::NAN));
    }
    // The general head is shown where the start is not known: first episodes only.
    let first: Vec<&Sample> = samples.iter().filter(|s| s.episode == 0).collect();
    let Rows {
        hidden,
        dose,
        truth,
        ..
    } = Rows::of(&first);
    let (before, after) = agent
        .model
        .refit_fatigue_head(&hidden, &dose, &truth, fit)?;
    let Rows {
        hidden,
        dose,
        truth,
        start,
    } = Rows::of(&samples.iter().collect::<Vec<_>>());
    agent.training.fatigue_head_refit = Some(format!(
        "to the absolute error on {episodes} simulated patients (seed {seed}): {before:.3} -> \
         {after:.3}"
    ));
    let (from, to) = agent
        .model
        .refit_known_start_head(&hidden, &dose, &start, &truth, fit)?;
    agent.training.known_start_head_fit = Some(format!(
        "to the absolute error on the same patients, their start known (fresh: 0, then carried \
         over their sessions' later episodes; others: off by {CARRIED_START_ERROR}): {from:.3} \
         (the fatigue head's start) -> {to:.3}"
    ));
    Ok((before, after))
}

/// What the heads read and the truth, a row per sample.
struct Rows {
    hidden: Tensor,
    dose: Tensor,
    truth: Tensor,
    start: Tensor,
}

impl Rows {
    fn of(samples: &[&Sample]) -> Self {
        let matrix = |row: &dyn Fn(&Sample) -> Vec<f32>| {
            let values: Vec<f32> = samples.iter().flat_map(|s| row(s)).collect();
            Tensor::from_slice(&values).view([samples.len() as i64, -1])
        };
        let floats = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<_>>();
        Self {
            hidden: matrix(&|s| s.hidden.clone()),
            dose: matrix(&|s| floats(&s.dose)),
            truth: matrix(&|s| floats(&s.truth)),
            start: matrix(&|s| floats(&s.start)),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RefitError {
    #[error(transparent)]
    Episode(#[from] RigFault),
    #[error(transparent)]
    Torch(#[from] tch::TchError),
}

/// The agent's controller, keeping its estimate after every action (of the fatigue at the
/// observation that action answered) and what the head read for it.
struct Estimates<'a> {
    controller: AgentController<'a>,
    estimates: Vec<Read>,
}

/// One step's estimates (None: no trained head), and the hidden state and dose they were read
/// from.
struct Read {
    estimate: Option<Vec<f64>>,
    from_start: Option<Vec<f64>>,
    hidden: Vec<f32>,
    dose: Vec<f64>,
}

impl Controller for Estimates<'_> {
    fn name(&self) -> &str {
        self.controller.name()
    }

    fn reset(&mut self) {
        self.controller.reset();
        self.estimates.clear();
    }

    fn act(&mut self, observation: &Observation, target: &Target) -> Vec<f64> {
        let action = self.controller.act(observation, target);
        self.estimates.push(Read {
            estimate: self.controller.estimated_fatigue(),
            from_start: self.controller.estimated_fatigue_from_start(),
            hidden: self.controller.hidden(),
            dose: self.controller.dose().to_vec(),
        });
        action
    }

    fn delivered(&mut self, stimulation: &[f64]) {
        self.controller.delivered(stimulation);
    }
}

mod calibration;
pub use calibration::*;
mod in_sessions;
pub use in_sessions::{InSessions, Shown, ShownEpisode, ShownTally};

#[cfg(test)]
mod tests;
