//! Control learning unit: Soft Actor-Critic (Haarnoja et al. 2018) with twin critics, target
//! critics and automatic entropy tuning. The squashed Gaussian policy's tanh output a in -1..1
//! maps to stimulation (a + 1) / 2 in 0..1 per channel.

use tch::nn::{self, Module, OptimizerConfig};
use tch::{Kind, Tensor};

use super::config::RlConfig;

const LOG_STD_MIN: f64 = -5.0;
const LOG_STD_MAX: f64 = 2.0;

/// Two hidden ReLU layers; with `layer_norm`, each normalised before its ReLU.
fn mlp(path: &nn::Path, input: i64, width: i64, output: i64, layer_norm: bool) -> nn::Sequential {
    let mut seq = nn::seq();
    for (i, from) in [(1, input), (2, width)] {
        seq = seq.add(nn::linear(
            path / format!("l{i}"),
            from,
            width,
            Default::default(),
        ));
        if layer_norm {
            seq = seq.add(nn::layer_norm(
                path / format!("norm{i}"),
                vec![width],
                Default::default(),
            ));
        }
        seq = seq.add_fn(|x| x.relu());
    }
    seq.add(nn::linear(path / "out", width, output, Default::default()))
}

/// The policy network: observation -> mean and log standard deviation of the pre-squash Gaussian.
#[derive(Debug)]
pub struct Actor {
    body: nn::Sequential,
    actions: i64,
}

impl Actor {
    pub fn new(path: &nn::Path, observation: i64, actions: i64, width: i64) -> Self {
        Self {
            body: mlp(path, observation, width, 2 * actions, false),
            actions,
        }
    }

    fn mean_log_std(&self, x: &Tensor) -> (Tensor, Tensor) {
        let out = self.body.forward(x);
        let mean = out.narrow(-1, 0, self.actions);
        let log_std = out
            .narrow(-1, self.actions, self.actions)
            .clamp(LOG_STD_MIN, LOG_STD_MAX);
        (mean, log_std)
    }

    /// The deterministic action (tanh of the mean), in -1..1.
    pub fn mean_action(&self, x: &Tensor) -> Tensor {
        self.mean_log_std(x).0.tanh()
    }

    /// A sampled action in -1..1 and its log-probability [B, 1] (with the tanh correction).
    pub fn sample(&self, x: &Tensor) -> (Tensor, Tensor) {
        let (mean, log_std) = self.mean_log_std(x);
        let std = log_std.exp();
        let noise = mean.randn_like();
        let u = &mean + &std * &noise;
        let a = u.tanh();
        let log_normal =
            (noise.square() * -0.5 - &log_std - 0.5 * (2.0 * std::f64::consts::PI).ln())
                .sum_dim_intlist(-1, true, Kind::Float);
        let squash = (a.square().neg() + (1.0 + 1e-6))
            .log()
            .sum_dim_intlist(-1, true, Kind::Float);
        (a, log_normal - squash)
    }
}

/// Twin Q networks.
#[derive(Debug)]
struct Critics {
    q1: nn::Sequential,
    q2: nn::Sequential,
}

impl Critics {
    fn new(path: &nn::Path, observation: i64, actions: i64, config: &RlConfig) -> Self {
        let (width, norm) = (config.layer_width, config.critic_layer_norm);
        Self {
            q1: mlp(&(path / "q1"), observation + actions, width, 1, norm),
            q2: mlp(&(path / "q2"), observation + actions, width, 1, norm),
        }
    }

    fn both(&self, x: &Tensor, a: &Tensor) -> (Tensor, Tensor) {
        let xa = Tensor::cat(&[x, a], -1);
        (self.q1.forward(&xa), self.q2.forward(&xa))
    }
}

/// A minibatch of transitions.
pub struct Batch {
    pub observation: Tensor,
    pub action: Tensor,
    pub reward: Tensor,
    pub next_observation: Tensor,
    /// The observation the critic's target bootstraps from (`RlConfig::n_step` steps on).
    pub bootstrap_observation: Tensor,
}

/// Losses and temperature of one update, for progress lines.
#[derive(Debug, Clone, Copy, Default)]
pub struct UpdateStats {
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub alpha: f64,
    /// The actor's weighted smoothness terms (0 when off).
    pub smoothness: f64,
}

pub struct Sac {
    pub actor_vs: nn::VarStore,
    pub actor: Actor,
    critic_vs: nn::VarStore,
    critics: Critics,
    _target_vs: nn::VarStore,
    target: Critics,
    /// (target, source) parameter pairs for the Polyak update, matched by name once.
    target_pairs: Vec<(Tensor, Tensor)>,
    log_alpha: Tensor,
    alpha_store: nn::VarStore,
    actor_opt: nn::Optimizer,
    critic_opt: nn::Optimizer,
    alpha_opt: nn::Optimizer,
    target_entropy: f64,
    /// gamma^n for n-step returns: the discount of the bootstrapped value.
    bootstrap_discount: f64,
    tau: f64,
    temporal_smoothness: f64,
    spatial_smoothness: f64,
    /// Fine-tuning keeps the actor near the policy it started from: (parameter, its value
    /// then) pairs and the weight of their mean squared distance in the actor's loss.
    anchor: Option<(Vec<(Tensor, Tensor)>, f64)>,
}

/// Standard deviation of the state perturbation of the spatial smoothness term (features are
/// of order one).
const SPATIAL_NOISE: f64 = 0.05;

impl Sac {
    pub fn new(observation: i64, actions: i64, config: &RlConfig) -> Result<Self, tch::TchError> {
        let device = tch::Device::Cpu;
        let actor_vs = nn::VarStore::new(device);
        let actor = Actor::new(&actor_vs.root(), observation, actions, config.layer_width);
        let critic_vs = nn::VarStore::new(device);
        let critics = Critics::new(&critic_vs.root(), observation, actions, config);
        let mut target_vs = nn::VarStore::new(device);
        let target = Critics::new(&target_vs.root(), observation, actions, config);
        target_vs.copy(&critic_vs)?;
        target_vs.freeze();
        let sources = critic_vs.variables();
        let target_pairs = target_vs
            .variables()
            .into_iter()
            .filter_map(|(name, t)| sources.get(&name).map(|s| (t, s.shallow_clone())))
            .collect();
        let alpha_vs = nn::VarStore::new(device);
        let log_alpha = alpha_vs
            .root()
            .var("log_alpha", &[1], nn::Init::Const(0.1f64.ln()));
        let lr = config.learning_rate;
        Ok(Self {
            actor_opt: nn::Adam::default().build(&actor_vs, lr)?,
            critic_opt: nn::Adam::default().build(&critic_vs, lr)?,
            alpha_opt: nn::Adam::default().build(&alpha_vs, lr)?,
            actor_vs,
            actor,
            critic_vs,
            critics,
            _target_vs: target_vs,
            target,
            target_pairs,
            log_alpha,
            alpha_store: alpha_vs,
            target_entropy: -(actions as f64),
            bootstrap_discount: config.gamma.powi(config.n_step.max(1) as i32),
            tau: config.tau,
            temporal_smoothness: config.temporal_smoothness,
            spatial_smoothness: config.spatial_smoothness,
            anchor: None,
        })
    }

    /// The temperature's variable store (saved with a policy, so fine-tuning resumes at the
    /// temperature training ended with).
    pub fn alpha_vs(&self) -> &nn::VarStore {
        &self.alpha_store
    }

    pub fn alpha_vs_mut(&mut self) -> &mut nn::VarStore {
        &mut self.alpha_store
    }

    /// Learning rate of the actor, the critics and the temperature from now on.
    pub fn set_learning_rate(&mut self, lr: f64) {
        for opt in [
            &mut self.actor_opt,
            &mut self.critic_opt,
            &mut self.alpha_opt,
        ] {
            opt.set_lr(lr);
        }
    }

    /// From now on the actor's loss adds `weight` x the mean squared distance of its
    /// parameters from their present values (0: no anchor).
    pub fn anchor_actor_here(&mut self, weight: f64) {
        self.anchor = (weight > 0.0).then(|| {
            let pairs = self
                .actor_vs
                .trainable_variables()
                .into_iter()
                .map(|p| {
                    let at = p.detach().copy();
                    (p, at)
                })
                .collect();
            (pairs, weight)
        });
    }

    pub fn critic_vs(&self) -> &nn::VarStore {
        &self.critic_vs
    }

    pub fn critic_vs_mut(&mut self) -> &mut nn::VarStore {
        &mut self.critic_vs
    }

    /// Sets the target critics to the critics (after loading them).
    pub fn sync_target(&mut self) {
        tch::no_grad(|| {
            for (target, source) in &mut self.target_pairs {
                target.copy_(source);
            }
        });
    }

    pub fn alpha(&self) -> f64 {
        self.log_alpha.exp().double_value(&[0])
    }

    pub fn set_alpha(&mut self, alpha: f64) {
        tch::no_grad(|| {
            let _ = self.log_alpha.fill_(alpha.max(1e-6).ln());
        });
    }

    /// One SAC update on a minibatch.
    pub fn update(&mut self, batch: &Batch) -> UpdateStats {
        let alpha = self.log_alpha.exp().detach();
        let target_q = tch::no_grad(|| {
            let (next_action, next_log_prob) = self.actor.sample(&batch.bootstrap_observation);
            let (t1, t2) = self.target.both(&batch.bootstrap_observation, &next_action);
            let soft = t1.minimum(&t2) - &alpha * next_log_prob;
            &batch.reward + self.bootstrap_discount * soft
        });
        let (q1, q2) = self.critics.both(&batch.observation, &batch.action);
        let critic_loss = (&q1 - &target_q).square().mean(Kind::Float)
            + (&q2 - &target_q).square().mean(Kind::Float);
        self.critic_opt.backward_step(&critic_loss);

        let (action, log_prob) = self.actor.sample(&batch.observation);
        let (p1, p2) = self.critics.both(&batch.observation, &action);
        let mut actor_loss = (&alpha * &log_prob - p1.minimum(&p2)).mean(Kind::Float);
        let smoothness = self.smoothness(batch);
        if let Some(term) = &smoothness {
            actor_loss += term;
        }
        if let Some((pairs, weight)) = &self.anchor {
            let mut distance = actor_loss.zeros_like();
            let mut count = 0;
            for (p, at) in pairs {
                distance += (p - at).square().sum(Kind::Float);
                count += p.numel();
            }
            actor_loss += distance * (*weight / count.max(1) as f64);
        }
        self.actor_opt.backward_step(&actor_loss);
        // The actor step left gradients on the critics; the next critic step zeroes them first.

        let alpha_loss =
            -(&self.log_alpha * (log_prob.detach() + self.target_entropy)).mean(Kind::Float);
        self.alpha_opt.backward_step(&alpha_loss);

        tch::no_grad(|| {
            for (target, source) in &mut self.target_pairs {
                let _ = target.lerp_(source, self.tau);
            }
        });
        UpdateStats {
            critic_loss: critic_loss.double_value(&[]),
            actor_loss: actor_loss.double_value(&[]),
            alpha: alpha.double_value(&[0]),
            smoothness: smoothness.map_or(0.0, |t| t.double_value(&[])),
        }
    }

    /// The weighted smoothness terms of the actor (CAPS): its mean action should change little
    /// from one step's state to the next and between nearby states, so the policy itself is
    /// smooth rather than only penalised for chatter after the fact. None when both weights
    /// are 0.
    fn smoothness(&self, batch: &Batch) -> Option<Tensor> {
        if self.temporal_smoothness <= 0.0 && self.spatial_smoothness <= 0.0 {
            return None;
        }
        let now = self.actor.mean_action(&batch.observation);
        let mut term = now.zeros_like().sum(Kind::Float);
        if self.temporal_smoothness > 0.0 {
            let next = self.actor.mean_action(&batch.next_observation);
            term += (&next - &now).square().mean(Kind::Float) * self.temporal_smoothness;
        }
        if self.spatial_smoothness > 0.0 {
            let noise = batch.observation.randn_like() * SPATIAL_NOISE;
            let near = self.actor.mean_action(&(&batch.observation + noise));
            term += (&near - &now).square().mean(Kind::Float) * self.spatial_smoothness;
        }
        Some(term)
    }
}
