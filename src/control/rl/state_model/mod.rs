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
//! (simulation); a series without truth (a real episode) trains the prediction only. After
//! training it is refitted alone to the absolute error over whole episodes
//! ([`StateModel::refit_fatigue_head`]). A third, the known-start head, also reads the fatigue
//! the episode started with, where a session knows it ([`StateModel::fatigue_from_start`]).

use tch::nn::{self, Module, OptimizerConfig, RNN};
use tch::{Kind, Tensor};

use super::features::{self, Features};
use super::residual::BaseSeries;
use crate::task::episode::EpisodeLog;
use crate::units::{CONTROL_PERIOD_S, Tracking};

#[derive(Debug)]
pub struct StateModel {
    gru: nn::GRU,
    head: nn::Linear,
    fatigue: FatigueHead,
    /// The fatigue estimate of an episode whose start is known ([`Self::fatigue_from_start`]).
    known_start: FatigueHead,
    hidden_size: i64,
}

/// How the fatigue is read off the hidden state.
#[derive(Debug)]
enum FatigueHead {
    /// A sigmoid of a linear layer of the hidden state.
    Linear(nn::Linear),
    /// A small network of the hidden state and the dose delivered so far ([`dose`]): fatigue
    /// grows with the dose at a rate the patient's response tells, a product a linear layer
    /// cannot form, and a GRU trained on 6 s chunks cannot count minutes of stimulation itself.
    Dose { hidden: nn::Linear, out: nn::Linear },
}

/// A layer that starts at zero (an output layer: an estimate of 0.5): it draws nothing from the
/// random generator, so the networks built after it start as they did before the head existed.
fn zero() -> nn::LinearConfig {
    nn::LinearConfig {
        ws_init: nn::Init::Const(0.0),
        bs_init: Some(nn::Init::Const(0.0)),
        bias: true,
    }
}

impl FatigueHead {
    fn build(path: &nn::Path, hidden_size: i64, channels: i64, dose: bool) -> Self {
        if dose {
            Self::network(path, hidden_size + channels, channels, Default::default())
        } else {
            Self::Linear(nn::linear(path, hidden_size, channels, zero()))
        }
    }

    /// The dose head's shape on `inputs` numbers (the hidden state and what it reads beside it).
    fn network(path: &nn::Path, inputs: i64, channels: i64, hidden: nn::LinearConfig) -> Self {
        Self::Dose {
            hidden: nn::linear(path / "hidden", inputs, DOSE_HEAD_WIDTH, hidden),
            out: nn::linear(path / "out", DOSE_HEAD_WIDTH, channels, zero()),
        }
    }

    /// The head that reads the fatigue at the episode's start beside the hidden state and the
    /// dose. It starts at zero (drawing nothing from the random generator, so the networks
    /// built after it start as before it existed) and gets its weights from
    /// [`StateModel::refit_known_start_head`] only.
    fn known_start(path: &nn::Path, hidden_size: i64, channels: i64) -> Self {
        Self::network(path, hidden_size + 2 * channels, channels, zero())
    }

    fn forward(&self, hidden: &Tensor, dose: &Tensor) -> Tensor {
        match self {
            Self::Linear(head) => head.forward(hidden).sigmoid(),
            Self::Dose { hidden: h, out } => out
                .forward(&h.forward(&Tensor::cat(&[hidden, dose], -1)).tanh())
                .sigmoid(),
        }
    }

    /// Every weight, in a fixed order.
    fn variables(&self) -> Vec<Tensor> {
        let layers: Vec<&nn::Linear> = match self {
            Self::Linear(head) => vec![head],
            Self::Dose { hidden, out } => vec![hidden, out],
        };
        layers
            .into_iter()
            .flat_map(|l| {
                std::iter::once(l.ws.shallow_clone())
                    .chain(l.bs.as_ref().map(Tensor::shallow_clone))
            })
            .collect()
    }
}

fn copy_bias(from: &nn::Linear, to: &nn::Linear) {
    if let (Some(from), Some(to)) = (&from.bs, &to.bs) {
        to.shallow_clone().copy_(from);
    }
}

/// Copies every weight of `from` into `to` (heads of the same shape).
fn copy_weights(from: &FatigueHead, to: &FatigueHead) {
    tch::no_grad(|| {
        for (from, to) in from.variables().into_iter().zip(to.variables()) {
            to.shallow_clone().copy_(&from);
        }
    });
}

/// A head sharing `head`'s tensors (the same weights, not a copy of their values).
fn copy_of(head: &FatigueHead) -> FatigueHead {
    let share = |l: &nn::Linear| nn::Linear {
        ws: l.ws.shallow_clone(),
        bs: l.bs.as_ref().map(Tensor::shallow_clone),
    };
    match head {
        FatigueHead::Linear(l) => FatigueHead::Linear(share(l)),
        FatigueHead::Dose { hidden, out } => FatigueHead::Dose {
            hidden: share(hidden),
            out: share(out),
        },
    }
}

/// Fits `candidate` (its weights in `vs` alone, so the optimiser sees nothing else; starting as
/// a copy of `current`) to the mean absolute error against `truth` from `hidden` and `extra`
/// (what the head reads beside it), and copies its weights into `current` where it ends better.
/// Returns `current`'s error before and the better of the two after.
fn fit_absolute_error(
    vs: &nn::VarStore,
    (current, candidate): (&FatigueHead, FatigueHead),
    hidden: &Tensor,
    extra: &Tensor,
    truth: &Tensor,
    fit: &HeadFit,
) -> Result<(f64, f64), tch::TchError> {
    let error = |head: &FatigueHead, rows: Option<&Tensor>| {
        let pick = |t: &Tensor| rows.map_or_else(|| t.shallow_clone(), |r| t.index_select(0, r));
        (head.forward(&pick(hidden), &pick(extra)) - pick(truth))
            .abs()
            .mean(Kind::Float)
    };
    let before = tch::no_grad(|| error(current, None).double_value(&[]));
    let saved: Vec<Tensor> = candidate.variables().iter().map(Tensor::copy).collect();
    let mut opt = nn::Adam::default().build(vs, fit.learning_rate)?;
    let rows = truth.size()[0];
    for _ in 0..fit.steps {
        let pick = Tensor::randint(rows, [fit.batch.min(rows)], (Kind::Int64, tch::Device::Cpu));
        opt.backward_step(&error(&candidate, Some(&pick)));
    }
    let after = tch::no_grad(|| error(&candidate, None).double_value(&[]));
    if after < before {
        copy_weights(&candidate, current);
    } else {
        // `current` may share the candidate's tensors (a head fitted from its own start).
        tch::no_grad(|| {
            for (t, s) in candidate.variables().into_iter().zip(&saved) {
                t.shallow_clone().copy_(s);
            }
        });
    }
    Ok((before, after.min(before)))
}

/// How the fatigue head is refitted ([`StateModel::refit_fatigue_head`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadFit {
    pub steps: usize,
    /// Rows (steps of episodes) per update.
    pub batch: i64,
    pub learning_rate: f64,
}

impl Default for HeadFit {
    fn default() -> Self {
        Self {
            steps: 3000,
            batch: 4096,
            learning_rate: 1e-3,
        }
    }
}

/// Width of the dose head's hidden layer.
const DOSE_HEAD_WIDTH: i64 = 32;

/// Seconds of full stimulation per unit of dose.
pub const DOSE_SCALE_S: f64 = 60.0;

/// The dose after each step of a series of stimulation sent (0..1 per channel, one row per
/// control period): the running sum of stimulation x time over [`DOSE_SCALE_S`], per channel.
pub fn dose(sent: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut total = vec![0.0; sent.first().map_or(0, Vec::len)];
    sent.iter()
        .map(|row| {
            for (t, s) in total.iter_mut().zip(row) {
                *t += s * CONTROL_PERIOD_S / DOSE_SCALE_S;
            }
            total.clone()
        })
        .collect()
}

/// Variable-name prefix of the fatigue head in `state_model.safetensors` (policies saved before
/// it existed lack it).
pub const FATIGUE_HEAD: &str = "fatigue.";

/// Variable-name prefix of the known-start head (policies saved before it existed lack it).
pub const KNOWN_START_HEAD: &str = "fatigue.known_start.";

impl StateModel {
    /// A model of samples of `state_size` numbers ([`Features::state_size`]) and `channels`,
    /// with the linear fatigue head.
    pub fn new(path: &nn::Path, state_size: i64, channels: i64, hidden_size: i64) -> Self {
        Self::build(path, state_size, channels, hidden_size, false)
    }

    /// The same with the fatigue head that also reads the dose.
    pub fn with_dose_head(
        path: &nn::Path,
        state_size: i64,
        channels: i64,
        hidden_size: i64,
    ) -> Self {
        Self::build(path, state_size, channels, hidden_size, true)
    }

    fn build(
        path: &nn::Path,
        state_size: i64,
        channels: i64,
        hidden_size: i64,
        dose: bool,
    ) -> Self {
        let gru = nn::gru(
            path / "gru",
            state_size + channels,
            hidden_size,
            Default::default(),
        );
        let head = nn::linear(path / "head", hidden_size, state_size, Default::default());
        let fatigue = FatigueHead::build(&(path / "fatigue"), hidden_size, channels, dose);
        let known_start =
            FatigueHead::known_start(&(path / "fatigue" / "known_start"), hidden_size, channels);
        Self {
            gru,
            head,
            fatigue,
            known_start,
            hidden_size,
        }
    }

    /// Estimated fatigue per channel (0..1) from hidden states [..., hidden] and the dose so far
    /// [..., channels] (which the linear head does not read) -> [..., channels].
    pub fn fatigue(&self, hidden: &Tensor, dose: &Tensor) -> Tensor {
        self.fatigue.forward(hidden, dose)
    }

    /// The estimate of an episode whose start is known: as [`Self::fatigue`], reading also
    /// `start` ([..., channels]), the fatigue each channel started the episode with (0 for a
    /// rested patient; the last episode's estimate less the rest's recovery after it).
    pub fn fatigue_from_start(&self, hidden: &Tensor, dose: &Tensor, start: &Tensor) -> Tensor {
        self.known_start
            .forward(hidden, &Tensor::cat(&[dose, start], -1))
    }

    /// Refits the fatigue head alone, the GRU as it is, to minimise the mean absolute error of
    /// its estimates against `truth` ([N, c]) from `hidden` ([N, hidden]) and `dose` ([N, c]):
    /// the figure sessions are judged by, on hidden states of whole episodes as sessions make
    /// them (training's joint loss sees 6 s chunks). Returns the error before and after.
    pub fn refit_fatigue_head(
        &self,
        hidden: &Tensor,
        dose: &Tensor,
        truth: &Tensor,
        fit: &HeadFit,
    ) -> Result<(f64, f64), tch::TchError> {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let copy = FatigueHead::build(
            &(vs.root() / "fatigue"),
            self.hidden_size,
            truth.size()[1],
            matches!(self.fatigue, FatigueHead::Dose { .. }),
        );
        copy_weights(&self.fatigue, &copy);
        fit_absolute_error(&vs, (&self.fatigue, copy), hidden, dose, truth, fit)
    }

    /// Fits the known-start head ([`Self::fatigue_from_start`]) to the absolute error on
    /// `start` ([N, c]) beside the rest, as [`Self::refit_fatigue_head`] fits the other. It
    /// starts from the fatigue head as it is, the start unread (so it begins no worse than
    /// that head); a linear fatigue head gives it a random start. Returns the error of that
    /// start and after.
    pub fn refit_known_start_head(
        &self,
        hidden: &Tensor,
        dose: &Tensor,
        start: &Tensor,
        truth: &Tensor,
        fit: &HeadFit,
    ) -> Result<(f64, f64), tch::TchError> {
        let channels = truth.size()[1];
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let copy = FatigueHead::network(
            &vs.root(),
            self.hidden_size + 2 * channels,
            channels,
            Default::default(),
        );
        if let (
            FatigueHead::Dose { hidden: h, out: o },
            FatigueHead::Dose {
                hidden: ch,
                out: co,
            },
        ) = (&self.fatigue, &copy)
        {
            tch::no_grad(|| {
                let mut ws = ch.ws.shallow_clone();
                let _ = ws.zero_();
                ws.narrow(1, 0, self.hidden_size + channels).copy_(&h.ws);
                copy_bias(h, ch);
                co.ws.shallow_clone().copy_(&o.ws);
                copy_bias(o, co);
            });
        }
        let extra = Tensor::cat(&[dose, start], -1);
        // Its own start is what it is measured against: the copy's first weights.
        let (start_error, after) =
            fit_absolute_error(&vs, (&copy, copy_of(&copy)), hidden, &extra, truth, fit)?;
        copy_weights(&copy, &self.known_start);
        Ok((start_error, after))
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
    /// What a residual policy's PID asked along the series (set by the trainer that keeps it).
    pub residual_base: Option<BaseSeries>,
    /// [T, c]: the [`dose`] after each step's stimulation (what the fatigue head reads beside
    /// the hidden state after it).
    pub dose: Tensor,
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
        let sent: Vec<Vec<f64>> = log.records[..t].iter().map(|r| r.delivered()).collect();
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
            residual_base: None,
            dose: Tensor::from_slice(&dose(&sent).concat())
                .to_kind(Kind::Float)
                .view([t as i64, channels as i64]),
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

mod chunks;
#[cfg(test)]
mod tests;

pub use chunks::{CHUNK_STEPS, ChunkBatch, ModelLoss, persistence_loss};
