//! The state model's training batch: whole episodes cut into chunks for truncated
//! backpropagation through time, and the two losses (next-state prediction, fatigue).

use tch::{Kind, Tensor};

use super::{SeriesTensors, StateModel, hidden_states};

/// Steps per chunk of truncated backpropagation through time: the GRU learns from chunks of
/// 6 s that start from the hidden state the whole series led to, so 1800-step episodes train as a
/// batch of short sequences instead of one long one (30x fewer sequential steps).
pub const CHUNK_STEPS: i64 = 60;

/// Training batch for the state model: every whole chunk of every series, with its start state
/// and, where its series knows it, the true fatigue.
pub struct ChunkBatch {
    inputs: Tensor,
    next: Tensor,
    initial: Tensor,
    /// [N, CHUNK_STEPS, c]: true fatigue (zeros where unknown).
    fatigue: Tensor,
    /// [N, CHUNK_STEPS, c]: the dose after each step.
    dose: Tensor,
    /// [N, 1, 1]: 1 where the chunk's series knows its fatigue, else 0.
    known: Tensor,
    /// Weight of the fatigue loss (0: prediction only).
    fatigue_weight: f64,
}

/// The two parts of the state model's loss.
pub struct ModelLoss {
    /// Mean squared error of the next-observation predictions (scaled units).
    pub prediction: Tensor,
    /// Mean squared error of the fatigue estimates over the chunks that know their fatigue;
    /// exactly 0 (and no gradient) where none does.
    pub fatigue: Tensor,
}

impl ChunkBatch {
    /// Cuts the series into chunks; start states come from the model as it is now.
    pub fn new(model: &StateModel, series: &[SeriesTensors]) -> Self {
        let mut inputs = Vec::new();
        let mut next = Vec::new();
        let mut initial = Vec::new();
        let mut fatigue = Vec::new();
        let mut dose = Vec::new();
        let mut known = Vec::new();
        let hidden_all = hidden_states(model, series);
        tch::no_grad(|| {
            for (s, hidden) in series.iter().zip(&hidden_all) {
                let chunks = s.steps() / CHUNK_STEPS;
                let channels = s.channels();
                for k in 0..chunks {
                    let start = k * CHUNK_STEPS;
                    inputs.push(s.inputs.narrow(0, start, CHUNK_STEPS));
                    dose.push(s.dose.narrow(0, start, CHUNK_STEPS));
                    next.push(s.observations.narrow(0, start + 1, CHUNK_STEPS));
                    match &s.fatigue {
                        Some(f) => {
                            fatigue.push(f.narrow(0, start, CHUNK_STEPS));
                            known.push(1.0f32);
                        }
                        None => {
                            fatigue.push(Tensor::zeros(
                                [CHUNK_STEPS, channels],
                                (Kind::Float, tch::Device::Cpu),
                            ));
                            known.push(0.0);
                        }
                    }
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
            fatigue: Tensor::stack(&fatigue, 0),
            dose: Tensor::stack(&dose, 0),
            known: Tensor::from_slice(&known).view([-1, 1, 1]),
            fatigue_weight: 0.0,
        }
    }

    /// Trains the fatigue head too: the loss becomes prediction + `weight` x fatigue.
    pub fn with_fatigue_weight(mut self, weight: f64) -> Self {
        self.fatigue_weight = weight;
        self
    }

    /// Both losses over the chunks `index` selects (all with None).
    pub fn losses(&self, model: &StateModel, index: Option<&Tensor>) -> ModelLoss {
        let pick = |t: &Tensor, dim: i64| match index {
            Some(i) => t.index_select(dim, i),
            None => t.shallow_clone(),
        };
        let (hidden, prediction) =
            model.forward_from(&pick(&self.inputs, 0), &pick(&self.initial, 1));
        let prediction = (prediction - pick(&self.next, 0))
            .square()
            .mean(Kind::Float);
        let known = pick(&self.known, 0);
        let cells = known.sum(Kind::Float) * (CHUNK_STEPS * self.fatigue.size()[2]) as f64;
        let estimate = model.fatigue(&hidden, &pick(&self.dose, 0));
        let error = (estimate - pick(&self.fatigue, 0)).square() * &known;
        let fatigue = error.sum(Kind::Float) / cells.clamp_min(1.0);
        ModelLoss {
            prediction,
            fatigue,
        }
    }

    fn total(&self, losses: ModelLoss) -> Tensor {
        if self.fatigue_weight > 0.0 {
            losses.prediction + losses.fatigue * self.fatigue_weight
        } else {
            losses.prediction
        }
    }

    /// The training loss over every chunk: prediction (mean squared error of the next
    /// observation, scaled units) plus the weighted fatigue loss.
    pub fn loss(&self, model: &StateModel) -> Tensor {
        self.total(self.losses(model, None))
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
        self.total(self.losses(model, Some(&index)))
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
