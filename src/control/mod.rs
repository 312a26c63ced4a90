//! Controllers: observation + target -> stimulation per channel.
pub mod pid;
pub mod rl;

use crate::limb::Observation;

/// Which controller to run.
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
    schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// The PID baseline with the tuned gains for the plant.
    #[default]
    Pid,
    /// A GRU + SAC policy (a folder from `stimloop train`).
    Rl,
}

impl ControllerKind {
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Pid => "pid",
            ControllerKind::Rl => "rl",
        }
    }
}

pub trait Controller {
    /// Short name for logs and reports.
    fn name(&self) -> &str;

    /// Forgets everything about the previous run.
    fn reset(&mut self);

    /// Stimulation (0..1 per channel) for the coming control period.
    fn act(&mut self, observation: &Observation, target_rad: f64) -> Vec<f64>;
}
