//! The seam between the two worlds: a limb is stimulated for one control period and observed.
//!
//! The simulated patient integrates its model; the real rig (stimulator + IMU) sends the
//! stimulation and waits for the next tick. Controllers, tasks and sessions only see this trait.

use crate::units::{MuscleGroup, Observation};

/// Why a limb could not complete a step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LimbFault {
    #[error("stimulation has {got} channels, the limb has {expected}")]
    ChannelCount { expected: usize, got: usize },
    #[error("{0}")]
    Device(String),
}

pub trait Limb {
    /// Muscle group driven by each stimulation channel, in channel order.
    fn channels(&self) -> &[MuscleGroup];

    /// The newest observation, without stepping.
    fn observe(&self) -> Observation;

    /// Applies `stimulation` (0..1 per channel) for one control period; returns the observation
    /// at its end.
    fn step(&mut self, stimulation: &[f64]) -> Result<Observation, LimbFault>;

    /// Force capacity (1 - fatigue, 0..1) of each channel's muscle group, where it is known
    /// (in simulation).
    fn true_capacity(&self) -> Option<Vec<f64>> {
        None
    }
}
