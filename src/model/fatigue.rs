//! Three-compartment muscle fatigue (Xia & Frey Law 2008), with the 3CC-r rest extension
//! (Looft et al. 2018) as an option.
//!
//! Motor units are active (MA), fatigued (MF) or resting (MR), summing to 1. Under FES the
//! compartments describe the pool of motor units the electrode reaches: the target load is the
//! share of that pool the stimulation drives (1 at full stimulation), and since FES cannot
//! recruit other units in their place, fatigue scales the force: capacity = 1 - MF, effective
//! activation = activation x capacity.

use serde::{Deserialize, Serialize};

/// Rates of the three-compartment model, all per second.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FatigueRates {
    /// F: active -> fatigued, 1/s.
    pub fatigue: f64,
    /// R: fatigued -> resting, 1/s.
    pub recovery: f64,
    /// 3CC-r: R is multiplied by this while the muscle rests (no target load). 1 = plain 3CC.
    #[serde(default = "one")]
    pub rest_recovery_multiplier: f64,
}

fn one() -> f64 {
    1.0
}

/// Gains of the recruitment controller (L_D development, L_R relaxation), 1/s.
const DEVELOPMENT_GAIN: f64 = 10.0;
const RELAXATION_GAIN: f64 = 10.0;

/// Target loads at or below this count as rest for 3CC-r.
const REST_LOAD: f64 = 1e-3;

/// Elbow recovery rate from Frey-Law et al. 2012, 1/s.
pub const ELBOW_RECOVERY_RATE: f64 = 0.00094;

impl FatigueRates {
    pub fn new(fatigue: f64, recovery: f64) -> Self {
        Self {
            fatigue,
            recovery,
            rest_recovery_multiplier: 1.0,
        }
    }

    /// The fatigue rate F that, with recovery rate R, brings a fresh muscle under maximal
    /// stimulation to 50 % fatigue after `seconds` (the paper's way of stating rates).
    pub fn fatigue_rate_for_half_fatigue_after(seconds: f64, recovery: f64) -> f64 {
        let half_after = |f: f64| {
            let mut state = FatigueState::fresh();
            let rates = FatigueRates::new(f, recovery);
            let dt = 0.01;
            let mut t = 0.0;
            while state.fatigued < 0.5 && t < 1e4 {
                state.step(&rates, 1.0, dt);
                t += dt;
            }
            t
        };
        // Time to half fatigue falls as F grows: bisect on log F.
        let (mut lo, mut hi) = (1e-4_f64.ln(), 1.0_f64.ln());
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if half_after(mid.exp()) > seconds {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        (0.5 * (lo + hi)).exp()
    }
}

/// Compartment fractions of one muscle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FatigueState {
    pub active: f64,
    pub fatigued: f64,
    pub resting: f64,
}

impl FatigueState {
    pub fn fresh() -> Self {
        Self::with_fatigue(0.0)
    }

    /// A muscle that starts with `fatigued` (0..1) of its motor units fatigued.
    pub fn with_fatigue(fatigued: f64) -> Self {
        let fatigued = fatigued.clamp(0.0, 1.0);
        Self {
            active: 0.0,
            fatigued,
            resting: 1.0 - fatigued,
        }
    }

    /// Fraction of maximal force the muscle can still produce.
    #[inline]
    pub fn capacity(&self) -> f64 {
        1.0 - self.fatigued
    }

    /// Advances by dt seconds (explicit Euler, fine for dt well under 1 / (L_D + F) = 0.1 s).
    #[inline]
    pub fn step(&mut self, rates: &FatigueRates, target_load: f64, dt: f64) {
        let (ma, mf, mr) = (self.active, self.fatigued, self.resting);
        let c = if ma < target_load {
            DEVELOPMENT_GAIN * (target_load - ma).min(mr)
        } else {
            RELAXATION_GAIN * (target_load - ma)
        };
        let r = if target_load <= REST_LOAD {
            rates.recovery * rates.rest_recovery_multiplier
        } else {
            rates.recovery
        };
        let d_active = c - rates.fatigue * ma;
        let d_fatigued = rates.fatigue * ma - r * mf;
        let active = (ma + dt * d_active).clamp(0.0, 1.0);
        let fatigued = (mf + dt * d_fatigued).clamp(0.0, 1.0 - active);
        *self = Self {
            active,
            fatigued,
            resting: 1.0 - active - fatigued,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compartments_sum_to_one_and_stay_in_range() {
        let rates = FatigueRates::new(0.01, 0.001);
        let mut s = FatigueState::with_fatigue(0.2);
        for i in 0..20_000 {
            let load = if (i / 500) % 2 == 0 { 1.0 } else { 0.0 };
            s.step(&rates, load, 0.005);
            let sum = s.active + s.fatigued + s.resting;
            assert!((sum - 1.0).abs() < 1e-12);
            for v in [s.active, s.fatigued, s.resting] {
                assert!((0.0..=1.0).contains(&v), "{s:?}");
            }
        }
    }

    #[test]
    fn half_fatigue_rates_bracket_the_paper_range() {
        let fast = FatigueRates::fatigue_rate_for_half_fatigue_after(60.0, ELBOW_RECOVERY_RATE);
        let slow = FatigueRates::fatigue_rate_for_half_fatigue_after(120.0, ELBOW_RECOVERY_RATE);
        assert!(fast > slow);
        // Under maximal load MF ~ F/(F+R) (1 - exp(-(F+R) t)) once MA has risen: close to ln 2 / t.
        assert!((fast - 0.0120).abs() < 0.0005, "{fast}");
        assert!((slow - 0.0062).abs() < 0.0005, "{slow}");
        let mut s = FatigueState::fresh();
        let rates = FatigueRates::new(fast, ELBOW_RECOVERY_RATE);
        for _ in 0..6000 {
            s.step(&rates, 1.0, 0.01);
        }
        assert!((s.fatigued - 0.5).abs() < 0.005, "{s:?}");
    }

    #[test]
    fn rest_recovers_faster_with_3ccr() {
        let plain = FatigueRates::new(0.01, 0.002);
        let with_r = FatigueRates {
            rest_recovery_multiplier: 5.0,
            ..plain
        };
        let mut a = FatigueState::with_fatigue(0.4);
        let mut b = a;
        for _ in 0..1000 {
            a.step(&plain, 0.0, 0.01);
            b.step(&with_r, 0.0, 0.01);
        }
        assert!(b.fatigued < a.fatigued && a.fatigued < 0.4);
    }
}
