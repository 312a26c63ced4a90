//! The built-in simulated patient as a [`Rig`]: each pulse's charge recruits the muscle through
//! the patient's recruitment curve, as on a real electrode (continuous stimulation, the paper's
//! setting, drives the excitation directly), and the model advances in the loop's time. The
//! model is the sensor: its sample is the state at the end of the last period, stamped with the
//! loop's clock; or, with a [`SensorModel`], the state `delay_s` before it plus white noise.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::clock::Clock;
use super::rig::{ElbowSample, Rig, RigFault};
use crate::model::patient::SimulatedPatient;
use crate::model::population::SensorModel;
use crate::units::{MuscleGroup, Observation, Stimulus};

#[derive(Clone)]
pub struct SimulatedRig {
    patient: SimulatedPatient,
    channels: Vec<MuscleGroup>,
    clock: Clock,
    sensor: SensorModel,
    noise: ChaCha8Rng,
    /// What the sensor shows now (the true state where the sensor is perfect).
    seen: Observation,
}

impl SimulatedRig {
    pub fn new(patient: SimulatedPatient, clock: Clock) -> Self {
        let channels = patient.channels().to_vec();
        Self {
            seen: patient.observe(),
            patient,
            channels,
            clock,
            sensor: SensorModel::default(),
            noise: ChaCha8Rng::seed_from_u64(0),
        }
    }

    /// Reads the elbow through an imperfect sensor; `seed` seeds its noise.
    pub fn with_sensor(mut self, sensor: SensorModel, seed: u64) -> Self {
        self.sensor = sensor;
        self.noise = ChaCha8Rng::seed_from_u64(seed);
        self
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

    /// Advances the patient by a period; the sensor's view is taken `delay_s` before its end.
    fn advance(&mut self, excitation: &[f64], period_s: f64) -> Result<(), RigFault> {
        let refused = |e: crate::model::patient::ChannelMismatch| RigFault::Refused(e.to_string());
        let delay_s = self.sensor.delay_s.clamp(0.0, period_s);
        let mut seen = self
            .patient
            .advance(excitation, period_s - delay_s)
            .map_err(refused)?;
        if delay_s > 0.0 {
            self.patient.advance(excitation, delay_s).map_err(refused)?;
        }
        if self.sensor.noise_deg > 0.0 {
            let (a, b) = standard_normal_pair(&mut self.noise);
            let sd = self.sensor.noise_deg.to_radians();
            seen.angle_rad += sd * a;
            seen.velocity_rad_s += SensorModel::VELOCITY_NOISE_RATIO * sd * b;
        }
        self.seen = seen;
        Ok(())
    }
}

/// Two independent standard normal draws (Box-Muller).
pub(crate) fn standard_normal_pair(rng: &mut ChaCha8Rng) -> (f64, f64) {
    let u: f64 = 1.0 - rng.random::<f64>(); // in (0, 1]: ln stays finite
    let v: f64 = rng.random();
    let r = (-2.0 * u.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * v).sin_cos();
    (r * c, r * s)
}

impl Rig for SimulatedRig {
    fn channels(&self) -> &[MuscleGroup] {
        &self.channels
    }

    fn start(&mut self) -> Result<(), RigFault> {
        Ok(())
    }

    /// A crank that stands still is pushed off (every ride starts so, see
    /// [`SimulatedPatient::push_off`]); an arm starts where it is.
    fn episode_begins(&mut self) {
        self.patient.push_off();
        self.seen = self.patient.observe();
    }

    /// Always fresh: the model's state is known at every instant of the loop's clock.
    fn sample(&mut self) -> Option<ElbowSample> {
        let o = self.seen;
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

    #[test]
    fn an_imperfect_sensor_shows_the_state_of_its_delay_ago_with_noise_of_its_size() {
        let clock = Clock::simulated();
        let mut exact = rig(&clock);
        let delayed = SensorModel {
            noise_deg: 0.0,
            delay_s: 0.03,
        };
        let mut late = rig(&clock).with_sensor(delayed, 1);
        let mut noisy = rig(&clock).with_sensor(
            SensorModel {
                noise_deg: 1.0,
                delay_s: 0.0,
            },
            2,
        );
        // The reference: the same patient advanced in 10 ms slices, its angle every 10 ms.
        let plant = Plant::VerticalArm;
        let mut reference =
            SimulatedPatient::new(plant, PatientParams::typical(), rest_angle(plant), true);
        let (mut lag, mut err2) = (0.0, Vec::new());
        for k in 0..40 {
            let u = if k < 20 { 0.6 } else { 0.1 };
            for r in [&mut exact, &mut late, &mut noisy] {
                r.apply(&[Stimulus::Continuous(u)], 0.1).unwrap();
            }
            let mut at = Vec::new();
            for _ in 0..10 {
                at.push(reference.advance(&[u], 0.01).unwrap().angle_rad);
            }
            let (e, l, n) = (
                exact.sample().unwrap(),
                late.sample().unwrap(),
                noisy.sample().unwrap(),
            );
            // 30 ms before the end of the period: the 7th of its ten slices.
            lag = f64::max(lag, (l.angle_deg - at[6].to_degrees()).abs());
            err2.push((n.angle_deg - e.angle_deg).powi(2));
        }
        assert!(lag < 0.02, "delayed reading off by {lag} deg");
        let sd = (err2.iter().sum::<f64>() / err2.len() as f64).sqrt();
        assert!((0.6..1.5).contains(&sd), "noise sd {sd} deg, 1 wanted");
        // The delay is the sensor's: the arm itself moves as without it.
        let (a, b) = (exact.patient().observe(), late.patient().observe());
        assert!((a.angle_rad - b.angle_rad).abs() < 1e-3, "{a:?} {b:?}");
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
