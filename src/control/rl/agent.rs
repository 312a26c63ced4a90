//! The learning controller: state model (GRU) + SAC agent, its saved form, and its Controller.
//!
//! A saved policy is a directory: `manifest.json` (plant, channels, sizes, training settings,
//! software version), `state_model.safetensors` (with the fatigue head, where the policy has
//! one), `actor.safetensors`, `critics.safetensors` and `temperature.safetensors` (SAC's
//! temperature as training ended; kept so the policy can be fine-tuned later).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor, nn};

use super::config::RlConfig;
use super::features::{self, Features};
use super::residual::{self, BasePid};
use super::sac::Sac;
use super::state_model::{DOSE_SCALE_S, FATIGUE_HEAD, KNOWN_START_HEAD, StateModel};
use crate::closed_loop::{Controller, Target};
use crate::units::{CONTROL_PERIOD_S, MuscleGroup, Observation, Plant};

/// Version of the policy directory layout.
const FORMAT: u32 = 1;

const TEMPERATURE_FILE: &str = "temperature.safetensors";

/// An agent's weights at one moment ([`Agent::snapshot`]): each variable with a copy of it.
pub struct Snapshot(Vec<(Tensor, Tensor)>);

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: not a StimLoop policy manifest: {message}", path.display())]
    Manifest { path: PathBuf, message: String },
    #[error("{}: the policy is for {found}, not {expected}", path.display())]
    Mismatch {
        path: PathBuf,
        expected: String,
        found: String,
    },
    #[error("{}: {source}", path.display())]
    Weights {
        path: PathBuf,
        source: tch::TchError,
    },
    #[error(transparent)]
    Torch(#[from] tch::TchError),
    #[error("residual learning is for a PID of one or two channels; the {0} has more")]
    ResidualOnTheBike(Plant),
}

/// How a policy was trained: written into its manifest.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainingRecord {
    pub episodes: usize,
    pub seed: u64,
    /// Seconds spent learning (between episodes), in total.
    pub learning_s: f64,
    /// How stimulation reached the simulated patients: through a profile's levels and limits
    /// (what sessions deliver), or None for continuous stimulation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delivery: Option<String>,
    /// The twin the training patients were drawn around (its file, personalised pre-training),
    /// or None for the training population.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub around_twin: Option<String>,
    /// How the fatigue head was refitted after training (`fatigue_estimate::refit_head`), or
    /// None: as the joint training left it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fatigue_head_refit: Option<String>,
    /// How the known-start fatigue head was fitted (`fatigue_estimate::refit_head`), or None:
    /// never (the policy estimates no episode from its start).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub known_start_head_fit: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: u32,
    pub plant: Plant,
    pub channels: Vec<MuscleGroup>,
    pub config: RlConfig,
    pub training: TrainingRecord,
    pub software_version: String,
}

pub struct Agent {
    pub plant: Plant,
    pub config: RlConfig,
    pub training: TrainingRecord,
    model_vs: nn::VarStore,
    pub model: StateModel,
    pub sac: Sac,
    /// Whether the state model's fatigue head is trained: false for a policy saved before the
    /// head existed (its weights lack it) or trained with `fatigue_weight` 0.
    fatigue_head: bool,
    saved_temperature: bool,
}

impl Agent {
    pub fn new(plant: Plant, config: RlConfig) -> Result<Self, PolicyError> {
        let channels = plant.channels().len() as i64;
        if config.residual_on.is_some() && channels > 2 {
            return Err(PolicyError::ResidualOnTheBike(plant));
        }
        let state = Features::of(plant.tracking()).state_size() as i64;
        let model_vs = nn::VarStore::new(tch::Device::Cpu);
        let model = if config.fatigue_dose {
            StateModel::with_dose_head(&model_vs.root(), state, channels, config.hidden_size)
        } else {
            StateModel::new(&model_vs.root(), state, channels, config.hidden_size)
        };
        let actions = match config.residual_on {
            Some(_) => residual::corrections_for(channels, config.net_drive),
            None => channels,
        };
        let sac = Sac::new(config.observation_size(state, channels), actions, &config)?;
        let fatigue_head = config.fatigue_weight > 0.0;
        Ok(Self {
            plant,
            config,
            training: TrainingRecord::default(),
            model_vs,
            model,
            sac,
            fatigue_head,
            saved_temperature: false,
        })
    }

    /// Whether the policy estimates fatigue (its state model has a trained fatigue head).
    pub fn has_fatigue_head(&self) -> bool {
        self.fatigue_head
    }

    /// Whether it also estimates the fatigue of an episode whose start is known (its
    /// known-start head was fitted and saved).
    pub fn has_known_start_head(&self) -> bool {
        self.fatigue_head && self.training.known_start_head_fit.is_some()
    }

    pub fn channels(&self) -> &'static [MuscleGroup] {
        self.plant.channels()
    }

    pub fn model_vs(&self) -> &nn::VarStore {
        &self.model_vs
    }

    pub fn manifest(&self) -> Manifest {
        Manifest {
            format: FORMAT,
            plant: self.plant,
            channels: self.channels().to_vec(),
            config: self.config.clone(),
            training: self.training.clone(),
            software_version: env!("CARGO_PKG_VERSION").to_owned(),
        }
    }

    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        std::fs::create_dir_all(dir).map_err(|source| PolicyError::Io {
            path: dir.to_owned(),
            source,
        })?;
        save_weights(&self.sac.actor_vs, &dir.join("actor.safetensors"))?;
        save_weights(self.sac.critic_vs(), &dir.join("critics.safetensors"))?;
        save_weights(self.sac.alpha_vs(), &dir.join(TEMPERATURE_FILE))?;
        self.save_state_model(dir)
    }

    /// Saves the state model and the manifest alone, into a policy directory that holds the
    /// rest: what changes when the fatigue head is refitted (the actor, the critics and the
    /// temperature, or its absence, stay as they were saved).
    pub fn save_state_model(&self, dir: &Path) -> Result<(), PolicyError> {
        save_weights(&self.model_vs, &dir.join("state_model.safetensors"))?;
        let path = dir.join("manifest.json");
        let text = serde_json::to_string_pretty(&self.manifest()).expect("manifest serializes");
        std::fs::write(&path, text + "\n").map_err(|source| PolicyError::Io { path, source })
    }

    /// Loads a policy; `expected` refuses a policy for another plant.
    pub fn load(dir: &Path, expected: Option<Plant>) -> Result<Self, PolicyError> {
        let path = dir.join("manifest.json");
        let text = std::fs::read_to_string(&path).map_err(|source| PolicyError::Io {
            path: path.clone(),
            source,
        })?;
        let manifest: Manifest =
            serde_json::from_str(&text).map_err(|e| PolicyError::Manifest {
                path: path.clone(),
                message: e.to_string(),
            })?;
        if manifest.format != FORMAT {
            return Err(PolicyError::Mismatch {
                path,
                expected: format!("policy format {FORMAT}"),
                found: format!("format {}", manifest.format),
            });
        }
        if let Some(plant) = expected
            && plant != manifest.plant
        {
            return Err(PolicyError::Mismatch {
                path,
                expected: plant.to_string(),
                found: manifest.plant.to_string(),
            });
        }
        if manifest.channels != manifest.plant.channels() {
            return Err(PolicyError::Mismatch {
                path,
                expected: format!("the channels of the {}", manifest.plant),
                found: format!("{:?}", manifest.channels),
            });
        }
        let mut agent = Self::new(manifest.plant, manifest.config)?;
        agent.training = manifest.training;
        let weights = |vs: &mut nn::VarStore, name: &str| {
            let path = dir.join(name);
            vs.load(&path)
                .map_err(|source| PolicyError::Weights { path, source })
        };
        // The fatigue head may be missing (policies saved before it existed): no estimate then.
        let path = dir.join("state_model.safetensors");
        let missing =
            agent
                .model_vs
                .load_partial(&path)
                .map_err(|source| PolicyError::Weights {
                    path: path.clone(),
                    source,
                })?;
        if let Some(name) = missing.iter().find(|n| !n.starts_with(FATIGUE_HEAD)) {
            return Err(PolicyError::Weights {
                path,
                source: tch::TchError::TensorNameNotFound(name.clone(), "the file".into()),
            });
        }
        let (known_start, others): (Vec<&String>, Vec<&String>) = missing
            .iter()
            .partition(|n| n.starts_with(KNOWN_START_HEAD));
        agent.fatigue_head &= others.is_empty();
        if !known_start.is_empty() {
            agent.training.known_start_head_fit = None;
        }
        weights(&mut agent.sac.actor_vs, "actor.safetensors")?;
        weights(agent.sac.critic_vs_mut(), "critics.safetensors")?;
        // Policies saved before the temperature was kept: None, the caller chooses one.
        agent.saved_temperature = dir.join(TEMPERATURE_FILE).exists();
        if agent.saved_temperature {
            weights(agent.sac.alpha_vs_mut(), TEMPERATURE_FILE)?;
        }
        agent.sac.sync_target();
        Ok(agent)
    }

    /// Whether the policy was loaded with the temperature its training ended at (policies saved
    /// before it was kept start at the initial temperature).
    pub fn has_saved_temperature(&self) -> bool {
        self.saved_temperature
    }

    /// A copy of every learnt weight (state model, actor, critics, temperature), to go back to.
    pub fn snapshot(&self) -> Snapshot {
        let stores = [
            &self.model_vs,
            &self.sac.actor_vs,
            self.sac.critic_vs(),
            self.sac.alpha_vs(),
        ];
        Snapshot(
            stores
                .iter()
                .flat_map(|vs| vs.variables().into_values())
                .map(|v| {
                    let copy = v.detach().copy();
                    (v, copy)
                })
                .collect(),
        )
    }

    /// Puts back the weights of `snapshot` (taken of this agent).
    pub fn restore(&mut self, snapshot: &Snapshot) {
        tch::no_grad(|| {
            for (variable, saved) in &snapshot.0 {
                variable.shallow_clone().copy_(saved);
            }
        });
        self.sac.sync_target();
    }

    /// A controller running this policy: the mean action, or sampled actions to explore.
    pub fn controller(&self, explore: bool) -> AgentController<'_> {
        AgentController {
            agent: self,
            state: self.model.zero_state(),
            previous_input: None,
            previous_target: None,
            explore,
            base: self
                .config
                .residual_on
                .map(|gains| BasePid::new(gains, self.channels().len())),
            dose: vec![0.0; self.channels().len()],
            start_fatigue: None,
        }
    }
}

fn save_weights(vs: &nn::VarStore, path: &Path) -> Result<(), PolicyError> {
    vs.save(path).map_err(|source| PolicyError::Weights {
        path: path.to_owned(),
        source,
    })
}

/// Runs an [`Agent`] step by step: feeds the last observation and action to the GRU, then asks
/// the actor for the next stimulation.
pub struct AgentController<'a> {
    agent: &'a Agent,
    state: nn::GRUState,
    previous_input: Option<Vec<f32>>,
    /// The last step's target (rad), for the target's rate of change.
    previous_target: Option<f64>,
    explore: bool,
    /// A residual policy's PID.
    base: Option<BasePid>,
    /// Stimulation sent since the reset ([`state_model::dose`]), per channel.
    dose: Vec<f64>,
    /// The fatigue each channel started the episode with, where it is known (kept across
    /// `reset`: whoever runs the episodes says what each starts from).
    start_fatigue: Option<Vec<f64>>,
}

impl AgentController<'_> {
    /// The GRU's current hidden state.
    pub fn hidden(&self) -> Vec<f32> {
        Vec::<f32>::try_from(&self.state.value().view([-1])).unwrap_or_default()
    }

    /// Stimulation sent since the reset, per channel: the dose the fatigue head reads.
    pub fn dose(&self) -> &[f64] {
        &self.dose
    }

    /// The fatigue head's estimate (0..1 per channel) for the current hidden state: the fatigue
    /// at the observation the last `act` saw. None where the policy has no trained head.
    pub fn estimated_fatigue(&self) -> Option<Vec<f64>> {
        if !self.agent.fatigue_head {
            return None;
        }
        let dose: Vec<f32> = self.dose.iter().map(|&d| d as f32).collect();
        let estimate = tch::no_grad(|| {
            self.agent
                .model
                .fatigue(&self.state.value().view([-1]), &Tensor::from_slice(&dose))
        });
        let estimate = Vec::<f32>::try_from(&estimate.to_kind(Kind::Float)).ok()?;
        Some(estimate.into_iter().map(f64::from).collect())
    }

    /// Says what fatigue each channel starts the next episodes with (None: unknown).
    pub fn know_start(&mut self, start: Option<Vec<f64>>) {
        self.start_fatigue = start.filter(|s| s.len() == self.dose.len());
    }

    /// The known-start head's estimate ([`StateModel::fatigue_from_start`]); None where the
    /// start is unknown or the policy has no such head.
    pub fn estimated_fatigue_from_start(&self) -> Option<Vec<f64>> {
        let start = self.start_fatigue.as_ref()?;
        if !self.agent.has_known_start_head() {
            return None;
        }
        let floats =
            |v: &[f64]| Tensor::from_slice(&v.iter().map(|&x| x as f32).collect::<Vec<_>>());
        let estimate = tch::no_grad(|| {
            self.agent.model.fatigue_from_start(
                &self.state.value().view([-1]),
                &floats(&self.dose),
                &floats(start),
            )
        });
        let estimate = Vec::<f32>::try_from(&estimate.to_kind(Kind::Float)).ok()?;
        Some(estimate.into_iter().map(f64::from).collect())
    }
}

impl Controller for AgentController<'_> {
    fn name(&self) -> &str {
        "rl"
    }

    fn reset(&mut self) {
        self.state = self.agent.model.zero_state();
        self.previous_input = None;
        self.previous_target = None;
        if let Some(base) = &mut self.base {
            base.reset();
        }
        self.dose.fill(0.0);
    }

    fn delivered(&mut self, stimulation: &[f64]) {
        if let Some(base) = &mut self.base {
            base.delivered(stimulation);
        }
        for (d, s) in self.dose.iter_mut().zip(stimulation) {
            *d += s * CONTROL_PERIOD_S / DOSE_SCALE_S;
        }
    }

    fn act(&mut self, observation: &Observation, target: &Target) -> Vec<f64> {
        let now = target.now_rad;
        let features = Features::of(self.agent.plant.tracking());
        tch::no_grad(|| {
            if let Some(input) = self.previous_input.take() {
                let input = Tensor::from_slice(&input).view([1, -1]);
                self.state = self.agent.model.step(&input, &self.state);
            }
            let obs = features.observation(observation);
            let mut seen = obs.clone();
            seen.push(features.target(now));
            if self.agent.config.target_rate_input {
                let previous = self.previous_target.unwrap_or(now);
                seen.push(features::target_rate((now - previous) / CONTROL_PERIOD_S));
            }
            self.previous_target = Some(now);
            let points = self.agent.config.preview_steps().len();
            seen.extend(
                target.ahead_rad[..points]
                    .iter()
                    .map(|&ahead| features.target_ahead(ahead, now)),
            );
            let base = self.base.as_mut().map(|pid| pid.ask(observation, target));
            if let Some(base) = &base {
                seen.extend(base.iter().map(|&b| features::action(b)));
            }
            let x = Tensor::cat(
                &[
                    self.state.value().view([1, -1]),
                    Tensor::from_slice(&seen).view([1, -1]),
                ],
                -1,
            );
            let action = if self.explore {
                self.agent.sac.actor.sample(&x).0
            } else {
                self.agent.sac.actor.mean_action(&x)
            };
            let action: Vec<f64> = Vec::<f32>::try_from(&action.to_kind(Kind::Float).view([-1]))
                .unwrap_or_default()
                .into_iter()
                .map(f64::from)
                .collect();
            let output = match &mut self.base {
                Some(pid) => pid.correct(&action, self.agent.config.residual_range),
                None => action
                    .iter()
                    .map(|&a| ((a + 1.0) / 2.0).clamp(0.0, 1.0))
                    .collect(),
            };
            // The state model learns what was asked of the plant: the output (2s - 1).
            let mut input = obs;
            input.extend(output.iter().map(|&s| features::action(s)));
            self.previous_input = Some(input);
            output
        })
    }
}
