//! The simulated patient as a session stimulates it: a controller's output (0..1 per channel)
//! becomes one of the profile's levels (rounded, capped at `max_level`, its rise limited per
//! step, exactly as the safety gate lets it through), that level's pulse from the intensity
//! table, and the pulse's charge recruits the muscle through the electrode's recruitment curve.
//! Training and evaluating through this is training what is deployed.

use crate::limb::{Limb, LimbFault};

use crate::model::patient::SimulatedPatient;
use crate::profile::Profile;
use crate::safety::deliverable_level;
use crate::units::LEVELS;
use crate::units::MuscleGroup;
use crate::units::Observation;

pub struct Delivered {
    patient: SimulatedPatient,
    profile: Profile,
    levels: Vec<u8>,
}

impl Delivered {
    /// Fails when the profile does not drive the patient's channels.
    pub fn new(patient: SimulatedPatient, profile: Profile) -> Result<Self, String> {
        if profile.channels.len() != patient.channels().len() {
            return Err(format!(
                "the profile has {} channels, the {} needs {}",
                profile.channels.len(),
                profile.plant,
                patient.channels().len()
            ));
        }
        Ok(Self {
            levels: vec![0; profile.channels.len()],
            patient,
            profile,
        })
    }

    /// Level sent per channel in the last period (0 = off).
    pub fn levels(&self) -> &[u8] {
        &self.levels
    }
}

/// The patient as a controller meets it: through `delivery`'s levels and limits where a profile
/// is given, else stimulated continuously (the paper's setting).
pub fn stimulated(
    patient: SimulatedPatient,
    delivery: Option<&Profile>,
) -> Result<Box<dyn Limb>, String> {
    Ok(match delivery {
        Some(profile) => Box::new(Delivered::new(patient, profile.clone())?),
        None => Box::new(patient),
    })
}

/// What training through a profile's levels records about it (policy manifests).
pub fn describe(profile: &Profile) -> String {
    let l = &profile.limits;
    format!(
        "profile {}: levels up to {} of {LEVELS}, rise {} per step",
        profile.id, l.max_level, l.max_rise_per_step
    )
}

impl Limb for Delivered {
    fn channels(&self) -> &[MuscleGroup] {
        self.patient.channels()
    }

    fn observe(&self) -> Observation {
        self.patient.observe()
    }

    fn step(&mut self, stimulation: &[f64]) -> Result<Observation, LimbFault> {
        if stimulation.len() != self.levels.len() {
            return Err(LimbFault::ChannelCount {
                expected: self.levels.len(),
                got: stimulation.len(),
            });
        }
        let mut pulses = Vec::with_capacity(stimulation.len());
        for (c, &u) in stimulation.iter().enumerate() {
            let u = if u.is_finite() { u } else { 0.0 };
            let (level, _) = deliverable_level(u, self.levels[c], &self.profile.limits);
            self.levels[c] = level;
            pulses.push(self.profile.intensity(c, f64::from(level) / LEVELS as f64));
        }
        let stimulation = self.patient.stimulation_for_pulses(&pulses);
        self.patient.step(&stimulation)
    }

    fn true_capacity(&self) -> Option<Vec<f64>> {
        self.patient.true_capacity()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::patient::{PatientParams, rest_angle};
    use crate::units::Plant;

    fn delivered() -> Delivered {
        let plant = Plant::VerticalArm;
        let patient =
            SimulatedPatient::new(plant, PatientParams::typical(), rest_angle(plant), false);
        Delivered::new(patient, Profile::demo()).unwrap()
    }

    #[test]
    fn outputs_reach_the_patient_as_the_gate_lets_them_through() {
        let mut limb = delivered();
        // Full output: the demo profile ramps 3 levels per step up to its max level 18.
        let mut sent = Vec::new();
        for _ in 0..8 {
            limb.step(&[1.0]).unwrap();
            sent.push(limb.levels()[0]);
        }
        assert_eq!(sent, [3, 6, 9, 12, 15, 18, 18, 18]);
        // Outputs round to the nearest of 20 levels; off is off at once; NaN is off.
        limb.step(&[0.0]).unwrap();
        assert_eq!(limb.levels(), [0]);
        limb.step(&[0.124]).unwrap();
        assert_eq!(limb.levels(), [2]);
        limb.step(&[f64::NAN]).unwrap();
        assert_eq!(limb.levels(), [0]);
    }

    #[test]
    fn a_profile_for_another_arm_is_refused() {
        let plant = Plant::HorizontalArm;
        let patient =
            SimulatedPatient::new(plant, PatientParams::typical(), rest_angle(plant), false);
        assert!(Delivered::new(patient, Profile::demo()).is_err());
    }
}
