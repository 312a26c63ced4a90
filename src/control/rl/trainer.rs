//! Episodic training, as in the paper: run an episode with the current policy, then learn from
//! the raw time series kept so far: state model first, then the replay buffer is rebuilt with
//! the new hidden states (and hindsight copies), then SAC gradient steps.

use std::collections::VecDeque;
use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::nn::{self, OptimizerConfig};

use super::agent::{Agent, PolicyError};
use super::config::RlConfig;
use super::replay::Replay;
use super::residual::BaseSeries;
use super::sac::UpdateStats;
use super::state_model::{CHUNK_STEPS, ChunkBatch, SeriesTensors};
use crate::closed_loop::RigFault;
use crate::closed_loop::episode::simulated_episode;
use crate::model::patient::{PatientParams, PatientSpec, rest_angle};
use crate::model::population::{sample_around, vary_recruitment};
use crate::profile::Profile;
use crate::task::episode::EpisodeLog;
use crate::units::Plant;

/// What one round of learning did.
#[derive(Debug, Clone, Copy, Default)]
pub struct LearnReport {
    /// State-model loss after its updates: prediction (scaled units) + weighted fatigue loss.
    pub model_loss: f64,
    /// Losses and temperature of the last SAC update.
    pub sac: UpdateStats,
    /// Transitions in the rebuilt buffer.
    pub transitions: i64,
    /// Wall-clock seconds spent learning.
    pub learning_s: f64,
}

impl LearnReport {
    /// A round that learnt nothing: no loss, no temperature (NaN, recorded as null), not zeros
    /// that read as a perfect fit.
    pub fn nothing_learnt() -> Self {
        Self {
            model_loss: f64::NAN,
            sac: UpdateStats {
                critic_loss: f64::NAN,
                actor_loss: f64::NAN,
                alpha: f64::NAN,
                smoothness: f64::NAN,
            },
            transitions: 0,
            learning_s: 0.0,
        }
    }
}

/// One training episode: how it went and what was learnt after it.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeReport {
    pub episode: usize,
    pub mean_abs_error_deg: f64,
    pub learn: LearnReport,
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error(transparent)]
    Torch(#[from] tch::TchError),
    #[error(transparent)]
    Rig(#[from] RigFault),
    #[error("delivery: {0}")]
    Delivery(String),
    #[error("patient: {0}")]
    Patient(String),
}

/// One intra-op thread: these networks are small, a second thread gains ~5 %, and OpenMP's
/// spinning threads slow to a crawl when another process (the session, the GUI, a build) takes a
/// core (measured: 10x longer learning rounds).
pub fn use_one_torch_thread() {
    tch::set_num_threads(1);
}

/// Chunks (of 6 s) per state-model step: about four episodes' worth.
const MODEL_BATCH_CHUNKS: i64 = 128;

/// Where the simulated patients of training and rehearsal come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PatientSource {
    /// The training population ([`PatientSpec::sample`]: the arm's, or the bike's cyclists).
    Population,
    /// Patients around one patient's twin ([`sample_around`]).
    Around(PatientParams),
}

/// How fine-tuning learns, where it differs from pre-training (docs/RL.md, "Adaptation").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FineTuning {
    /// Learning rate of the actor, critics and temperature.
    pub learning_rate: f64,
    pub model_learning_rate: f64,
    /// SAC gradient steps and state-model steps per round.
    pub gradient_steps: usize,
    pub model_steps: usize,
    /// Weight of the actor's distance from the policy fine-tuning started from.
    pub anchor_weight: f64,
    /// The temperature of a policy saved before the temperature was kept.
    pub temperature: f64,
}

impl Default for FineTuning {
    fn default() -> Self {
        Self {
            learning_rate: 2e-4,
            model_learning_rate: 5e-4,
            gradient_steps: 400,
            model_steps: 10,
            anchor_weight: 10.0,
            temperature: 0.03,
        }
    }
}

pub struct Trainer {
    agent: Agent,
    model_opt: nn::Optimizer,
    series: VecDeque<SeriesTensors>,
    rng: ChaCha8Rng,
    episodes: usize,
    /// Training patients are stimulated through this profile's levels, as in a session.
    delivery: Option<Profile>,
    patients: PatientSource,
    gradient_steps: usize,
    model_steps: usize,
}

impl Trainer {
    pub fn new(plant: Plant, config: RlConfig, seed: u64) -> Result<Self, TrainError> {
        tch::manual_seed(seed as i64);
        let mut agent = Agent::new(plant, config)?;
        agent.training.seed = seed;
        Self::from_agent(agent, seed)
    }

    /// Continues training a loaded agent (fine-tuning). Every trainer learns on one torch thread
    /// (see [`use_one_torch_thread`]), whoever made it.
    pub fn from_agent(agent: Agent, seed: u64) -> Result<Self, TrainError> {
        use_one_torch_thread();
        let model_opt =
            nn::Adam::default().build(agent.model_vs(), agent.config.model_learning_rate)?;
        Ok(Self {
            episodes: agent.training.episodes,
            gradient_steps: agent.config.gradient_steps,
            model_steps: agent.config.model_steps,
            agent,
            model_opt,
            series: VecDeque::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            delivery: None,
            patients: PatientSource::Population,
        })
    }

    /// Learns from now on as fine-tuning does: lower rates, fewer steps, the actor anchored
    /// where it is now.
    pub fn fine_tune_with(&mut self, settings: &FineTuning) {
        self.agent.sac.set_learning_rate(settings.learning_rate);
        self.model_opt.set_lr(settings.model_learning_rate);
        self.gradient_steps = settings.gradient_steps;
        self.model_steps = settings.model_steps;
        self.agent.sac.anchor_actor_here(settings.anchor_weight);
        if !self.agent.has_saved_temperature() {
            self.agent.sac.set_alpha(settings.temperature);
        }
    }

    /// Draws the simulated patients of later episodes from `source`.
    pub fn sample_patients_from(&mut self, source: PatientSource) {
        self.patients = source;
    }

    /// Personalised pre-training: every training patient is drawn around `twin` (named `name`
    /// in the policy's manifest) instead of from the training population.
    pub fn personalise(&mut self, twin: PatientParams, name: impl Into<String>) {
        self.patients = PatientSource::Around(twin);
        self.agent.training.around_twin = Some(name.into());
    }

    pub fn agent_mut(&mut self) -> &mut Agent {
        &mut self.agent
    }

    /// The profile training stimulates through (None: continuously).
    pub fn delivery(&self) -> Option<&Profile> {
        self.delivery.as_ref()
    }

    /// Stimulates the training patients through `profile`'s levels, ramp and cap (what a
    /// session delivers) instead of continuously.
    pub fn deliver_through(&mut self, profile: Profile) -> Result<(), TrainError> {
        if profile.plant != self.agent.plant {
            return Err(TrainError::Delivery(format!(
                "profile {} is for the {}, training is for the {}",
                profile.id, profile.plant, self.agent.plant
            )));
        }
        self.agent.training.delivery = Some(profile.delivery_summary());
        self.delivery = Some(profile);
        Ok(())
    }

    pub fn agent(&self) -> &Agent {
        &self.agent
    }

    pub fn into_agent(self) -> Agent {
        self.agent
    }

    /// A training episode on a freshly sampled patient with random targets (the paper's setup),
    /// the policy exploring; then learning.
    pub fn run_episode(&mut self) -> Result<EpisodeReport, TrainError> {
        let log = self.simulated_episode()?;
        let episode = self.episodes;
        let learn = self.learn_from(&log)?;
        Ok(EpisodeReport {
            episode,
            mean_abs_error_deg: log.metrics().mae_deg,
            learn,
        })
    }

    /// Keeps `episodes` more simulated episodes (the policy exploring, as in training) without
    /// learning from them yet: fine-tuning on a real patient starts from these, so that one
    /// short real episode does not make up the whole replay (many gradient steps over a single
    /// episode overfit it and worsen the policy).
    pub fn rehearse(&mut self, episodes: usize) -> Result<(), TrainError> {
        for _ in 0..episodes {
            let log = self.simulated_episode()?;
            self.keep(&log);
        }
        Ok(())
    }

    /// Episodes of series kept for learning.
    pub fn kept_episodes(&self) -> usize {
        self.series.len()
    }

    /// One episode on a freshly sampled patient with random targets, the policy exploring.
    fn simulated_episode(&mut self) -> Result<EpisodeLog, TrainError> {
        let plant = self.agent.plant;
        let params = self.draw_patient();
        let trajectory = self
            .agent
            .config
            .training_task
            .trajectory(plant, &mut self.rng);
        let patient = params
            .simulate(plant, rest_angle(plant), true)
            .map_err(TrainError::Patient)?;
        let mut controller = self.agent.controller(true);
        Ok(simulated_episode(
            patient,
            self.delivery.as_ref(),
            &mut controller,
            &trajectory,
        )?)
    }

    /// The next training patient, from the population or around the twin.
    fn draw_patient(&mut self) -> PatientSpec {
        match self.patients {
            PatientSource::Population => {
                let mut patient = PatientSpec::sample(self.agent.plant, &mut self.rng);
                let share = self.agent.config.recruitment_spread;
                if let PatientSpec::Arm(params) = &mut patient
                    && share > 0.0
                {
                    *params = vary_recruitment(*params, share.min(0.9), &mut self.rng);
                }
                if self
                    .rng
                    .random_bool(self.agent.config.fresh_patients.clamp(0.0, 1.0))
                {
                    patient.fresh()
                } else {
                    patient
                }
            }
            PatientSource::Around(twin) => PatientSpec::Arm(sample_around(&twin, &mut self.rng)),
        }
    }

    /// Keeps an episode's series (one the gate stopped at its first step has none).
    fn keep(&mut self, log: &EpisodeLog) {
        let Some(mut series) = SeriesTensors::from_log(log) else {
            return;
        };
        if let Some(gains) = self.agent.config.residual_on {
            series.residual_base = Some(BaseSeries::of(gains, log, series.steps() as usize));
        }
        self.series.push_back(series);
        while self.series.len() > self.agent.config.kept_episodes {
            self.series.pop_front();
        }
    }

    /// Learns from one more recorded episode (simulated or real).
    pub fn learn_from(&mut self, log: &EpisodeLog) -> Result<LearnReport, TrainError> {
        let start = Instant::now();
        let config = self.agent.config.clone();
        self.keep(log);
        let model_loss = self.train_state_model(self.model_steps);
        let model_s = start.elapsed().as_secs_f64();
        let replay = Replay::build(&self.agent.model, self.series.make_contiguous(), &config);
        let replay_s = start.elapsed().as_secs_f64() - model_s;
        let mut sac = UpdateStats::default();
        for _ in 0..self.gradient_steps {
            sac = self.agent.sac.update(&replay.sample(config.batch_size));
        }
        tracing::info!(
            model_s,
            replay_s,
            sac_s = start.elapsed().as_secs_f64() - model_s - replay_s,
            "learning time"
        );
        self.episodes += 1;
        let learning_s = start.elapsed().as_secs_f64();
        self.agent.training.episodes = self.episodes;
        self.agent.training.learning_s += learning_s;
        Ok(LearnReport {
            model_loss,
            sac: UpdateStats {
                alpha: self.agent.sac.alpha(),
                ..sac
            },
            transitions: replay.len(),
            learning_s,
        })
    }

    /// Supervised steps of the state model over all kept series (truncated BPTT in chunks): the
    /// next-state prediction and, on series that know their true fatigue, the fatigue head (so
    /// the estimate is refitted whenever the state model changes). Returns the last loss.
    fn train_state_model(&mut self, steps: usize) -> f64 {
        let series = self.series.make_contiguous();
        if series.iter().all(|s| s.steps() < CHUNK_STEPS) {
            return f64::NAN;
        }
        let batch = ChunkBatch::new(&self.agent.model, series)
            .with_fatigue_weight(self.agent.config.fatigue_weight);
        let mut last = f64::NAN;
        for _ in 0..steps {
            let loss = batch.minibatch_loss(&self.agent.model, MODEL_BATCH_CHUNKS);
            self.model_opt.backward_step_clip_norm(&loss, 1.0);
            last = loss.double_value(&[]);
        }
        last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_patients_recruitment_curves_move_only_when_asked() {
        let curves = |share| {
            let config = RlConfig {
                recruitment_spread: share,
                ..RlConfig::default()
            };
            let mut trainer = Trainer::new(Plant::VerticalArm, config, 3).expect("trainer");
            (0..40)
                .map(|_| match trainer.draw_patient() {
                    PatientSpec::Arm(p) => p.biceps.recruitment,
                    PatientSpec::Cyclist(_) => panic!("an arm patient"),
                })
                .collect::<Vec<_>>()
        };
        let typical = crate::model::recruitment::Recruitment::default();
        assert!(
            curves(0.0)
                .iter()
                .all(|r| r.threshold_nc == typical.threshold_nc
                    && r.half_nc == typical.half_nc
                    && r.spread_nc == typical.spread_nc)
        );
        let moved = curves(0.25);
        for r in &moved {
            assert!((1500.0..=2500.0).contains(&r.threshold_nc), "{r:?}");
            let gap = r.half_nc - r.threshold_nc;
            assert!((2250.0..=3750.0).contains(&gap), "{r:?}");
            assert!((750.0..=1250.0).contains(&r.spread_nc), "{r:?}");
        }
        let lowest = moved
            .iter()
            .map(|r| r.threshold_nc)
            .fold(f64::MAX, f64::min);
        let highest = moved.iter().map(|r| r.threshold_nc).fold(0.0, f64::max);
        assert!(lowest < 1700.0 && highest > 2300.0, "{lowest}..{highest}");
    }

    #[test]
    fn personalised_training_draws_every_patient_around_the_twin_and_says_so() {
        let mut trainer =
            Trainer::new(Plant::VerticalArm, RlConfig::default(), 3).expect("trainer");
        let mut twin = PatientParams::typical();
        // Far outside the training population's 0.85..1.15.
        twin.biceps.strength = 2.0;
        trainer.personalise(twin, "p-0042.toml");
        assert_eq!(
            trainer.agent().training.around_twin.as_deref(),
            Some("p-0042.toml")
        );
        for _ in 0..50 {
            let PatientSpec::Arm(p) = trainer.draw_patient() else {
                panic!("an arm patient");
            };
            assert!((1.8..=2.2).contains(&p.biceps.strength), "{p:?}");
        }
    }
}
