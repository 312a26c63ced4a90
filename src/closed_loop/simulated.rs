//! The built-in simulated patient as a [`Rig`]: each pulse's charge recruits the muscle through
//! the patient's recruitment curve, as on a real electrode (continuous stimulation, the paper's
//! setting, drives the excitation directly), and the model advances in the loop's time. The
//! model is the sensor: its sample is the state at the end of the last period, stamped with the
//! loop's clock.

use super::clock::Clock;
use super::rig::{ElbowSample, Rig, RigFault};
use crate::model::patient::SimulatedPatient;
use crate::units::{MuscleGroup, Stimulus};

pub struct SimulatedRig {
    patient: SimulatedPatient,
    channels: Vec<MuscleGroup>,
    clock: Clock,
}

impl SimulatedRig {
    pub fn new(patient: SimulatedPatient, clock: Clock) -> Self {
        let channels = patient.channels().to_vec();
        Self {
            patient,
            channels,
            clock,
        }
    }

    pub fn patient(&self) -> &SimulatedPatient {
        &self.patient
    }

    /// Excitation per channel, 0..1, for one period of `stimuli`.
    fn excitation(&self, stimuli: &[Stimulus]) -> Vec<f64> {
        stimuli
            .iter()
            .enumerate()
            .map(|(c, s)| match *s {
                Stimulus::Off => 0.0,
                Stimulus::Pulse { intensity, .. } => self
                    .patient
                    .stimulation_for_charge(c, f64::from(intensity.charge_nc())),
                Stimulus::Continuous(u) => u.clamp(0.0, 1.0),
            })
            .collect()
    }

    fn advance(&mut self, excitation: &[f64], period_s: f64) -> Result<(), RigFault> {
        self.patient
            .advance(excitation, period_s)
            .map(|_| ())
            .map_err(|e| RigFault::Refused(e.to_string()))
    }
}

impl Rig for SimulatedRig {
    fn channels(&self) -> &[MuscleGroup] {
        &self.channels
    }

    fn start(&mut self) -> Result<(), RigFault> {
        Ok(())
    }

    /// Always fresh: the model's state is known at every instant of the loop's clock.
    fn sample(&mut self) -> Option<ElbowSample> {
        let o = self.patient.observe();
        Some(ElbowSample::healthy(
            o.angle_rad.to_degrees(),
            o.velocity_rad_s.to_degrees(),
            self.clock.now(),
        ))
    }

    fn apply(&mut self, stimuli: &[Stimulus], period_s: f64) -> Result<(), RigFault> {
        if stimuli.len() != self.channels.len() {
            return Err(RigFault::ChannelCount {
                expected: self.channels.len(),
                got: stimuli.len(),
            });
        }
        let excitation = self.excitation(stimuli);
        self.advance(&excitation, period_s)
    }

    fn idle(&mut self, period_s: f64) {
        let off = vec![0.0; self.channels.len()];
        // The channel count matches by construction, so this cannot fail.
        let _ = self.advance(&off, period_s);
    }

    fn stop(&mut self) -> Result<(), RigFault> {
        Ok(())
    }

    fn use_clock(&mut self, clock: &Clock) {
        self.clock = clock.clone();
    }

    fn true_fatigue(&self) -> Option<Vec<f64>> {
        self.patient
            .true_capacity()
            .map(|c| c.iter().map(|c| 1.0 - c).collect())
    }
}
