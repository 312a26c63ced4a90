//! What a simulated patient is made of, for either plant: an arm's parameters or a cyclist's,
//! drawn, loaded from a file, or typical, and the patient they make at an episode's start.

use std::path::Path;

use rand::Rng;
use serde::Serialize;

use super::cycling::patient::CyclistParams;
use super::patient::{GroupCondition, PatientParams, SimulatedPatient};
use crate::input::InputError;
use crate::units::Plant;

/// The cadence a cycling episode starts at, rpm: a push-off, as FES rides start.
pub const PUSH_OFF_RPM: f64 = 10.0;

/// A simulated patient's parameters, of either kind of plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(untagged)]
#[allow(clippy::large_enum_variant)] // a few per run, copied rarely: boxing buys nothing
pub enum PatientSpec {
    Arm(PatientParams),
    Cyclist(CyclistParams),
}

impl From<PatientParams> for PatientSpec {
    fn from(params: PatientParams) -> Self {
        Self::Arm(params)
    }
}

impl From<CyclistParams> for PatientSpec {
    fn from(params: CyclistParams) -> Self {
        Self::Cyclist(params)
    }
}

impl PatientSpec {
    /// A patient for `plant` drawn as the paper does.
    pub fn sample(plant: Plant, rng: &mut impl Rng) -> Self {
        match plant {
            Plant::Cycling => Self::Cyclist(CyclistParams::sample(rng)),
            _ => Self::Arm(PatientParams::sample(rng)),
        }
    }

    /// Why these parameters are unusable, naming the field, or None.
    pub fn problem(&self) -> Option<String> {
        match self {
            Self::Arm(p) => p.problem(),
            Self::Cyclist(p) => p.problem(),
        }
    }

    /// An average, fresh patient for `plant` (the app's simulated patient).
    pub fn typical(plant: Plant) -> Self {
        match plant {
            Plant::Cycling => Self::Cyclist(CyclistParams::typical()),
            _ => Self::Arm(PatientParams::typical()),
        }
    }

    /// A patient file for `plant` (an arm's and a cyclist's have different tables).
    pub fn load(plant: Plant, path: &Path) -> Result<Self, InputError> {
        Ok(match plant {
            Plant::Cycling => Self::Cyclist(CyclistParams::load(path)?),
            _ => Self::Arm(PatientParams::load(path)?),
        })
    }

    /// The same patient with no fatigue at the start (every group fresh).
    pub fn fresh(self) -> Self {
        let rested = |mut g: GroupCondition| {
            g.initial_fatigue = 0.0;
            g
        };
        match self {
            Self::Arm(p) => Self::Arm(PatientParams {
                biceps: rested(p.biceps),
                triceps: rested(p.triceps),
            }),
            Self::Cyclist(p) => Self::Cyclist(CyclistParams {
                rect_fem_r: rested(p.rect_fem_r),
                glut_max_r: rested(p.glut_max_r),
                hamstrings_r: rested(p.hamstrings_r),
                rect_fem_l: rested(p.rect_fem_l),
                glut_max_l: rested(p.glut_max_l),
                hamstrings_l: rested(p.hamstrings_l),
            }),
        }
    }

    /// This patient on `plant` at the start of a control episode: an arm at rest at `angle` rad;
    /// a cyclist in the model's start pose, pushed off at [`PUSH_OFF_RPM`]. Fails when the
    /// parameters are of the other kind of plant.
    pub fn simulate(
        &self,
        plant: Plant,
        angle: f64,
        fatigue: bool,
    ) -> Result<SimulatedPatient, String> {
        match (self, plant) {
            (Self::Cyclist(p), Plant::Cycling) => {
                Ok(SimulatedPatient::cyclist(*p, fatigue).pushed_off(PUSH_OFF_RPM))
            }
            (Self::Arm(p), plant) if plant != Plant::Cycling => {
                Ok(SimulatedPatient::new(plant, *p, angle, fatigue))
            }
            _ => Err(format!("these patient parameters are not for the {plant}")),
        }
    }
}
