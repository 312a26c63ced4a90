//! The built-in simulated patient as a [`Rig`]: each pulse's charge recruits the muscle through
//! the patient's recruitment curve, as on a real electrode, and the model advances in the
//! session's time.

use std::time::Instant;

use crate::limb::Limb;
use crate::model::patient::SimulatedPatient;
use crate::units::Intensity;
use crate::units::MuscleGroup;

use super::rig::{ElbowSample, Rig, RigFault};

pub struct SimulatedRig {
    patient: SimulatedPatient,
    channels: Vec<MuscleGroup>,
    sample: ElbowSample,
}

impl SimulatedRig {
    pub fn new(patient: SimulatedPatient) -> Self {
        let channels = patient.channels().to_vec();
        let sample = Self::read(&patient);
        Self {
            patient,
            channels,
            sample,
        }
    }

    pub fn patient(&self) -> &SimulatedPatient {
        &self.patient
    }

    fn read(patient: &SimulatedPatient) -> ElbowSample {
        let o = patient.observe();
        ElbowSample::healthy(
            o.angle_rad.to_degrees(),
            o.velocity_rad_s.to_degrees(),
            Instant::now(),
        )
    }

    fn advance(&mut self, stimulation: &[f64], period_s: f64) -> Result<(), RigFault> {
        self.patient
            .advance(stimulation, period_s)
            .map_err(|e| RigFault::Stimulator(e.to_string()))?;
        self.sample = Self::read(&self.patient);
        Ok(())
    }
}

impl Rig for SimulatedRig {
    fn channels(&self) -> &[MuscleGroup] {
        &self.channels
    }

    fn start(&mut self) -> Result<(), RigFault> {
        Ok(())
    }

    /// The model is the sensor: its reading is always fresh, in simulated time too.
    fn sample(&mut self) -> Option<ElbowSample> {
        Some(ElbowSample::healthy(
            self.sample.angle_deg,
            self.sample.velocity_deg_s,
            Instant::now(),
        ))
    }

    fn apply(&mut self, pulses: &[Option<Intensity>], period_s: f64) -> Result<(), RigFault> {
        if pulses.len() != self.channels.len() {
            return Err(RigFault::ChannelCount {
                expected: self.channels.len(),
                got: pulses.len(),
            });
        }
        let stimulation = self.patient.stimulation_for_pulses(pulses);
        self.advance(&stimulation, period_s)
    }

    fn idle(&mut self, period_s: f64) {
        let off = vec![0.0; self.channels.len()];
        // The channel count matches by construction, so this cannot fail.
        let _ = self.advance(&off, period_s);
    }

    fn stop(&mut self) -> Result<(), RigFault> {
        Ok(())
    }

    fn true_fatigue(&self) -> Option<Vec<f64>> {
        self.patient
            .true_capacity()
            .map(|c| c.iter().map(|c| 1.0 - c).collect())
    }
}
