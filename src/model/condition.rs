//! The person's muscle on top of a model's anatomy: strength, fatigue rates, and how much of it
//! the electrode reaches.

use super::fatigue::FatigueRates;
use super::muscle::MIN_ACTIVATION;

/// Per-muscle properties of the person on top of the model's anatomy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MuscleCondition {
    /// Force scale relative to the model (1 = the model's strength).
    pub strength: f64,
    pub fatigue_rates: FatigueRates,
    /// Share of the muscle the stimulation reaches (0..1]: fatigue load = activation above the
    /// minimum / reach. 1 = the whole muscle (voluntary-like, as OpenSim's model).
    pub reach: f64,
}

impl MuscleCondition {
    /// The model's own muscle: its strength, no fatigue, all of it reached.
    pub fn of_model() -> Self {
        Self {
            strength: 1.0,
            fatigue_rates: FatigueRates::new(0.0, 0.0),
            reach: 1.0,
        }
    }

    /// Load on the stimulated pool (0..1) for an activation.
    #[inline]
    pub fn pool_load(&self, activation: f64) -> f64 {
        ((activation - MIN_ACTIVATION) / self.reach).clamp(0.0, 1.0)
    }
}
