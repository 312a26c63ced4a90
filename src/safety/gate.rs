//! The gate itself: its state (levels sent, stimulation timers, the latched stop) and its step.

use super::*;
use crate::profile::{Profile, Resolution, SafetyLimits};
use crate::units::{DEG_S_PER_RPM, LEVELS, Level, Plant, Stimulus, Tracking};

/// Under this cadence the crank counts as stalled, rpm.
pub const STALL_RPM: f64 = 2.0;

/// How the gate's outputs reach the muscle.
#[derive(Debug, Clone, PartialEq)]
enum Delivery {
    /// Through the profile's table of levels, capped and rise-limited (every session). Boxed: a
    /// profile is several times the size of the other variant.
    Levels(Box<Profile>),
    /// The paper's continuous stimulation, in simulation only: the output clamped to 0..1 with
    /// every sensor and output check of the gate, no table, cap, ramp or stimulation timers.
    Continuous { limits: SafetyLimits, plant: Plant },
}

/// Cloned only to plan on (the oracle's rollouts, `control::oracle`): the loop has one gate.
#[derive(Clone)]
pub struct SafetyGate {
    delivery: Delivery,
    levels: Vec<Level>,
    /// The fractional level last let through per channel ([`Stimulus::position`]): what the
    /// rise limit counts from with `resolution = "pulse-width"`.
    positions: Vec<f64>,
    continuous_s: Vec<f64>,
    saturated_s: Vec<f64>,
    /// How long the crank has been stalled while stimulated, s (cycling).
    stalled_s: f64,
    stopped: Option<StopReason>,
    emergency: EmergencyStop,
}

impl SafetyGate {
    pub fn new(profile: Profile) -> Self {
        let channels = profile.channels.len();
        Self::with(Delivery::Levels(Box::new(profile)), channels)
    }

    /// A gate for the paper's continuous stimulation of `plant`'s channels (simulation only:
    /// no rig on a wire takes it): outputs are clamped to 0..1; non-finite outputs, a missing or
    /// bad sensor, the elbow outside the joint's range (`ELBOW_DEG`), and a crank too fast or
    /// stalled (the default limits) stop it, as any gate.
    pub fn continuous(plant: Plant) -> Self {
        let range = crate::profile::ELBOW_DEG;
        let limits = SafetyLimits {
            max_level: LEVELS as u8,
            max_rise_per_step: LEVELS as u8,
            elbow_min_deg: Some(*range.start()),
            elbow_max_deg: Some(*range.end()),
            max_continuous_stimulation_s: f64::INFINITY,
            max_saturated_s: f64::INFINITY,
            ..Profile::demo().limits
        };
        Self::with(
            Delivery::Continuous { limits, plant },
            plant.channels().len(),
        )
    }

    fn with(delivery: Delivery, channels: usize) -> Self {
        Self {
            delivery,
            levels: vec![Level::OFF; channels],
            positions: vec![0.0; channels],
            continuous_s: vec![0.0; channels],
            saturated_s: vec![0.0; channels],
            stalled_s: 0.0,
            stopped: None,
            emergency: EmergencyStop::new(),
        }
    }

    /// The profile whose levels the gate sends (None for continuous stimulation).
    pub fn profile(&self) -> Option<&Profile> {
        match &self.delivery {
            Delivery::Levels(profile) => Some(profile.as_ref()),
            Delivery::Continuous { .. } => None,
        }
    }

    pub fn limits(&self) -> &SafetyLimits {
        match &self.delivery {
            Delivery::Levels(profile) => &profile.limits,
            Delivery::Continuous { limits, .. } => limits,
        }
    }

    /// What the gate's sensor reads: the elbow, or the crank.
    pub fn tracking(&self) -> Tracking {
        match &self.delivery {
            Delivery::Levels(profile) => profile.plant.tracking(),
            Delivery::Continuous { plant, .. } => plant.tracking(),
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
        self.positions.iter_mut().for_each(|p| *p = 0.0);
        self.continuous_s.iter_mut().for_each(|s| *s = 0.0);
        self.saturated_s.iter_mut().for_each(|s| *s = 0.0);
        self.stalled_s = 0.0;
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
        } else if reading.wrong_mode {
            Some(StopReason::SensorWrongMode {
                crank_needed: self.tracking() == Tracking::Cadence,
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
        } else {
            self.joint_problem(&reading)
        }
    }

    /// Why the joint the sensor reads is where no stimulation may continue, if it is: the elbow
    /// outside the profile's range, or the crank faster than its limit (a crank angle wraps: any
    /// angle is in range).
    fn joint_problem(&self, reading: &SensorReading) -> Option<StopReason> {
        let limits = self.limits();
        match self.tracking() {
            // A valid arm profile has the range (`Profile::problem`); without one every angle
            // stops.
            Tracking::ElbowAngle => (!limits
                .elbow_range()
                .is_some_and(|range| range.contains(&reading.angle_deg)))
            .then_some(StopReason::AngleOutOfRange {
                angle_deg: reading.angle_deg,
            }),
            Tracking::Cadence => {
                let rpm = reading.velocity_deg_s.abs() / DEG_S_PER_RPM;
                (!rpm.is_finite() || rpm > limits.max_cadence_rpm)
                    .then_some(StopReason::CadenceTooHigh { rpm })
            }
        }
    }

    /// Counts how long a stimulated crank has stood still; Some once it is longer than the
    /// profile allows. The arm never stalls.
    fn stall_problem(&mut self, sensor: Option<SensorReading>, dt_s: f64) -> Option<StopReason> {
        let reading = sensor.filter(|_| self.tracking() == Tracking::Cadence)?;
        let stimulating = self.levels.iter().any(|l| !l.is_off());
        let still = reading.velocity_deg_s.abs() / DEG_S_PER_RPM < STALL_RPM;
        self.stalled_s = if stimulating && still {
            self.stalled_s + dt_s
        } else {
            0.0
        };
        (self.stalled_s > self.limits().max_stall_s + 1e-9).then_some(StopReason::CrankStalled {
            seconds: self.stalled_s,
        })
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
        } else if let Some(problem) = self.stall_problem(sensor, dt_s) {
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
            let (sent, limit) = match &self.delivery {
                Delivery::Levels(profile) if profile.resolution == Resolution::PulseWidth => {
                    match profile.channels.get(c) {
                        Some(channel) => {
                            deliverable_pulse(u, self.positions[c], &channel.levels, &limits)
                        }
                        None => (Stimulus::Off, None),
                    }
                }
                Delivery::Levels(profile) => {
                    let (level, limit) = deliverable_level(u, self.levels[c], &limits);
                    let sent = match profile.intensity(c, level) {
                        Some(intensity) => Stimulus::level_pulse(level, intensity),
                        None => Stimulus::Off,
                    };
                    (sent, limit)
                }
                Delivery::Continuous { .. } => (Stimulus::Continuous(u.clamp(0.0, 1.0)), None),
            };
            let level = match sent {
                Stimulus::Continuous(_) => Level::nearest(u),
                s => s.level(),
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
            // Saturated: in the top step of the channel's range, above the level below the cap.
            // With pulse-width resolution the charge can sit just under the cap for good without
            // reaching it; a muscle that needs that much is as unresponsive.
            let saturated = match sent {
                Stimulus::Pulse { .. } => {
                    sent.position() > f64::from(limits.max_level.saturating_sub(1)) + 1e-9
                }
                _ => level.get() >= limits.max_level,
            };
            self.saturated_s[c] = if saturated {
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
            self.positions[c] = sent.position();
            stimulus.push(sent);
        }
        Decision {
            stimulus,
            events,
            stopped: false,
            limited,
        }
    }
}
