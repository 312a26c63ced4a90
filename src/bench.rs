//! Workloads shared by `stimloop bench` and the criterion benches, so both measure the same thing.

use crate::model::arm::{Arm, MUSCLE_GROUPS};
use crate::model::cycling::patient::CyclistParams;
use crate::model::cycling::{Cycling, CyclingParams, STIMULATED_COUNT};
use crate::model::geometry::MUSCLE_COUNT;
use crate::model::patient::PatientParams;
use crate::units::CONTROL_PERIOD_S;
use crate::units::{MuscleGroup, Plant};

/// The simulator benchmark's arm: vertical, fatigue on, an average patient.
pub fn vertical_arm_with_fatigue() -> Arm {
    PatientParams::typical().build_arm(Plant::VerticalArm, 0.3, true)
}

/// Simulates `control_steps` periods of 100 ms with a biceps excitation that changes every period
/// (a fixed pseudo-random sequence in 0..0.6, like a controller's output). Returns the final angle
/// so the work cannot be optimised away.
pub fn drive(arm: &mut Arm, control_steps: usize) -> f64 {
    let mut x: u32 = 0x2545_F491;
    for _ in 0..control_steps {
        // xorshift32: cheap and deterministic.
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        let u = 0.6 * f64::from(x) / f64::from(u32::MAX);
        let excitation: [f64; MUSCLE_COUNT] = std::array::from_fn(|m| match MUSCLE_GROUPS[m] {
            MuscleGroup::Biceps => u,
            _ => 0.0,
        });
        arm.advance(&excitation, CONTROL_PERIOD_S);
    }
    arm.state().angle
}

/// The cycling benchmark's legs: fatigue on, an average cyclist, the bike's default parameters.
pub fn cycling_with_fatigue() -> Cycling {
    CyclistParams::typical().build(CyclingParams::default(), true)
}

/// Simulates `control_steps` periods of 100 ms with each stimulated muscle's excitation changing
/// every period (fixed pseudo-random levels in 0..0.6, each muscle on about half the time, like a
/// pattern). Returns the final crank angle so the work cannot be optimised away.
pub fn drive_cycling(bike: &mut Cycling, control_steps: usize) -> f64 {
    let mut x: u32 = 0x2545_F491;
    for _ in 0..control_steps {
        let excitation: [f64; STIMULATED_COUNT] = std::array::from_fn(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            let u = f64::from(x) / f64::from(u32::MAX);
            if u < 0.5 { 0.0 } else { 1.2 * (u - 0.5) }
        });
        bike.advance(&excitation, CONTROL_PERIOD_S);
    }
    bike.state().crank_rad
}
