//! Sizes and learning settings of the GRU + SAC controller. Stored in every policy's manifest.

use serde::{Deserialize, Serialize};

use super::residual::{DEFAULT_RESIDUAL_RANGE, HORIZONTAL_RESIDUAL_RANGE};
use crate::closed_loop::{PREVIEW_STEPS, SHORT_PREVIEW_POINTS};
use crate::task::builtin::TaskName;
use crate::units::{PidGains, Plant};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RlConfig {
    /// GRU hidden size (the paper: 20; below 10 fatigue is not learnt, above 30 learning slows).
    pub hidden_size: i64,
    /// Width of the two hidden layers of the actor and of each critic.
    pub layer_width: i64,
    /// Layer normalisation after each hidden layer of the critics (Ball et al. 2023, RLPD): it
    /// bounds their values' growth, which lets them take many gradient steps per episode.
    pub critic_layer_norm: bool,
    /// Discount per 100 ms step.
    pub gamma: f64,
    /// Polyak factor of the target critics.
    pub tau: f64,
    /// Learning rates of the actor, critics and temperature.
    pub learning_rate: f64,
    /// Learning rate of the state model (GRU and head).
    pub model_learning_rate: f64,
    /// SAC minibatch size.
    pub batch_size: i64,
    /// SAC gradient steps after each episode.
    pub gradient_steps: usize,
    /// State-model gradient steps (one over every kept series each) after each episode.
    pub model_steps: usize,
    /// Episodes of raw time series kept for learning (oldest dropped first).
    pub kept_episodes: usize,
    /// Add a hindsight copy of every series with target := the angle reached.
    pub hindsight: bool,
    /// Reward cost per unit of mean stimulation (0..1), rad-equivalent: effort, hence fatigue and
    /// discomfort. 0 = the paper's reward.
    pub effort_penalty: f64,
    /// Reward cost per unit of mean stimulation change from the previous step: chatter.
    /// (The paper's reward has 0; the default is 0.05, docs/RL.md.)
    pub chatter_penalty: f64,
    /// Weight of the fatigue head's loss (mean squared error of the estimated against the true
    /// fatigue, 0..1 per channel, on series where simulation knows it) beside the next-state
    /// prediction's in the state model's training. 0: the head is not trained and the policy gives
    /// no fatigue estimate. Manifests written before the head existed read the default, but their
    /// weights lack the head: no estimate either.
    pub fatigue_weight: f64,
    /// Targets of the training episodes: the paper's random steps, or mixed steps, ramps and
    /// sinusoids. (Fields from here on default to the paper's setting in older manifests.)
    #[serde(default = "paper_targets")]
    pub training_task: TaskName,
    /// The agent also observes the target's rate of change (over the last step).
    #[serde(default)]
    pub target_rate_input: bool,
    /// Weight of the actor's temporal smoothness term: mean squared change of its mean action
    /// (-1..1) from one step's state to the next (Mysore et al. 2021, CAPS).
    #[serde(default)]
    pub temporal_smoothness: f64,
    /// Weight of the actor's spatial smoothness term: mean squared change of its mean action for
    /// a nearby state (Gaussian noise of 0.05 on every observed feature).
    #[serde(default)]
    pub spatial_smoothness: f64,
    /// The agent also sees the targets of the coming steps ([`PREVIEW_STEPS`] ahead, relative
    /// to the current one): the trajectory is known in advance, so it can move before a step.
    #[serde(default)]
    pub target_preview: bool,
    /// With `target_preview`, the preview also reaches 1.0 and 1.5 s ahead (the oracle's
    /// horizon) instead of 0.6 s. Policies whose manifest predates it read it as off.
    #[serde(default)]
    pub long_preview: bool,
    /// Share of training patients who start rested (no initial fatigue), as a session's first
    /// episode usually does; the others as the population draws them (0..30 %). The fatigue
    /// head learns what a fresh patient looks like only if it meets some.
    #[serde(default)]
    pub fresh_patients: f64,
    /// Residual learning on this PID (`residual.rs`): the policy's output is the PID's plus a
    /// correction of at most `residual_range`, and the agent sees what the PID asks. None: the
    /// policy sets the stimulation itself. Arms only (the PID drives one or two channels).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual_on: Option<PidGains>,
    /// The fatigue head also reads the dose of stimulation sent so far
    /// (`state_model::dose`), through a small network. Off: a linear head of the hidden state.
    #[serde(default)]
    pub fatigue_dose: bool,
    /// Reward cost per unit of co-contraction on a two-channel arm: the stimulation both
    /// antagonists get at once (the smaller of the two), which moves nothing and tires both.
    /// 0 (the default, and what older manifests read): no such cost.
    #[serde(default)]
    pub co_contraction_penalty: f64,
    /// On an arm, training patients' recruitment curves move: threshold, midpoint gap and
    /// spread each scaled within 1 +- this share ([`vary_recruitment`]). 0 (the default, and
    /// what older manifests read): every training patient has the typical curve.
    ///
    /// [`vary_recruitment`]: crate::model::population::vary_recruitment
    #[serde(default)]
    pub recruitment_spread: f64,
    /// On a residual policy of an antagonist pair (the horizontal arm), one correction of the
    /// PID's net drive (biceps minus triceps), split as the PID splits it: the policy cannot
    /// stimulate both muscles at once. Off (what older manifests read): one per channel.
    #[serde(default)]
    pub net_drive: bool,
    /// A residual policy's largest correction per channel (or of a pair's net drive), as a
    /// share of full stimulation. Older manifests read a quarter, what every policy had then.
    #[serde(default = "default_residual_range")]
    pub residual_range: f64,
    /// Reward cost per radian an arm moves away from its target in a step while it is past the
    /// overshoot band (`task::metrics::OVERSHOOT_BAND_DEG`) on the far side: it charges the
    /// momentum that carries the elbow through a target, not the error itself. 0 (the default,
    /// and what older manifests read): no such cost.
    #[serde(default)]
    pub overshoot_penalty: f64,
    /// On an arm, the tracking cost grows with the square of errors beyond this many degrees
    /// (a reverse Huber: |e| up to it, (e^2 + c^2) / 2c past it), as the RMSE weighs them: with
    /// |e| alone, moving early for a coming step costs as much now as it saves later, so the
    /// preview buys nothing. 0 (the default, and what older manifests read): the paper's |e|.
    #[serde(default)]
    pub quadratic_beyond_deg: f64,
    /// Rewards summed per critic target: n-step returns (Sutton and Barto 7.1) bootstrapped n
    /// steps on, which carry a correction's effect back faster than one step at a time. 1 (the
    /// default, and what older manifests read): one-step SAC.
    #[serde(default = "one_step")]
    pub n_step: i64,
}

/// The bike's effort cost: without it the policy brakes with out-of-window muscles and tires
/// the legs (seven times the PID's stimulation, docs/RL.md "Cycling").
pub const CYCLING_EFFORT_PENALTY: f64 = 0.5;

fn paper_targets() -> TaskName {
    TaskName::Random
}

/// The horizontal residual policy's temporal smoothness weight. The term weighs the action
/// (-1..1), and a tenth's range moves the output 2.5 times less per unit of action than a
/// quarter's: the default weight 1 would hold the output 6 times as firmly (docs/RL.md,
/// "Horizontal arm against its fair PID").
pub const HORIZONTAL_TEMPORAL_SMOOTHNESS: f64 = 0.3;

fn one_step() -> i64 {
    1
}

fn default_residual_range() -> f64 {
    DEFAULT_RESIDUAL_RANGE
}

impl Default for RlConfig {
    fn default() -> Self {
        Self {
            hidden_size: 20,
            layer_width: 64,
            critic_layer_norm: false,
            gamma: 0.95,
            tau: 0.005,
            learning_rate: 1e-3,
            model_learning_rate: 3e-3,
            batch_size: 256,
            gradient_steps: 1200,
            model_steps: 40,
            kept_episodes: 50,
            hindsight: true,
            effort_penalty: 0.0,
            chatter_penalty: 0.05,
            training_task: TaskName::Mixed,
            target_rate_input: true,
            temporal_smoothness: 1.0,
            spatial_smoothness: 0.1,
            fatigue_weight: 1.0,
            target_preview: true,
            long_preview: false,
            fresh_patients: 0.5,
            residual_on: None,
            fatigue_dose: true,
            co_contraction_penalty: 0.0,
            recruitment_spread: 0.0,
            net_drive: false,
            residual_range: DEFAULT_RESIDUAL_RANGE,
            overshoot_penalty: 0.0,
            quadratic_beyond_deg: 0.0,
            n_step: 1,
        }
    }
}

impl RlConfig {
    /// The paper's setting: random steps as targets, the paper's observation and reward, no
    /// smoothness terms.
    pub fn paper() -> Self {
        Self {
            chatter_penalty: 0.0,
            training_task: paper_targets(),
            target_rate_input: false,
            temporal_smoothness: 0.0,
            spatial_smoothness: 0.0,
            target_preview: false,
            fresh_patients: 0.0,
            fatigue_dose: false,
            ..Self::default()
        }
    }

    /// The settings with `plant`'s own reward recipe: on the bike the effort cost (0.5) and
    /// random cadence steps as targets, the recipe that beats the pattern PID on unseen cyclists
    /// (docs/RL.md "Cycling"); the arm's are the defaults.
    pub fn recipe_for(self, plant: Plant) -> Self {
        match plant {
            Plant::Cycling => Self {
                effort_penalty: CYCLING_EFFORT_PENALTY,
                training_task: TaskName::Random,
                ..self
            },
            _ => self,
        }
    }

    /// Residual learning on `gains` (a profile's PID) where the plant's PID can carry it, the
    /// arms: what the app's pre-training does (docs/RL.md "Residual learning"). On the
    /// horizontal arm's antagonist pair, one correction of the net drive ([`net_drive`]):
    /// corrected per muscle, the policy buys accuracy by stimulating both at once (4.6 times the
    /// PID's stimulation), and on patients unlike the training ones fights its PID; and a
    /// smaller one ([`HORIZONTAL_RESIDUAL_RANGE`]), held less firmly
    /// ([`HORIZONTAL_TEMPORAL_SMOOTHNESS`]). The bike's policy sets its stimulation itself.
    ///
    /// [`net_drive`]: RlConfig::net_drive
    pub fn residual_on_arms(self, plant: Plant, gains: PidGains) -> Self {
        match plant {
            Plant::Cycling => self,
            _ => Self {
                residual_on: Some(gains),
                net_drive: plant == Plant::HorizontalArm,
                ..match plant {
                    Plant::HorizontalArm => Self {
                        residual_range: HORIZONTAL_RESIDUAL_RANGE,
                        temporal_smoothness: HORIZONTAL_TEMPORAL_SMOOTHNESS,
                        ..self
                    },
                    _ => self,
                }
            },
        }
    }

    /// How many steps ahead each preview point the agent sees lies: none without
    /// `target_preview`, the first [`SHORT_PREVIEW_POINTS`] of [`PREVIEW_STEPS`] without
    /// `long_preview`.
    pub fn preview_steps(&self) -> &'static [usize] {
        match (self.target_preview, self.long_preview) {
            (false, _) => &[],
            (true, false) => &PREVIEW_STEPS[..SHORT_PREVIEW_POINTS],
            (true, true) => &PREVIEW_STEPS,
        }
    }

    /// Size of the agent's observation: hidden state, the sample (`state` numbers,
    /// [`super::features::Features::state_size`]), target (its rate and its preview), and on a
    /// residual policy what its PID asks on each of the `channels`.
    pub fn observation_size(&self, state: i64, channels: i64) -> i64 {
        let preview = self.preview_steps().len() as i64;
        let base = if self.residual_on.is_some() {
            channels
        } else {
            0
        };
        self.hidden_size + state + 1 + i64::from(self.target_rate_input) + preview + base
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_horizontal_arms_pair_is_corrected_by_its_net_drive() {
        let gains = PidGains::tuned(Plant::HorizontalArm);
        let residual = |plant| RlConfig::default().residual_on_arms(plant, gains);
        let horizontal = residual(Plant::HorizontalArm);
        assert_eq!(
            (horizontal.residual_on, horizontal.net_drive),
            (Some(gains), true)
        );
        assert_eq!(
            (horizontal.residual_range, horizontal.temporal_smoothness),
            (HORIZONTAL_RESIDUAL_RANGE, HORIZONTAL_TEMPORAL_SMOOTHNESS)
        );
        let vertical = residual(Plant::VerticalArm);
        assert_eq!(
            (vertical.residual_on, vertical.net_drive),
            (Some(gains), false)
        );
        assert_eq!(
            RlConfig {
                residual_on: None,
                ..vertical
            },
            RlConfig::default(),
            "the vertical arm keeps the default recipe"
        );
        let bike = residual(Plant::Cycling);
        assert_eq!((bike.residual_on, bike.net_drive), (None, false));
        assert!(
            !RlConfig::default().net_drive,
            "older manifests read per-muscle corrections"
        );
        let older: RlConfig = serde_json::from_str(r#"{"net_drive": true}"#).unwrap();
        assert_eq!(
            older.residual_range, DEFAULT_RESIDUAL_RANGE,
            "older manifests read a quarter of full stimulation"
        );
    }
}
