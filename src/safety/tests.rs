use super::*;
use crate::profile::Profile;
use crate::units::Intensity;
use proptest::prelude::*;

/// What a decision sent, as levels and pulses (what these tests check).
impl Decision {
    /// The level sent per channel (off for continuous stimulation).
    pub fn levels(&self) -> Vec<Level> {
        self.stimulus.iter().map(|s| s.level()).collect()
    }

    /// The pulse sent per channel, if any.
    pub fn intensities(&self) -> Vec<Option<Intensity>> {
        self.stimulus.iter().map(|s| s.intensity()).collect()
    }
}

fn demo() -> Profile {
    Profile::demo()
}

fn ok_sensor(angle_deg: f64) -> Option<SensorReading> {
    Some(SensorReading::healthy(angle_deg, 10))
}

/// A healthy reading at 40 deg, changed by `f`.
fn with(f: impl Fn(&mut SensorReading)) -> Option<SensorReading> {
    let mut r = SensorReading::healthy(40.0, 10);
    f(&mut r);
    Some(r)
}

#[test]
fn after_stimulation_was_off_the_ramp_starts_from_zero() {
    let mut gate = SafetyGate::new(demo());
    for _ in 0..5 {
        gate.step(&[1.0], ok_sensor(40.0), 0.1);
    }
    assert_eq!(gate.levels(), [15]);
    // A rest, a pause or a Stop: the next pulse is at most one rise above 0.
    gate.delivered_off();
    assert_eq!(gate.step(&[1.0], ok_sensor(40.0), 0.1).levels(), [3]);
}

#[test]
fn the_continuous_stimulation_timer_restarts_after_a_rest() {
    let mut gate = SafetyGate::new(demo());
    let limit = demo().limits.max_continuous_stimulation_s;
    // Three stretches of stimulation, each just under the limit, with rests between.
    for _ in 0..3 {
        for _ in 0..((limit / 0.1) as usize - 1) {
            assert!(!gate.step(&[0.3], ok_sensor(40.0), 0.1).stopped);
        }
        gate.delivered_off();
    }
    // A late step counts its whole length: the timer follows wall time.
    let mut gate = SafetyGate::new(demo());
    assert!(!gate.step(&[0.3], ok_sensor(40.0), 0.1).stopped);
    assert!(gate.step(&[0.3], ok_sensor(40.0), limit).stopped);
}

#[test]
fn a_frozen_angle_stops_only_while_stimulating() {
    let mut gate = SafetyGate::new(demo());
    // Off: an arm at rest may read the same value for a while.
    assert!(
        !gate
            .step(&[0.0], with(|r| r.unchanged_ms = 2000), 0.1)
            .stopped
    );
    assert!(
        !gate
            .step(&[0.3], with(|r| r.unchanged_ms = 300), 0.1)
            .stopped
    );
    let d = gate.step(&[0.3], with(|r| r.unchanged_ms = 400), 0.1);
    assert!(d.stopped);
    assert_eq!(
        d.events,
        [SafetyEvent::Stopped(StopReason::SensorFrozen { ms: 400 })]
    );
}

#[test]
fn limits_applied_as_designed_are_counted_not_reported() {
    let mut gate = SafetyGate::new(demo());
    let mut counts = LimitCounts::default();
    for _ in 0..8 {
        let d = gate.step(&[1.0], ok_sensor(40.0), 0.1);
        assert!(d.events.is_empty(), "{:?}", d.events);
        counts.add(d.limited);
    }
    // 3, 6, ..., 15 lowered by the rise limit (5 steps), then 20 capped at 18 (3 steps).
    assert_eq!(
        counts,
        LimitCounts {
            rise: 5,
            max_level: 3
        }
    );
    assert_eq!(counts.to_string(), "rise limit 5 steps, max level 3 steps");
}

#[test]
fn ramps_up_by_the_allowed_rise_and_caps_at_max_level() {
    let mut gate = SafetyGate::new(demo());
    let levels: Vec<u8> = (0..8)
        .map(|_| gate.step(&[1.0], ok_sensor(40.0), 0.1).levels()[0].get())
        .collect();
    assert_eq!(levels, vec![3, 6, 9, 12, 15, 18, 18, 18]);
    assert_eq!(
        gate.step(&[0.0], ok_sensor(40.0), 0.1).levels(),
        vec![0],
        "falls at once"
    );
}

#[test]
fn every_fault_stops_and_latches_with_its_reason() {
    type Fault = Box<dyn Fn(&mut SafetyGate) -> Decision>;
    let cases: Vec<(Fault, &str)> = vec![
        (
            Box::new(|g| g.step(&[0.5], ok_sensor(125.0), 0.1)),
            "outside the profile's range",
        ),
        (
            Box::new(|g| g.step(&[0.5], Some(SensorReading::healthy(40.0, 301)), 0.1)),
            "no fresh sensor sample for 301 ms",
        ),
        (
            Box::new(|g| g.step(&[0.5], None, 0.1)),
            "no sensor sample yet",
        ),
        (
            Box::new(|g| g.step(&[f64::NAN], ok_sensor(40.0), 0.1)),
            "controller output",
        ),
        (
            Box::new(|g| g.step(&[0.5], ok_sensor(f64::NAN), 0.1)),
            "not a number",
        ),
        (
            Box::new(|g| g.step(&[0.5], with(|r| r.fault = true), 0.1)),
            "sensor reports a fault",
        ),
        (
            Box::new(|g| g.step(&[0.5], with(|r| r.calibrated = false), 0.1)),
            "not calibrated",
        ),
        (
            Box::new(|g| g.step(&[0.5], with(|r| r.degraded_ms = 301), 0.1)),
            "degraded for 301 ms",
        ),
        (
            // The previous step stimulated (level 6): a frozen angle stops.
            Box::new(|g| g.step(&[0.5], with(|r| r.unchanged_ms = 301), 0.1)),
            "has not changed for 301 ms",
        ),
        (
            Box::new(|g| g.step(&[0.5, 0.5], ok_sensor(40.0), 0.1)),
            "controller output",
        ),
        (
            Box::new(|g| {
                g.emergency_stop().press();
                g.step(&[0.5], ok_sensor(40.0), 0.1)
            }),
            "emergency stop",
        ),
        (
            Box::new(|g| g.stop(StopReason::Stimulator("NAK for update".into()))),
            "stimulator: NAK for update",
        ),
    ];
    for (fault, reason) in cases {
        let mut gate = SafetyGate::new(demo());
        assert!(!gate.step(&[0.3], ok_sensor(40.0), 0.1).stopped);
        let d = fault(&mut gate);
        assert!(
            d.stopped && d.levels() == vec![0] && d.intensities() == vec![None],
            "{reason}"
        );
        match &d.events[..] {
            [SafetyEvent::Stopped(r)] => {
                assert!(r.to_string().contains(reason), "{r} vs {reason}")
            }
            other => panic!("{reason}: {other:?}"),
        }
        // Latched: a good step afterwards still sends nothing, and says nothing new.
        let after = gate.step(&[0.3], ok_sensor(40.0), 0.1);
        assert!(after.stopped && after.levels() == vec![0] && after.events.is_empty());
        gate.rearm();
        assert!(!gate.step(&[0.1], ok_sensor(40.0), 0.1).stopped, "re-armed");
    }
}

#[test]
fn continuous_stimulation_is_cut_off() {
    let mut gate = SafetyGate::new(demo());
    let steps = (demo().limits.max_continuous_stimulation_s / 0.1).round() as usize;
    for _ in 0..steps {
        assert!(!gate.step(&[0.2], ok_sensor(40.0), 0.1).stopped);
    }
    let d = gate.step(&[0.2], ok_sensor(40.0), 0.1);
    assert!(d.stopped);
    assert!(matches!(
        d.events[..],
        [SafetyEvent::Stopped(StopReason::ContinuousStimulation {
            channel: 0,
            ..
        })]
    ));
}

#[test]
fn a_channel_held_at_its_maximum_level_stops_as_unresponsive() {
    let mut gate = SafetyGate::new(demo());
    // Level 18 from the 6th step on; 5 s (50 steps) at it are allowed, the 51st is not.
    for k in 0..55 {
        let d = gate.step(&[1.0], ok_sensor(40.0), 0.1);
        assert!(!d.stopped, "step {k}");
    }
    let d = gate.step(&[1.0], ok_sensor(40.0), 0.1);
    assert!(d.stopped && d.levels() == vec![0]);
    assert!(matches!(
        d.events.last(),
        Some(SafetyEvent::Stopped(StopReason::Saturated {
            channel: 0,
            ..
        }))
    ));
    // One level below the maximum is never stopped for this.
    let mut gate = SafetyGate::new(demo());
    for _ in 0..200 {
        assert!(!gate.step(&[0.85], ok_sensor(40.0), 0.1).stopped);
    }
}

proptest! {
    #[test]
    fn nothing_outside_the_profile_ever_leaves_the_gate(
        steps in prop::collection::vec((any::<f64>(), 0.0..140.0f64, 0u64..400, 0u8..20), 1..300),
    ) {
        let profile = demo();
        let limits = profile.limits.clone();
        let mut gate = SafetyGate::new(profile);
        let mut previous = 0u8;
        for (u, angle, age, event) in steps {
            let d = match event {
                0 => gate.stop(StopReason::Stimulator("fault".into())),
                1 => { gate.emergency_stop().press(); gate.step(&[u], ok_sensor(angle), 0.1) }
                2 => { gate.rearm(); previous = 0; gate.step(&[u], Some(SensorReading::healthy(angle, age)), 0.1) }
                3 => { gate.delivered_off(); previous = 0; gate.step(&[u], Some(SensorReading::healthy(angle, age)), 0.1) }
                _ => gate.step(&[u], Some(SensorReading::healthy(angle, age)), 0.1),
            };
            let level = d.levels()[0].get();
            prop_assert!(level <= limits.max_level);
            prop_assert!(level <= previous.saturating_add(limits.max_rise_per_step));
            if d.stopped || !(limits.elbow_min_deg..=limits.elbow_max_deg).contains(&angle) || age > 300 {
                prop_assert_eq!(level, 0);
            }
            if let Some(i) = d.intensities()[0] {
                prop_assert!(i.current_ma <= limits.max_current_ma && i.pulse_width_us <= limits.max_pulse_width_us);
                prop_assert!(i.current_ma % 2 == 0 && (20..=500).contains(&i.pulse_width_us));
            }
            prop_assert_eq!(d.intensities()[0].is_some(), level > 0);
            previous = level;
        }
    }
}
