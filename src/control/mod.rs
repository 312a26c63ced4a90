//! Controllers: observation + target -> stimulation per channel.
pub mod pid;
pub mod rl;

use crate::units::Observation;

pub trait Controller {
    /// Short name for logs and reports.
    fn name(&self) -> &str;

    /// Forgets everything about the previous run.
    fn reset(&mut self);

    /// Stimulation (0..1 per channel) for the coming control period.
    fn act(&mut self, observation: &Observation, target_rad: f64) -> Vec<f64>;
}
