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

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::closed_loop::rig::await_fresh_sample;
    use crate::model::patient::{PatientParams, rest_angle};
    use crate::units::{Intensity, Level, Plant};

    fn rig(clock: &Clock) -> SimulatedRig {
        let plant = Plant::VerticalArm;
        let patient =
            SimulatedPatient::new(plant, PatientParams::typical(), rest_angle(plant), true);
        SimulatedRig::new(patient, clock.clone())
    }

    #[test]
    fn samples_carry_the_loops_clock_and_pulses_and_continuous_stimulation_both_move_the_arm() {
        let clock = Clock::simulated();
        let mut pulsed = rig(&clock);
        let mut continuous = rig(&clock);
        clock.advance(Duration::from_secs(3));
        assert_eq!(pulsed.sample().unwrap().received, clock.now());
        let pulse = Stimulus::level_pulse(
            Level::new(20).unwrap(),
            Intensity {
                current_ma: 50,
                pulse_width_us: 300,
            },
        );
        for _ in 0..10 {
            pulsed.apply(&[pulse], 0.1).unwrap();
            continuous.apply(&[Stimulus::Continuous(0.5)], 0.1).unwrap();
        }
        assert!(pulsed.sample().unwrap().angle_deg > 5.0);
        assert!(continuous.sample().unwrap().angle_deg > 5.0);
        assert!(
            pulsed.apply(&[pulse, pulse], 0.1).is_err(),
            "two channels for one"
        );
    }

    /// A rig whose sensor never answers: on a simulated clock the wait still ends.
    struct Silent;

    impl Rig for Silent {
        fn channels(&self) -> &[MuscleGroup] {
            &[MuscleGroup::Biceps]
        }
        fn start(&mut self) -> Result<(), RigFault> {
            Ok(())
        }
        fn sample(&mut self) -> Option<ElbowSample> {
            None
        }
        fn apply(&mut self, _: &[Stimulus], _: f64) -> Result<(), RigFault> {
            Ok(())
        }
        fn stop(&mut self) -> Result<(), RigFault> {
            Ok(())
        }
    }

    #[test]
    fn waiting_for_a_silent_sensor_ends_on_a_simulated_clock_too() {
        let clock = Clock::simulated();
        let (t0, wait) = (clock.now(), Duration::from_secs(2));
        let err = await_fresh_sample(&mut Silent, &clock, Duration::from_millis(300), wait);
        assert!(matches!(err, Err(RigFault::Sensor(_))), "{err:?}");
        assert!(
            clock.now() - t0 >= wait,
            "gave up after the wait, in simulated time"
        );
    }
}
