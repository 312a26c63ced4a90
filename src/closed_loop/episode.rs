//! An episode run unpaced, on a simulated clock (evaluation, training, PID tuning, the fatigue
//! probe): the same start and the same [`step`] as a session's episode, without the ticker,
//! commands and publishing a session adds around it.
//!
//! On a gate stop the episode ends there, as a session's would: its log keeps the steps so far
//! and says why it stopped (training learns from those steps; evaluation reports the stop).

use std::time::Duration;

use super::Controller;
use super::clock::Clock;
use super::rig::{Rig, RigFault};
use super::simulated::SimulatedRig;
use super::step::{StepEnd, StepInput, step};
use super::target::Target;
use crate::model::patient::SimulatedPatient;
use crate::profile::Profile;
use crate::safety::SafetyGate;
use crate::task::episode::{ElbowState, EpisodeLog};
use crate::task::trajectory::Trajectory;
use crate::units::{CONTROL_PERIOD_S, Plant};

/// The target of step `k` of an episode along `trajectory` (which repeats if the episode is
/// longer), rad.
pub fn target_of_step(trajectory: &Trajectory, k: usize) -> f64 {
    let t = k as f64 * CONTROL_PERIOD_S;
    trajectory.target_at(t % trajectory.duration().max(CONTROL_PERIOD_S))
}

/// What every episode starts with, paced or not: the rig prepared, the gate ramping from 0,
/// the controller fresh.
pub fn start_episode(
    rig: &mut dyn Rig,
    controller: &mut dyn Controller,
    gate: &mut SafetyGate,
) -> Result<(), RigFault> {
    rig.start()?;
    rig.episode_begins();
    gate.delivered_off();
    controller.reset();
    Ok(())
}

/// Runs `steps` steps of `controller` on `rig` through `gate` along `trajectory`, advancing
/// `clock` (simulated) one period per step. A rig fault is an error; a gate stop ends the log.
pub fn run_episode(
    rig: &mut dyn Rig,
    controller: &mut dyn Controller,
    gate: &mut SafetyGate,
    trajectory: &Trajectory,
    steps: usize,
    clock: &Clock,
) -> Result<EpisodeLog, RigFault> {
    start_episode(rig, controller, gate)?;
    let period = Duration::from_secs_f64(CONTROL_PERIOD_S);
    let mut log = EpisodeLog::new(rig.channels().to_vec());
    log.records.reserve(steps);
    for k in 0..steps {
        let input = StepInput {
            step: k,
            target: Target::along(trajectory, k, steps),
            dt_s: CONTROL_PERIOD_S,
            now: clock.now(),
        };
        match step(rig, controller, gate, input) {
            Ok(done) => log.records.push(done.record),
            Err(StepEnd::Fault(fault)) => {
                let _ = rig.stop();
                return Err(fault);
            }
            Err(StepEnd::Stopped { reason, .. }) => {
                let _ = rig.stop();
                log.stopped = Some(reason.to_string());
                break;
            }
        }
        clock.advance(period);
    }
    log.end = rig.sample().map(|s| ElbowState {
        angle_deg: s.angle_deg,
        velocity_deg_s: s.velocity_deg_s,
    });
    Ok(log)
}

/// The gate a simulated run goes through: `delivery`'s levels and limits (what a session
/// sends), or the paper's continuous stimulation without a profile.
pub fn gate_for(delivery: Option<&Profile>, plant: Plant) -> SafetyGate {
    match delivery {
        Some(profile) => SafetyGate::new(profile.clone()),
        None => SafetyGate::continuous(plant),
    }
}

/// One unpaced episode of `controller` on a simulated patient along `trajectory` (its whole
/// length), through `delivery`'s gate (see [`gate_for`]). Fails when the profile does not drive
/// the patient's channels.
pub fn simulated_episode(
    patient: SimulatedPatient,
    delivery: Option<&Profile>,
    controller: &mut dyn Controller,
    trajectory: &Trajectory,
) -> Result<EpisodeLog, RigFault> {
    SimulatedSession::new(patient, delivery)?.episode(controller, trajectory)
}

/// Unpaced episodes of one simulated patient, one after another with rests between, as a
/// session runs them: the patient's fatigue carries over from one to the next and recovers
/// over each rest.
pub struct SimulatedSession {
    rig: SimulatedRig,
    gate: SafetyGate,
    clock: Clock,
}

impl SimulatedSession {
    /// Fails when `delivery`'s profile does not drive the patient's channels.
    pub fn new(patient: SimulatedPatient, delivery: Option<&Profile>) -> Result<Self, RigFault> {
        let channels = patient.channels().len();
        if let Some(profile) = delivery.filter(|p| p.channels.len() != channels) {
            return Err(RigFault::ChannelCount {
                expected: channels,
                got: profile.channels.len(),
            });
        }
        let gate = gate_for(delivery, patient.plant());
        let clock = Clock::simulated();
        let rig = SimulatedRig::new(patient, clock.clone());
        Ok(Self { rig, gate, clock })
    }

    /// One episode along `trajectory` (its whole length).
    pub fn episode(
        &mut self,
        controller: &mut dyn Controller,
        trajectory: &Trajectory,
    ) -> Result<EpisodeLog, RigFault> {
        let steps = (trajectory.duration() / CONTROL_PERIOD_S).round() as usize;
        let (rig, gate, clock) = (&mut self.rig, &mut self.gate, &self.clock);
        run_episode(rig, controller, gate, trajectory, steps, clock)
    }

    /// `seconds` without stimulation (the next episode's gate ramps from 0 again).
    pub fn rest(&mut self, seconds: f64) {
        let period = Duration::from_secs_f64(CONTROL_PERIOD_S);
        for _ in 0..(seconds / CONTROL_PERIOD_S).round() as usize {
            self.rig.idle(CONTROL_PERIOD_S);
            self.clock.advance(period);
        }
    }
}
