//! A simulated patient: the arm26 elbow (or both legs on the cycling crank) with one person's
//! strength, fatigue and recruitment.
//!
//! As in the paper, one electrode pair excites every muscle of its group equally. A channel's
//! stimulation (0..1) is scaled by the electrode's reach (the share of the muscle it recruits,
//! `recruitment.saturation`) to give the muscles' excitation; reach 1 is the paper's mapping
//! (excitation = stimulation). Fatigue acts on the recruited pool: full stimulation is full load.
//! Initial fatigue and fatigue rates are drawn per muscle group as in the paper: initial fatigue
//! uniform in 0..30 %, fatigue rate uniform between the rates that bring a fresh pool to 50 %
//! fatigue after 2 and after 1 minute of maximal stimulation; strength in 0.85..1.15 and reach in
//! 0.2..0.35 go beyond it.

use std::path::Path;

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::arm::{Arm, ArmParams, MUSCLE_GROUPS};
pub use super::condition::GroupCondition;
use super::cycling::patient::CyclistParams;
use super::cycling::{
    Cycling, CyclingParams, DESOUSA_ZERO_RAD, FORWARD, START_CRANK_RAD, STIMULATED_COUNT,
};
use super::geometry::MUSCLE_COUNT;
use super::muscle::MIN_ACTIVATION;
use crate::input::{InputError, parse_toml, read_text};
use crate::units::{MuscleGroup, Observation, Plant};

/// Everything that makes one simulated patient: reproduces a run exactly. Stored as TOML.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PatientParams {
    pub biceps: GroupCondition,
    pub triceps: GroupCondition,
}

impl PatientParams {
    pub fn sample(rng: &mut impl Rng) -> Self {
        Self {
            biceps: GroupCondition::sample(rng),
            triceps: GroupCondition::sample(rng),
        }
    }

    pub fn typical() -> Self {
        Self {
            biceps: GroupCondition::typical(),
            triceps: GroupCondition::typical(),
        }
    }

    /// The condition of an arm group (None for a leg group).
    pub fn group(&self, group: MuscleGroup) -> Option<&GroupCondition> {
        match group {
            MuscleGroup::Biceps => Some(&self.biceps),
            MuscleGroup::Triceps => Some(&self.triceps),
            _ => None,
        }
    }

    /// The condition of an arm group to change (None for a leg group).
    pub fn group_mut(&mut self, group: MuscleGroup) -> Option<&mut GroupCondition> {
        match group {
            MuscleGroup::Biceps => Some(&mut self.biceps),
            MuscleGroup::Triceps => Some(&mut self.triceps),
            _ => None,
        }
    }

    /// Why these parameters are unusable, naming the field, or None.
    pub fn problem(&self) -> Option<String> {
        self.biceps
            .problem("biceps")
            .or_else(|| self.triceps.problem("triceps"))
    }

    pub fn from_toml(path: &Path, text: &str) -> Result<Self, InputError> {
        let params: Self = parse_toml(path, text)?;
        match params.problem() {
            Some(problem) => Err(InputError::file(path, problem)),
            None => Ok(params),
        }
    }

    /// The arm of this patient at rest at `angle` rad; `fatigue` off keeps every muscle at its
    /// initial capacity.
    pub fn build_arm(&self, plant: Plant, angle: f64, fatigue: bool) -> Arm {
        let mut arm = Arm::new(ArmParams::for_plant(plant), angle);
        for (m, group) in MUSCLE_GROUPS.iter().enumerate() {
            let g = self
                .group(*group)
                .expect("the arm's muscles are arm groups");
            arm.set_condition(m, g.muscle_condition(), g.initial_fatigue);
        }
        arm.set_fatigue_enabled(fatigue);
        arm
    }

    pub fn load(path: &Path) -> Result<Self, InputError> {
        Self::from_toml(path, &read_text(path)?)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("patient parameters serialize")
    }
}

pub use super::patient_spec::{PUSH_OFF_RPM, PatientSpec};

/// Where a run starts by default, rad: hanging (vertical arm) or at 1 rad (arm on the table, as
/// OpenSim's reference run); for cycling, the crank angle the sensor reads at the model's start
/// pose (where every cycling run starts).
pub fn rest_angle(plant: Plant) -> f64 {
    match plant {
        Plant::VerticalArm => 0.0,
        Plant::HorizontalArm => 1.0,
        Plant::Cycling => sensor_crank_rad(START_CRANK_RAD),
    }
}

/// The crank angle a crank sensor reads, rad in 0..2 pi: forward from the right pedal's top
/// dead centre (de Sousa's angle, to which his stimulation windows refer), from the model's.
pub fn sensor_crank_rad(model_crank_rad: f64) -> f64 {
    (DESOUSA_ZERO_RAD + FORWARD * model_crank_rad).rem_euclid(std::f64::consts::TAU)
}

/// Stimulation for another number of channels than the patient has.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("stimulation has {got} channels, the patient has {expected}")]
pub struct ChannelMismatch {
    pub expected: usize,
    pub got: usize,
}

/// What is simulated, with the person's parameters.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // one per patient, never moved in a loop
enum Body {
    Arm {
        params: PatientParams,
        arm: Arm,
    },
    Legs {
        params: CyclistParams,
        bike: Cycling,
    },
}

/// The simulated patient: an arm (or both legs on a bike), its recruitment curves and its
/// fatigue.
#[derive(Debug, Clone)]
pub struct SimulatedPatient {
    plant: Plant,
    body: Body,
}

impl SimulatedPatient {
    /// An arm patient at rest at `angle` rad; `fatigue` off keeps every muscle at its initial
    /// capacity. For the cycling plant, see [`SimulatedPatient::cyclist`].
    pub fn new(plant: Plant, params: PatientParams, angle: f64, fatigue: bool) -> Self {
        assert!(
            plant != Plant::Cycling,
            "a cyclist is built with SimulatedPatient::cyclist"
        );
        Self {
            plant,
            body: Body::Arm {
                params,
                arm: params.build_arm(plant, angle, fatigue),
            },
        }
    }

    /// A cyclist in the model's start pose, the crank at rest (as the reference runs start).
    pub fn cyclist(params: CyclistParams, fatigue: bool) -> Self {
        Self {
            plant: Plant::Cycling,
            body: Body::Legs {
                params,
                bike: params.build(CyclingParams::default(), fatigue),
            },
        }
    }

    /// The same cyclist with the crank pushed off forward at `rpm`, as a therapist or the bike's
    /// motor starts every FES ride: from rest, the muscle whose window the start pose is in
    /// does not always break the crank away alone (the model's start is one muscle's window).
    /// No effect on an arm.
    /// A cyclist whose crank turns forward slower than [`PUSH_OFF_RPM`] is pushed off to it,
    /// as a therapist pushes the pedals before each ride; an arm, or a crank already turning,
    /// is left as it is.
    pub fn push_off(&mut self) {
        if let Body::Legs { bike, .. } = &mut self.body {
            let forward = FORWARD * bike.state().crank_rad_s;
            if forward < PUSH_OFF_RPM * crate::units::RAD_S_PER_RPM {
                bike.set_crank_rate(FORWARD * PUSH_OFF_RPM * crate::units::RAD_S_PER_RPM);
            }
        }
    }

    pub fn pushed_off(mut self, rpm: f64) -> Self {
        if let Body::Legs { bike, .. } = &mut self.body {
            bike.set_crank_rate(FORWARD * rpm * crate::units::RAD_S_PER_RPM);
        }
        self
    }

    pub fn plant(&self) -> Plant {
        self.plant
    }

    /// The arm patient's parameters (None for a cyclist).
    pub fn params(&self) -> Option<&PatientParams> {
        match &self.body {
            Body::Arm { params, .. } => Some(params),
            Body::Legs { .. } => None,
        }
    }

    /// The simulated arm (None for a cyclist).
    pub fn arm(&self) -> Option<&Arm> {
        match &self.body {
            Body::Arm { arm, .. } => Some(arm),
            Body::Legs { .. } => None,
        }
    }

    /// The simulated legs on the bike (None for an arm patient).
    pub fn bike(&self) -> Option<&Cycling> {
        match &self.body {
            Body::Legs { bike, .. } => Some(bike),
            Body::Arm { .. } => None,
        }
    }

    /// The condition of each channel's muscle group, in channel order.
    fn conditions(&self) -> Vec<&GroupCondition> {
        match &self.body {
            Body::Arm { params, .. } => self
                .channels()
                .iter()
                .map(|g| {
                    params
                        .group(*g)
                        .expect("an arm plant's channels are arm groups")
                })
                .collect(),
            Body::Legs { params, .. } => params.channels().to_vec(),
        }
    }

    /// Muscle group driven by each stimulation channel, in channel order.
    pub fn channels(&self) -> &'static [MuscleGroup] {
        self.plant.channels()
    }

    /// The sensed joint now (model time since the start): the elbow, or the crank as a crank
    /// sensor reads it ([`sensor_crank_rad`], and its forward rate).
    pub fn observe(&self) -> Observation {
        match &self.body {
            Body::Arm { arm, .. } => {
                let s = arm.state();
                Observation {
                    time_s: s.time,
                    angle_rad: s.angle,
                    velocity_rad_s: s.velocity,
                }
            }
            Body::Legs { bike, .. } => {
                let s = bike.state();
                Observation {
                    time_s: s.time,
                    angle_rad: sensor_crank_rad(s.crank_rad),
                    velocity_rad_s: FORWARD * s.crank_rad_s,
                }
            }
        }
    }

    /// Force capacity (1 - fatigue, 0..1) of each channel's muscle group.
    pub fn true_capacity(&self) -> Option<Vec<f64>> {
        Some(match &self.body {
            Body::Arm { .. } => self
                .channels()
                .iter()
                .map(|g| self.group_capacity(*g))
                .collect(),
            Body::Legs { bike, .. } => bike.state().fatigue.iter().map(|f| f.capacity()).collect(),
        })
    }

    /// Applies `stimulation` (0..1 of the electrode's reach per channel) for `dt_s` seconds,
    /// any length (a loop's control period; the emulator advances in real-time slices).
    pub fn advance(
        &mut self,
        stimulation: &[f64],
        dt_s: f64,
    ) -> Result<Observation, ChannelMismatch> {
        let expected = self.channels().len();
        if stimulation.len() != expected {
            return Err(ChannelMismatch {
                expected,
                got: stimulation.len(),
            });
        }
        let reach: Vec<f64> = self
            .conditions()
            .iter()
            .map(|c| c.recruitment.saturation)
            .collect();
        let channels = self.plant.channels();
        match &mut self.body {
            Body::Arm { arm, .. } => {
                // One electrode pair excites every muscle of its group equally.
                let excitation: [f64; MUSCLE_COUNT] = std::array::from_fn(|m| {
                    channels
                        .iter()
                        .position(|g| *g == MUSCLE_GROUPS[m])
                        .map_or(0.0, |c| stimulation[c].clamp(0.0, 1.0) * reach[c])
                });
                arm.advance(&excitation, dt_s);
            }
            Body::Legs { bike, .. } => {
                // Unstimulated (and barely stimulated) muscles keep the minimum activation.
                let excitation: [f64; STIMULATED_COUNT] = std::array::from_fn(|c| {
                    (stimulation[c].clamp(0.0, 1.0) * reach[c]).max(MIN_ACTIVATION)
                });
                bike.advance(&excitation, dt_s);
            }
        }
        Ok(self.observe())
    }

    /// Stimulation (0..1, the share of the electrode's reach) that a pulse of `charge_nc`
    /// recruits on `channel`, through the patient's recruitment curve.
    pub fn stimulation_for_charge(&self, channel: usize, charge_nc: f64) -> f64 {
        self.conditions().get(channel).map_or(0.0, |c| {
            let curve = &c.recruitment;
            curve.excitation(charge_nc) / curve.saturation
        })
    }

    /// Mean force capacity of a group's muscles, 0..1 (1 for a group the patient lacks).
    pub fn group_capacity(&self, group: MuscleGroup) -> f64 {
        match &self.body {
            Body::Arm { arm, .. } => {
                let state = arm.state();
                let (sum, n) = MUSCLE_GROUPS
                    .iter()
                    .zip(&state.fatigue)
                    .filter(|(g, _)| **g == group)
                    .fold((0.0, 0), |(s, n), (_, f)| (s + f.capacity(), n + 1));
                if n == 0 { 1.0 } else { sum / f64::from(n) }
            }
            Body::Legs { bike, .. } => MuscleGroup::LEGS
                .iter()
                .position(|g| *g == group)
                .map_or(1.0, |c| bike.state().fatigue[c].capacity()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn sampled_patients_follow_the_paper_ranges() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (slow, fast) = GroupCondition::fatigue_rate_range();
        for _ in 0..200 {
            let p = PatientParams::sample(&mut rng);
            assert!(p.problem().is_none());
            for g in [p.biceps, p.triceps] {
                assert!((0.0..0.3).contains(&g.initial_fatigue));
                assert!((slow..fast).contains(&g.fatigue_rate));
            }
        }
    }

    #[test]
    fn toml_round_trip_and_field_errors() {
        let p = PatientParams::typical();
        let text = p.to_toml();
        assert_eq!(
            PatientParams::from_toml(Path::new("p.toml"), &text).ok(),
            Some(p)
        );
        let bad = text.replacen("initial_fatigue = 0.0", "initial_fatigue = 1.5", 1);
        let e = PatientParams::from_toml(Path::new("p.toml"), &bad).unwrap_err();
        assert!(
            e.to_string()
                .contains("biceps.initial_fatigue must be in 0..1"),
            "{e}"
        );
        let typo = text.replacen("strength", "strenght", 1);
        let e = PatientParams::from_toml(Path::new("p.toml"), &typo).unwrap_err();
        assert!(e.to_string().starts_with("p.toml:"), "{e}");
        assert!(e.to_string().contains("strenght"), "{e}");
    }

    #[test]
    fn stimulation_drives_the_channel_group_only() {
        let mut patient =
            SimulatedPatient::new(Plant::HorizontalArm, PatientParams::typical(), 1.0, true);
        for _ in 0..20 {
            patient.advance(&[0.4, 0.0], 0.1).expect("two channels");
        }
        assert!(patient.observe().angle_rad > 1.3, "biceps flexes");
        assert!(patient.group_capacity(MuscleGroup::Biceps) < 1.0);
        assert!(patient.group_capacity(MuscleGroup::Triceps) > 0.999);
        assert!(matches!(
            patient.advance(&[0.1], 0.1),
            Err(ChannelMismatch {
                expected: 2,
                got: 1
            })
        ));
    }
}
