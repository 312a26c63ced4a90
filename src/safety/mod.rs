//! The safety gate: the only way from a controller's output to a stimulator command.
//!
//! Each control step the gate turns the controller's 0..1 outputs into profile levels and
//! enforces, per the patient's profile: the maximum level, the maximum rise per step (falls are
//! always allowed), the elbow-angle range, a sensor that is fresh, calibrated, not faulty, not
//! degraded and not frozen, the longest continuous stimulation per channel, and the emergency
//! stop, which any thread may press. Any stop is latched: every later step is off until the
//! clinician re-arms the gate.
//!
//! The gate's state follows what was delivered: after any time with stimulation off (a rest, a
//! pause, a Stop, a new episode) the caller says so with [`SafetyGate::delivered_off`], and the
//! next pulse ramps from 0 again with fresh continuous-stimulation and saturation timers. Each
//! step's `dt_s` is the time since the previous delivered step (longer when a step was late), so
//! the timers count wall time and the rise limit holds per step actually sent.
//!
//! Stops are events with their reason; limits applied as designed (the rise limit, the
//! max_level cap) are counted ([`Decision::limited`], [`LimitCounts`]), not reported one by one.

mod events;
mod gate;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::profile::SafetyLimits;
use crate::units::{Intensity, LEVELS, Level, Stimulus, device_current_ok, device_pulse_width_ok};

pub use events::{SafetyEvent, StopReason};
pub use gate::{STALL_RPM, SafetyGate};

/// How often limits applied as designed lowered a level: channel-steps, per episode.
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
pub struct LimitCounts {
    /// Lowered by `max_rise_per_step` (the ramp).
    pub rise: u32,
    /// Capped at `max_level`.
    pub max_level: u32,
}

impl LimitCounts {
    pub fn add(&mut self, other: LimitCounts) {
        self.rise += other.rise;
        self.max_level += other.max_level;
    }

    pub fn total(&self) -> u32 {
        self.rise + self.max_level
    }
}

impl std::fmt::Display for LimitCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rise limit {} steps, max level {} steps",
            self.rise, self.max_level
        )
    }
}

/// What one step may send: a stimulus per channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub stimulus: Vec<Stimulus>,
    /// The stop this step caused, if any (a latched gate reports nothing new).
    pub events: Vec<SafetyEvent>,
    /// True from the step the gate stops on: the caller must send Stop.
    pub stopped: bool,
    /// Limits applied as designed on this step.
    pub limited: LimitCounts,
}

/// The latest sensor reading as the gate needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorReading {
    /// The joint's angle (the elbow, or the crank) and its rate.
    pub angle_deg: f64,
    pub velocity_deg_s: f64,
    /// Age of the newest sample, ms.
    pub age_ms: u64,
    /// How long the angle has been bit-identical, ms.
    pub unchanged_ms: u64,
    /// How long every sample has been flagged degraded, ms (0 when the newest is not).
    pub degraded_ms: u64,
    /// The sensor reports CALIBRATED.
    pub calibrated: bool,
    /// The sensor flags a fault of its own.
    pub fault: bool,
    /// The sensor measures the other joint (the elbow for a cycling profile, the crank for an
    /// arm's): its mode does not fit the profile.
    pub wrong_mode: bool,
}

impl SensorReading {
    /// A calibrated, healthy sample `age_ms` old whose angle just changed (the simulated
    /// patient's, and tests').
    pub fn healthy(angle_deg: f64, age_ms: u64) -> Self {
        Self {
            angle_deg,
            velocity_deg_s: 0.0,
            age_ms,
            unchanged_ms: 0,
            degraded_ms: 0,
            calibrated: true,
            fault: false,
            wrong_mode: false,
        }
    }
}

/// Presses the emergency stop from any thread (GUI, signal handler, panic hook).
#[derive(Debug, Clone)]
pub struct EmergencyStop(Arc<AtomicBool>);

impl EmergencyStop {
    /// A stop of its own, not pressed (a gate makes one; the watchdog tests too).
    pub fn new() -> Self {
        Self(Arc::new(AtomicBool::new(false)))
    }

    pub fn press(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    pub fn is_pressed(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }

    fn release(&self) {
        self.0.store(false, Ordering::SeqCst);
    }
}

impl Default for EmergencyStop {
    fn default() -> Self {
        Self::new()
    }
}

/// Which limit lowered a level.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Limit {
    Rise,
    MaxLevel,
}

/// The level the gate lets through for output `u` after `previous` on the same channel: rounded
/// to the table, capped at `max_level`, its rise limited to `max_rise_per_step`; with the limit
/// that lowered it, if one did. Training simulates delivery with this too (what a session sends).
pub fn deliverable_level(u: f64, previous: Level, limits: &SafetyLimits) -> (Level, Option<Limit>) {
    let requested = Level::nearest(u);
    let capped = requested.min(Level::new(limits.max_level).unwrap_or(Level::MAX));
    let ceiling = previous.raised(limits.max_rise_per_step);
    if capped > ceiling {
        (ceiling, Some(Limit::Rise))
    } else if capped < requested {
        (capped, Some(Limit::MaxLevel))
    } else {
        (capped, None)
    }
}

/// What the gate sends for output `u` after the fractional level `previous` (the previous
/// stimulus's [`Stimulus::position`]) on a channel whose table is `table`, with
/// `resolution = "pulse-width"`; with the limit that lowered it, if one did.
///
/// The output asks for the fractional level x = 20 u; the cap (`max_level`, exactly) and the
/// rise limit (`max_rise_per_step` levels above `previous`) apply to x. Below 0.5 is off and
/// 0.5..1 is level 1, as the nearest-level rounding has it (a level's own pulse is the weakest
/// there is). From 1 up, level k = floor(x) keeps its current and its pulse width is
/// round(charge / current), the charge interpolated linearly between level k's and level
/// k + 1's: never below level k's charge nor above level k + 1's, never above the rise limit.
/// A pulse width that would break `max_pulse_width_us` or the device's range falls back to
/// level k's own pulse.
pub fn deliverable_pulse(
    u: f64,
    previous: f64,
    table: &[Intensity],
    limits: &SafetyLimits,
) -> (Stimulus, Option<Limit>) {
    let requested = if u.is_nan() {
        0.0
    } else {
        u.clamp(0.0, 1.0) * LEVELS as f64
    };
    let cap = f64::from(limits.max_level.min(LEVELS as u8));
    let capped = requested.min(cap);
    let ceiling = previous + f64::from(limits.max_rise_per_step);
    let (x, limit) = if capped > ceiling {
        (ceiling, Some(Limit::Rise))
    } else if capped < requested {
        (capped, Some(Limit::MaxLevel))
    } else {
        (capped, None)
    };
    if x < 0.5 {
        return (Stimulus::Off, limit);
    }
    // 1 <= k <= max_level (x >= 0.5 and x <= cap).
    let k = (x.floor() as u8).clamp(1, LEVELS as u8);
    let (Some(level), Some(own)) = (Level::new(k), table.get(usize::from(k) - 1).copied()) else {
        return (Stimulus::Off, limit);
    };
    let own_pulse = (Stimulus::level_pulse(level, own), limit);
    let next = match table.get(usize::from(k)) {
        Some(next) if f64::from(k) < x && own.current_ma > 0 => *next,
        _ => return own_pulse,
    };
    let (low, high) = (own.charge_nc(), next.charge_nc());
    if high <= low {
        return own_pulse;
    }
    let current = u32::from(own.current_ma);
    let charge = f64::from(low) + (x - f64::from(k)) * f64::from(high - low);
    // Below the next level's charge: a sub-level is always below 1.
    let (narrowest, widest) = (u32::from(own.pulse_width_us), (high - 1) / current);
    let sublevel = |width: u32| f64::from(current * width - low) / f64::from(high - low);
    let mut width = ((charge / f64::from(current)).round() as u32).clamp(narrowest, widest);
    // Rounded up past the rise limit: narrower (the floor, or below it where the limit is met
    // only to the last bit), so that the level sent is never above the limit.
    while width > narrowest && f64::from(k) + sublevel(width) > ceiling {
        width -= 1;
    }
    let Ok(width) = u16::try_from(width) else {
        return own_pulse;
    };
    let pulse = Intensity {
        current_ma: own.current_ma,
        pulse_width_us: width,
    };
    let fits = width <= limits.max_pulse_width_us
        && device_pulse_width_ok(width)
        && pulse.current_ma <= limits.max_current_ma
        && device_current_ok(pulse.current_ma);
    if !fits || width == own.pulse_width_us {
        return own_pulse;
    }
    (
        Stimulus::Pulse {
            level,
            intensity: pulse,
            sublevel: sublevel(u32::from(width)),
        },
        limit,
    )
}

#[cfg(test)]
mod crank_tests;
#[cfg(test)]
mod tests;
