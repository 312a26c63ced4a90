//! The hardware rig: a RehaStim 1 and the elbow sensor behind the session's [`Rig`] trait.
//!
//! Built from the patient's profile: its channels (muscle group, stimulator output, level
//! table) and stimulation frequency. `start` sends Channel List Mode Init for the profile's
//! outputs at the profile's frequency; `apply` sends one Update per control step, acknowledged
//! before it returns (channels without a pulse get 0 mA / 0 us); `stop` sends Stop. Dropping the
//! rig drops the driver, which sends Stop.
//!
//! Defence in depth: the safety gate decides every pulse, and the rig still refuses (with a
//! Stop) any pulse that is not one of the channel's first `max_level` table levels within the
//! profile's current and pulse-width limits, or, with `resolution = "pulse-width"`, a level's
//! current with a pulse width between its own and the next level's charge
//! ([`Profile::allowed_pulses`]). The pulse width goes on the wire as it is, in the protocol's
//! 1 us resolution.
//!
//! Samples carry what the gate needs to trust them: the sensor's CALIBRATED and fault flags,
//! since when the angle has been bit-identical (a frozen sensor repeats its last value), and
//! since when every sample has been flagged degraded, and whether it measures the profile's
//! joint (a crank sample for a cycling profile, an elbow sample for an arm's): the gate stops on
//! a sensor in the wrong mode, before any pulse.

use crate::closed_loop::rig::{ElbowSample, Rig, RigFault};
use crate::hw::imu::ImuFlags;
use crate::hw::rehastim::{RehaStim, StimPort, StimulatorError};
use crate::hw::sciencemode::{
    Channel, ChannelListInit, ChannelSet, ChannelUpdate, Current, PulseMode, PulseWidth,
    RangeError, TimingError, Update,
};
use crate::hw::sensor_port::SensorPort;
use crate::profile::{AllowedPulses, Profile};
use crate::safety::EmergencyStop;
use crate::units::{Intensity, MuscleGroup, Stimulus, Tracking};
use std::time::Instant;

/// Why a profile cannot drive the stimulator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigConfigError {
    #[error("profile channel {index}: {source}")]
    Channel { index: usize, source: RangeError },
    #[error("frequency: {0}")]
    Frequency(RangeError),
    #[error("channel list timing: {0}")]
    Timing(TimingError),
}

pub struct HardwareRig<P: StimPort> {
    groups: Vec<MuscleGroup>,
    /// Stimulator output of each profile channel, in profile order.
    outputs: Vec<Channel>,
    /// Pulses each channel may receive: its table up to the profile's maximum level, and
    /// between its levels with pulse-width resolution.
    allowed: Vec<Vec<AllowedPulses>>,
    init: ChannelListInit,
    stim: RehaStim<P>,
    sensor: SensorPort,
    /// What the profile's plant needs the sensor to measure.
    tracking: Tracking,
    /// Since when every sample seen was flagged degraded.
    degraded_since: Option<Instant>,
}

impl<P: StimPort> HardwareRig<P> {
    /// Checks that the profile's outputs and frequency make a valid Channel List Mode Init
    /// (single pulses); sends nothing.
    pub fn new(
        profile: &Profile,
        stim: RehaStim<P>,
        sensor: SensorPort,
    ) -> Result<Self, RigConfigError> {
        let outputs = profile
            .channels
            .iter()
            .enumerate()
            .map(|(index, c)| {
                Channel::new(c.stimulator_channel)
                    .map_err(|source| RigConfigError::Channel { index, source })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let active: ChannelSet = outputs.iter().copied().collect();
        let init = ChannelListInit::at_frequency(profile.frequency_hz, active)
            .map_err(RigConfigError::Frequency)?;
        init.check_timing(PulseMode::Single)
            .map_err(RigConfigError::Timing)?;
        let allowed = (0..profile.channels.len())
            .map(|c| profile.allowed_pulses(c))
            .collect();
        Ok(Self {
            tracking: profile.plant.tracking(),
            groups: profile.channels.iter().map(|c| c.group).collect(),
            outputs,
            allowed,
            init,
            stim,
            sensor,
            degraded_since: None,
        })
    }

    /// The Init `start` sends (its period is the profile's frequency rounded to 0.5 ms steps).
    pub fn init_command(&self) -> &ChannelListInit {
        &self.init
    }

    pub fn sensor(&self) -> &SensorPort {
        &self.sensor
    }

    /// Whether a sample with `flags` measures what the profile's plant needs.
    fn measures_the_plant(&self, flags: ImuFlags) -> bool {
        flags.crank() == (self.tracking == Tracking::Cadence)
    }

    /// Sends Stop and returns `fault` (the Stop's own failure, if any, is in the driver's
    /// errors; here the first fault is what matters).
    fn stop_with(&mut self, fault: RigFault) -> RigFault {
        let _ = self.stim.stop();
        fault
    }

    fn update_for(&self, pulses: &[Option<Intensity>]) -> Result<Update, RigFault> {
        let mut entries = Vec::with_capacity(pulses.len());
        let channels = self.outputs.iter().zip(&self.allowed);
        for (i, (pulse, (&output, allowed))) in pulses.iter().zip(channels).enumerate() {
            let (pulse_width, current) = match pulse {
                None => (PulseWidth::ZERO, Current::ZERO),
                Some(p) if !allowed.iter().any(|a| a.contains(*p)) => {
                    return Err(RigFault::Refused(format!(
                        "channel {}: {} mA / {} us is not an allowed pulse of the profile",
                        i + 1,
                        p.current_ma,
                        p.pulse_width_us
                    )));
                }
                Some(p) => {
                    let range = |e: RangeError| RigFault::Refused(e.to_string());
                    (
                        PulseWidth::from_micros(p.pulse_width_us).map_err(range)?,
                        Current::from_milliamps(p.current_ma).map_err(range)?,
                    )
                }
            };
            let mode = PulseMode::Single;
            let update = ChannelUpdate {
                mode,
                pulse_width,
                current,
            };
            entries.push((output, update));
        }
        // The wire carries no channel numbers: blocks go in increasing output order.
        entries.sort_by_key(|&(ch, _)| ch);
        Update::new(self.init.channels(), entries).map_err(|e| RigFault::Refused(e.to_string()))
    }
}

/// The driver's failure as the loop sees it: the link, or a refusal.
fn rig_fault(e: StimulatorError) -> RigFault {
    if e.is_link() {
        RigFault::Link(e.to_string())
    } else {
        RigFault::Refused(e.to_string())
    }
}

impl<P: StimPort> Rig for HardwareRig<P> {
    fn channels(&self) -> &[MuscleGroup] {
        &self.groups
    }

    fn start(&mut self) -> Result<(), RigFault> {
        let init = self.init;
        self.stim.init(&init).map_err(rig_fault)
    }

    fn sample(&mut self) -> Option<ElbowSample> {
        let snapshot = self.sensor.snapshot();
        let (s, received) = snapshot.newest?;
        // Judged on the samples this rig takes (one per step): a non-degraded sample between
        // two steps is not seen, which errs on the side of stopping.
        self.degraded_since = if s.flags.degraded() {
            Some(self.degraded_since.unwrap_or(received))
        } else {
            None
        };
        Some(ElbowSample {
            angle_deg: s.angle_rad.to_degrees(),
            velocity_deg_s: s.velocity_rad_s.to_degrees(),
            received,
            unchanged_since: snapshot.unchanged_since.unwrap_or(received),
            degraded_since: self.degraded_since,
            calibrated: s.flags.calibrated(),
            fault: s.flags.fault(),
            wrong_mode: !self.measures_the_plant(s.flags),
        })
    }

    /// Sends the Update and returns once it is acknowledged; the session's clock paces the
    /// steps, so `period_s` is not used here. Continuous stimulation is refused (Stop sent):
    /// only the profile's levels go on the wire.
    fn apply(&mut self, stimuli: &[Stimulus], _period_s: f64) -> Result<(), RigFault> {
        let mut pulses = Vec::with_capacity(stimuli.len());
        for s in stimuli {
            match s {
                Stimulus::Continuous(_) => {
                    let fault = RigFault::Refused(
                        "continuous stimulation is for simulation; a stimulator takes levels"
                            .into(),
                    );
                    return Err(self.stop_with(fault));
                }
                s => pulses.push(s.intensity()),
            }
        }
        if pulses.len() != self.outputs.len() {
            let (expected, got) = (self.outputs.len(), pulses.len());
            return Err(self.stop_with(RigFault::ChannelCount { expected, got }));
        }
        if let Some(why) = self.sensor.ended() {
            return Err(self.stop_with(RigFault::Sensor(why)));
        }
        if self.stim.active().is_none() {
            let fault = RigFault::Refused("update before start (no Init in force)".into());
            return Err(self.stop_with(fault));
        }
        let update = match self.update_for(&pulses) {
            Ok(update) => update,
            Err(fault) => return Err(self.stop_with(fault)),
        };
        // The driver has already sent Stop when this fails.
        self.stim.update(&update).map_err(rig_fault)
    }

    fn stop(&mut self) -> Result<(), RigFault> {
        self.stim.stop().map_err(rig_fault)
    }

    fn watch_emergency_stop(&mut self, estop: &EmergencyStop) {
        self.stim.watch_emergency_stop(estop);
    }
}

#[cfg(test)]
mod tests;
