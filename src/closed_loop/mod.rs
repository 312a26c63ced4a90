//! The one loop of the design, everywhere: a [`Rig`] (the seam between the simulated and the
//! real patient) driven one [`step`] at a time: newest sample -> controller -> safety gate ->
//! the gate's stimuli applied -> a step record. Evaluation, training, PID tuning, the fatigue
//! probe, sessions, calibration bursts and the app's synthetic data all run this step; a session
//! only adds pacing, commands and publishing around it.
pub mod clock;
pub mod episode;
pub mod rig;
pub mod simulated;
pub mod step;
pub mod target;

pub use clock::Clock;
pub use rig::{ElbowSample, Rig, RigFault, StopOnDrop};
pub use simulated::SimulatedRig;
pub use step::{Step, StepEnd, step};
pub use target::{PREVIEW_STEPS, SHORT_PREVIEW_POINTS, Target};

use crate::units::Observation;

/// A controller: observation + target -> output per channel (0..1 of the table or of full
/// stimulation), which the safety gate turns into stimuli.
pub trait Controller {
    /// Short name for logs and reports.
    fn name(&self) -> &str;

    /// Forgets everything about the previous run.
    fn reset(&mut self);

    /// Output (0..1 per channel) for the coming control period, towards `target` (now and the
    /// coming steps', which a controller may anticipate).
    fn act(&mut self, observation: &Observation, target: &Target) -> Vec<f64>;

    /// What the gate sent for the step just decided, per channel (0..1: the level / 20, or the
    /// continuous value): a controller whose output the gate cut (the profile's cap, the rise
    /// limit) can stop integrating. Called by the step after every decision it applies.
    fn delivered(&mut self, _stimulation: &[f64]) {}
}
