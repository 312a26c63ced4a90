//! The seam between the two worlds: what every loop drives. A rig is a patient's limb behind
//! the safety gate's stimuli: the built-in simulated patient (pulses -> recruitment ->
//! excitation, or the paper's continuous stimulation), or the hardware rig (RehaStim 1 + IMU,
//! real or emulated behind pseudo-terminals). The step never knows which it drives. Only the
//! safety gate's decisions reach `apply`.

use std::time::{Duration, Instant};

use super::clock::Clock;
use crate::safety::{EmergencyStop, SensorReading, StopReason};
use crate::units::{MuscleGroup, Stimulus};

/// The newest elbow reading a rig has, with what the safety gate needs to trust it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElbowSample {
    pub angle_deg: f64,
    pub velocity_deg_s: f64,
    /// When it arrived (hardware) or was computed (simulation).
    pub received: Instant,
    /// Since when the angle has been bit-identical: the arrival of the first sample of the run
    /// of identical angles that ends with this one (`received` when it just changed).
    pub unchanged_since: Instant,
    /// Since when every sample has been flagged degraded (saturated gyro, disturbed
    /// accelerometer); None when this one is not.
    pub degraded_since: Option<Instant>,
    /// The sensor reports CALIBRATED (its zero was set).
    pub calibrated: bool,
    /// The sensor flags a fault of its own (I2C failure, NaN).
    pub fault: bool,
    /// The sensor measures the other joint than the profile's plant (its mode is wrong).
    pub wrong_mode: bool,
}

impl ElbowSample {
    /// A healthy, calibrated sample that arrived at `received` (the simulated patient's).
    pub fn healthy(angle_deg: f64, velocity_deg_s: f64, received: Instant) -> Self {
        Self {
            angle_deg,
            velocity_deg_s,
            received,
            unchanged_since: received,
            degraded_since: None,
            calibrated: true,
            fault: false,
            wrong_mode: false,
        }
    }

    /// The reading the safety gate judges, as seen at `now`.
    pub fn reading(&self, now: Instant) -> SensorReading {
        let ms = |since: Instant| now.saturating_duration_since(since).as_millis() as u64;
        SensorReading {
            angle_deg: self.angle_deg,
            velocity_deg_s: self.velocity_deg_s,
            age_ms: ms(self.received),
            unchanged_ms: ms(self.unchanged_since),
            degraded_ms: self.degraded_since.map_or(0, ms),
            calibrated: self.calibrated,
            fault: self.fault,
            wrong_mode: self.wrong_mode,
        }
    }
}

/// Why a rig could not do what it was asked, keeping the driver's distinction.
#[derive(
    Debug,
    Clone,
    PartialEq,
    thiserror::Error,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
pub enum RigFault {
    /// The link to the stimulator failed: no answer, a write that failed or blocked, the port
    /// gone.
    #[error("stimulator link: {0}")]
    Link(String),
    /// The stimulator (NAK, an ack for another command) or the rig itself (a pulse outside the
    /// profile, an update before Init) refused.
    #[error("stimulator refused: {0}")]
    Refused(String),
    /// The elbow sensor's stream ended or failed.
    #[error("sensor: {0}")]
    Sensor(String),
    #[error("pulses for {got} channels, the rig has {expected}")]
    ChannelCount { expected: usize, got: usize },
}

impl RigFault {
    /// The safety stop this fault causes, of the same kind.
    pub fn stop_reason(&self) -> StopReason {
        match self {
            RigFault::Link(why) => StopReason::StimulatorLink(why.clone()),
            RigFault::Refused(why) => StopReason::StimulatorRefused(why.clone()),
            RigFault::Sensor(why) => StopReason::SensorLost(why.clone()),
            RigFault::ChannelCount { .. } => StopReason::StimulatorRefused(self.to_string()),
        }
    }
}

pub trait Rig: Send {
    /// Muscle group on each channel, in the profile's channel order.
    fn channels(&self) -> &[MuscleGroup];

    /// Prepares stimulation (Channel List Mode initialisation on a RehaStim); nothing is
    /// stimulated yet.
    fn start(&mut self) -> Result<(), RigFault>;

    /// The newest elbow sample, if any arrived yet.
    fn sample(&mut self) -> Option<ElbowSample>;

    /// Applies one control period's stimuli, one per channel. A simulated rig advances its
    /// model by `period_s`; hardware sends an update and returns once it is acknowledged (and
    /// refuses continuous stimulation, which no stimulator takes).
    fn apply(&mut self, stimuli: &[Stimulus], period_s: f64) -> Result<(), RigFault>;

    /// A control episode begins (after `start`): the simulated patient's crank, if it stands
    /// still, is pushed off, as a therapist pushes the pedals at the start of each ride. Nothing
    /// to do on an arm, or on a wire (the real bike is pushed by hand). Calibration bursts are
    /// no episode: their crank stays where it is.
    fn episode_begins(&mut self) {}

    /// Lets one period pass with no stimulation (rests, pauses). A simulated rig advances its
    /// model; on hardware time passes by itself.
    fn idle(&mut self, _period_s: f64) {}

    /// Stops all stimulation (the ScienceMode Stop command). Must be safe to call at any time,
    /// repeatedly, and after a fault.
    fn stop(&mut self) -> Result<(), RigFault>;

    /// Fatigue per channel (1 - force capacity) where it is known: in simulation.
    fn true_fatigue(&self) -> Option<Vec<f64>> {
        None
    }

    /// Hands the rig the emergency stop of whoever drives it: a rig on a wire gives it to its
    /// stimulation watchdog, which writes Stop when it is pressed even if the driving thread is
    /// stuck. Nothing to do where nothing is on a wire.
    fn watch_emergency_stop(&mut self, _estop: &EmergencyStop) {}

    /// Hands the rig the loop's clock: a simulated rig stamps its samples with it (a rig on a
    /// wire stamps them with their arrival on the wall clock).
    fn use_clock(&mut self, _clock: &Clock) {}
}

/// Holds a rig; dropping it (on any way out, unwinding included) stops stimulation.
pub struct StopOnDrop(pub Box<dyn Rig>);

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        if let Err(e) = self.0.stop() {
            tracing::error!("stopping the stimulator on the way out failed: {e}");
        }
    }
}

/// Waits up to `wait` for a sample no older than `fresh` (a sensor just opened has sent nothing
/// yet); nothing may be stimulated before one arrives.
pub fn await_fresh_sample(
    rig: &mut dyn Rig,
    clock: &Clock,
    fresh: Duration,
    wait: Duration,
) -> Result<ElbowSample, RigFault> {
    let deadline = clock.now() + wait;
    loop {
        let now = clock.now();
        if let Some(s) = rig
            .sample()
            .filter(|s| now.saturating_duration_since(s.received) <= fresh)
        {
            return Ok(s);
        }
        if now >= deadline {
            return Err(RigFault::Sensor(format!(
                "no sample within {} ms of the start",
                wait.as_millis()
            )));
        }
        // On a simulated clock waiting is moving it: the deadline is reached either way.
        if clock.is_simulated() {
            clock.advance(Duration::from_millis(5));
        } else {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}
