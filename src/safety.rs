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

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::profile::{Profile, SafetyLimits};
use crate::units::{Intensity, LEVELS, Level, Stimulus};

/// Why stimulation stopped.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub enum StopReason {
    EmergencyStop,
    AngleOutOfRange {
        angle_deg: f64,
    },
    SensorStale {
        age_ms: u64,
    },
    SensorMissing,
    /// The sensor reported an angle that is not a number.
    SensorInvalid,
    /// The sensor flagged a fault of its own (I2C failure, NaN in its filter).
    SensorFault,
    /// The sensor never reported CALIBRATED (zero not set on the Connect page).
    SensorUncalibrated,
    /// The angle stayed bit-identical while stimulating: a frozen sensor repeats its last value.
    SensorFrozen {
        ms: u64,
    },
    /// Every sample for this long was flagged degraded (gyro saturated, accelerometer disturbed).
    SensorDegraded {
        ms: u64,
    },
    ContinuousStimulation {
        channel: usize,
        seconds: f64,
    },
    /// A channel stayed at the profile's maximum level: the muscle does not respond.
    Saturated {
        channel: usize,
        seconds: f64,
    },
    /// The stimulator or its link failed (NAK, timeout, write error): the reason as reported.
    Stimulator(String),
    /// The controller produced something unusable (wrong channel count, not a number).
    BadOutput(String),
    /// The process was asked to end by a signal (SIGHUP, SIGTERM, ...).
    Signal(String),
    /// The session ended (normal end, quit, window closed).
    SessionEnded,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::EmergencyStop => write!(f, "emergency stop"),
            StopReason::AngleOutOfRange { angle_deg } => write!(
                f,
                "elbow at {angle_deg:.1} deg, outside the profile's range"
            ),
            StopReason::SensorStale { age_ms } => {
                write!(f, "no fresh sensor sample for {age_ms} ms")
            }
            StopReason::SensorMissing => write!(f, "no sensor sample yet"),
            StopReason::SensorInvalid => write!(f, "the sensor sent an angle that is not a number"),
            StopReason::SensorFault => write!(
                f,
                "the sensor reports a fault (no data from its IMU): check its cable and mounting"
            ),
            StopReason::SensorUncalibrated => write!(
                f,
                "the sensor is not calibrated: set its zero on the Connect page"
            ),
            StopReason::SensorFrozen { ms } => write!(
                f,
                "the sensor's angle has not changed for {ms} ms while stimulating: frozen sensor"
            ),
            StopReason::SensorDegraded { ms } => write!(
                f,
                "the sensor has flagged every sample degraded for {ms} ms"
            ),
            StopReason::ContinuousStimulation { channel, seconds } => {
                write!(
                    f,
                    "channel {} stimulated for {seconds:.1} s without a pause",
                    channel + 1
                )
            }
            StopReason::Saturated { channel, seconds } => write!(
                f,
                "channel {} at its maximum level for {seconds:.1} s: check the electrodes (off, dry) and the muscle (exhausted)",
                channel + 1
            ),
            StopReason::Stimulator(why) => write!(f, "stimulator: {why}"),
            StopReason::BadOutput(why) => write!(f, "controller output: {why}"),
            StopReason::Signal(name) => write!(f, "the program received {name}"),
            StopReason::SessionEnded => write!(f, "session ended"),
        }
    }
}

/// Something the gate did.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub enum SafetyEvent {
    /// A channel's level was lowered from what the controller asked. Only in recordings made
    /// before limits were counted per episode ([`LimitCounts`]); sessions no longer publish it.
    Limited {
        channel: usize,
        requested: u8,
        sent: u8,
        why: String,
    },
    /// Stimulation stopped; it stays off until re-armed.
    Stopped(StopReason),
}

/// The one wording of a safety event: the app, the CLI and the recording all use it.
impl std::fmt::Display for SafetyEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SafetyEvent::Limited {
                channel,
                requested,
                sent,
                why,
            } => write!(
                f,
                "channel {}: level {requested} lowered to {sent} ({why})",
                channel + 1
            ),
            SafetyEvent::Stopped(reason) => write!(f, "stimulation stopped: {reason}"),
        }
    }
}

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

impl Decision {
    /// The level sent per channel (off for continuous stimulation).
    pub fn levels(&self) -> Vec<Level> {
        self.stimulus.iter().map(|s| s.level()).collect()
    }

    /// The pulse sent per channel, if any.
    pub fn intensities(&self) -> Vec<Option<Intensity>> {
        self.stimulus.iter().map(|s| s.intensity()).collect()
    }
}

/// The latest sensor reading as the gate needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorReading {
    pub angle_deg: f64,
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
}

impl SensorReading {
    /// A calibrated, healthy sample `age_ms` old whose angle just changed (the simulated
    /// patient's, and tests').
    pub fn healthy(angle_deg: f64, age_ms: u64) -> Self {
        Self {
            angle_deg,
            age_ms,
            unchanged_ms: 0,
            degraded_ms: 0,
            calibrated: true,
            fault: false,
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

/// How the gate's outputs reach the muscle.
#[derive(Debug, Clone, PartialEq)]
enum Delivery {
    /// Through the profile's table of levels, capped and rise-limited (every session).
    Levels(Profile),
    /// The paper's continuous stimulation, in simulation only: the output clamped to 0..1 with
    /// every sensor and output check of the gate, no table, cap, ramp or stimulation timers.
    Continuous { limits: SafetyLimits },
}

pub struct SafetyGate {
    delivery: Delivery,
    levels: Vec<Level>,
    continuous_s: Vec<f64>,
    saturated_s: Vec<f64>,
    stopped: Option<StopReason>,
    emergency: EmergencyStop,
}

impl SafetyGate {
    pub fn new(profile: Profile) -> Self {
        let channels = profile.channels.len();
        Self::with(Delivery::Levels(profile), channels)
    }

    /// A gate for the paper's continuous stimulation of `channels` channels (simulation only:
    /// no rig on a wire takes it): outputs are clamped to 0..1; non-finite outputs, a missing or
    /// bad sensor and the elbow outside the joint's range (`ELBOW_DEG`) stop it, as any gate.
    pub fn continuous(channels: usize) -> Self {
        let range = crate::profile::ELBOW_DEG;
        let limits = SafetyLimits {
            max_level: LEVELS as u8,
            max_rise_per_step: LEVELS as u8,
            elbow_min_deg: *range.start(),
            elbow_max_deg: *range.end(),
            max_continuous_stimulation_s: f64::INFINITY,
            max_saturated_s: f64::INFINITY,
            ..Profile::demo().limits
        };
        Self::with(Delivery::Continuous { limits }, channels)
    }

    fn with(delivery: Delivery, channels: usize) -> Self {
        Self {
            delivery,
            levels: vec![Level::OFF; channels],
            continuous_s: vec![0.0; channels],
            saturated_s: vec![0.0; channels],
            stopped: None,
            emergency: EmergencyStop::new(),
        }
    }

    /// The profile whose levels the gate sends (None for continuous stimulation).
    pub fn profile(&self) -> Option<&Profile> {
        match &self.delivery {
            Delivery::Levels(profile) => Some(profile),
            Delivery::Continuous { .. } => None,
        }
    }

    pub fn limits(&self) -> &SafetyLimits {
        match &self.delivery {
            Delivery::Levels(profile) => &profile.limits,
            Delivery::Continuous { limits } => limits,
        }
    }

    pub fn emergency_stop(&self) -> EmergencyStop {
        self.emergency.clone()
    }

    /// Why the gate is stopped, if it is.
    pub fn stop_reason(&self) -> Option<&StopReason> {
        self.stopped.as_ref()
    }

    /// The levels last let through (off = 0), as delivered (the nearest level for
    /// continuous stimulation).
    pub fn levels(&self) -> &[Level] {
        &self.levels
    }

    /// Stimulation was off (a rest or a pause passed, a Stop was sent, an episode starts): the
    /// next pulse ramps from 0, and the continuous and saturation timers start again.
    pub fn delivered_off(&mut self) {
        self.levels.iter_mut().for_each(|l| *l = Level::OFF);
        self.continuous_s.iter_mut().for_each(|s| *s = 0.0);
        self.saturated_s.iter_mut().for_each(|s| *s = 0.0);
    }

    /// Re-arms after a stop (the clinician's decision); the emergency stop is released too.
    pub fn rearm(&mut self) {
        self.stopped = None;
        self.emergency.release();
        self.delivered_off();
    }

    /// Records a stop from outside the gate (stimulator fault, session end).
    pub fn stop(&mut self, reason: StopReason) -> Decision {
        let mut events = Vec::new();
        self.latch(reason, &mut events);
        self.off(events)
    }

    fn latch(&mut self, reason: StopReason, events: &mut Vec<SafetyEvent>) {
        if self.stopped.is_none() {
            events.push(SafetyEvent::Stopped(reason.clone()));
            self.stopped = Some(reason);
        }
        self.delivered_off();
    }

    fn off(&self, events: Vec<SafetyEvent>) -> Decision {
        let n = self.levels.len();
        Decision {
            stimulus: vec![Stimulus::Off; n],
            events,
            stopped: true,
            limited: LimitCounts::default(),
        }
    }

    /// Why the sensor cannot be trusted for the next step, if it cannot (also asked before an
    /// episode starts, so that nothing starts on a sensor that would be refused).
    pub fn sensor_problem(&self, sensor: Option<SensorReading>) -> Option<StopReason> {
        let limits = self.limits();
        let timeout = u64::from(limits.sensor_timeout_ms);
        let Some(reading) = sensor else {
            return Some(StopReason::SensorMissing);
        };
        let stimulating = self.levels.iter().any(|l| !l.is_off());
        if reading.age_ms > timeout {
            Some(StopReason::SensorStale {
                age_ms: reading.age_ms,
            })
        } else if reading.fault {
            Some(StopReason::SensorFault)
        } else if !reading.calibrated {
            Some(StopReason::SensorUncalibrated)
        } else if !reading.angle_deg.is_finite() {
            Some(StopReason::SensorInvalid)
        } else if reading.degraded_ms > timeout {
            Some(StopReason::SensorDegraded {
                ms: reading.degraded_ms,
            })
        } else if stimulating && reading.unchanged_ms > timeout {
            Some(StopReason::SensorFrozen {
                ms: reading.unchanged_ms,
            })
        } else if !(limits.elbow_min_deg..=limits.elbow_max_deg).contains(&reading.angle_deg) {
            Some(StopReason::AngleOutOfRange {
                angle_deg: reading.angle_deg,
            })
        } else {
            None
        }
    }

    /// One control step: controller outputs (0..1 per channel), the newest sensor reading, and
    /// the time since the previous step was delivered, s.
    pub fn step(&mut self, outputs: &[f64], sensor: Option<SensorReading>, dt_s: f64) -> Decision {
        let mut events = Vec::new();
        let problem = if let Some(latched) = self.stopped.clone() {
            Some(latched)
        } else if self.emergency.is_pressed() {
            Some(StopReason::EmergencyStop)
        } else if let Some(problem) = self.sensor_problem(sensor) {
            Some(problem)
        } else if outputs.len() != self.levels.len() || outputs.iter().any(|u| !u.is_finite()) {
            Some(StopReason::BadOutput(format!(
                "{outputs:?} for {} channels",
                self.levels.len()
            )))
        } else {
            None
        };
        if let Some(reason) = problem {
            self.latch(reason, &mut events);
            return self.off(events);
        }
        let limits = self.limits().clone();
        let mut limited = LimitCounts::default();
        let mut stimulus = Vec::with_capacity(outputs.len());
        for (c, &u) in outputs.iter().enumerate() {
            let (level, limit) = match &self.delivery {
                Delivery::Levels(_) => deliverable_level(u, self.levels[c], &limits),
                Delivery::Continuous { .. } => (Level::nearest(u), None),
            };
            match limit {
                Some(Limit::Rise) => limited.rise += 1,
                Some(Limit::MaxLevel) => limited.max_level += 1,
                None => {}
            }
            let on = match &self.delivery {
                Delivery::Levels(_) => !level.is_off(),
                Delivery::Continuous { .. } => u > 0.0,
            };
            self.continuous_s[c] = if on { self.continuous_s[c] + dt_s } else { 0.0 };
            if self.continuous_s[c] > limits.max_continuous_stimulation_s {
                let seconds = self.continuous_s[c];
                self.latch(
                    StopReason::ContinuousStimulation {
                        channel: c,
                        seconds,
                    },
                    &mut events,
                );
                return self.off(events);
            }
            self.saturated_s[c] = if level.get() >= limits.max_level {
                self.saturated_s[c] + dt_s
            } else {
                0.0
            };
            if self.saturated_s[c] > limits.max_saturated_s + 1e-9 {
                let seconds = self.saturated_s[c];
                self.latch(
                    StopReason::Saturated {
                        channel: c,
                        seconds,
                    },
                    &mut events,
                );
                return self.off(events);
            }
            self.levels[c] = level;
            stimulus.push(match &self.delivery {
                Delivery::Levels(profile) => match profile.intensity(c, level) {
                    Some(intensity) => Stimulus::Pulse { level, intensity },
                    None => Stimulus::Off,
                },
                Delivery::Continuous { .. } => Stimulus::Continuous(u.clamp(0.0, 1.0)),
            });
        }
        Decision {
            stimulus,
            events,
            stopped: false,
            limited,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn demo() -> Profile {
        Profile::demo()
    }

    fn ok_sensor(angle_deg: f64) -> Option<SensorReading> {
        Some(SensorReading::healthy(angle_deg, 10))
    }

    /// A healthy reading at 40 deg, changed by `f`.
    fn with(f: impl Fn(&mut SensorReading)) -> Option<SensorReading> {
        let mut r = SensorReading::healthy(40.0, 10);
        f(&mut r);
        Some(r)
    }

    #[test]
    fn after_stimulation_was_off_the_ramp_starts_from_zero() {
        let mut gate = SafetyGate::new(demo());
        for _ in 0..5 {
            gate.step(&[1.0], ok_sensor(40.0), 0.1);
        }
        assert_eq!(gate.levels(), [15]);
        // A rest, a pause or a Stop: the next pulse is at most one rise above 0.
        gate.delivered_off();
        assert_eq!(gate.step(&[1.0], ok_sensor(40.0), 0.1).levels(), [3]);
    }

    #[test]
    fn the_continuous_stimulation_timer_restarts_after_a_rest() {
        let mut gate = SafetyGate::new(demo());
        let limit = demo().limits.max_continuous_stimulation_s;
        // Three stretches of stimulation, each just under the limit, with rests between.
        for _ in 0..3 {
            for _ in 0..((limit / 0.1) as usize - 1) {
                assert!(!gate.step(&[0.3], ok_sensor(40.0), 0.1).stopped);
            }
            gate.delivered_off();
        }
        // A late step counts its whole length: the timer follows wall time.
        let mut gate = SafetyGate::new(demo());
        assert!(!gate.step(&[0.3], ok_sensor(40.0), 0.1).stopped);
        assert!(gate.step(&[0.3], ok_sensor(40.0), limit).stopped);
    }

    #[test]
    fn a_frozen_angle_stops_only_while_stimulating() {
        let mut gate = SafetyGate::new(demo());
        // Off: an arm at rest may read the same value for a while.
        assert!(
            !gate
                .step(&[0.0], with(|r| r.unchanged_ms = 2000), 0.1)
                .stopped
        );
        assert!(
            !gate
                .step(&[0.3], with(|r| r.unchanged_ms = 300), 0.1)
                .stopped
        );
        let d = gate.step(&[0.3], with(|r| r.unchanged_ms = 400), 0.1);
        assert!(d.stopped);
        assert_eq!(
            d.events,
            [SafetyEvent::Stopped(StopReason::SensorFrozen { ms: 400 })]
        );
    }

    #[test]
    fn limits_applied_as_designed_are_counted_not_reported() {
        let mut gate = SafetyGate::new(demo());
        let mut counts = LimitCounts::default();
        for _ in 0..8 {
            let d = gate.step(&[1.0], ok_sensor(40.0), 0.1);
            assert!(d.events.is_empty(), "{:?}", d.events);
            counts.add(d.limited);
        }
        // 3, 6, ..., 15 lowered by the rise limit (5 steps), then 20 capped at 18 (3 steps).
        assert_eq!(
            counts,
            LimitCounts {
                rise: 5,
                max_level: 3
            }
        );
        assert_eq!(counts.to_string(), "rise limit 5 steps, max level 3 steps");
    }

    #[test]
    fn ramps_up_by_the_allowed_rise_and_caps_at_max_level() {
        let mut gate = SafetyGate::new(demo());
        let levels: Vec<u8> = (0..8)
            .map(|_| gate.step(&[1.0], ok_sensor(40.0), 0.1).levels()[0].get())
            .collect();
        assert_eq!(levels, vec![3, 6, 9, 12, 15, 18, 18, 18]);
        assert_eq!(
            gate.step(&[0.0], ok_sensor(40.0), 0.1).levels(),
            vec![0],
            "falls at once"
        );
    }

    #[test]
    fn every_fault_stops_and_latches_with_its_reason() {
        type Fault = Box<dyn Fn(&mut SafetyGate) -> Decision>;
        let cases: Vec<(Fault, &str)> = vec![
            (
                Box::new(|g| g.step(&[0.5], ok_sensor(125.0), 0.1)),
                "outside the profile's range",
            ),
            (
                Box::new(|g| g.step(&[0.5], Some(SensorReading::healthy(40.0, 301)), 0.1)),
                "no fresh sensor sample for 301 ms",
            ),
            (
                Box::new(|g| g.step(&[0.5], None, 0.1)),
                "no sensor sample yet",
            ),
            (
                Box::new(|g| g.step(&[f64::NAN], ok_sensor(40.0), 0.1)),
                "controller output",
            ),
            (
                Box::new(|g| g.step(&[0.5], ok_sensor(f64::NAN), 0.1)),
                "not a number",
            ),
            (
                Box::new(|g| g.step(&[0.5], with(|r| r.fault = true), 0.1)),
                "sensor reports a fault",
            ),
            (
                Box::new(|g| g.step(&[0.5], with(|r| r.calibrated = false), 0.1)),
                "not calibrated",
            ),
            (
                Box::new(|g| g.step(&[0.5], with(|r| r.degraded_ms = 301), 0.1)),
                "degraded for 301 ms",
            ),
            (
                // The previous step stimulated (level 6): a frozen angle stops.
                Box::new(|g| g.step(&[0.5], with(|r| r.unchanged_ms = 301), 0.1)),
                "has not changed for 301 ms",
            ),
            (
                Box::new(|g| g.step(&[0.5, 0.5], ok_sensor(40.0), 0.1)),
                "controller output",
            ),
            (
                Box::new(|g| {
                    g.emergency_stop().press();
                    g.step(&[0.5], ok_sensor(40.0), 0.1)
                }),
                "emergency stop",
            ),
            (
                Box::new(|g| g.stop(StopReason::Stimulator("NAK for update".into()))),
                "stimulator: NAK for update",
            ),
        ];
        for (fault, reason) in cases {
            let mut gate = SafetyGate::new(demo());
            assert!(!gate.step(&[0.3], ok_sensor(40.0), 0.1).stopped);
            let d = fault(&mut gate);
            assert!(
                d.stopped && d.levels() == vec![0] && d.intensities() == vec![None],
                "{reason}"
            );
            match &d.events[..] {
                [SafetyEvent::Stopped(r)] => {
                    assert!(r.to_string().contains(reason), "{r} vs {reason}")
                }
                other => panic!("{reason}: {other:?}"),
            }
            // Latched: a good step afterwards still sends nothing, and says nothing new.
            let after = gate.step(&[0.3], ok_sensor(40.0), 0.1);
            assert!(after.stopped && after.levels() == vec![0] && after.events.is_empty());
            gate.rearm();
            assert!(!gate.step(&[0.1], ok_sensor(40.0), 0.1).stopped, "re-armed");
        }
    }

    #[test]
    fn continuous_stimulation_is_cut_off() {
        let mut gate = SafetyGate::new(demo());
        let steps = (demo().limits.max_continuous_stimulation_s / 0.1).round() as usize;
        for _ in 0..steps {
            assert!(!gate.step(&[0.2], ok_sensor(40.0), 0.1).stopped);
        }
        let d = gate.step(&[0.2], ok_sensor(40.0), 0.1);
        assert!(d.stopped);
        assert!(matches!(
            d.events[..],
            [SafetyEvent::Stopped(StopReason::ContinuousStimulation {
                channel: 0,
                ..
            })]
        ));
    }

    #[test]
    fn a_channel_held_at_its_maximum_level_stops_as_unresponsive() {
        let mut gate = SafetyGate::new(demo());
        // Level 18 from the 6th step on; 5 s (50 steps) at it are allowed, the 51st is not.
        for k in 0..55 {
            let d = gate.step(&[1.0], ok_sensor(40.0), 0.1);
            assert!(!d.stopped, "step {k}");
        }
        let d = gate.step(&[1.0], ok_sensor(40.0), 0.1);
        assert!(d.stopped && d.levels() == vec![0]);
        assert!(matches!(
            d.events.last(),
            Some(SafetyEvent::Stopped(StopReason::Saturated {
                channel: 0,
                ..
            }))
        ));
        // One level below the maximum is never stopped for this.
        let mut gate = SafetyGate::new(demo());
        for _ in 0..200 {
            assert!(!gate.step(&[0.85], ok_sensor(40.0), 0.1).stopped);
        }
    }

    proptest! {
        #[test]
        fn nothing_outside_the_profile_ever_leaves_the_gate(
            steps in prop::collection::vec((any::<f64>(), 0.0..140.0f64, 0u64..400, 0u8..20), 1..300),
        ) {
            let profile = demo();
            let limits = profile.limits.clone();
            let mut gate = SafetyGate::new(profile);
            let mut previous = 0u8;
            for (u, angle, age, event) in steps {
                let d = match event {
                    0 => gate.stop(StopReason::Stimulator("fault".into())),
                    1 => { gate.emergency_stop().press(); gate.step(&[u], ok_sensor(angle), 0.1) }
                    2 => { gate.rearm(); previous = 0; gate.step(&[u], Some(SensorReading::healthy(angle, age)), 0.1) }
                    3 => { gate.delivered_off(); previous = 0; gate.step(&[u], Some(SensorReading::healthy(angle, age)), 0.1) }
                    _ => gate.step(&[u], Some(SensorReading::healthy(angle, age)), 0.1),
                };
                let level = d.levels()[0].get();
                prop_assert!(level <= limits.max_level);
                prop_assert!(level <= previous.saturating_add(limits.max_rise_per_step));
                if d.stopped || !(limits.elbow_min_deg..=limits.elbow_max_deg).contains(&angle) || age > 300 {
                    prop_assert_eq!(level, 0);
                }
                if let Some(i) = d.intensities()[0] {
                    prop_assert!(i.current_ma <= limits.max_current_ma && i.pulse_width_us <= limits.max_pulse_width_us);
                    prop_assert!(i.current_ma % 2 == 0 && (20..=500).contains(&i.pulse_width_us));
                }
                prop_assert_eq!(d.intensities()[0].is_some(), level > 0);
                previous = level;
            }
        }
    }
}
