//! A controller that knows what no real one can: the simulated patient itself and the whole
//! trajectory ahead. It is a rollout on the PID (Bertsekas's rollout algorithm): at every step
//! it plans a few blocks of held outputs, each from a grid or the PID's own, and then the PID
//! taking over, on a copy of the patient and of the gate (the very muscle, fatigue, table, cap
//! and rise limit), block by block (coordinate descent, from the PID's plan); it sends the
//! first output of the best plan, scored by the squared error over the horizon, as the RMSE
//! weighs it. The PID's own plan is among the candidates, so on a deterministic patient it does
//! at least as well as its PID over each horizon; what it reaches is a figure any controller
//! through the same delivery can reach, and says how much room a learned controller has above
//! the PID (`stimloop bench oracle`).
//!
//! Its copies stay the patient's only where nothing is left to chance: a simulated patient
//! with a perfect sensor. [`Oracle::divergence_deg`] says how far they drifted apart.

use crate::closed_loop::episode::{gate_for, target_of_step};
use crate::closed_loop::{Clock, Controller, Rig, SimulatedRig, Target};
use crate::control::pid::Pid;
use crate::model::patient::SimulatedPatient;
use crate::profile::Profile;
use crate::safety::{SafetyGate, SensorReading};
use crate::task::trajectory::Trajectory;
use crate::units::{CONTROL_PERIOD_S, Observation, PidGains};

/// How the oracle plans.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Planning {
    /// Steps planned ahead (the PID's after the tried output's).
    pub horizon: usize,
    /// Steps each planned block of outputs holds.
    pub hold: usize,
    /// Blocks planned before the PID takes over, and passes over them.
    pub blocks: usize,
    pub passes: usize,
    /// Outputs tried per block: this many evenly from 0 to 1 (an antagonist pair's net drive,
    /// biceps minus triceps, from -1 to 1), and the PID's own.
    pub outputs: usize,
}

impl Default for Planning {
    fn default() -> Self {
        Self {
            horizon: 15,
            hold: 2,
            blocks: 1,
            passes: 1,
            outputs: 21,
        }
    }
}

/// The patient, the gate and the PID as they are at a step.
#[derive(Clone)]
struct World {
    rig: SimulatedRig,
    gate: SafetyGate,
    pid: Pid,
}

pub struct Oracle {
    start: World,
    /// As they are now: stepped with every output sent.
    now: World,
    targets_rad: Vec<f64>,
    planning: Planning,
    step: usize,
    divergence_deg: f64,
}

impl Oracle {
    /// An oracle on `gains`' PID for an episode of `patient` (an arm, as it is now)
    /// through `delivery`'s gate (see [`gate_for`]) along `trajectory`, as
    /// [`simulated_episode`] runs it.
    ///
    /// [`simulated_episode`]: crate::closed_loop::episode::simulated_episode
    pub fn for_episode(
        patient: &SimulatedPatient,
        delivery: Option<&Profile>,
        trajectory: &Trajectory,
        gains: PidGains,
        planning: Planning,
    ) -> Self {
        let steps = (trajectory.duration() / CONTROL_PERIOD_S).round() as usize;
        let start = World {
            rig: SimulatedRig::new(patient.clone(), Clock::simulated()),
            gate: gate_for(delivery, patient.plant()),
            pid: Pid::new(gains, patient.channels().len()),
        };
        Self {
            now: start.clone(),
            start,
            targets_rad: (0..steps).map(|k| target_of_step(trajectory, k)).collect(),
            planning,
            step: 0,
            divergence_deg: 0.0,
        }
    }

    /// The largest gap between the angle observed and the one the oracle's copy holds, deg (0
    /// while the copy is the patient).
    pub fn divergence_deg(&self) -> f64 {
        self.divergence_deg
    }

    fn target(&self, k: usize) -> Target {
        Target::of_series(
            &self.targets_rad,
            k.min(self.targets_rad.len().saturating_sub(1)),
        )
    }

    /// Steps `world` once with `outputs` (None: what its PID asks): the squared error (rad^2)
    /// of the step's target against the angle it ends at, and the outputs; None where the gate
    /// stops.
    fn advance(
        &self,
        world: &mut World,
        k: usize,
        outputs: Option<&[f64]>,
    ) -> Option<(f64, Vec<f64>)> {
        let seen = world.rig.patient().observe();
        let observation = Observation {
            time_s: k as f64 * CONTROL_PERIOD_S,
            ..seen
        };
        let target = self.target(k);
        // The PID runs either way, as it would inside the loop, so it takes over where it is.
        let asked = world.pid.act(&observation, &target);
        let outputs = outputs.map_or(asked, <[f64]>::to_vec);
        let reading = SensorReading::healthy(seen.angle_rad.to_degrees(), 0);
        let decision = world.gate.step(&outputs, Some(reading), CONTROL_PERIOD_S);
        if decision.stopped {
            return None;
        }
        let sent: Vec<f64> = decision.stimulus.iter().map(|s| s.fraction()).collect();
        world.pid.delivered(&sent);
        world.rig.apply(&decision.stimulus, CONTROL_PERIOD_S).ok()?;
        let error = target.now_rad - world.rig.patient().observe().angle_rad;
        Some((error * error, outputs))
    }

    /// The cost of `plan`: each block's outputs (None: the PID's) held for the hold, then the
    /// PID's.
    fn cost(&self, plan: &[Option<Vec<f64>>]) -> f64 {
        let mut world = self.now.clone();
        let mut cost = 0.0;
        let hold = self.planning.hold.max(1);
        for j in 0..self.planning.horizon.max(1) {
            let tried = plan.get(j / hold).and_then(|b| b.as_deref());
            match self.advance(&mut world, self.step + j, tried) {
                Some((c, _)) => cost += c,
                None => return f64::INFINITY,
            }
        }
        cost
    }
}

impl Controller for Oracle {
    fn name(&self) -> &str {
        "oracle"
    }

    fn reset(&mut self) {
        self.now = self.start.clone();
        self.now.rig.episode_begins();
        self.now.gate.delivered_off();
        self.now.pid.reset();
        self.step = 0;
    }

    fn act(&mut self, observation: &Observation, _: &Target) -> Vec<f64> {
        let held = self.now.rig.patient().observe().angle_rad;
        self.divergence_deg = self
            .divergence_deg
            .max((observation.angle_rad - held).abs().to_degrees());
        let channels = self.now.rig.channels().len();
        let grid = self.planning.outputs.max(2);
        let candidate = |i: usize| {
            let share = i as f64 / (grid - 1) as f64;
            match channels {
                // One muscle of the pair at a time, as its PID drives them.
                2 => {
                    let drive = 2.0 * share - 1.0;
                    vec![drive.max(0.0), (-drive).max(0.0)]
                }
                _ => vec![share; channels],
            }
        };
        let mut plan: Vec<Option<Vec<f64>>> = vec![None; self.planning.blocks.max(1)];
        let mut best = self.cost(&plan);
        for _ in 0..self.planning.passes.max(1) {
            for b in 0..plan.len() {
                for i in 0..=grid {
                    let mut tried = plan.clone();
                    // The last candidate is the PID's own output.
                    tried[b] = (i < grid).then(|| candidate(i));
                    let cost = self.cost(&tried);
                    if cost < best {
                        (best, plan) = (cost, tried);
                    }
                }
            }
        }
        // The copy takes the step the patient takes: the same output through the same gate.
        let mut world = self.now.clone();
        let sent = self.advance(&mut world, self.step, plan[0].as_deref());
        self.now = world;
        self.step += 1;
        // Where even the best stops the gate, the real gate stops on the same output.
        sent.map_or_else(|| vec![0.0; channels], |(_, outputs)| outputs)
    }
}
