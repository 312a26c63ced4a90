//! Fatigue estimate: a linear probe from the GRU's hidden state to the stimulated pool's fatigue
//! (1 - force capacity) of each channel, fitted by ridge regression in simulation, where the
//! true fatigue is known. The GUI shows its estimate live; R^2 on patients not used to fit it says
//! how much of the hidden state is fatigue.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::agent::{Agent, AgentController};
use crate::closed_loop::episode::simulated_episode;
use crate::closed_loop::{Controller, RigFault};
use crate::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use crate::profile::Profile;
use crate::task::builtin::TaskName;
use crate::units::Observation;

/// Hidden state and true fatigue per channel at one step.
pub struct Sample {
    pub hidden: Vec<f32>,
    pub fatigue: Vec<f64>,
    /// Time since the episode started, s (for the time-only baseline).
    pub time_s: f64,
}

/// The same samples with the elapsed time (and its square) in place of the hidden state: a
/// baseline that knows only how long the patient has been stimulated.
pub fn time_only(samples: &[Sample]) -> Vec<Sample> {
    samples
        .iter()
        .map(|s| {
            let t = (s.time_s / 180.0) as f32;
            Sample {
                hidden: vec![t, t * t],
                fatigue: s.fatigue.clone(),
                time_s: s.time_s,
            }
        })
        .collect()
}

/// Runs the agent (mean actions) on `episodes` sampled patients with random targets and records
/// (hidden state after each step's action, true fatigue at that step's end) at every step but
/// the last. Patients come from `seed`; with `delivery`, they are stimulated through that
/// profile's levels (as the policy was trained and will be used).
pub fn collect(
    agent: &Agent,
    episodes: usize,
    seed: u64,
    delivery: Option<&Profile>,
) -> Result<Vec<Sample>, RigFault> {
    let plant = agent.plant;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut samples = Vec::new();
    for _ in 0..episodes {
        let params = PatientParams::sample(&mut rng);
        let trajectory = TaskName::Random.trajectory(plant, &mut rng);
        let patient = SimulatedPatient::new(plant, params, rest_angle(plant), true);
        let mut controller = HiddenStates {
            controller: agent.controller(false),
            hidden: Vec::new(),
        };
        let log = simulated_episode(patient, delivery, &mut controller, &trajectory)?;
        for (hidden, next) in controller
            .hidden
            .into_iter()
            .zip(log.records.iter().skip(1))
        {
            samples.push(Sample {
                hidden,
                fatigue: next.true_fatigue.clone().unwrap_or_default(),
                time_s: next.time_s(),
            });
        }
    }
    Ok(samples)
}

/// The agent's controller, keeping its hidden state after every action.
struct HiddenStates<'a> {
    controller: AgentController<'a>,
    hidden: Vec<Vec<f32>>,
}

impl Controller for HiddenStates<'_> {
    fn name(&self) -> &str {
        self.controller.name()
    }

    fn reset(&mut self) {
        self.controller.reset();
        self.hidden.clear();
    }

    fn act(&mut self, observation: &Observation, target_rad: f64) -> Vec<f64> {
        let action = self.controller.act(observation, target_rad);
        self.hidden.push(self.controller.hidden());
        action
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FatigueProbe {
    /// Per channel: weights of the hidden state, then the bias.
    pub weights: Vec<Vec<f64>>,
}

fn design(samples: &[Sample]) -> DMatrix<f64> {
    let width = samples.first().map_or(0, |s| s.hidden.len()) + 1;
    DMatrix::from_fn(samples.len(), width, |i, j| {
        samples[i].hidden.get(j).map_or(1.0, |&h| f64::from(h))
    })
}

impl FatigueProbe {
    /// Ridge regression with penalty `lambda` (bias not penalised).
    pub fn fit(samples: &[Sample], lambda: f64) -> Option<Self> {
        let x = design(samples);
        let channels = samples.first()?.fatigue.len();
        let mut gram = x.transpose() * &x;
        for j in 0..gram.ncols() - 1 {
            gram[(j, j)] += lambda;
        }
        let cholesky = gram.cholesky()?;
        let weights = (0..channels)
            .map(|c| {
                let y = DVector::from_iterator(samples.len(), samples.iter().map(|s| s.fatigue[c]));
                cholesky
                    .solve(&(x.transpose() * y))
                    .iter()
                    .copied()
                    .collect()
            })
            .collect();
        Some(Self { weights })
    }

    /// Estimated fatigue (0..1) per channel.
    pub fn estimate(&self, hidden: &[f32]) -> Vec<f64> {
        self.weights
            .iter()
            .map(|w| {
                let bias = w.last().copied().unwrap_or(0.0);
                let dot: f64 = w.iter().zip(hidden).map(|(w, &h)| w * f64::from(h)).sum();
                (dot + bias).clamp(0.0, 1.0)
            })
            .collect()
    }

    /// Coefficient of determination per channel on `samples`.
    pub fn r_squared(&self, samples: &[Sample]) -> Vec<f64> {
        (0..self.weights.len())
            .map(|c| {
                let truth: Vec<f64> = samples.iter().map(|s| s.fatigue[c]).collect();
                let mean = truth.iter().sum::<f64>() / truth.len() as f64;
                let total: f64 = truth.iter().map(|t| (t - mean).powi(2)).sum();
                let residual: f64 = samples
                    .iter()
                    .zip(&truth)
                    .map(|(s, t)| (self.estimate(&s.hidden)[c] - t).powi(2))
                    .sum();
                1.0 - residual / total
            })
            .collect()
    }
}
