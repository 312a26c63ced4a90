//! How finely the gate may deliver between a table's levels (`resolution`), and the pulses that
//! allows on each channel: what the hardware rig checks every pulse against.

use std::ops::RangeInclusive;

use serde::{Deserialize, Serialize};

use super::{Profile, device_current, device_pulse_width};
use crate::units::Intensity;

/// How finely the gate delivers outputs between the table's levels (`resolution`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Resolution {
    /// The nearest level of the table, and its pulse (profiles without the key).
    #[default]
    Levels,
    /// Between two adjacent levels k and k + 1: level k's current with a pulse width in 1 us
    /// steps whose charge is interpolated between the two levels' charges, never outside them.
    PulseWidth,
}

impl Resolution {
    pub fn name(self) -> &'static str {
        match self {
            Resolution::Levels => "levels",
            Resolution::PulseWidth => "pulse-width",
        }
    }
}

impl<'de> Deserialize<'de> for Resolution {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = String::deserialize(deserializer)?;
        match name.as_str() {
            "levels" => Ok(Resolution::Levels),
            "pulse-width" => Ok(Resolution::PulseWidth),
            other => Err(serde::de::Error::custom(format!(
                "resolution: must be \"levels\" or \"pulse-width\", got \"{other}\""
            ))),
        }
    }
}

/// The pulses a channel may receive at one current: `current_ma` with any pulse width in
/// `pulse_width_us` (a single width for a level's own pulse).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AllowedPulses {
    pub current_ma: u8,
    pub pulse_width_us: RangeInclusive<u16>,
}

impl AllowedPulses {
    pub fn contains(&self, pulse: Intensity) -> bool {
        pulse.current_ma == self.current_ma && self.pulse_width_us.contains(&pulse.pulse_width_us)
    }
}

impl Profile {
    /// Every pulse the gate may send on `channel` (besides off), for the rig to check each
    /// pulse against: each level up to `max_level` with its own pulse, and with
    /// `resolution = "pulse-width"` each level below `max_level` with its current and any pulse
    /// width from its own up to (not reaching) the next level's charge, within the limits' and the device's
    /// pulse widths. Empty for a channel the profile does not have.
    pub fn allowed_pulses(&self, channel: usize) -> Vec<AllowedPulses> {
        let l = &self.limits;
        let Some(channel) = self.channels.get(channel) else {
            return Vec::new();
        };
        let table = &channel.levels[..usize::from(l.max_level).min(channel.levels.len())];
        let in_limits = |p: &Intensity| {
            p.current_ma <= l.max_current_ma
                && p.pulse_width_us <= l.max_pulse_width_us
                && device_current(p.current_ma)
                && device_pulse_width(p.pulse_width_us)
        };
        table
            .iter()
            .enumerate()
            .filter(|(_, p)| in_limits(p))
            .map(|(i, p)| {
                let widest = match (self.resolution, table.get(i + 1)) {
                    (Resolution::PulseWidth, Some(next)) if p.current_ma > 0 => {
                        let reach = (next.charge_nc() - 1) / u32::from(p.current_ma);
                        let cap = u32::from(l.max_pulse_width_us.min(500));
                        u16::try_from(reach.min(cap)).unwrap_or(p.pulse_width_us)
                    }
                    _ => p.pulse_width_us,
                };
                AllowedPulses {
                    current_ma: p.current_ma,
                    pulse_width_us: p.pulse_width_us..=widest.max(p.pulse_width_us),
                }
            })
            .collect()
    }
}
