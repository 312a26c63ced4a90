//! Who the simulated patients are: the population StimLoop trains on, and a `clinic` population
//! unlike it that no training, fatigue probe or twin fit ever sees, for measuring how a policy
//! copes with (and adapts to) patients it was not made for.
//!
//! Clinic patients differ from the training ones where real patients and electrode placements do
//! (docs/RL.md, "Adaptation"): per muscle group, the recruitment curve's threshold 1.4-3 uC
//! (training: 2), midpoint 2-3.5 uC above it (training: 3), spread 0.6-1.6 uC (training: 1) and
//! reach 0.2-0.42 (training 0.2-0.35); strength 0.7-1.3 (0.85-1.15); initial fatigue 0-0.5
//! (0-0.3); fatigue rate 0.8x the slowest to 1.5x the fastest training rate; recovery rate
//! 0.6-1.6x. Their sensor is imperfect: angle noise of 0.2-1 deg (velocity 5x that, deg/s) and an
//! extra delay of 0-30 ms. Curves shifted further (a midpoint beyond 6.5 uC) put the muscle's
//! useful range past a 20-level table that tops out near 9 uC: such a patient needs the table
//! recalibrated (guided calibration), not a controller that adapts.

use rand::{Rng, RngExt};

use super::fatigue::ELBOW_RECOVERY_RATE;
use super::patient::{GroupCondition, PatientParams};
use super::recruitment::Recruitment;

/// A population of simulated patients.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Population {
    /// The one pre-training samples from ([`PatientParams::sample`]), with a perfect sensor.
    Training,
    /// Outside the training population in every respect above, with an imperfect sensor.
    Clinic,
}

/// The elbow sensor of a simulated patient: what it adds to the true angle.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct SensorModel {
    /// Standard deviation of the angle's white noise, deg (the velocity's is 5x, deg/s).
    pub noise_deg: f64,
    /// How old a sample is when the loop reads it, s (beyond the loop's own timing).
    pub delay_s: f64,
}

impl SensorModel {
    /// Velocity noise per degree of angle noise, (deg/s) / deg: a gyro is noisier than the
    /// angle filtered from it.
    pub const VELOCITY_NOISE_RATIO: f64 = 5.0;

    pub fn is_perfect(&self) -> bool {
        self.noise_deg == 0.0 && self.delay_s == 0.0
    }
}

/// One simulated patient with their sensor.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Subject {
    pub params: PatientParams,
    pub sensor: SensorModel,
}

impl Population {
    pub const ALL: [Population; 2] = [Population::Training, Population::Clinic];

    pub fn name(self) -> &'static str {
        match self {
            Population::Training => "training",
            Population::Clinic => "clinic",
        }
    }

    /// Draws a patient.
    pub fn sample(self, rng: &mut impl Rng) -> Subject {
        match self {
            Population::Training => Subject {
                params: PatientParams::sample(rng),
                sensor: SensorModel::default(),
            },
            Population::Clinic => Subject {
                params: PatientParams {
                    biceps: clinic_group(rng),
                    triceps: clinic_group(rng),
                },
                sensor: SensorModel {
                    noise_deg: rng.random_range(0.2..1.0),
                    delay_s: rng.random_range(0.0..0.030),
                },
            },
        }
    }
}

impl std::str::FromStr for Population {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("unknown population {s:?} (training or clinic)"))
    }
}

impl std::fmt::Display for Population {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Relative spread of the patients drawn around a twin: each rate, strength and point of the
/// recruitment curve within +-this share of the twin's (what its fit cannot pin down).
pub const AROUND_TWIN_SPREAD: f64 = 0.1;

/// `params` with each group's recruitment curve moved: its threshold, the gap from threshold to
/// midpoint and its spread each scaled by a factor within 1 +- `share` (training on other
/// electrode placements than the typical one; the reach is the population's already).
pub fn vary_recruitment(params: PatientParams, share: f64, rng: &mut impl Rng) -> PatientParams {
    let mut factor = || rng.random_range(1.0 - share..=1.0 + share);
    let mut curve = |r: Recruitment| {
        let threshold_nc = r.threshold_nc * factor();
        Recruitment {
            threshold_nc,
            half_nc: threshold_nc + (r.half_nc - r.threshold_nc) * factor(),
            spread_nc: r.spread_nc * factor(),
            ..r
        }
    };
    let mut varied = params;
    varied.biceps.recruitment = curve(params.biceps.recruitment);
    varied.triceps.recruitment = curve(params.triceps.recruitment);
    varied
}

/// A patient near `twin` (personalised pre-training, fine-tuning's rehearsal): every parameter
/// within [`AROUND_TWIN_SPREAD`] of the twin's, initial fatigue within 0.1.
pub fn sample_around(twin: &PatientParams, rng: &mut impl Rng) -> PatientParams {
    let mut near = |g: &GroupCondition| {
        let mut scale =
            |v: f64| v * rng.random_range(1.0 - AROUND_TWIN_SPREAD..1.0 + AROUND_TWIN_SPREAD);
        let threshold_nc = scale(g.recruitment.threshold_nc);
        let gap = scale(g.recruitment.half_nc - g.recruitment.threshold_nc).max(100.0);
        GroupCondition {
            fatigue_rate: scale(g.fatigue_rate),
            recovery_rate: scale(g.recovery_rate),
            strength: scale(g.strength),
            recruitment: Recruitment {
                threshold_nc,
                half_nc: threshold_nc + gap,
                spread_nc: scale(g.recruitment.spread_nc),
                saturation: scale(g.recruitment.saturation).min(1.0),
            },
            initial_fatigue: (g.initial_fatigue + rng.random_range(-0.1..0.1)).clamp(0.0, 0.8),
            ..*g
        }
    };
    PatientParams {
        biceps: near(&twin.biceps),
        triceps: near(&twin.triceps),
    }
}

fn clinic_group(rng: &mut impl Rng) -> GroupCondition {
    let (slow, fast) = GroupCondition::fatigue_rate_range();
    let threshold_nc = rng.random_range(1400.0..3000.0);
    GroupCondition {
        initial_fatigue: rng.random_range(0.0..0.5),
        fatigue_rate: rng.random_range(0.8 * slow..1.5 * fast),
        recovery_rate: ELBOW_RECOVERY_RATE * rng.random_range(0.6..1.6),
        rest_recovery_multiplier: 1.0,
        strength: rng.random_range(0.7..1.3),
        recruitment: Recruitment {
            threshold_nc,
            half_nc: threshold_nc + rng.random_range(2000.0..3500.0),
            spread_nc: rng.random_range(600.0..1600.0),
            saturation: rng.random_range(0.2..0.42),
        },
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn s_params(rng: &mut ChaCha8Rng) -> PatientParams {
        Population::Clinic.sample(rng).params
    }

    #[test]
    fn clinic_patients_are_valid_and_leave_the_training_population() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (slow, fast) = GroupCondition::fatigue_rate_range();
        let mut outside = 0;
        for _ in 0..200 {
            let s = Population::Clinic.sample(&mut rng);
            assert_eq!(s.params.problem(), None);
            assert!(s.sensor.noise_deg > 0.0 && s.sensor.delay_s < 0.030);
            let b = s.params.biceps;
            let out_of_training = b.recruitment.threshold_nc != 2000.0
                && (b.strength < 0.85
                    || b.strength > 1.15
                    || b.initial_fatigue > 0.3
                    || b.fatigue_rate < slow
                    || b.fatigue_rate > fast);
            outside += usize::from(out_of_training);
        }
        assert!(outside > 100, "{outside} of 200 outside");
        let t = Population::Training.sample(&mut rng);
        assert!(t.sensor.is_perfect());
        assert_eq!("clinic".parse(), Ok(Population::Clinic));
        for _ in 0..50 {
            let twin = s_params(&mut rng);
            let near = sample_around(&twin, &mut rng);
            assert_eq!(near.problem(), None);
            let ratio = near.biceps.recruitment.half_nc / twin.biceps.recruitment.half_nc;
            assert!((0.85..1.15).contains(&ratio), "{ratio}");
        }
        assert!("ward".parse::<Population>().is_err());
    }
}
