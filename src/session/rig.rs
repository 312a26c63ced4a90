//! What a session drives: a patient's limb, stimulated with the safety gate's pulses.
//!
//! Two kinds exist: the built-in simulated patient (pulses -> recruitment -> excitation) and the
//! hardware rig (RehaStim 1 + IMU, real or emulated behind pseudo-terminals). The session loop
//! never knows which it drives. Only the safety gate's decisions reach `apply`.

use std::time::{Duration, Instant};

use crate::model::arm::MuscleGroup;
use crate::profile::Intensity;

/// The newest elbow reading a rig has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElbowSample {
    pub angle_deg: f64,
    pub velocity_deg_s: f64,
    /// When it arrived (hardware) or was computed (simulation).
    pub received: Instant,
    /// The sensor's own flags say its estimate is degraded (saturated gyro, disturbed accel).
    pub degraded: bool,
}

/// Why a rig could not do what it was asked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigFault {
    #[error("stimulator: {0}")]
    Stimulator(String),
    #[error("sensor: {0}")]
    Sensor(String),
    #[error("pulses for {got} channels, the rig has {expected}")]
    ChannelCount { expected: usize, got: usize },
}

pub trait Rig: Send {
    /// Muscle group on each channel, in the profile's channel order.
    fn channels(&self) -> &[MuscleGroup];

    /// Prepares stimulation (Channel List Mode initialisation on a RehaStim); nothing is
    /// stimulated yet.
    fn start(&mut self) -> Result<(), RigFault>;

    /// The newest elbow sample, if any arrived yet.
    fn sample(&mut self) -> Option<ElbowSample>;

    /// Applies one control period's pulses (None = channel off). A simulated rig advances its
    /// model by `period_s`; hardware sends an update and returns once it is acknowledged.
    fn apply(&mut self, pulses: &[Option<Intensity>], period_s: f64) -> Result<(), RigFault>;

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
    fresh: Duration,
    wait: Duration,
) -> Result<ElbowSample, RigFault> {
    let deadline = Instant::now() + wait;
    loop {
        if let Some(s) = rig.sample().filter(|s| s.received.elapsed() <= fresh) {
            return Ok(s);
        }
        if Instant::now() >= deadline {
            return Err(RigFault::Sensor(format!(
                "no sample within {} ms of the start",
                wait.as_millis()
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
