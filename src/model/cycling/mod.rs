//! FES cycling: both legs of Gait10dof18musc on a crank (the closed FES-cycling model), one
//! degree of freedom, the crank.
//!
//! The crank angle fixes the whole linkage ([`crank`]), so the motion is Lagrange's equation in
//! one coordinate: `I(q) q'' + I'(q) q'^2 / 2 = -V'(q) - sum_m F_m dL_m/dq`, with the inertia
//! I, the gravity potential V and each musculotendon length L_m functions of the crank angle q.
//! The 18 Millard muscles are the arm's musculotendon model with the cycling model's figures;
//! six are stimulated (rectus femoris, gluteus maximus and hamstrings of each leg), the others
//! stay at the minimum excitation and resist through their passive forces. Integration per 1 ms
//! substep: velocity Verlet on the crank, and between its two half steps each activation, then
//! each fibre by the trapezoidal rule to its length at the new angle (docs/MODEL.md has what
//! each choice buys against OpenSim).

pub mod crank;
pub mod patient;

use serde::{Deserialize, Serialize};

use self::crank::{CrankGeometry, CrankPose, JOINT_COUNT, MUSCLE_COUNT};
use super::condition::MuscleCondition;
use super::curves::MuscleCurves;
use super::fatigue::FatigueState;
use super::muscle::{Fiber, MIN_ACTIVATION, MuscleParams, Musculotendon};

/// The cycling model's muscles (its own figures, not Gait10dof18musc's: the hamstrings,
/// glutei, rectus femoris and vasti differ), right leg then left, in the geometry table's order.
pub const MUSCLES: [MuscleParams; MUSCLE_COUNT] = [
    MuscleParams::millard("hamstrings_r", 1500.0, 0.109, 0.326, 0.0),
    MuscleParams::millard("bifemsh_r", 804.0, 0.173, 0.089, 0.40142573),
    MuscleParams::millard("glut_max_r", 1000.0, 0.1569, 0.0733, 0.0),
    MuscleParams::millard("iliopsoas_r", 2342.0, 0.1, 0.16, 0.13962634),
    MuscleParams::millard("rect_fem_r", 2000.0, 0.114, 0.31, 0.08726646),
    MuscleParams::millard("vasti_r", 1000.0, 0.107, 0.116, 0.05235988),
    MuscleParams::millard("gastroc_r", 2500.0, 0.09, 0.36, 0.29670597),
    MuscleParams::millard("soleus_r", 5137.0, 0.05, 0.25, 0.43633231),
    MuscleParams::millard("tib_ant_r", 3000.0, 0.098, 0.223, 0.08726646),
    MuscleParams::millard("hamstrings_l", 1500.0, 0.109, 0.326, 0.0),
    MuscleParams::millard("bifemsh_l", 804.0, 0.173, 0.089, 0.40142573),
    MuscleParams::millard("glut_max_l", 1000.0, 0.1569, 0.0733, 0.0),
    MuscleParams::millard("iliopsoas_l", 2342.0, 0.1, 0.16, 0.13962634),
    MuscleParams::millard("rect_fem_l", 2000.0, 0.114, 0.31, 0.08726646),
    MuscleParams::millard("vasti_l", 1000.0, 0.107, 0.116, 0.05235988),
    MuscleParams::millard("gastroc_l", 2500.0, 0.09, 0.36, 0.29670597),
    MuscleParams::millard("soleus_l", 5137.0, 0.05, 0.25, 0.43633231),
    MuscleParams::millard("tib_ant_l", 3000.0, 0.098, 0.223, 0.08726646),
];

/// How many muscles are stimulated (one channel each).
pub const STIMULATED_COUNT: usize = 6;

/// The stimulated muscles' indices in [`MUSCLES`], in channel order: rect_fem_r, glut_max_r,
/// hamstrings_r, rect_fem_l, glut_max_l, hamstrings_l.
pub const STIMULATED: [usize; STIMULATED_COUNT] = [4, 2, 0, 13, 11, 9];

/// Names of the stimulated muscles, in channel order (the excitation file's columns).
pub fn stimulated_names() -> [&'static str; STIMULATED_COUNT] {
    STIMULATED.map(|m| MUSCLES[m].name)
}

/// The direction the legs pedal in when each muscle works inside de Sousa's window: the
/// model's negative crank direction (the shipped OpenSim runs' open-loop patterns happen to turn
/// it the other way).
pub const FORWARD: f64 = -1.0;

/// De Sousa's crank angle 0 in the model's crank angle, rad: 40 deg, where each stimulated
/// muscle's moment arm about the crank puts the middle of its window (his angle runs
/// [`FORWARD`]).
pub const DESOUSA_ZERO_RAD: f64 = 40.0 * std::f64::consts::PI / 180.0;

/// The crank angle of the model's default pose assembled (OpenSim's start), rad.
pub const START_CRANK_RAD: f64 = -0.0014294565919387775;

/// Mechanical parameters of the bike.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CyclingParams {
    /// Resisting torque at the crank per crank speed (an ergometer's brake), N m s/rad; the
    /// model has none. Explicit in the step: keep it well under inertia / substep.
    pub crank_damping: f64,
    /// Integration substep, s.
    pub substep: f64,
}

impl Default for CyclingParams {
    fn default() -> Self {
        Self {
            crank_damping: 0.0,
            substep: 0.001,
        }
    }
}

/// de Sousa's active windows (his crank angle, deg, start -> end, wrapping through 0) for the
/// right leg's rectus femoris, gluteus maximus and hamstrings; the left leg's are half a turn
/// later.
pub const DE_SOUSA_WINDOWS_DEG: [(f64, f64); 3] = [(300.0, 40.0), (30.0, 100.0), (70.0, 170.0)];

/// Whether stimulated muscle `channel` (channel order) works at his crank angle `crank_rad`
/// (forward from the right pedal's top dead centre: what a crank sensor reads).
pub fn in_de_sousa_window(channel: usize, crank_rad: f64) -> bool {
    let (start, end) = DE_SOUSA_WINDOWS_DEG[channel % 3];
    let half_turn = if channel >= 3 { 180.0 } else { 0.0 };
    let deg = (crank_rad.to_degrees() + half_turn).rem_euclid(360.0);
    if start < end {
        (start..end).contains(&deg)
    } else {
        deg >= start || deg < end
    }
}

/// The full simulator state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CyclingState {
    /// Simulated time, s.
    pub time: f64,
    /// Crank angle (not wrapped: it counts turns), rad, and its rate, rad/s.
    pub crank_rad: f64,
    pub crank_rad_s: f64,
    pub activation: [f64; MUSCLE_COUNT],
    /// Fibre state of each muscle at the model's strength.
    pub fiber: [Fiber; MUSCLE_COUNT],
    /// Tendon force of each muscle with the person's strength, N.
    pub tendon_force: [f64; MUSCLE_COUNT],
    /// Fatigue of each stimulated muscle, in channel order.
    pub fatigue: [FatigueState; STIMULATED_COUNT],
}

/// The simulated legs on the crank.
#[derive(Debug, Clone)]
pub struct Cycling {
    params: CyclingParams,
    muscles: [Musculotendon; MUSCLE_COUNT],
    geometry: &'static CrankGeometry,
    curves: &'static MuscleCurves,
    /// The person's stimulated muscles, in channel order.
    condition: [MuscleCondition; STIMULATED_COUNT],
    fatigue_enabled: bool,
    /// What the current crank angle fixes (kept from the end of the last substep).
    pose: CrankPose,
    state: CyclingState,
}

impl Cycling {
    /// The legs at rest in the model's default pose, minimal activation, fibres in equilibrium
    /// (OpenSim's `equilibrateMuscles`), fresh muscles of the model's strength.
    pub fn new(params: CyclingParams) -> Self {
        let geometry = CrankGeometry::shared();
        let curves = MuscleCurves::shared();
        let muscles = MUSCLES.map(Musculotendon::trapezoidal);
        let pose = geometry.pose(START_CRANK_RAD);
        let fiber: [Fiber; MUSCLE_COUNT] =
            std::array::from_fn(|m| muscles[m].equilibrium(curves, pose.length[m], MIN_ACTIVATION));
        Self {
            params,
            muscles,
            geometry,
            curves,
            condition: [MuscleCondition::of_model(); STIMULATED_COUNT],
            fatigue_enabled: false,
            pose,
            state: CyclingState {
                time: 0.0,
                crank_rad: START_CRANK_RAD,
                crank_rad_s: 0.0,
                activation: [MIN_ACTIVATION; MUSCLE_COUNT],
                tendon_force: fiber.map(|f| f.tendon_force),
                fiber,
                fatigue: [FatigueState::fresh(); STIMULATED_COUNT],
            },
        }
    }

    /// Sets the strength and fatigue rates of one stimulated muscle (channel order) and its
    /// current fatigue; enables fatigue.
    pub fn set_condition(&mut self, channel: usize, condition: MuscleCondition, fatigued: f64) {
        self.condition[channel] = condition;
        self.state.fatigue[channel] = FatigueState::with_fatigue(fatigued);
        let m = STIMULATED[channel];
        self.state.tendon_force[m] = condition.strength * self.state.fiber[m].tendon_force;
        self.fatigue_enabled = true;
    }

    /// Switches fatigue off (force capacity stays where it is) or back on.
    pub fn set_fatigue_enabled(&mut self, enabled: bool) {
        self.fatigue_enabled = enabled;
    }

    pub fn params(&self) -> &CyclingParams {
        &self.params
    }

    /// Sets the crank turning at `rad_s` (model sign), as a push by hand or by the bike's motor
    /// leaves it; the muscles follow from their current state.
    pub fn set_crank_rate(&mut self, rad_s: f64) {
        self.state.crank_rad_s = rad_s;
    }

    pub fn state(&self) -> &CyclingState {
        &self.state
    }

    /// Hip and knee angles of the current pose (hip_flexion_r, knee_angle_r, hip_flexion_l,
    /// knee_angle_l), rad.
    pub fn joints(&self) -> [f64; JOINT_COUNT] {
        self.geometry.joints(self.state.crank_rad)
    }

    /// Integrates for `duration` s with the six stimulated excitations (channel order) held
    /// constant; the other muscles stay at the minimum. Whole substeps; a duration that is not a
    /// multiple of the substep ends with one shorter substep.
    pub fn advance(&mut self, excitation: &[f64; STIMULATED_COUNT], duration: f64) {
        let mut all = [MIN_ACTIVATION; MUSCLE_COUNT];
        for (channel, &m) in STIMULATED.iter().enumerate() {
            all[m] = excitation[channel];
        }
        let h = self.params.substep;
        let mut left = duration;
        while left > 1e-12 {
            let dt = if left < h * 1.000_001 { left } else { h };
            self.substep(&all, dt);
            left -= dt;
        }
    }

    /// Crank acceleration of the current forces at crank speed `v`, rad/s^2.
    #[inline]
    fn acceleration(&self, v: f64) -> f64 {
        let pose = &self.pose;
        let muscles: f64 = self
            .state
            .tendon_force
            .iter()
            .zip(&pose.d_length)
            .map(|(f, dl)| -f * dl)
            .sum();
        let torque = muscles
            - pose.d_potential
            - 0.5 * pose.d_inertia * v * v
            - self.params.crank_damping * v;
        torque / pose.inertia
    }

    /// Velocity Verlet on the crank (second order: a first-order step left 0.26 rad of crank
    /// angle after 10 s at 1 ms on a reference run), the fibres in between.
    fn substep(&mut self, excitation: &[f64; MUSCLE_COUNT], dt: f64) {
        let half = self.state.crank_rad_s + 0.5 * dt * self.acceleration(self.state.crank_rad_s);
        self.state.crank_rad += dt * half;
        self.pose = self.geometry.pose(self.state.crank_rad);
        let s = &mut self.state;
        let pose = &self.pose;
        let mut capacity = [1.0; MUSCLE_COUNT];
        let mut strength = [1.0; MUSCLE_COUNT];
        for (channel, &m) in STIMULATED.iter().enumerate() {
            capacity[m] = s.fatigue[channel].capacity();
            strength[m] = self.condition[channel].strength;
            if self.fatigue_enabled {
                let condition = &self.condition[channel];
                let load = condition.pool_load(s.activation[m]);
                s.fatigue[channel].step(&condition.fatigue_rates, load, dt);
            }
        }
        for (m, muscle) in self.muscles.iter().enumerate() {
            // The fibre step ends at the end of the substep: with the activation of the end
            // too (the one of the start delays every force by a substep).
            s.activation[m] = muscle.activation_step(s.activation[m], excitation[m], dt);
            let effective = s.activation[m] * capacity[m];
            muscle.fiber_step(self.curves, &mut s.fiber[m], pose.length[m], effective, dt);
            s.tendon_force[m] = strength[m] * s.fiber[m].tendon_force;
        }
        s.time += dt;
        self.state.crank_rad_s = half + 0.5 * dt * self.acceleration(half);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::fatigue::FatigueRates;

    /// His pattern by the model's crank angle: each muscle at `amplitude` inside its window.
    fn pattern(crank_rad: f64, amplitude: f64) -> [f64; STIMULATED_COUNT] {
        let his = DESOUSA_ZERO_RAD + FORWARD * crank_rad;
        std::array::from_fn(|channel| {
            if in_de_sousa_window(channel, his) {
                amplitude
            } else {
                MIN_ACTIVATION
            }
        })
    }

    #[test]
    fn de_sousas_pattern_by_the_crank_angle_pedals_forward() {
        let mut bike = Cycling::new(CyclingParams::default());
        for _ in 0..50 {
            let e = pattern(bike.state().crank_rad, 0.4);
            bike.advance(&e, 0.1);
        }
        let s = bike.state();
        let rpm = FORWARD * s.crank_rad_s * 60.0 / std::f64::consts::TAU;
        assert!(rpm > 20.0, "{rpm} rpm after 5 s");
        assert!(FORWARD * s.crank_rad > 3.0, "{} rad", s.crank_rad);
        // The same pattern half a turn out of phase pushes against the legs.
        let mut wrong = Cycling::new(CyclingParams::default());
        for _ in 0..50 {
            let e = pattern(wrong.state().crank_rad + std::f64::consts::PI, 0.4);
            wrong.advance(&e, 0.1);
        }
        assert!(FORWARD * wrong.state().crank_rad < 1.0);
    }

    #[test]
    fn same_inputs_same_run_and_nothing_happens_in_no_time() {
        let run = || {
            let mut bike = Cycling::new(CyclingParams::default());
            let before = *bike.state();
            bike.advance(&[1.0; STIMULATED_COUNT], 0.0);
            assert_eq!(before, *bike.state());
            for k in 0..30 {
                let u = f64::from(k % 5) / 5.0;
                bike.advance(&[u, 0.0, 1.0 - u, 0.3, u, 0.0], 0.1);
            }
            *bike.state()
        };
        let s = run();
        assert_eq!(s, run());
        assert!(s.crank_rad.is_finite() && (s.time - 3.0).abs() < 1e-9);
    }

    #[test]
    fn stimulated_muscles_tire_only_with_fatigue_on_and_strength_scales_force() {
        let condition = MuscleCondition {
            strength: 1.0,
            fatigue_rates: FatigueRates::new(0.012, 0.00094),
            reach: 1.0,
        };
        let mut bike = Cycling::new(CyclingParams::default());
        bike.set_condition(0, condition, 0.0);
        let mut on = [MIN_ACTIVATION; STIMULATED_COUNT];
        on[0] = 1.0;
        bike.advance(&on, 20.0);
        let tired = bike.state().fatigue[0].fatigued;
        assert!(tired > 0.1, "{tired}");
        assert_eq!(
            bike.state().fatigue[1].fatigued,
            0.0,
            "an unstimulated muscle rests"
        );
        bike.set_fatigue_enabled(false);
        bike.advance(&on, 5.0);
        assert_eq!(bike.state().fatigue[0].fatigued, tired);

        let mut weak = Cycling::new(CyclingParams::default());
        weak.set_condition(
            2,
            MuscleCondition {
                strength: 0.5,
                ..condition
            },
            0.0,
        );
        let m = STIMULATED[2];
        let s = weak.state();
        assert!((s.tendon_force[m] - 0.5 * s.fiber[m].tendon_force).abs() < 1e-9);
    }
}
