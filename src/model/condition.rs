//! The person's muscle on top of a model's anatomy: strength, fatigue rates, and how much of it
//! the electrode reaches: the simulator's [`MuscleCondition`], and the [`GroupCondition`] of a
//! patient file (one per stimulated group, as the paper samples it).

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use super::fatigue::{ELBOW_RECOVERY_RATE, FatigueRates};
use super::muscle::MIN_ACTIVATION;
use super::recruitment::Recruitment;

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

/// One muscle group's condition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GroupCondition {
    /// Fatigued fraction of motor units at the start, 0..1 (0.3 = 70 % of maximal force left).
    pub initial_fatigue: f64,
    /// Fatigue rate F of the three-compartment model, 1/s.
    pub fatigue_rate: f64,
    /// Recovery rate R, 1/s (default: elbow, Frey-Law 2012).
    #[serde(default = "default_recovery")]
    pub recovery_rate: f64,
    /// 3CC-r: recovery multiplier during rest (default 1: plain 3CC).
    #[serde(default = "default_one")]
    pub rest_recovery_multiplier: f64,
    /// Force scale relative to arm26 (default 1).
    #[serde(default = "default_one")]
    pub strength: f64,
    /// Charge-to-excitation curve of this group's electrode (used on the emulated hardware path).
    #[serde(default)]
    pub recruitment: Recruitment,
}

fn default_recovery() -> f64 {
    ELBOW_RECOVERY_RATE
}

fn default_one() -> f64 {
    1.0
}

impl GroupCondition {
    /// Range of fatigue rates the paper samples from: (half fatigue after 2 min, after 1 min).
    pub fn fatigue_rate_range() -> (f64, f64) {
        static RANGE: std::sync::OnceLock<(f64, f64)> = std::sync::OnceLock::new();
        *RANGE.get_or_init(|| {
            (
                FatigueRates::fatigue_rate_for_half_fatigue_after(120.0, ELBOW_RECOVERY_RATE),
                FatigueRates::fatigue_rate_for_half_fatigue_after(60.0, ELBOW_RECOVERY_RATE),
            )
        })
    }

    /// Draws a condition as the paper does, plus strength and reach.
    pub fn sample(rng: &mut impl Rng) -> Self {
        let (slow, fast) = Self::fatigue_rate_range();
        Self {
            initial_fatigue: rng.random_range(0.0..0.3),
            fatigue_rate: rng.random_range(slow..fast),
            recovery_rate: ELBOW_RECOVERY_RATE,
            rest_recovery_multiplier: 1.0,
            strength: rng.random_range(0.85..1.15),
            recruitment: Recruitment {
                saturation: rng.random_range(0.2..0.35),
                ..Recruitment::default()
            },
        }
    }

    /// A fresh, average muscle group (no initial fatigue, the middle fatigue rate, strength 1).
    pub fn typical() -> Self {
        let (slow, fast) = Self::fatigue_rate_range();
        Self {
            initial_fatigue: 0.0,
            fatigue_rate: 0.5 * (slow + fast),
            recovery_rate: ELBOW_RECOVERY_RATE,
            rest_recovery_multiplier: 1.0,
            strength: 1.0,
            recruitment: Recruitment::default(),
        }
    }

    /// What the simulator needs of this condition (the initial fatigue aside).
    pub fn muscle_condition(&self) -> MuscleCondition {
        MuscleCondition {
            strength: self.strength,
            fatigue_rates: FatigueRates {
                fatigue: self.fatigue_rate,
                recovery: self.recovery_rate,
                rest_recovery_multiplier: self.rest_recovery_multiplier,
            },
            reach: self.recruitment.saturation,
        }
    }

    /// Why this condition is unusable, naming the field under `group`, or None.
    pub fn problem(&self, group: &str) -> Option<String> {
        let field = |name: &str, value: f64, ok: bool, want: &str| {
            (!ok).then(|| format!("{group}.{name} must be {want}, got {value}"))
        };
        field(
            "initial_fatigue",
            self.initial_fatigue,
            (0.0..1.0).contains(&self.initial_fatigue),
            "in 0..1",
        )
        .or_else(|| {
            field(
                "fatigue_rate",
                self.fatigue_rate,
                self.fatigue_rate >= 0.0 && self.fatigue_rate < 1.0,
                "in 0..1 (1/s)",
            )
        })
        .or_else(|| {
            field(
                "recovery_rate",
                self.recovery_rate,
                self.recovery_rate >= 0.0 && self.recovery_rate < 1.0,
                "in 0..1 (1/s)",
            )
        })
        .or_else(|| {
            field(
                "rest_recovery_multiplier",
                self.rest_recovery_multiplier,
                (1.0..=100.0).contains(&self.rest_recovery_multiplier),
                "in 1..100",
            )
        })
        .or_else(|| {
            field(
                "strength",
                self.strength,
                self.strength > 0.0 && self.strength <= 5.0,
                "in (0, 5]",
            )
        })
        .or_else(|| {
            self.recruitment
                .problem()
                .map(|p| format!("{group}.recruitment.{p}"))
        })
    }
}
