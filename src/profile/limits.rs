//! What the safety gate enforces for a patient, and why a set of limits is unusable.

use serde::{Deserialize, Serialize};

use super::*;
use crate::units::Tracking;

/// What the safety gate enforces for this patient. Ranges are inclusive and checked on load
/// (`Profile::problem`, bounds above); a field without a default must be in the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SafetyLimits {
    /// Highest level that may be used, 1..=20 (no default).
    pub max_level: u8,
    /// Highest current any level may have, whatever the table says, mA: even, 0..=126, the
    /// stimulator's range (no default).
    pub max_current_ma: u8,
    /// Highest pulse width any level may have, us: 20..=500, the stimulator's range (no
    /// default).
    pub max_pulse_width_us: u16,
    /// Largest rise in level from one 100 ms step to the next, 1..=5 (falls are always
    /// allowed; no default).
    pub max_rise_per_step: u8,
    /// Arm: stimulation stops when the elbow leaves `elbow_min_deg..=elbow_max_deg`, deg: both
    /// within -10..=140, min below max (no default). A cycling profile has no elbow and must
    /// leave them out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elbow_min_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elbow_max_deg: Option<f64>,
    /// Longest uninterrupted stimulation of a channel, s: 1..=600 (no default).
    pub max_continuous_stimulation_s: f64,
    /// Stimulation stops when no fresh sensor sample arrived for this long, ms: 50..=500,
    /// default 300.
    #[serde(default = "default_sensor_timeout")]
    pub sensor_timeout_ms: u32,
    /// Stimulation stops when a channel stays at `max_level`, or above the level below it (with
    /// pulse-width resolution), this long, s: the muscle is not doing what it is asked (electrode
    /// off, skin resistance too high, muscle exhausted).
    /// 0.5..=60, default 5.
    #[serde(default = "default_max_saturated")]
    pub max_saturated_s: f64,
    /// Cycling: stimulation stops when the cadence (either way) exceeds this, rpm: 10..=120,
    /// default 60.
    #[serde(default = "default_max_cadence")]
    pub max_cadence_rpm: f64,
    /// Cycling: stimulation stops when the crank stays stalled (under 2 rpm) while stimulated
    /// this long, s: the legs push against a dead centre or the bike is blocked. 1..=30,
    /// default 3.
    #[serde(default = "default_max_stall")]
    pub max_stall_s: f64,
}

impl SafetyLimits {
    /// The elbow's allowed range, deg (None on the bike, or where the file left it out).
    pub fn elbow_range(&self) -> Option<std::ops::RangeInclusive<f64>> {
        Some(self.elbow_min_deg?..=self.elbow_max_deg?)
    }

    /// Why the elbow fields are unusable for `plant`: required on an arm, absent on the bike.
    fn elbow_problem(&self, plant: Plant) -> Option<String> {
        match (plant.tracking(), self.elbow_min_deg, self.elbow_max_deg) {
            (Tracking::Cadence, None, None) => None,
            (Tracking::Cadence, ..) => Some(
                "limits.elbow_min_deg/elbow_max_deg: a cycling profile has no elbow limits; \
                 remove them (the crank is limited by max_cadence_rpm and max_stall_s)"
                    .into(),
            ),
            (Tracking::ElbowAngle, Some(min), Some(max))
                if ELBOW_DEG.contains(&min) && ELBOW_DEG.contains(&max) && min < max =>
            {
                None
            }
            (Tracking::ElbowAngle, min, max) => {
                let shown = |v: Option<f64>| v.map_or("missing".to_owned(), |v| v.to_string());
                Some(format!(
                    "limits.elbow_min_deg/elbow_max_deg: need {} <= min < max <= {} deg, got {}..{}",
                    ELBOW_DEG.start(),
                    ELBOW_DEG.end(),
                    shown(min),
                    shown(max)
                ))
            }
        }
    }

    /// Why the limits are unusable on their own for `plant` (the table is checked against them
    /// after), naming the field, or None.
    pub(super) fn problem(&self, plant: Plant) -> Option<String> {
        if let Some(problem) = outside("limits.max_level", &MAX_LEVEL, "", self.max_level) {
            return Some(problem);
        }
        if !device_current(self.max_current_ma) {
            return Some(format!(
                "limits.max_current_ma: must be even and at most 126 mA, got {}",
                self.max_current_ma
            ));
        }
        if !device_pulse_width(self.max_pulse_width_us) {
            return Some(format!(
                "limits.max_pulse_width_us: must be within 20..500 us, got {}",
                self.max_pulse_width_us
            ));
        }
        if let Some(problem) = self.elbow_problem(plant) {
            return Some(problem);
        }
        [
            outside(
                "limits.max_rise_per_step",
                &MAX_RISE_PER_STEP,
                " levels per step",
                self.max_rise_per_step,
            ),
            outside(
                "limits.max_continuous_stimulation_s",
                &MAX_CONTINUOUS_STIMULATION_S,
                " s",
                self.max_continuous_stimulation_s,
            ),
            outside(
                "limits.max_saturated_s",
                &MAX_SATURATED_S,
                " s",
                self.max_saturated_s,
            ),
            outside(
                "limits.sensor_timeout_ms",
                &SENSOR_TIMEOUT_MS,
                " ms",
                self.sensor_timeout_ms,
            ),
            outside(
                "limits.max_cadence_rpm",
                &MAX_CADENCE_RPM,
                " rpm",
                self.max_cadence_rpm,
            ),
            outside("limits.max_stall_s", &MAX_STALL_S, " s", self.max_stall_s),
        ]
        .into_iter()
        .flatten()
        .next()
    }
}

fn default_max_saturated() -> f64 {
    5.0
}

fn default_max_cadence() -> f64 {
    60.0
}

fn default_max_stall() -> f64 {
    3.0
}

fn default_sensor_timeout() -> u32 {
    300
}
