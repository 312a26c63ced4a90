//! The one step from sensor to stimulator: take the newest sample, ask the controller, pass its
//! output through the safety gate, apply the gate's stimuli to the rig, return the step record.
//! Every loop runs exactly this; nothing else turns a controller's output into stimulation.

use std::time::Instant;

use super::Controller;
use super::rig::{Rig, RigFault};
use super::target::Target;
use crate::safety::{LimitCounts, SafetyEvent, SafetyGate, StopReason};
use crate::task::episode::StepRecord;
use crate::units::{CONTROL_PERIOD_S, Observation};

/// What a step needs besides the rig, the controller and the gate.
#[derive(Debug, Clone, Copy)]
pub struct StepInput {
    /// Index of the step in its episode.
    pub step: usize,
    pub target: Target,
    /// Time since the previous step's stimuli were sent, s (the gate's timers count it): one
    /// period, longer after a late step.
    pub dt_s: f64,
    /// Now, on the loop's clock: the sample's age is judged against it.
    pub now: Instant,
}

/// A step that was applied.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub record: StepRecord,
    /// Limits the gate applied as designed (rise, cap).
    pub limited: LimitCounts,
    /// Age of the sample the step started from, us (u64::MAX without one).
    pub sensor_age_us: u64,
}

/// Why a step was not applied. Either way nothing of this step reached the rig.
#[derive(Debug, Clone, PartialEq)]
pub enum StepEnd {
    /// The gate stopped (its events say why, once).
    Stopped {
        reason: StopReason,
        events: Vec<SafetyEvent>,
    },
    /// The rig could not apply the gate's stimuli.
    Fault(RigFault),
}

/// One control step. The record's time is the step's start in its episode.
pub fn step(
    rig: &mut dyn Rig,
    controller: &mut dyn Controller,
    gate: &mut SafetyGate,
    input: StepInput,
) -> Result<Step, StepEnd> {
    let sample = rig.sample();
    let true_fatigue = rig.true_fatigue();
    let observation = Observation {
        time_s: input.step as f64 * CONTROL_PERIOD_S,
        angle_rad: sample.map_or(0.0, |s| s.angle_deg.to_radians()),
        velocity_rad_s: sample.map_or(0.0, |s| s.velocity_deg_s.to_radians()),
    };
    let action = controller.act(&observation, &input.target);
    let decision = gate.step(&action, sample.map(|s| s.reading(input.now)), input.dt_s);
    if decision.stopped {
        let reason = gate
            .stop_reason()
            .cloned()
            .unwrap_or(StopReason::SessionEnded);
        return Err(StepEnd::Stopped {
            reason,
            events: decision.events,
        });
    }
    let sent: Vec<f64> = decision.stimulus.iter().map(|s| s.fraction()).collect();
    controller.delivered(&sent);
    rig.apply(&decision.stimulus, CONTROL_PERIOD_S)
        .map_err(StepEnd::Fault)?;
    let sensor_age_us = sample.map_or(u64::MAX, |s| {
        input.now.saturating_duration_since(s.received).as_micros() as u64
    });
    Ok(Step {
        record: StepRecord {
            step: input.step,
            target_deg: input.target.now_rad.to_degrees(),
            angle_deg: sample.map_or(0.0, |s| s.angle_deg),
            velocity_deg_s: sample.map_or(0.0, |s| s.velocity_deg_s),
            action,
            stimulus: decision.stimulus,
            true_fatigue,
        },
        limited: decision.limited,
        sensor_age_us,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::closed_loop::{Clock, SimulatedRig};
    use crate::model::patient::{PatientParams, SimulatedPatient, rest_angle};
    use crate::profile::Profile;
    use crate::units::{Plant, Stimulus};

    struct Fixed(f64);

    impl Controller for Fixed {
        fn name(&self) -> &str {
            "fixed"
        }
        fn reset(&mut self) {}
        fn act(&mut self, _: &Observation, _: &Target) -> Vec<f64> {
            vec![self.0]
        }
    }

    fn rig(clock: &Clock) -> SimulatedRig {
        let plant = Plant::VerticalArm;
        let patient =
            SimulatedPatient::new(plant, PatientParams::typical(), rest_angle(plant), true);
        SimulatedRig::new(patient, clock.clone())
    }

    fn input(clock: &Clock) -> StepInput {
        StepInput {
            step: 0,
            target: Target::hold(0.5),
            dt_s: CONTROL_PERIOD_S,
            now: clock.now(),
        }
    }

    #[test]
    fn a_step_sends_what_the_gate_lets_through_and_records_it() {
        let clock = Clock::simulated();
        let mut rig = rig(&clock);
        let mut gate = SafetyGate::new(Profile::demo());
        let done = step(&mut rig, &mut Fixed(1.0), &mut gate, input(&clock)).unwrap();
        // The demo profile ramps 3 levels per step: full output sends level 3.
        assert_eq!(done.record.levels(), [3]);
        assert_eq!(done.record.action, [1.0]);
        assert_eq!(done.record.target_deg, 0.5f64.to_degrees());
        let mut continuous = SafetyGate::continuous(Plant::VerticalArm);
        let done = step(&mut rig, &mut Fixed(0.3), &mut continuous, input(&clock)).unwrap();
        assert_eq!(done.record.stimulus, [Stimulus::Continuous(0.3)]);
    }

    #[test]
    fn a_stopped_step_sends_nothing() {
        let clock = Clock::simulated();
        let mut rig = rig(&clock);
        let before = rig.patient().observe();
        let mut gate = SafetyGate::new(Profile::demo());
        let end = step(&mut rig, &mut Fixed(f64::NAN), &mut gate, input(&clock)).unwrap_err();
        assert!(
            matches!(&end, StepEnd::Stopped { reason: StopReason::BadOutput(_), events } if events.len() == 1),
            "{end:?}"
        );
        assert_eq!(rig.patient().observe(), before, "the rig was not stepped");
    }
}
