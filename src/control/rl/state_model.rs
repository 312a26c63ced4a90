//! State representation unit: a GRU that learns a hidden muscle state by predicting the next
//! observable state (the arm's angle and velocity; the bike's crank angle as sine and cosine, and
//! cadence: [`Features`]) from the current one and the stimulation applied.
//!
//! Input at step t: [s_t, action_t]; the GRU's output after it is h_{t+1}, from which a linear
//! head predicts s_{t+1} (the paper's Fig. 2b). The agent at
//! step t+1 sees h_{t+1}: everything the GRU has gathered up to the last action, fatigue included.
//!
//! A second head estimates each channel's fatigue (1 - force capacity, 0..1) from the same hidden
//! state: a sigmoid of a linear layer, trained jointly with the prediction where the truth is known
//! (simulation); a series without truth (a real episode) trains the prediction only.

use tch::nn::{self, Module, RNN};
use tch::{Kind, Tensor};

use super::features::{self, Features};
use crate::task::episode::EpisodeLog;
use crate::units::Tracking;

#[derive(Debug)]
pub struct StateModel {
    gru: nn::GRU,
    head: nn::Linear,
    fatigue: nn::Linear,
    hidden_size: i64,
}

/// Variable-name prefix of the fatigue head in `state_model.safetensors` (policies saved before
/// it existed lack it).
pub const FATIGUE_HEAD: &str = "fatigue.";

impl StateModel {
    /// A model of samples of `state_size` numbers ([`Features::state_size`]) and `channels`.
    pub fn new(path: &nn::Path, state_size: i64, channels: i64, hidden_size: i64) -> Self {
        let gru = nn::gru(
            path / "gru",
            state_size + channels,
            hidden_size,
            Default::default(),
        );
        let head = nn::linear(path / "head", hidden_size, state_size, Default::default());
        // Zero start (an estimate of 0.5): draws nothing from the random generator, so the other
        // networks start as they did before the head existed.
        let zero = nn::LinearConfig {
            ws_init: nn::Init::Const(0.0),
            bs_init: Some(nn::Init::Const(0.0)),
            bias: true,
        };
        let fatigue = nn::linear(path / "fatigue", hidden_size, channels, zero);
        Self {
            gru,
            head,
            fatigue,
            hidden_size,
        }
    }

    /// Estimated fatigue per channel (0..1) from hidden states [..., hidden] -> [..., channels].
    pub fn fatigue(&self, hidden: &Tensor) -> Tensor {
        self.fatigue.forward(hidden).sigmoid()
    }

    pub fn hidden_size(&self) -> i64 {
        self.hidden_size
    }

    pub fn zero_state(&self) -> nn::GRUState {
        self.gru.zero_state(1)
    }

    /// One step: input [1, state + channels] -> the next state.
    pub fn step(&self, input: &Tensor, state: &nn::GRUState) -> nn::GRUState {
        self.gru.step(input, state)
    }

    /// Hidden states after every input and the predictions made from them: inputs
    /// [B, T, state + c] -> ([B, T, hidden], [B, T, state]).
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
    /// [T, state + c]: observation and action at each step.
    pub inputs: Tensor,
    /// [T + 1, state]: observations s_0..s_T ([`Features::state`]).
    pub observations: Tensor,
    /// [T]: target (SI: rad, or rad/s of cadence) requested at each step.
    pub targets: Tensor,
    /// [T + 1]: the tracked value (SI: the angle, or the cadence) at each step.
    pub tracked: Tensor,
    /// What the numbers are (the plant's features).
    pub features: Features,
    /// [T, c]: true fatigue after each step's input (at s_{t+1}, what the hidden state after it
    /// estimates), where every step of the episode knows it (simulation); None otherwise.
    pub fatigue: Option<Tensor>,
}

impl SeriesTensors {
    /// The series of an episode: each step's observation and action, and the observation after
    /// the last one (where the log has no end, its last step is dropped). None with no
    /// transition at all.
    pub fn from_log(log: &EpisodeLog) -> Option<Self> {
        let states = log.states_rad();
        let t = states.len().checked_sub(1).filter(|&t| t > 0)?;
        let channels = log.channels.len();
        let features = Features::of(Tracking::of_channels(&log.channels));
        let n = features.state_size();
        let mut observations = Vec::with_capacity(n * (t + 1));
        let mut tracked = Vec::with_capacity(t + 1);
        for &(angle, velocity) in &states {
            observations.extend(features.state(angle, velocity));
            tracked.push(features.tracked(angle, velocity) as f32);
        }
        let mut inputs = Vec::with_capacity(t * (n + channels));
        for (k, r) in log.records[..t].iter().enumerate() {
            inputs.extend_from_slice(&observations[n * k..n * k + n]);
            inputs.extend(r.action.iter().map(|&s| features::action(s)));
        }
        // Recorded in deg (deg/s of cadence): SI as the loop's targets.
        let targets: Vec<f32> = log.records[..t]
            .iter()
            .map(|r| r.target_deg.to_radians() as f32)
            .collect();
        // Fatigue at s_{t+1}: the next record's; after the last record (the end state) the last
        // record's (fatigue changes little in 100 ms).
        let fatigue: Option<Vec<f32>> = (1..=t)
            .map(|k| log.records.get(k).unwrap_or(&log.records[t - 1]))
            .map(|r| {
                r.true_fatigue
                    .as_ref()
                    .filter(|f| f.len() == channels)
                    .map(|f| f.iter().map(|&x| x as f32).collect::<Vec<_>>())
            })
            .collect::<Option<Vec<_>>>()
            .map(|rows| rows.concat());
        Some(Self {
            inputs: Tensor::from_slice(&inputs).view([t as i64, (n + channels) as i64]),
            observations: Tensor::from_slice(&observations).view([t as i64 + 1, n as i64]),
            targets: Tensor::from_slice(&targets),
            tracked: Tensor::from_slice(&tracked),
            features,
            fatigue: fatigue.map(|f| Tensor::from_slice(&f).view([t as i64, channels as i64])),
        })
    }

    pub fn steps(&self) -> i64 {
        self.targets.size()[0]
    }

    /// Stimulation channels of the series.
    pub fn channels(&self) -> i64 {
        self.inputs.size()[1] - self.observations.size()[1]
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

/// Training batch for the state model: every whole chunk of every series, with its start state
/// and, where its series knows it, the true fatigue.
pub struct ChunkBatch {
    inputs: Tensor,
    next: Tensor,
    initial: Tensor,
    /// [N, CHUNK_STEPS, c]: true fatigue (zeros where unknown).
    fatigue: Tensor,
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
        let mut known = Vec::new();
        let hidden_all = hidden_states(model, series);
        tch::no_grad(|| {
            for (s, hidden) in series.iter().zip(&hidden_all) {
                let chunks = s.steps() / CHUNK_STEPS;
                let channels = s.channels();
                for k in 0..chunks {
                    let start = k * CHUNK_STEPS;
                    inputs.push(s.inputs.narrow(0, start, CHUNK_STEPS));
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
        let error = (model.fatigue(&hidden) - pick(&self.fatigue, 0)).square() * &known;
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

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use tch::nn::OptimizerConfig;

    use super::*;
    use crate::closed_loop::episode::simulated_episode;
    use crate::closed_loop::{Controller, Target};
    use crate::model::patient::{PatientParams, SimulatedPatient, rest_angle};
    use crate::task::trajectory::Trajectory;
    use crate::units::{Observation, Plant};

    /// Random stimulation (0.3..1) held for 1 s.
    struct Babble(ChaCha8Rng, f64, usize);

    impl Controller for Babble {
        fn name(&self) -> &str {
            "babble"
        }
        fn reset(&mut self) {}
        fn act(&mut self, _: &Observation, _: &Target) -> Vec<f64> {
            if self.2.is_multiple_of(10) {
                self.1 = self.0.random_range(0.3..1.0);
            }
            self.2 += 1;
            vec![self.1]
        }
    }

    /// A `seconds`-long episode of random stimulation on a sampled patient, fresh at the start
    /// (so that its fatigue is what the stimulation did, which the series shows).
    fn series(seed: u64, seconds: f64) -> SeriesTensors {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = PatientParams::sample(&mut rng);
        params.biceps.initial_fatigue = 0.0;
        let plant = Plant::VerticalArm;
        let patient = SimulatedPatient::new(plant, params, rest_angle(plant), true);
        let trajectory = Trajectory::from_degrees(&[(0.0, 45.0), (seconds, 45.0)]);
        let mut babble = Babble(rng, 0.0, 0);
        let log = simulated_episode(patient, None, &mut babble, &trajectory).expect("simulated");
        SeriesTensors::from_log(&log).expect("a series")
    }

    fn without_truth(s: &SeriesTensors) -> SeriesTensors {
        SeriesTensors {
            inputs: s.inputs.shallow_clone(),
            observations: s.observations.shallow_clone(),
            targets: s.targets.shallow_clone(),
            tracked: s.tracked.shallow_clone(),
            features: s.features,
            fatigue: None,
        }
    }

    fn head_weights(vs: &nn::VarStore) -> Vec<f32> {
        let vars = vs.variables();
        let mut out = Vec::new();
        for name in ["fatigue.weight", "fatigue.bias"] {
            out.extend(Vec::<f32>::try_from(&vars[name].view([-1])).unwrap());
        }
        out
    }

    #[test]
    fn a_series_without_truth_trains_the_prediction_only() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let model = StateModel::new(&vs.root(), 2, 1, 8);
        let known = series(1, 12.0);
        assert_eq!(known.fatigue.as_ref().unwrap().size(), [known.steps(), 1]);
        let real = without_truth(&known);
        // Alone, a series without truth: a fatigue loss of exactly 0, and the head never moves.
        let batch = ChunkBatch::new(&model, std::slice::from_ref(&real)).with_fatigue_weight(1.0);
        assert_eq!(batch.losses(&model, None).fatigue.double_value(&[]), 0.0);
        let before = head_weights(&vs);
        let gru_before = Vec::<f32>::try_from(&vs.variables()["gru.weight_ih_l0"].view([-1]));
        let mut opt = nn::Adam::default().build(&vs, 1e-2).unwrap();
        for _ in 0..5 {
            opt.backward_step(&batch.loss(&model));
        }
        assert_eq!(head_weights(&vs), before, "the fatigue head is untouched");
        let gru_after = Vec::<f32>::try_from(&vs.variables()["gru.weight_ih_l0"].view([-1]));
        assert_ne!(gru_before.unwrap(), gru_after.unwrap(), "the GRU learns");
        // Beside one with truth, it adds nothing to the fatigue loss.
        let mixed = ChunkBatch::new(&model, &[real, series(1, 12.0)]).with_fatigue_weight(1.0);
        let alone = ChunkBatch::new(&model, &[known]).with_fatigue_weight(1.0);
        let (a, b) = (
            mixed.losses(&model, None).fatigue.double_value(&[]),
            alone.losses(&model, None).fatigue.double_value(&[]),
        );
        assert!(a > 0.0 && (a - b).abs() < 1e-7, "{a} vs {b}");
    }

    #[test]
    fn the_fatigue_head_learns_better_than_a_constant() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let model = StateModel::new(&vs.root(), 2, 1, 16);
        let train: Vec<SeriesTensors> = (10..14).map(|s| series(s, 60.0)).collect();
        let test = [series(20, 60.0), series(21, 60.0)];
        let mut opt = nn::Adam::default().build(&vs, 1e-2).unwrap();
        for _ in 0..8 {
            let batch = ChunkBatch::new(&model, &train).with_fatigue_weight(1.0);
            for _ in 0..40 {
                opt.backward_step(&batch.loss(&model));
            }
        }
        let truth = |s: &[SeriesTensors]| {
            Tensor::cat(
                &s.iter()
                    .map(|s| s.fatigue.as_ref().unwrap().shallow_clone())
                    .collect::<Vec<_>>(),
                0,
            )
        };
        // The best constant: the mean fatigue of the training series.
        let constant = truth(&train).mean(Kind::Float);
        let mse = |s: &[SeriesTensors]| {
            let head = ChunkBatch::new(&model, s).losses(&model, None).fatigue;
            let constant = (truth(s) - &constant).square().mean(Kind::Float);
            (head.double_value(&[]), constant.double_value(&[]))
        };
        let (fit, fit_constant) = mse(&train);
        let (held_out, held_out_constant) = mse(&test);
        println!(
            "fatigue MSE: head {fit:.5} (constant {fit_constant:.5}) on the training series, \
             {held_out:.5} ({held_out_constant:.5}) on unseen patients"
        );
        assert!(fit < fit_constant, "{fit} vs {fit_constant}");
        assert!(
            held_out < held_out_constant,
            "{held_out} vs {held_out_constant}"
        );
    }
}
