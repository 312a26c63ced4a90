//! The safety gate: the only way from a controller's output to a stimulator command.
//!
//! Each control step the gate turns the controller's 0..1 outputs into profile levels and
//! enforces, per the patient's profile: the maximum level, the maximum rise per step (falls are
//! always allowed), the elbow-angle range, a fresh sensor sample, the longest continuous
//! stimulation per channel, and the emergency stop, which any thread may press. Any stop is
//! latched: every later step is off until the clinician re-arms the gate. Every intervention is
//! an event with its reason.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::profile::{Intensity, Profile, SafetyLimits};

/// Why stimulation stopped.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum StopReason {
    EmergencyStop,
    AngleOutOfRange {
        angle_deg: f64,
    },
    SensorStale {
        age_ms: u64,
    },
    SensorMissing,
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
            StopReason::SessionEnded => write!(f, "session ended"),
        }
    }
}

/// Something the gate did.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum SafetyEvent {
    /// A channel's level was lowered from what the controller asked.
    Limited {
        channel: usize,
        requested: u8,
        sent: u8,
        why: String,
    },
    /// Stimulation stopped; it stays off until re-armed.
    Stopped(StopReason),
}

/// What one step may send: a level per channel (0 = off) and its intensity.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub levels: Vec<u8>,
    pub intensities: Vec<Option<Intensity>>,
    pub events: Vec<SafetyEvent>,
    /// True from the step the gate stops on: the caller must send Stop.
    pub stopped: bool,
}

/// The latest sensor reading as the gate needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorReading {
    pub angle_deg: f64,
    pub age_ms: u64,
}

/// Presses the emergency stop from any thread (GUI, signal handler, panic hook).
#[derive(Debug, Clone)]
pub struct EmergencyStop(Arc<AtomicBool>);

impl EmergencyStop {
    pub fn press(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    pub fn is_pressed(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// The level (0..20) a controller output (0..1) asks for.
fn requested_level(u: f64) -> u8 {
    (u.clamp(0.0, 1.0) * crate::profile::LEVELS as f64).round() as u8
}

/// The level the gate lets through for output `u` after `previous` on the same channel: rounded
/// to the table, capped at `max_level`, its rise limited to `max_rise_per_step`; with why it
/// was lowered, if it was. Training simulates delivery with this too (what a session sends).
pub fn deliverable_level(
    u: f64,
    previous: u8,
    limits: &SafetyLimits,
) -> (u8, Option<&'static str>) {
    let requested = requested_level(u);
    let capped = requested.min(limits.max_level);
    let ceiling = previous.saturating_add(limits.max_rise_per_step);
    if capped > ceiling {
        (ceiling, Some("rise per step above max_rise_per_step"))
    } else if capped < requested {
        (capped, Some("above the profile's max_level"))
    } else {
        (capped, None)
    }
}

pub struct SafetyGate {
    profile: Profile,
    levels: Vec<u8>,
    continuous_s: Vec<f64>,
    saturated_s: Vec<f64>,
    stopped: Option<StopReason>,
    emergency: EmergencyStop,
}

impl SafetyGate {
    pub fn new(profile: Profile) -> Self {
        let channels = profile.channels.len();
        Self {
            profile,
            levels: vec![0; channels],
            continuous_s: vec![0.0; channels],
            saturated_s: vec![0.0; channels],
            stopped: None,
            emergency: EmergencyStop(Arc::new(AtomicBool::new(false))),
        }
    }

    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    pub fn emergency_stop(&self) -> EmergencyStop {
        self.emergency.clone()
    }

    /// Why the gate is stopped, if it is.
    pub fn stop_reason(&self) -> Option<&StopReason> {
        self.stopped.as_ref()
    }

    /// Re-arms after a stop (the clinician's decision); the emergency stop is released too.
    pub fn rearm(&mut self) {
        self.stopped = None;
        self.emergency.0.store(false, Ordering::SeqCst);
        self.levels.iter_mut().for_each(|l| *l = 0);
        self.continuous_s.iter_mut().for_each(|s| *s = 0.0);
        self.saturated_s.iter_mut().for_each(|s| *s = 0.0);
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
        self.levels.iter_mut().for_each(|l| *l = 0);
    }

    fn off(&self, events: Vec<SafetyEvent>) -> Decision {
        let n = self.levels.len();
        Decision {
            levels: vec![0; n],
            intensities: vec![None; n],
            events,
            stopped: true,
        }
    }

    /// One control step: controller outputs (0..1 per channel), the newest sensor reading, and
    /// the step's length.
    pub fn step(&mut self, outputs: &[f64], sensor: Option<SensorReading>, dt_s: f64) -> Decision {
        let mut events = Vec::new();
        let limits = self.profile.limits.clone();
        let check = || -> Result<(), StopReason> {
            if self.emergency.is_pressed() {
                return Err(StopReason::EmergencyStop);
            }
            let reading = sensor.ok_or(StopReason::SensorMissing)?;
            if reading.age_ms > u64::from(limits.sensor_timeout_ms) {
                return Err(StopReason::SensorStale {
                    age_ms: reading.age_ms,
                });
            }
            if !(limits.elbow_min_deg..=limits.elbow_max_deg).contains(&reading.angle_deg) {
                return Err(StopReason::AngleOutOfRange {
                    angle_deg: reading.angle_deg,
                });
            }
            if outputs.len() != self.levels.len() || outputs.iter().any(|u| !u.is_finite()) {
                return Err(StopReason::BadOutput(format!(
                    "{outputs:?} for {} channels",
                    self.levels.len()
                )));
            }
            Ok(())
        };
        if let Some(reason) = self.stopped.clone().map(Err).unwrap_or_else(check).err() {
            self.latch(reason, &mut events);
            return self.off(events);
        }
        let mut intensities = Vec::with_capacity(outputs.len());
        for (c, &u) in outputs.iter().enumerate() {
            let (level, limited) = deliverable_level(u, self.levels[c], &limits);
            if let Some(why) = limited {
                events.push(SafetyEvent::Limited {
                    channel: c,
                    requested: requested_level(u),
                    sent: level,
                    why: why.into(),
                });
            }
            self.continuous_s[c] = if level > 0 {
                self.continuous_s[c] + dt_s
            } else {
                0.0
            };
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
            self.saturated_s[c] = if level >= limits.max_level {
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
            intensities.push(
                self.profile
                    .intensity(c, f64::from(level) / crate::profile::LEVELS as f64),
            );
        }
        Decision {
            levels: self.levels.clone(),
            intensities,
            events,
            stopped: false,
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
        Some(SensorReading {
            angle_deg,
            age_ms: 10,
        })
    }

    #[test]
    fn ramps_up_by_the_allowed_rise_and_caps_at_max_level() {
        let mut gate = SafetyGate::new(demo());
        let levels: Vec<u8> = (0..8)
            .map(|_| gate.step(&[1.0], ok_sensor(40.0), 0.1).levels[0])
            .collect();
        assert_eq!(levels, vec![3, 6, 9, 12, 15, 18, 18, 18]);
        assert_eq!(
            gate.step(&[0.0], ok_sensor(40.0), 0.1).levels,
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
                Box::new(|g| {
                    g.step(
                        &[0.5],
                        Some(SensorReading {
                            angle_deg: 40.0,
                            age_ms: 301,
                        }),
                        0.1,
                    )
                }),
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
                d.stopped && d.levels == vec![0] && d.intensities == vec![None],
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
            assert!(after.stopped && after.levels == vec![0] && after.events.is_empty());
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
        assert!(d.stopped && d.levels == vec![0]);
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
                    2 => { gate.rearm(); previous = 0; gate.step(&[u], Some(SensorReading { angle_deg: angle, age_ms: age }), 0.1) }
                    _ => gate.step(&[u], Some(SensorReading { angle_deg: angle, age_ms: age }), 0.1),
                };
                let level = d.levels[0];
                prop_assert!(level <= limits.max_level);
                prop_assert!(level <= previous.saturating_add(limits.max_rise_per_step));
                if d.stopped || !(limits.elbow_min_deg..=limits.elbow_max_deg).contains(&angle) || age > 300 {
                    prop_assert_eq!(level, 0);
                }
                if let Some(i) = d.intensities[0] {
                    prop_assert!(i.current_ma <= limits.max_current_ma && i.pulse_width_us <= limits.max_pulse_width_us);
                    prop_assert!(i.current_ma % 2 == 0 && (20..=500).contains(&i.pulse_width_us));
                }
                prop_assert_eq!(d.intensities[0].is_some(), level > 0);
                previous = level;
            }
        }
    }
}
