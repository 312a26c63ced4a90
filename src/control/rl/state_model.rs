//! State representation unit: a GRU that learns a hidden muscle state by predicting the next
//! observable state (angle, velocity) from the current one and the stimulation applied.
//!
//! Input at step t: [angle_t, velocity_t, action_t]; the GRU's output after it is h_{t+1}, from
//! which a linear head predicts [angle_{t+1}, velocity_{t+1}] (the paper's Fig. 2b). The agent at
//! step t+1 sees h_{t+1}: everything the GRU has gathered up to the last action, fatigue included.

use tch::nn::{self, Module, RNN};
use tch::{Kind, Tensor};

use super::features;
use crate::task::episode::EpisodeLog;

#[derive(Debug)]
pub struct StateModel {
    gru: nn::GRU,
    head: nn::Linear,
    hidden_size: i64,
}

impl StateModel {
    pub fn new(path: &nn::Path, channels: i64, hidden_size: i64) -> Self {
        let gru = nn::gru(path / "gru", 2 + channels, hidden_size, Default::default());
        let head = nn::linear(path / "head", hidden_size, 2, Default::default());
        Self {
            gru,
            head,
            hidden_size,
        }
    }

    pub fn hidden_size(&self) -> i64 {
        self.hidden_size
    }

    pub fn zero_state(&self) -> nn::GRUState {
        self.gru.zero_state(1)
    }

    /// One step: input [1, 2 + channels] -> the next state.
    pub fn step(&self, input: &Tensor, state: &nn::GRUState) -> nn::GRUState {
        self.gru.step(input, state)
    }

    /// Hidden states after every input and the predictions made from them: inputs [B, T, 2 + c]
    /// -> ([B, T, hidden], [B, T, 2]).
    pub fn forward(&self, inputs: &Tensor) -> (Tensor, Tensor) {
        let (hidden, _) = self.gru.seq(inputs);
        let prediction = self.head.forward(&hidden);
        (hidden, prediction)
    }

    /// As [`forward`](Self::forward), from given initial states [1, B, hidden].
    pub fn forward_from(&self, inputs: &Tensor, initial: &Tensor) -> (Tensor, Tensor) {
        let (hidden, _) = self
            .gru
            .seq_init(inputs, &nn::GRUState(initial.shallow_clone()));
        let prediction = self.head.forward(&hidden);
        (hidden, prediction)
    }
}

/// One recorded episode as tensors for the state model.
#[derive(Debug)]
pub struct SeriesTensors {
    /// [T, 2 + c]: observation and action at each step.
    pub inputs: Tensor,
    /// [T + 1, 2]: observations s_0..s_T.
    pub observations: Tensor,
    /// [T]: target (rad) requested at each step.
    pub targets: Tensor,
    /// [T + 1]: angle (rad) at each step.
    pub angles: Tensor,
}

impl SeriesTensors {
    /// The series of an episode: each step's observation and action, and the observation after
    /// the last one (where the log has no end, its last step is dropped). None with no
    /// transition at all.
    pub fn from_log(log: &EpisodeLog) -> Option<Self> {
        let states = log.states_rad();
        let t = states.len().checked_sub(1).filter(|&t| t > 0)?;
        let channels = log.channels.len();
        let mut observations = Vec::with_capacity(2 * (t + 1));
        let mut angles = Vec::with_capacity(t + 1);
        for &(angle, velocity) in &states {
            observations.extend([features::angle(angle), features::velocity(velocity)]);
            angles.push(angle as f32);
        }
        let mut inputs = Vec::with_capacity(t * (2 + channels));
        for (k, r) in log.records[..t].iter().enumerate() {
            inputs.extend_from_slice(&observations[2 * k..2 * k + 2]);
            inputs.extend(r.action.iter().map(|&s| features::action(s)));
        }
        let targets: Vec<f32> = log.records[..t]
            .iter()
            .map(|r| r.target_deg.to_radians() as f32)
            .collect();
        Some(Self {
            inputs: Tensor::from_slice(&inputs).view([t as i64, 2 + channels as i64]),
            observations: Tensor::from_slice(&observations).view([t as i64 + 1, 2]),
            targets: Tensor::from_slice(&targets),
            angles: Tensor::from_slice(&angles),
        })
    }

    pub fn steps(&self) -> i64 {
        self.targets.size()[0]
    }
}

/// The hidden states [T, hidden] of every series under the current model (no gradients). Series of
/// equal length run as one batch: the sequential cost is one series', whatever their number.
pub fn hidden_states(model: &StateModel, series: &[SeriesTensors]) -> Vec<Tensor> {
    let mut by_length: std::collections::BTreeMap<i64, Vec<usize>> = Default::default();
    for (i, s) in series.iter().enumerate() {
        by_length.entry(s.steps()).or_default().push(i);
    }
    let mut hidden: Vec<Option<Tensor>> = series.iter().map(|_| None).collect();
    tch::no_grad(|| {
        for indices in by_length.values() {
            let inputs: Vec<Tensor> = indices
                .iter()
                .map(|&i| series[i].inputs.shallow_clone())
                .collect();
            let (h, _) = model.forward(&Tensor::stack(&inputs, 0));
            for (row, &i) in indices.iter().enumerate() {
                hidden[i] = Some(h.get(row as i64));
            }
        }
    });
    hidden.into_iter().flatten().collect()
}

/// Steps per chunk of truncated backpropagation through time: the GRU learns from chunks of
/// 6 s that start from the hidden state the whole series led to, so 1800-step episodes train as a
/// batch of short sequences instead of one long one (30x fewer sequential steps).
pub const CHUNK_STEPS: i64 = 60;

/// Training batch for the state model: every whole chunk of every series, with its start state.
pub struct ChunkBatch {
    inputs: Tensor,
    next: Tensor,
    initial: Tensor,
}

impl ChunkBatch {
    /// Cuts the series into chunks; start states come from the model as it is now.
    pub fn new(model: &StateModel, series: &[SeriesTensors]) -> Self {
        let mut inputs = Vec::new();
        let mut next = Vec::new();
        let mut initial = Vec::new();
        let hidden_all = hidden_states(model, series);
        tch::no_grad(|| {
            for (s, hidden) in series.iter().zip(&hidden_all) {
                let chunks = s.steps() / CHUNK_STEPS;
                for k in 0..chunks {
                    let start = k * CHUNK_STEPS;
                    inputs.push(s.inputs.narrow(0, start, CHUNK_STEPS));
                    next.push(s.observations.narrow(0, start + 1, CHUNK_STEPS));
                    initial.push(if k == 0 {
                        hidden.get(0).zeros_like()
                    } else {
                        hidden.get(start - 1)
                    });
                }
            }
        });
        Self {
            inputs: Tensor::stack(&inputs, 0),
            next: Tensor::stack(&next, 0),
            initial: Tensor::stack(&initial, 0).unsqueeze(0),
        }
    }

    /// Mean squared error of the next-observation predictions, in the scaled units.
    pub fn loss(&self, model: &StateModel) -> Tensor {
        let (_, prediction) = model.forward_from(&self.inputs, &self.initial);
        (prediction - &self.next).square().mean(Kind::Float)
    }

    pub fn chunks(&self) -> i64 {
        self.inputs.size()[0]
    }

    /// The loss on `size` chunks drawn at random (all of them if there are fewer), so a step's
    /// cost does not grow with the number of kept episodes.
    pub fn minibatch_loss(&self, model: &StateModel, size: i64) -> Tensor {
        if self.chunks() <= size {
            return self.loss(model);
        }
        let index =
            Tensor::randperm(self.chunks(), (Kind::Int64, tch::Device::Cpu)).narrow(0, 0, size);
        let (_, prediction) = model.forward_from(
            &self.inputs.index_select(0, &index),
            &self.initial.index_select(1, &index),
        );
        (prediction - self.next.index_select(0, &index))
            .square()
            .mean(Kind::Float)
    }
}

/// The loss of predicting "no change" (next = current): the trivial baseline a useful state model
/// must beat.
pub fn persistence_loss(series: &[SeriesTensors]) -> f64 {
    let losses: Vec<f64> = series
        .iter()
        .map(|s| {
            let now = s.observations.narrow(0, 0, s.steps());
            let next = s.observations.narrow(0, 1, s.steps());
            (next - now).square().mean(Kind::Float).double_value(&[])
        })
        .collect();
    losses.iter().sum::<f64>() / losses.len() as f64
}
