//! The gate on the bike: a crank angle wraps (any angle is in range), but a crank turning too
//! fast, or stalled while stimulated, stops stimulation.

use super::*;
use crate::units::{DEG_S_PER_RPM, Plant};

/// A healthy crank reading at `deg` turning at `rpm`.
fn crank(deg: f64, rpm: f64) -> Option<SensorReading> {
    Some(SensorReading {
        velocity_deg_s: rpm * DEG_S_PER_RPM,
        ..SensorReading::healthy(deg, 10)
    })
}

const SIX: [f64; 6] = [0.3; 6];

#[test]
fn any_crank_angle_is_in_range_but_the_cadence_limit_stops() {
    let mut gate = SafetyGate::continuous(Plant::Cycling);
    let max = gate.limits().max_cadence_rpm;
    assert_eq!(max, 60.0, "the default");
    for deg in [0.0, 135.0, 200.0, 359.9] {
        let d = gate.step(&SIX, crank(deg, 30.0), 0.1);
        assert!(!d.stopped, "{deg} deg");
    }
    // Backwards as fast counts the same.
    let d = gate.step(&SIX, crank(10.0, -(max + 1.0)), 0.1);
    assert!(d.stopped);
    assert!(
        matches!(gate.stop_reason(), Some(StopReason::CadenceTooHigh { rpm }) if (*rpm - 61.0).abs() < 1e-9),
        "{:?}",
        gate.stop_reason()
    );
    assert!(d.stimulus.iter().all(|s| *s == Stimulus::Off));
    // The arm's gate still holds the elbow to its range.
    let mut arm = SafetyGate::continuous(Plant::VerticalArm);
    assert!(arm.step(&[0.3], crank(200.0, 0.0), 0.1).stopped);
}

#[test]
fn a_stalled_crank_stops_stimulation_only_while_stimulated_and_only_after_the_limit() {
    let mut gate = SafetyGate::continuous(Plant::Cycling);
    let limit = gate.limits().max_stall_s;
    // Standing still without stimulation is a rest, not a stall.
    for _ in 0..100 {
        assert!(!gate.step(&[0.0; 6], crank(90.0, 0.0), 0.1).stopped);
    }
    // Stimulated, it may stand still up to the limit (the crank starts from rest)...
    let steps = (limit / 0.1).round() as usize;
    for k in 0..steps {
        assert!(!gate.step(&SIX, crank(90.0, 1.0), 0.1).stopped, "step {k}");
    }
    // ... and moving again restarts the count.
    assert!(!gate.step(&SIX, crank(95.0, 10.0), 0.1).stopped);
    for _ in 0..steps {
        assert!(!gate.step(&SIX, crank(95.0, 0.5), 0.1).stopped);
    }
    let d = gate.step(&SIX, crank(95.0, 0.5), 0.1);
    assert!(d.stopped, "past {limit} s stalled");
    assert!(matches!(
        gate.stop_reason(),
        Some(StopReason::CrankStalled { seconds }) if *seconds > limit
    ));
}

/// A sensor measuring the other joint stops before any pulse, saying which mode is needed.
#[test]
fn a_sensor_in_the_wrong_mode_stops_before_any_pulse() {
    for (plant, crank_needed) in [(Plant::Cycling, true), (Plant::VerticalArm, false)] {
        let mut gate = SafetyGate::continuous(plant);
        let n = plant.channels().len();
        let reading = SensorReading {
            wrong_mode: true,
            ..SensorReading::healthy(30.0, 10)
        };
        let d = gate.step(&vec![0.3; n], Some(reading), 0.1);
        assert!(d.stopped && d.stimulus.iter().all(|s| *s == Stimulus::Off));
        assert_eq!(
            gate.stop_reason(),
            Some(&StopReason::SensorWrongMode { crank_needed })
        );
    }
}
