//! The temporary replay buffer, rebuilt from raw time series after every state-model update.
//!
//! Transitions are not stored: the agent's observation contains the GRU's hidden state, which
//! changes whenever the GRU learns. So the raw series are kept, and after each GRU update their
//! hidden states are regenerated and joined with the targets into transitions. The agent at step t
//! sees [h_t, s_t, target_t] (h_0 = 0; s the plant's sample, [`super::features::Features`]),
//! and with `target_rate_input` the target's rate of change over the last step, and with
//! `target_preview` the coming targets; the reward is -|target_t - y_{t+1}| for the tracked value
//! y (the angle in rad; the cadence so that 15 rpm weighs as 1.1 rad, the two features' scales),
//! quadratic past `quadratic_beyond_deg` where that is set.
//!
//! Hindsight (after Andrychowicz et al. 2017, as in the paper): every series gets a copy whose
//! target at each step is the value its action actually reached, y_{t+1}, so the buffer always
//! holds examples of actions that hit their target (reward 0, less any stimulation penalties).

use tch::{Kind, Tensor};

use super::config::RlConfig;
use super::features;
use super::residual;
use super::sac::Batch;
use super::state_model::{SeriesTensors, StateModel, hidden_states};
use crate::task::metrics::OVERSHOOT_BAND_DEG;
use crate::units::CONTROL_PERIOD_S;

/// All transitions of the kept series, as [N, ...] tensors.
pub struct Replay {
    observation: Tensor,
    action: Tensor,
    reward: Tensor,
    next_observation: Tensor,
    /// Where the critic's target bootstraps: the observation `n_step` steps on (the next one
    /// with one-step returns).
    bootstrap_observation: Tensor,
}

/// Agent observations for every step 0..=T of a series: [T + 1, observation size], with the
/// target of step t (the last step repeats the last target); with `target_rate_input` its change
/// since step t - 1 per second (0 at the first step, as for a controller just reset); with
/// `target_preview` the targets [`RlConfig::preview_steps`] ahead, the last one where the series ends
/// sooner (as [`crate::closed_loop::Target::along`] gives them for an episode of that length).
pub fn agent_observations(
    hidden: &Tensor,
    series: &SeriesTensors,
    targets_si: &Tensor,
    config: &RlConfig,
) -> Tensor {
    let steps = series.steps();
    let (center, scale) = series.features.tracked_scale();
    let h = Tensor::cat(
        &[hidden.zeros_like().narrow(0, 0, 1), hidden.shallow_clone()],
        0,
    );
    let last = targets_si.narrow(0, steps - 1, 1);
    let targets = Tensor::cat(&[targets_si.shallow_clone(), last], 0);
    let target_features = targets
        .g_sub_scalar(center)
        .g_div_scalar(scale)
        .unsqueeze(-1);
    let mut columns = vec![h, series.observations.shallow_clone(), target_features];
    if config.target_rate_input {
        let previous = Tensor::cat(&[targets.narrow(0, 0, 1), targets.narrow(0, 0, steps)], 0);
        let rate = (&targets - previous) / CONTROL_PERIOD_S;
        columns.push((rate / features::TARGET_RATE_SCALE).tanh().unsqueeze(-1));
    }
    for &p in config.preview_steps() {
        let shift = (p as i64).min(steps);
        let ahead = Tensor::cat(
            &[
                targets.narrow(0, shift, steps + 1 - shift),
                targets.narrow(0, steps, 1).repeat([shift]),
            ],
            0,
        );
        columns.push(((ahead - &targets) / scale).unsqueeze(-1));
    }
    Tensor::cat(&columns, -1)
}

/// Costs of stimulating, per unit of mean stimulation and of its change per step.
#[derive(Debug, Clone, Copy, Default)]
struct Penalties {
    effort: f64,
    chatter: f64,
    co_contraction: f64,
    overshoot: f64,
}

/// Transitions of one series for one choice of targets, [observation, action, return, next
/// observation, bootstrap observation]; on a residual policy, `base` is what its PID asked along
/// them ([T + 1, c]). With `n_step` n the return sums n discounted rewards and bootstraps from
/// the observation n steps on; the last n - 1 steps, with fewer rewards left, give none.
fn transitions(
    hidden: &Tensor,
    series: &SeriesTensors,
    targets_si: &Tensor,
    base: Option<&Tensor>,
    penalties: Penalties,
    config: &RlConfig,
) -> [Tensor; 5] {
    let steps = series.steps();
    let n = config.n_step.clamp(1, steps);
    let rows = steps - n + 1;
    let mut x = agent_observations(hidden, series, targets_si, config);
    let state = series.observations.size()[1];
    // The output sent to the gate, 2s - 1 (what the state model learns from).
    let action = series.inputs.narrow(1, state, series.channels());
    let reached = series.tracked.narrow(0, 1, steps);
    // The error on the target's scale: a radian of elbow angle, or 15 rpm of cadence.
    let scale = series.features.tracked_scale().1 / features::ANGLE_SCALE;
    let mut reward = -tracking_cost(
        &((targets_si - reached).abs() / scale),
        config.quadratic_beyond_deg.to_radians(),
    )
    .unsqueeze(-1);
    if penalties.effort > 0.0 || penalties.chatter > 0.0 {
        // Actions are 2s - 1: stimulation s = (a + 1) / 2, a change of a is twice that of s.
        let stimulation = (&action + 1.0) * 0.5;
        let previous = Tensor::cat(&[action.narrow(0, 0, 1), action.narrow(0, 0, steps - 1)], 0);
        let change = (&action - previous).abs() * 0.5;
        reward = reward
            - stimulation.mean_dim(-1, true, Kind::Float) * penalties.effort
            - change.mean_dim(-1, true, Kind::Float) * penalties.chatter;
    }
    if penalties.co_contraction > 0.0 && series.channels() == 2 {
        let stimulation = (&action + 1.0) * 0.5;
        let both = stimulation
            .narrow(1, 0, 1)
            .minimum(&stimulation.narrow(1, 1, 1));
        reward -= both * penalties.co_contraction;
    }
    if penalties.overshoot > 0.0 {
        reward -= away_past_target(targets_si, &series.tracked) * penalties.overshoot;
    }
    let reward = n_step_returns(&reward, n, config.gamma);
    let Some(base) = base else {
        return [
            x.narrow(0, 0, rows),
            action.narrow(0, 0, rows),
            reward,
            x.narrow(0, 1, rows),
            x.narrow(0, n, rows),
        ];
    };
    // A residual policy sees what its PID asks, and its action is the correction on top.
    x = Tensor::cat(&[x, base * 2.0 - 1.0], -1);
    let output = (&action + 1.0) * 0.5;
    let (correction, exact) = residual::corrections(
        &base.narrow(0, 0, steps),
        &output,
        config.net_drive,
        config.residual_range,
    );
    let keep = exact.narrow(0, 0, rows).nonzero().view([-1]);
    let kept = |t: &Tensor| t.index_select(0, &keep);
    [
        kept(&x.narrow(0, 0, rows)),
        kept(&correction.narrow(0, 0, rows)),
        kept(&reward),
        kept(&x.narrow(0, 1, rows)),
        kept(&x.narrow(0, n, rows)),
    ]
}

/// The n-step returns of per-step rewards [T, 1]: sum over k < n of gamma^k r_{t+k}, for
/// t = 0..=T - n ([T - n + 1, 1]).
fn n_step_returns(reward: &Tensor, n: i64, gamma: f64) -> Tensor {
    if n == 1 {
        return reward.shallow_clone();
    }
    let rows = reward.size()[0] - n + 1;
    (1..n).fold(reward.narrow(0, 0, rows), |sum, k| {
        sum + reward.narrow(0, k, rows) * gamma.powi(k as i32)
    })
}

/// The cost of each scaled absolute error: itself, or past `beyond` (> 0) a reverse Huber,
/// (e^2 + beyond^2) / (2 beyond), which meets it there with the same slope.
fn tracking_cost(error: &Tensor, beyond: f64) -> Tensor {
    if beyond <= 0.0 {
        return error.shallow_clone();
    }
    let quadratic = (error.square() + beyond * beyond) / (2.0 * beyond);
    error.where_self(&error.le(beyond), &quadratic)
}

/// Per step [T, 1]: how far the tracked angle moved away from its target (rad) in steps that
/// end past the overshoot band on the target's far side, 0 elsewhere (approaching, or within
/// the band). The overshoot metric counts these excursions (`task::metrics::overshoots`).
fn away_past_target(targets_si: &Tensor, tracked: &Tensor) -> Tensor {
    let steps = targets_si.size()[0];
    let reached = tracked.narrow(0, 1, steps);
    let error = targets_si - &reached;
    let moved = reached - tracked.narrow(0, 0, steps);
    let away = (-error.sign() * moved).relu();
    let past = error.abs().gt(OVERSHOOT_BAND_DEG.to_radians());
    (away * past).unsqueeze(-1)
}

impl Replay {
    /// A buffer of random transitions of the given sizes (for benchmarks).
    pub fn random(transitions: i64, observation: i64, actions: i64) -> Self {
        let opts = (Kind::Float, tch::Device::Cpu);
        let next_observation = Tensor::randn([transitions, observation], opts);
        Self {
            observation: Tensor::randn([transitions, observation], opts),
            action: Tensor::rand([transitions, actions], opts) * 2.0 - 1.0,
            reward: -Tensor::rand([transitions, 1], opts),
            bootstrap_observation: next_observation.shallow_clone(),
            next_observation,
        }
    }

    /// Regenerates the hidden states of every series with the current state model and builds the
    /// transitions (and, with `config.hindsight`, their hindsight copies) with the config's
    /// observation and reward penalties.
    pub fn build(model: &StateModel, series: &[SeriesTensors], config: &RlConfig) -> Self {
        let penalties = Penalties {
            effort: config.effort_penalty,
            chatter: config.chatter_penalty,
            co_contraction: config.co_contraction_penalty,
            overshoot: config.overshoot_penalty,
        };
        let mut parts: Vec<[Tensor; 5]> = Vec::new();
        let hidden_all = hidden_states(model, series);
        tch::no_grad(|| {
            for (s, hidden) in series.iter().zip(&hidden_all) {
                let base = s.residual_base.as_ref();
                let own = base.map(|b| &b.own);
                parts.push(transitions(hidden, s, &s.targets, own, penalties, config));
                if config.hindsight {
                    let achieved = s.tracked.narrow(0, 1, s.steps());
                    let hindsight = base.map(|b| &b.hindsight);
                    parts.push(transitions(
                        hidden, s, &achieved, hindsight, penalties, config,
                    ));
                }
            }
        });
        let column = |i: usize| {
            Tensor::cat(
                &parts
                    .iter()
                    .map(|p| p[i].shallow_clone())
                    .collect::<Vec<_>>(),
                0,
            )
        };
        Self {
            observation: column(0),
            action: column(1),
            reward: column(2),
            next_observation: column(3),
            bootstrap_observation: column(4),
        }
    }

    /// Agent observations [N, observation size] (for inspection).
    pub fn observations(&self) -> &Tensor {
        &self.observation
    }

    /// Where each transition's critic target bootstraps, [N, observation size] (for inspection).
    pub fn bootstrap_observations(&self) -> &Tensor {
        &self.bootstrap_observation
    }

    /// Rewards [N, 1] (for inspection).
    pub fn rewards(&self) -> &Tensor {
        &self.reward
    }

    /// Actions [N, channels] in -1..1 (for inspection).
    pub fn actions(&self) -> &Tensor {
        &self.action
    }

    pub fn len(&self) -> i64 {
        self.reward.size()[0]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A uniformly sampled minibatch.
    pub fn sample(&self, batch_size: i64) -> Batch {
        let index = Tensor::randint(self.len(), [batch_size], (Kind::Int64, tch::Device::Cpu));
        Batch {
            observation: self.observation.index_select(0, &index),
            action: self.action.index_select(0, &index),
            reward: self.reward.index_select(0, &index),
            next_observation: self.next_observation.index_select(0, &index),
            bootstrap_observation: self.bootstrap_observation.index_select(0, &index),
        }
    }

    /// Mean reward of the buffer (hindsight copies included).
    pub fn mean_reward(&self) -> f64 {
        self.reward.mean(Kind::Float).double_value(&[])
    }
}
