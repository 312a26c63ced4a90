//! Stimulation-to-excitation recruitment of one electrode channel.
//!
//! A surface electrode recruits motor units in proportion to the charge per pulse (current x pulse
//! width): nothing below a threshold, then a sigmoidal rise, then saturation when every unit it
//! can reach fires. The units it reaches are only part of the muscle (`saturation`, its reach);
//! FES fires that same pool over and over, which is why FES fatigues muscles much faster than
//! voluntary use. The curve differs between patients and placements, so it is part of the
//! simulated patient; the emulated hardware path turns each (current, pulse width) level into
//! excitation through it.

use serde::{Deserialize, Serialize};

/// Recruitment curve: excitation (0..saturation) as a function of charge per pulse (nC = mA x us).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Recruitment {
    /// Charge below which nothing contracts, nC.
    pub threshold_nc: f64,
    /// Charge at the sigmoid's midpoint, nC.
    pub half_nc: f64,
    /// Width of the sigmoid (charge from midpoint to 73 %), nC.
    pub spread_nc: f64,
    /// Excitation when every motor unit the electrode reaches fires (its share of the muscle), 0..1.
    pub saturation: f64,
}

impl Default for Recruitment {
    /// A typical biceps placement: threshold 2 uC (e.g. 10 mA x 200 us), half at 5 uC, full near
    /// 9 uC, reaching a quarter of the muscle.
    fn default() -> Self {
        Self {
            threshold_nc: 2000.0,
            half_nc: 5000.0,
            spread_nc: 1000.0,
            saturation: TYPICAL_REACH,
        }
    }
}

/// Share of a muscle a typical surface electrode reaches.
pub const TYPICAL_REACH: f64 = 0.25;

impl Recruitment {
    /// Excitation for a pulse of `charge_nc`: 0 up to the threshold, continuous and rising after it.
    pub fn excitation(&self, charge_nc: f64) -> f64 {
        if charge_nc <= self.threshold_nc {
            return 0.0;
        }
        let logistic = |q: f64| 1.0 / (1.0 + (-(q - self.half_nc) / self.spread_nc).exp());
        let at_threshold = logistic(self.threshold_nc);
        let rise = (logistic(charge_nc) - at_threshold) / (1.0 - at_threshold);
        (self.saturation * rise).clamp(0.0, 1.0)
    }

    /// Why the curve is unusable, naming the field, or None.
    pub fn problem(&self) -> Option<String> {
        if !(self.threshold_nc >= 0.0 && self.threshold_nc.is_finite()) {
            return Some(format!(
                "threshold_nc must be >= 0, got {}",
                self.threshold_nc
            ));
        }
        if !(self.half_nc > self.threshold_nc && self.half_nc.is_finite()) {
            return Some(format!(
                "half_nc must be above threshold_nc ({}), got {}",
                self.threshold_nc, self.half_nc
            ));
        }
        if !(self.spread_nc > 0.0 && self.spread_nc.is_finite()) {
            return Some(format!("spread_nc must be > 0, got {}", self.spread_nc));
        }
        if !(self.saturation > 0.0 && self.saturation <= 1.0) {
            return Some(format!(
                "saturation must be in (0, 1], got {}",
                self.saturation
            ));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threshold_rise_and_saturation() {
        let r = Recruitment::default();
        assert_eq!(r.excitation(0.0), 0.0);
        assert_eq!(r.excitation(2000.0), 0.0);
        assert!(r.excitation(2100.0) > 0.0 && r.excitation(2100.0) < 0.02);
        assert!((r.excitation(5000.0) - 0.5 * r.saturation).abs() < 0.05 * r.saturation);
        assert!(r.excitation(20_000.0) > 0.99 * r.saturation);
        let mut last = 0.0;
        for q in (2000..20_000).step_by(100) {
            let e = r.excitation(f64::from(q));
            assert!(e >= last);
            last = e;
        }
    }

    #[test]
    fn saturation_caps_excitation() {
        let r = Recruitment {
            saturation: 0.6,
            ..Recruitment::default()
        };
        assert!(r.excitation(1e6) <= 0.6 + 1e-12);
    }

    #[test]
    fn problems_name_the_field() {
        let bad = Recruitment {
            half_nc: 1000.0,
            ..Recruitment::default()
        };
        assert!(bad.problem().is_some_and(|p| p.contains("half_nc")));
        assert!(Recruitment::default().problem().is_none());
    }
}
