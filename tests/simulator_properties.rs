//! Properties of the simulator under arbitrary stimulation: it stays finite, inside its limits and
//! consistent, whatever a controller (or a learning agent exploring) asks of it.

use proptest::prelude::*;
use stimloop::model::patient::{GroupCondition, PatientParams, SimulatedPatient};
use stimloop::model::recruitment::Recruitment;
use stimloop::units::Plant;

fn group() -> impl Strategy<Value = GroupCondition> {
    (
        0.0..0.99f64,
        0.0..0.05f64,
        0.0..0.01f64,
        1.0..30.0f64,
        0.3..2.0f64,
        0.05..1.0f64,
    )
        .prop_map(
            |(initial_fatigue, fatigue_rate, recovery_rate, rest, strength, reach)| {
                GroupCondition {
                    initial_fatigue,
                    fatigue_rate,
                    recovery_rate,
                    rest_recovery_multiplier: rest,
                    strength,
                    recruitment: Recruitment {
                        saturation: reach,
                        ..Recruitment::default()
                    },
                }
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn any_stimulation_keeps_the_arm_finite_and_in_range(
        biceps in group(),
        triceps in group(),
        horizontal in any::<bool>(),
        q0 in 0.0..2.2f64,
        stimulation in prop::collection::vec((0.0..=1.0f64, 0.0..=1.0f64), 1..150),
    ) {
        let plant = if horizontal { Plant::HorizontalArm } else { Plant::VerticalArm };
        let params = PatientParams { biceps, triceps };
        let mut patient = SimulatedPatient::new(plant, params, q0, true);
        let channels = patient.channels().len();
        for (b, t) in stimulation {
            let command = if channels == 1 { vec![b] } else { vec![b, t] };
            let o = patient.advance(&command, stimloop::units::CONTROL_PERIOD_S).expect("right channel count");
            prop_assert!(o.angle_rad.is_finite() && o.velocity_rad_s.is_finite());
            // The limit torque keeps the elbow within 8 deg of 0..130 deg even when a strong
            // muscle slams it into the stop.
            prop_assert!(o.angle_rad > (-8f64).to_radians() && o.angle_rad < 138f64.to_radians(),
                "angle {} deg", o.angle_rad.to_degrees());
            let s = patient.arm().expect("an arm patient").state();
            for m in 0..6 {
                prop_assert!((0.01..=1.0).contains(&s.activation[m]));
                let f = s.fatigue[m];
                prop_assert!((f.active + f.fatigued + f.resting - 1.0).abs() < 1e-9);
                prop_assert!(f.fatigued >= 0.0 && f.fatigued <= 1.0);
                prop_assert!(s.tendon_force[m].is_finite() && s.tendon_force[m] >= 0.0);
            }
        }
    }
}
