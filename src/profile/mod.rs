//! Patient profiles (`profiles/*.toml`): who the patient is, where the electrodes are, the
//! patient's own table of 20 safe stimulation intensities per channel, the safety limits, and
//! the controller settings. A profile that is invalid is refused with a message naming the field.

use std::ops::RangeInclusive;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::input::{InputError, read_text};
use crate::units::{
    ControllerKind, Intensity, LEVELS, Level, MuscleGroup, PidGains, Plant, device_current_ok,
    device_pulse_width_ok,
};

pub mod diff;
pub mod history;
mod limits;
mod resolution;
pub use limits::SafetyLimits;
pub use resolution::{AllowedPulses, Resolution};

const DEMO_TOML: &str = include_str!("../../profiles/demo.toml");

/// The device's current and pulse-width ranges (one definition, in `units`, which the
/// ScienceMode codec checks too); a level also needs a pulse, so a pulse width of 0 is refused
/// here.
fn device_current(ma: u8) -> bool {
    device_current_ok(ma)
}

fn device_pulse_width(us: u16) -> bool {
    us > 0 && device_pulse_width_ok(us)
}

// Bounds of the profile's settings (inclusive; refusal messages write them `lo..hi`). The
// Patients page's fields use the same constants.

/// Stimulation frequency, Hz: the FES range (fused contractions from about 20 Hz; above 50 Hz
/// the muscle tires faster for no more force). The stimulator's own timing for the channel list
/// is checked when the rig opens (src/hw/rig.rs).
pub const FREQUENCY_HZ: RangeInclusive<f64> = 10.0..=50.0;
/// `limits.max_level`: a level of the table.
pub const MAX_LEVEL: RangeInclusive<u8> = 1..=LEVELS as u8;
/// `limits.max_rise_per_step`, levels per 100 ms step: at least 1 or nothing could start; at
/// most 5, so that one step multiplies charge by at most `MAX_STEP_CHARGE_RATIO`^5 (about 7.6).
pub const MAX_RISE_PER_STEP: RangeInclusive<u8> = 1..=5;
/// `limits.elbow_min_deg` and `elbow_max_deg`, deg: the joint moves 0..130 deg and a sensor
/// reads a little past either end.
pub const ELBOW_DEG: RangeInclusive<f64> = -10.0..=140.0;
/// `limits.max_continuous_stimulation_s`, s: at least the 1 s calibration burst, at most 10 min.
pub const MAX_CONTINUOUS_STIMULATION_S: RangeInclusive<f64> = 1.0..=600.0;
/// `limits.sensor_timeout_ms`, ms: 50 ms is five samples of the elbow sensor (100 Hz); beyond
/// 500 ms the gate would go on stimulating for more than five control steps on a stale angle.
pub const SENSOR_TIMEOUT_MS: RangeInclusive<u32> = 50..=500;
/// `controller.pid` gains (per rad, per rad s, per rad/s): a full-scale output for a 1 deg error
/// is a gain of about 57; beyond 20 the table's levels are all a PID could reach in one step.
pub const PID_GAIN: RangeInclusive<f64> = 0.0..=20.0;
/// `controller.pid.lead_s`, s: how far ahead the PID tracks the target, within what the
/// target's preview reaches (1.5 s, `closed_loop::target::PREVIEW_REACH_S`, whose tests check
/// it: the profile sits below the loop); 0 (the default) is no lead.
pub const PID_LEAD_S: RangeInclusive<f64> = 0.0..=0.6;
/// `limits.max_saturated_s`, s.
pub const MAX_SATURATED_S: RangeInclusive<f64> = 0.5..=60.0;
/// Highest cadence a cycling session allows, rpm.
pub const MAX_CADENCE_RPM: RangeInclusive<f64> = 10.0..=120.0;
/// Longest a stimulated crank may stay stalled, s.
pub const MAX_STALL_S: RangeInclusive<f64> = 1.0..=30.0;

/// Largest charge ratio between adjacent levels of a table: no level more than 50 % stronger
/// than the one below. A level is the smallest change a controller can make, so it must be a
/// modest change in recruitment, and the gate lets a channel rise by `max_rise_per_step` levels
/// per 100 ms step: at the largest rise (5) one step multiplies charge by at most 1.5^5 (about
/// 7.6), at the demo's 3 by 3.4. A table spread over the clinical range (first contraction to
/// full recruitment, 4..10x the charge) steps by about 1.1x (the demo's by 1.04..1.17x); a
/// slipped digit (20 -> 200 us) is 10x. 1.5 is also what a 2 mA current step (the device's
/// resolution) needs from 4 mA up.
pub const MAX_STEP_CHARGE_RATIO: f64 = 1.5;

/// `field: must be within lo..hi unit, got value` when `value` is outside `range` (NaN is).
fn outside<T: PartialOrd + std::fmt::Display>(
    field: &str,
    range: &RangeInclusive<T>,
    unit: &str,
    value: T,
) -> Option<String> {
    (!range.contains(&value)).then(|| {
        format!(
            "{field}: must be within {}..{}{unit}, got {value}",
            range.start(),
            range.end()
        )
    })
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ChannelProfile {
    /// Muscle group this electrode pair stimulates.
    pub group: MuscleGroup,
    /// Stimulator output, 1..8.
    pub stimulator_channel: u8,
    /// Where the electrodes are (free text for the clinician).
    #[serde(default)]
    pub electrodes: String,
    /// Levels 1..=20 in increasing strength: each level's charge above the one below and at
    /// most `MAX_STEP_CHARGE_RATIO` times it; currents even and at most `max_current_ma`, pulse
    /// widths 20..=`max_pulse_width_us`.
    pub levels: Vec<Intensity>,
}

fn default_frequency() -> f64 {
    35.0
}

/// Why a profile was not saved.
#[derive(Debug, thiserror::Error)]
pub enum SaveError {
    #[error("not saved: {0}")]
    Invalid(String),
    /// The history beside the profile does not read (or cannot be written): nothing was saved.
    #[error("not saved: {0}")]
    History(#[from] history::HistoryError),
    /// The profile file on disk does not read, so its history could not keep it: left as it is.
    #[error("not saved: the profile on disk does not read, and is left as it is: {0}")]
    Unreadable(String),
    #[error("{}: cannot write: {source}", path.display())]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// Pseudonymous identifier, also the file name.
    pub id: String,
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub notes: String,
    pub plant: Plant,
    /// Stimulation frequency, Hz: 10..=50, default 35 (the paper's).
    #[serde(default = "default_frequency")]
    pub frequency_hz: f64,
    /// What the gate sends between two levels: `levels` (the nearest level of the table; the
    /// default) or `pulse-width` (the lower level's current, the pulse width interpolated so
    /// that the charge follows the output between the two levels' charges).
    #[serde(default)]
    pub resolution: Resolution,
    pub channels: Vec<ChannelProfile>,
    pub limits: SafetyLimits,
    #[serde(default)]
    pub controller: ControllerSettings,
}

/// How this patient's sessions run (the defaults of `stimloop session` and the app).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSettings {
    /// `pid` or `rl`.
    pub kind: ControllerKind,
    /// Policy folder for `rl` (relative paths are from the working directory).
    pub policy: Option<std::path::PathBuf>,
    /// Episodes per session, their length and the rest between them, s.
    pub episodes: usize,
    pub episode_s: f64,
    pub rest_s: f64,
    /// Fine-tune the learning controller during rests. Off by default: in simulation it does not
    /// yet beat the frozen policy (docs/RL.md).
    pub fine_tune: bool,
    /// PID gains tuned through this profile's table, cap and rise limit (`stimloop tune-pid
    /// --profile`): `kp`, `ki`, `kd` each within 0..=20, `lead_s` within 0..=0.6 s (default 0,
    /// no lead); without them the PID uses the gains tuned on continuous stimulation.
    pub pid: Option<PidGains>,
}

impl ControllerSettings {
    fn problem(&self) -> Option<String> {
        if let Some(g) = self.pid {
            for (name, value) in [("kp", g.kp), ("ki", g.ki), ("kd", g.kd)] {
                if let Some(problem) =
                    outside(&format!("controller.pid.{name}"), &PID_GAIN, "", value)
                {
                    return Some(problem);
                }
            }
            if let Some(problem) = outside("controller.pid.lead_s", &PID_LEAD_S, " s", g.lead_s) {
                return Some(problem);
            }
        }
        if self.kind == ControllerKind::Rl && self.policy.is_none() {
            return Some("controller.policy: the rl controller needs a policy folder".into());
        }
        if self.episodes == 0 {
            return Some("controller.episodes: must be at least 1".into());
        }
        if !(self.episode_s >= 1.0 && self.episode_s.is_finite()) {
            return Some(format!(
                "controller.episode_s: must be at least 1 s, got {}",
                self.episode_s
            ));
        }
        if !(self.rest_s >= 0.0 && self.rest_s.is_finite()) {
            return Some(format!(
                "controller.rest_s: must be >= 0 s, got {}",
                self.rest_s
            ));
        }
        None
    }
}

impl Default for ControllerSettings {
    fn default() -> Self {
        Self {
            kind: ControllerKind::Pid,
            policy: None,
            episodes: 3,
            episode_s: 180.0,
            rest_s: 60.0,
            fine_tune: false,
            pid: None,
        }
    }
}

impl Profile {
    /// What stimulating through this profile means, in a line (policy manifests record it).
    pub fn delivery_summary(&self) -> String {
        let l = &self.limits;
        let resolution = match self.resolution {
            Resolution::Levels => "",
            Resolution::PulseWidth => ", pulse-width resolution",
        };
        format!(
            "profile {}: levels up to {} of {LEVELS}, rise {} per step{resolution}",
            self.id, l.max_level, l.max_rise_per_step
        )
    }

    /// Why the profile is unusable, naming the field, or None.
    pub fn problem(&self) -> Option<String> {
        let l = &self.limits;
        if self.id.trim().is_empty() || self.id.contains(['/', '\\']) {
            return Some("id: must be a non-empty name without slashes".into());
        }
        if let Some(problem) = outside("frequency_hz", &FREQUENCY_HZ, " Hz", self.frequency_hz) {
            return Some(problem);
        }
        let expected = self.plant.channels();
        let groups: Vec<MuscleGroup> = self.channels.iter().map(|c| c.group).collect();
        if groups != expected {
            return Some(format!(
                "channels: the {} needs one channel per group {:?}, found {:?}",
                self.plant, expected, groups
            ));
        }
        if let Some(problem) = l.problem(self.plant) {
            return Some(problem);
        }
        let mut outputs = std::collections::HashSet::new();
        for (c, channel) in self.channels.iter().enumerate() {
            let at = format!("channels[{c}]");
            if !(1..=8).contains(&channel.stimulator_channel)
                || !outputs.insert(channel.stimulator_channel)
            {
                return Some(format!(
                    "{at}.stimulator_channel: must be a distinct output 1..8, got {}",
                    channel.stimulator_channel
                ));
            }
            if channel.levels.len() != LEVELS {
                return Some(format!(
                    "{at}.levels: needs exactly {LEVELS} levels, got {}",
                    channel.levels.len()
                ));
            }
            for (i, level) in channel.levels.iter().enumerate() {
                let at = format!("{at}.levels[{i}] (level {})", i + 1);
                if !level.current_ma.is_multiple_of(2) || level.current_ma > l.max_current_ma {
                    return Some(format!(
                        "{at}.current_ma: must be even and at most limits.max_current_ma ({} mA), got {}",
                        l.max_current_ma, level.current_ma
                    ));
                }
                if !device_pulse_width(level.pulse_width_us)
                    || level.pulse_width_us > l.max_pulse_width_us
                {
                    return Some(format!(
                        "{at}.pulse_width_us: must be within 20..limits.max_pulse_width_us ({} us), got {}",
                        l.max_pulse_width_us, level.pulse_width_us
                    ));
                }
                let Some(previous) = i.checked_sub(1).map(|p| channel.levels[p]) else {
                    continue;
                };
                let (charge, below) = (level.charge_nc(), previous.charge_nc());
                if charge <= below {
                    return Some(format!(
                        "{at}: must be stronger (charge = current x pulse width) than level {i}"
                    ));
                }
                if f64::from(charge) > MAX_STEP_CHARGE_RATIO * f64::from(below) {
                    return Some(format!(
                        "{at}: must be at most {MAX_STEP_CHARGE_RATIO}x the charge of level {i} \
                         ({below} nC), got {charge} nC"
                    ));
                }
            }
        }
        if self.controller.fine_tune && self.plant == Plant::Cycling {
            return Some(
                "controller.fine_tune: not available on the bike yet (the twin that judges each \
                 candidate is an arm's): set it to false"
                    .into(),
            );
        }
        self.controller.problem()
    }

    pub fn from_toml(path: &Path, text: &str) -> Result<Self, InputError> {
        let profile: Self = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].lines().count().max(1));
            match line {
                Some(line) => InputError::line(path, line as u64, e.message().to_owned()),
                None => InputError::file(path, e.message().to_owned()),
            }
        })?;
        match profile.problem() {
            Some(problem) => Err(InputError::file(path, problem)),
            None => Ok(profile),
        }
    }

    /// The shipped demo patient (profiles/demo.toml, built in so the app and the tests always
    /// have one).
    pub fn demo() -> Self {
        Self::from_toml(Path::new("profiles/demo.toml"), DEMO_TOML)
            .expect("the shipped demo profile is valid (tested)")
    }

    pub fn load(path: &Path) -> Result<Self, InputError> {
        Self::from_toml(path, &read_text(path)?)
    }

    /// The profile as TOML, in the layout `from_toml` reads.
    pub fn to_toml(&self) -> String {
        // Plain data with string keys: serialisation cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Writes the profile atomically: a valid profile only, to a temporary file in the same
    /// folder, then renamed over `path`, so a crash mid-save never leaves a half-written profile.
    /// This writes the file alone; a clinician's saves go through [`history::save`], which
    /// records each version beside it.
    pub fn save(&self, path: &Path) -> Result<(), SaveError> {
        if let Some(problem) = self.problem() {
            return Err(SaveError::Invalid(problem));
        }
        let io = |source| SaveError::Io {
            path: path.to_owned(),
            source,
        };
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        let temp = path.with_file_name(format!(".{}.tmp", name.unwrap_or_default()));
        {
            use std::io::Write;
            let mut file = std::fs::File::create(&temp).map_err(io)?;
            file.write_all(self.to_toml().as_bytes()).map_err(io)?;
            file.sync_all().map_err(io)?;
        }
        std::fs::rename(&temp, path).map_err(io)
    }

    /// The intensity of `level` on a channel, capped at the profile's maximum level; None for
    /// off.
    pub fn intensity(&self, channel: usize, level: Level) -> Option<Intensity> {
        let level = level.min(Level::new(self.limits.max_level).unwrap_or(Level::MAX));
        let levels = &self.channels.get(channel)?.levels;
        level.row().and_then(|i| levels.get(i)).copied()
    }
}

#[cfg(test)]
mod tests;
