//! A simulated patient: the arm26 elbow with one person's strength, fatigue and recruitment.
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

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use super::arm::{Arm, ArmParams, MUSCLE_GROUPS};
use super::condition::MuscleCondition;
use super::fatigue::{ELBOW_RECOVERY_RATE, FatigueRates};
use super::geometry::MUSCLE_COUNT;
use super::recruitment::Recruitment;
use crate::input::{InputError, parse_toml, read_text};
use crate::units::{MuscleGroup, Observation, Plant};

/// One muscle group's condition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupCondition {
    /// Fatigued fraction of motor units at the start, 0..1 (0.3 = 70 % of maximal force left).
    pub initial_fatigue: f64,
    /// Fatigue rate F of the three-compartment model, 1/s.
    pub fatigue_rate: f64,
    /// Recovery rate R, 1/s (default: elbow, Frey-Law 2012).
    #[serde(default = "default_recovery")]
    pub recovery_rate: f64,
    /// 3CC-r: recovery multiplier during rest (default 1: plain 3CC).
    #[serde(default = "default_one")]
    pub rest_recovery_multiplier: f64,
    /// Force scale relative to arm26 (default 1).
    #[serde(default = "default_one")]
    pub strength: f64,
    /// Charge-to-excitation curve of this group's electrode (used on the emulated hardware path).
    #[serde(default)]
    pub recruitment: Recruitment,
}

fn default_recovery() -> f64 {
    ELBOW_RECOVERY_RATE
}

fn default_one() -> f64 {
    1.0
}

impl GroupCondition {
    /// Range of fatigue rates the paper samples from: (half fatigue after 2 min, after 1 min).
    pub fn fatigue_rate_range() -> (f64, f64) {
        static RANGE: std::sync::OnceLock<(f64, f64)> = std::sync::OnceLock::new();
        *RANGE.get_or_init(|| {
            (
                FatigueRates::fatigue_rate_for_half_fatigue_after(120.0, ELBOW_RECOVERY_RATE),
                FatigueRates::fatigue_rate_for_half_fatigue_after(60.0, ELBOW_RECOVERY_RATE),
            )
        })
    }

    /// Draws a condition as the paper does, plus strength and reach.
    pub fn sample(rng: &mut impl Rng) -> Self {
        let (slow, fast) = Self::fatigue_rate_range();
        Self {
            initial_fatigue: rng.random_range(0.0..0.3),
            fatigue_rate: rng.random_range(slow..fast),
            recovery_rate: ELBOW_RECOVERY_RATE,
            rest_recovery_multiplier: 1.0,
            strength: rng.random_range(0.85..1.15),
            recruitment: Recruitment {
                saturation: rng.random_range(0.2..0.35),
                ..Recruitment::default()
            },
        }
    }

    /// A fresh, average muscle group (no initial fatigue, the middle fatigue rate, strength 1).
    pub fn typical() -> Self {
        let (slow, fast) = Self::fatigue_rate_range();
        Self {
            initial_fatigue: 0.0,
            fatigue_rate: 0.5 * (slow + fast),
            recovery_rate: ELBOW_RECOVERY_RATE,
            rest_recovery_multiplier: 1.0,
            strength: 1.0,
            recruitment: Recruitment::default(),
        }
    }

    /// What the simulator needs of this condition (the initial fatigue aside).
    pub fn muscle_condition(&self) -> MuscleCondition {
        MuscleCondition {
            strength: self.strength,
            fatigue_rates: FatigueRates {
                fatigue: self.fatigue_rate,
                recovery: self.recovery_rate,
                rest_recovery_multiplier: self.rest_recovery_multiplier,
            },
            reach: self.recruitment.saturation,
        }
    }

    /// Why this condition is unusable, naming the field under `group`, or None.
    pub fn problem(&self, group: &str) -> Option<String> {
        let field = |name: &str, value: f64, ok: bool, want: &str| {
            (!ok).then(|| format!("{group}.{name} must be {want}, got {value}"))
        };
        field(
            "initial_fatigue",
            self.initial_fatigue,
            (0.0..1.0).contains(&self.initial_fatigue),
            "in 0..1",
        )
        .or_else(|| {
            field(
                "fatigue_rate",
                self.fatigue_rate,
                self.fatigue_rate >= 0.0 && self.fatigue_rate < 1.0,
                "in 0..1 (1/s)",
            )
        })
        .or_else(|| {
            field(
                "recovery_rate",
                self.recovery_rate,
                self.recovery_rate >= 0.0 && self.recovery_rate < 1.0,
                "in 0..1 (1/s)",
            )
        })
        .or_else(|| {
            field(
                "rest_recovery_multiplier",
                self.rest_recovery_multiplier,
                (1.0..=100.0).contains(&self.rest_recovery_multiplier),
                "in 1..100",
            )
        })
        .or_else(|| {
            field(
                "strength",
                self.strength,
                self.strength > 0.0 && self.strength <= 5.0,
                "in (0, 5]",
            )
        })
        .or_else(|| {
            self.recruitment
                .problem()
                .map(|p| format!("{group}.recruitment.{p}"))
        })
    }
}

/// Everything that makes one simulated patient: reproduces a run exactly. Stored as TOML.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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

    pub fn group(&self, group: MuscleGroup) -> &GroupCondition {
        match group {
            MuscleGroup::Biceps => &self.biceps,
            MuscleGroup::Triceps => &self.triceps,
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
            let g = self.group(*group);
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

/// Where a run starts by default, rad: hanging (vertical arm) or at 1 rad (arm on the table, as
/// OpenSim's reference run).
pub fn rest_angle(plant: Plant) -> f64 {
    match plant {
        Plant::VerticalArm => 0.0,
        Plant::HorizontalArm => 1.0,
    }
}

/// Stimulation for another number of channels than the patient has.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("stimulation has {got} channels, the patient has {expected}")]
pub struct ChannelMismatch {
    pub expected: usize,
    pub got: usize,
}

/// The simulated patient: an arm, its recruitment curves and its fatigue.
#[derive(Debug, Clone)]
pub struct SimulatedPatient {
    plant: Plant,
    params: PatientParams,
    arm: Arm,
}

impl SimulatedPatient {
    /// A patient at rest at `angle` rad; `fatigue` off keeps every muscle at its initial capacity.
    pub fn new(plant: Plant, params: PatientParams, angle: f64, fatigue: bool) -> Self {
        Self {
            plant,
            params,
            arm: params.build_arm(plant, angle, fatigue),
        }
    }

    pub fn plant(&self) -> Plant {
        self.plant
    }

    pub fn params(&self) -> &PatientParams {
        &self.params
    }

    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// Excitation of every muscle for the given channel stimulation (scaled by the reach).
    fn excitation(&self, stimulation: &[f64]) -> [f64; MUSCLE_COUNT] {
        let channels = self.plant.channels();
        std::array::from_fn(|m| {
            let group = MUSCLE_GROUPS[m];
            channels.iter().position(|g| *g == group).map_or(0.0, |c| {
                stimulation[c].clamp(0.0, 1.0) * self.params.group(group).recruitment.saturation
            })
        })
    }

    /// Muscle group driven by each stimulation channel, in channel order.
    pub fn channels(&self) -> &'static [MuscleGroup] {
        self.plant.channels()
    }

    /// The elbow now (model time since the start).
    pub fn observe(&self) -> Observation {
        let s = self.arm.state();
        Observation {
            time_s: s.time,
            angle_rad: s.angle,
            velocity_rad_s: s.velocity,
        }
    }

    /// Force capacity (1 - fatigue, 0..1) of each channel's muscle group.
    pub fn true_capacity(&self) -> Option<Vec<f64>> {
        Some(
            self.channels()
                .iter()
                .map(|g| self.group_capacity(*g))
                .collect(),
        )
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
        let excitation = self.excitation(stimulation);
        self.arm.advance(&excitation, dt_s);
        Ok(self.observe())
    }

    /// Stimulation (0..1, the share of the electrode's reach) that a pulse of `charge_nc`
    /// recruits on `channel`, through the patient's recruitment curve.
    pub fn stimulation_for_charge(&self, channel: usize, charge_nc: f64) -> f64 {
        self.plant.channels().get(channel).map_or(0.0, |g| {
            let curve = &self.params.group(*g).recruitment;
            curve.excitation(charge_nc) / curve.saturation
        })
    }

    /// Mean force capacity of a group's muscles, 0..1.
    pub fn group_capacity(&self, group: MuscleGroup) -> f64 {
        let state = self.arm.state();
        let (sum, n) = MUSCLE_GROUPS
            .iter()
            .zip(&state.fatigue)
            .filter(|(g, _)| **g == group)
            .fold((0.0, 0), |(s, n), (_, f)| (s + f.capacity(), n + 1));
        sum / f64::from(n)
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
