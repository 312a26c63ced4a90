//! The arm26 elbow: six muscles on a one-degree-of-freedom forearm, vertical (gravity) or on a table.
//!
//! Integration, staggered per substep: the elbow's velocity from the tendon forces of the current
//! state (joint damping and the stiff joint limit implicit), the angle from the new velocity, then each fibre by implicit Euler to its musculotendon length
//! at the new angle, then activations and fatigue. The default 10 ms substep keeps every OpenSim
//! reference run within 1.6 deg RMSE at 50x MuJoCo's speed; 2 ms brings it under 1 deg.

use serde::{Deserialize, Serialize};

pub use super::condition::MuscleCondition;
use super::curves::MuscleCurves;
use super::fatigue::FatigueState;
use super::geometry::{MUSCLE_COUNT, PathFit, arm26_paths};
use super::muscle::{Fiber, MIN_ACTIVATION, MuscleParams, Musculotendon};
use crate::units::{MuscleGroup, Plant};

/// arm26's muscles (OpenSim's figures), in the order of excitation files.
pub const MUSCLES: [MuscleParams; MUSCLE_COUNT] = [
    MuscleParams::millard("TRIlong", 798.52, 0.134, 0.143, 0.20944),
    MuscleParams::millard("TRIlat", 624.3, 0.1138, 0.098, 0.15708),
    MuscleParams::millard("TRImed", 624.3, 0.1138, 0.0908, 0.15708),
    MuscleParams::millard("BIClong", 624.3, 0.1157, 0.2723, 0.0),
    MuscleParams::millard("BICshort", 435.56, 0.1321, 0.1923, 0.0),
    MuscleParams::millard("BRA", 987.26, 0.0858, 0.0535, 0.0),
];

/// Group of each muscle in [`MUSCLES`].
pub const MUSCLE_GROUPS: [MuscleGroup; MUSCLE_COUNT] = [
    MuscleGroup::Triceps,
    MuscleGroup::Triceps,
    MuscleGroup::Triceps,
    MuscleGroup::Biceps,
    MuscleGroup::Biceps,
    MuscleGroup::Biceps,
];

/// Mechanical parameters of the elbow. Defaults in [`ArmParams::for_plant`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArmParams {
    /// Forearm and hand inertia about the elbow axis, kg m^2 (arm26: 0.020062 + 1.534315 * 0.181479^2).
    pub inertia: f64,
    /// Gravity torque amplitude m g d, N m (torque = -amplitude * sin q); 0 on the table.
    pub gravity_torque: f64,
    /// Viscous joint damping, N m s/rad.
    pub joint_damping: f64,
    /// Joint range, rad (0..130 deg).
    pub lower_limit: f64,
    pub upper_limit: f64,
    /// Passive limit torque beyond the range: stiffness (N m/rad) and damping (N m s/rad).
    pub limit_stiffness: f64,
    pub limit_damping: f64,
    /// Integration substep, s.
    pub substep: f64,
}

impl ArmParams {
    pub fn for_plant(plant: Plant) -> Self {
        let mass = 1.534315;
        let com = 0.181479;
        Self {
            inertia: 0.020062 + mass * com * com,
            // Only the vertical arm lifts its forearm against gravity.
            gravity_torque: if plant == Plant::VerticalArm {
                mass * 9.8066 * com
            } else {
                0.0
            },
            joint_damping: 0.02,
            lower_limit: 0.0,
            upper_limit: 130f64.to_radians(),
            limit_stiffness: 20000.0,
            limit_damping: 40.0,
            substep: 0.01,
        }
    }
}

/// The full simulator state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArmState {
    /// Simulated time, s.
    pub time: f64,
    /// Elbow flexion, rad, and its rate, rad/s.
    pub angle: f64,
    pub velocity: f64,
    pub activation: [f64; MUSCLE_COUNT],
    pub fatigue: [FatigueState; MUSCLE_COUNT],
    /// Fibre length, velocity and tendon force of each muscle at arm26 strength.
    pub fiber: [Fiber; MUSCLE_COUNT],
    /// Tendon force of each muscle with the patient's strength, N.
    pub tendon_force: [f64; MUSCLE_COUNT],
}

/// The simulated elbow with its muscles.
#[derive(Debug, Clone)]
pub struct Arm {
    params: ArmParams,
    muscles: [Musculotendon; MUSCLE_COUNT],
    paths: &'static [PathFit; MUSCLE_COUNT],
    /// Moment arms at the current angle, m (computed with the lengths in each substep).
    moment_arms: [f64; MUSCLE_COUNT],
    curves: &'static MuscleCurves,
    condition: [MuscleCondition; MUSCLE_COUNT],
    fatigue_enabled: bool,
    state: ArmState,
}

impl Arm {
    /// An arm at rest at `angle` rad with minimal activation and its fibres in equilibrium
    /// (OpenSim's initial state), fresh muscles of arm26 strength.
    pub fn new(params: ArmParams, angle: f64) -> Self {
        let fresh = MuscleCondition::of_model();
        let paths = arm26_paths();
        let curves = MuscleCurves::shared();
        let muscles = MUSCLES.map(Musculotendon::new);
        let fiber = std::array::from_fn(|i| {
            let (length, _) = paths[i].length_and_moment_arm(angle);
            muscles[i].equilibrium(curves, length, MIN_ACTIVATION)
        });
        Self {
            params,
            muscles,
            paths,
            moment_arms: std::array::from_fn(|i| paths[i].length_and_moment_arm(angle).1),
            curves,
            condition: [fresh; MUSCLE_COUNT],
            fatigue_enabled: false,
            state: ArmState {
                time: 0.0,
                angle,
                velocity: 0.0,
                activation: [MIN_ACTIVATION; MUSCLE_COUNT],
                fatigue: [FatigueState::fresh(); MUSCLE_COUNT],
                tendon_force: fiber.map(|f| f.tendon_force),
                fiber,
            },
        }
    }

    /// Sets strength and fatigue rates of one muscle and its current fatigue; enables fatigue.
    pub fn set_condition(&mut self, muscle: usize, condition: MuscleCondition, fatigued: f64) {
        self.condition[muscle] = condition;
        self.state.fatigue[muscle] = FatigueState::with_fatigue(fatigued);
        self.state.tendon_force[muscle] =
            condition.strength * self.state.fiber[muscle].tendon_force;
        self.fatigue_enabled = true;
    }

    /// Switches fatigue off (force capacity stays where it is) or back on.
    pub fn set_fatigue_enabled(&mut self, enabled: bool) {
        self.fatigue_enabled = enabled;
    }

    pub fn params(&self) -> &ArmParams {
        &self.params
    }

    pub fn state(&self) -> &ArmState {
        &self.state
    }

    /// Integrates for `duration` seconds with the excitations held constant (whole substeps; a
    /// duration that is not a multiple of the substep ends with one shorter substep).
    pub fn advance(&mut self, excitation: &[f64; MUSCLE_COUNT], duration: f64) {
        let h = self.params.substep;
        let mut left = duration;
        while left > 1e-12 {
            let dt = if left < h * 1.000_001 { left } else { h };
            self.substep(excitation, dt);
            left -= dt;
        }
    }

    /// Net elbow torque of the current state without the joint limit (N m), and its derivative
    /// with respect to the elbow velocity (the joint damping).
    fn torque(&self) -> (f64, f64) {
        let s = &self.state;
        let muscles: f64 = self
            .moment_arms
            .iter()
            .zip(&s.tendon_force)
            .map(|(r, f)| r * f)
            .sum();
        let p = &self.params;
        let passive = -p.gravity_torque * s.angle.sin() - p.joint_damping * s.velocity;
        (muscles + passive, -p.joint_damping)
    }

    /// Velocity at the end of a substep with the joint limit: a stiff spring-damper on the
    /// penetration at the end of the step, implicit, so a fast swing cannot jump through the stop
    /// within one substep. It only ever pushes back.
    fn limited_velocity(&self, free: f64, torque: f64, d_velocity: f64, dt: f64) -> f64 {
        let p = &self.params;
        let (q, v, inertia) = (self.state.angle, self.state.velocity, p.inertia);
        let end = q + dt * free;
        let (limit, outward) = if end > p.upper_limit {
            (p.upper_limit, -1.0)
        } else if end < p.lower_limit {
            (p.lower_limit, 1.0)
        } else {
            return free;
        };
        let (k, c) = (p.limit_stiffness, p.limit_damping);
        // I (v1 - v) = dt [torque + dv (v1 - v) - k (q + dt v1 - limit) - c v1]
        let v1 = (inertia * v + dt * (torque - d_velocity * v - k * (q - limit)))
            / (inertia - dt * d_velocity + dt * dt * k + dt * c);
        let push = -k * (q + dt * v1 - limit) - c * v1;
        if push * outward > 0.0 { v1 } else { free }
    }

    fn substep(&mut self, excitation: &[f64; MUSCLE_COUNT], dt: f64) {
        let (torque, d_velocity) = self.torque();
        // Joint damping implicit; gravity explicit (implicit gravity would damp the swing).
        let free = self.state.velocity + dt * torque / (self.params.inertia - dt * d_velocity);
        let velocity = self.limited_velocity(free, torque, d_velocity, dt);
        let s = &mut self.state;
        s.velocity = velocity;
        s.angle += dt * s.velocity;
        for (i, muscle) in self.muscles.iter().enumerate() {
            let (length, arm) = self.paths[i].length_and_moment_arm(s.angle);
            self.moment_arms[i] = arm;
            let effective = s.activation[i] * s.fatigue[i].capacity();
            muscle.fiber_step(self.curves, &mut s.fiber[i], length, effective, dt);
            s.tendon_force[i] = self.condition[i].strength * s.fiber[i].tendon_force;
            if self.fatigue_enabled {
                let condition = &self.condition[i];
                let load = condition.pool_load(s.activation[i]);
                s.fatigue[i].step(&condition.fatigue_rates, load, dt);
            }
            s.activation[i] = muscle.activation_step(s.activation[i], excitation[i], dt);
        }
        s.time += dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::fatigue::FatigueRates;

    fn excite(biceps: f64, triceps: f64) -> [f64; MUSCLE_COUNT] {
        std::array::from_fn(|i| match MUSCLE_GROUPS[i] {
            MuscleGroup::Triceps => triceps,
            _ => biceps,
        })
    }

    #[test]
    fn resting_forearm_hangs_near_straight() {
        let mut arm = Arm::new(ArmParams::for_plant(Plant::VerticalArm), 0.5);
        arm.advance(&excite(0.0, 0.0), 5.0);
        let s = arm.state();
        assert!(s.angle < 0.5 && s.angle > -0.05, "{}", s.angle);
        assert!(s.velocity.abs() < 0.05);
    }

    #[test]
    fn full_biceps_stimulation_stays_inside_the_limit() {
        let mut arm = Arm::new(ArmParams::for_plant(Plant::VerticalArm), 0.2);
        arm.advance(&excite(1.0, 0.0), 3.0);
        let s = arm.state();
        assert!(s.angle.is_finite());
        assert!(s.angle > 120f64.to_radians(), "flexed: {}", s.angle);
        assert!(s.angle < 140f64.to_radians(), "limit holds: {}", s.angle);
    }

    #[test]
    fn same_inputs_same_trajectory() {
        let run = || {
            let mut arm = Arm::new(ArmParams::for_plant(Plant::HorizontalArm), 1.0);
            for k in 0..50 {
                let u = f64::from(k % 7) / 7.0;
                arm.advance(&excite(u, 1.0 - u), 0.1);
            }
            *arm.state()
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn zero_duration_changes_nothing() {
        let mut arm = Arm::new(ArmParams::for_plant(Plant::VerticalArm), 0.7);
        let before = *arm.state();
        arm.advance(&excite(1.0, 1.0), 0.0);
        assert_eq!(before, *arm.state());
    }

    #[test]
    fn fatigue_lowers_capacity_only_when_enabled() {
        let mut arm = Arm::new(ArmParams::for_plant(Plant::VerticalArm), 0.5);
        let condition = MuscleCondition {
            strength: 1.0,
            fatigue_rates: FatigueRates::new(0.012, 0.00094),
            reach: 1.0,
        };
        for m in 3..6 {
            arm.set_condition(m, condition, 0.1);
        }
        arm.advance(&excite(1.0, 0.0), 30.0);
        let tired = arm.state().fatigue[3].fatigued;
        assert!(tired > 0.2, "{tired}");
        arm.set_fatigue_enabled(false);
        arm.advance(&excite(1.0, 0.0), 10.0);
        assert_eq!(arm.state().fatigue[3].fatigued, tired);
    }
}
