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
    // Just under it, between the two top levels (the demo's pulse-width resolution: level 17's
    // current, the pulse widened toward 18's charge), is as saturated: a controller cannot
    // dodge the rule by staying a hair under the cap.
    let mut gate = SafetyGate::new(demo());
    let mut stopped_at = None;
    for k in 0..200 {
        let d = gate.step(&[0.895], ok_sensor(40.0), 0.1);
        // Up by the rise limit first, then there.
        assert!(
            d.stopped || k < 5 || d.stimulus[0].level().get() == 17,
            "step {k}"
        );
        if d.stopped {
            stopped_at = Some(k);
            break;
        }
    }
    assert_eq!(stopped_at, Some(55), "as at the maximum level itself");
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
            if d.stopped || !limits.elbow_range().unwrap().contains(&angle) || age > 300 {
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

/// The demo profile with the nearest-level delivery of profiles without `resolution`.
fn levels_demo() -> Profile {
    Profile {
        resolution: crate::profile::Resolution::Levels,
        ..demo()
    }
}

/// What the demo's table sends for output `u` after the fractional level `previous`.
fn pulse(u: f64, previous: f64) -> (Stimulus, Option<Limit>) {
    let p = demo();
    deliverable_pulse(u, previous, &p.channels[0].levels, &p.limits)
}

fn intensity(current_ma: u8, pulse_width_us: u16) -> Intensity {
    Intensity {
        current_ma,
        pulse_width_us,
    }
}

#[test]
fn between_two_levels_the_lower_current_gets_an_interpolated_pulse_width() {
    // Off below half a level, as the nearest-level rounding; level 1's own pulse up to 1.
    assert_eq!(pulse(0.024, 0.0), (Stimulus::Off, None));
    let level_1 = Stimulus::level_pulse(Level::new(1).unwrap(), intensity(12, 200));
    assert_eq!(pulse(0.025, 0.0), (level_1, None));
    assert_eq!(pulse(0.049, 0.0), (level_1, None));
    assert_eq!(pulse(0.05, 0.0), (level_1, None));
    // Level 10.5: level 10's 30 mA, the charge halfway to level 11's (6000..6400 nC): 6200 nC
    // is 206.7 us, sent as 207 us (6210 nC, level 10.525).
    let (s, limit) = pulse(10.5 / 20.0, 9.0);
    assert_eq!(limit, None);
    assert_eq!(s.level(), Level::new(10).unwrap());
    assert_eq!(s.intensity(), Some(intensity(30, 207)));
    assert_eq!(s.position(), 10.525);
    assert_eq!(s.fraction(), 10.525 / 20.0);
    // A level's own output is its own pulse; just below the next level stays below its charge.
    assert_eq!(
        pulse(0.5, 9.0).0,
        Stimulus::level_pulse(Level::new(10).unwrap(), intensity(30, 200))
    );
    let (s, _) = pulse(10.9999 / 20.0, 10.0);
    assert_eq!(s.intensity(), Some(intensity(30, 213)), "6390 nC < 6400 nC");
    assert!(s.position() < 11.0);
}

#[test]
fn the_cap_and_the_rise_limit_apply_to_the_fractional_level() {
    // Capped at max_level 18 exactly: its own pulse.
    let (s, limit) = pulse(0.95, 17.5);
    assert_eq!(limit, Some(Limit::MaxLevel));
    assert_eq!(
        s,
        Stimulus::level_pulse(Level::new(18).unwrap(), intensity(46, 200))
    );
    // Rise limited to 2.5 + 3 = level 5.5: 20 mA, 4200 nC = 210 us.
    let (s, limit) = pulse(1.0, 2.5);
    assert_eq!(limit, Some(Limit::Rise));
    assert_eq!(s.intensity(), Some(intensity(20, 210)));
    assert_eq!(s.position(), 5.5);
    // Rise limited to 5.33 (4132 nC, 206.6 us): rounding up (207 us, 5.35) would pass the
    // limit, so 206 us (5.3).
    let (s, _) = pulse(1.0, 2.33);
    assert_eq!(s.intensity(), Some(intensity(20, 206)));
    assert!(s.position() <= 5.33);
}

#[test]
fn a_pulse_width_beyond_the_limits_falls_back_to_the_lower_level() {
    // max_pulse_width_us 210: level 1 (12 mA, 200 us) towards level 2 (14 mA, 200 us) needs
    // up to 233 us; past 210 us the gate sends level 1's own pulse, never a longer one.
    let mut p = demo();
    p.limits.max_pulse_width_us = 210;
    assert!(p.problem().is_none());
    let table = &p.channels[0].levels;
    let at = |x: f64| deliverable_pulse(x / 20.0, 1.0, table, &p.limits).0;
    assert_eq!(
        at(1.25).intensity(),
        Some(intensity(12, 208)),
        "2500 nC: 208.3 us"
    );
    assert_eq!(
        at(1.6),
        Stimulus::level_pulse(Level::new(1).unwrap(), intensity(12, 200))
    );
    // The rig's allowed pulses stop at the same limit.
    assert_eq!(p.allowed_pulses(0)[0].pulse_width_us, 200..=210);
}

#[test]
fn profiles_without_the_setting_send_the_nearest_level() {
    let mut gate = SafetyGate::new(levels_demo());
    let d = gate.step(&[0.1], ok_sensor(40.0), 0.1);
    assert_eq!(d.levels(), [2]);
    let d = gate.step(&[10.4 / 20.0], ok_sensor(40.0), 0.1);
    assert_eq!(d.levels(), [5], "rise-limited from 2");
    for _ in 0..3 {
        gate.step(&[10.4 / 20.0], ok_sensor(40.0), 0.1);
    }
    let d = gate.step(&[10.4 / 20.0], ok_sensor(40.0), 0.1);
    assert_eq!(d.stimulus[0].intensity(), Some(intensity(30, 200)));
    assert_eq!(d.stimulus[0].fraction(), 0.5);
    // The same output through pulse-width resolution: 30 mA, 6160 nC = 205.3 us -> 205 us.
    let mut gate = SafetyGate::new(demo());
    for _ in 0..5 {
        gate.step(&[10.4 / 20.0], ok_sensor(40.0), 0.1);
    }
    let d = gate.step(&[10.4 / 20.0], ok_sensor(40.0), 0.1);
    assert_eq!(d.stimulus[0].intensity(), Some(intensity(30, 205)));
    assert_eq!(d.stimulus[0].fraction(), 10.375 / 20.0);
}

/// A valid table from random steps: each level changes current by -2, 0 or +2 mA and widens
/// its pulse, within 1.5x the charge below.
fn random_profile(
    start: (u8, u16),
    steps: &[(i8, u16)],
    max_level: u8,
    rise: u8,
    spare_us: u16,
) -> Option<Profile> {
    let (mut current, mut width) = (start.0 * 2, start.1);
    let mut levels = vec![intensity(current, width)];
    for &(dc, dw) in steps {
        let below = u32::from(current) * u32::from(width);
        current = (i16::from(current) + 2 * i16::from(dc)).clamp(2, 126) as u8;
        let least = below / u32::from(current) + 1;
        let mut w = u32::from(width + dw).max(least);
        if f64::from(w * u32::from(current)) > MAX_STEP * f64::from(below) {
            w = least;
        }
        width = u16::try_from(w).ok()?;
        levels.push(intensity(current, width));
    }
    let mut p = demo();
    p.channels[0].levels = levels;
    let widest = p.channels[0]
        .levels
        .iter()
        .map(|l| l.pulse_width_us)
        .max()?;
    p.limits.max_current_ma = 126;
    p.limits.max_pulse_width_us = (widest + spare_us).min(500);
    p.limits.max_level = max_level;
    p.limits.max_rise_per_step = rise;
    p.problem().is_none().then_some(p)
}

const MAX_STEP: f64 = crate::profile::MAX_STEP_CHARGE_RATIO;

proptest! {
    #[test]
    fn sub_level_pulses_stay_between_their_two_levels_within_every_limit(
        start in (1u8..=20, 20u16..=300),
        steps in prop::collection::vec((-1i8..=1, 0u16..=40), 19),
        max_level in 1u8..=20,
        rise in 1u8..=5,
        spare_us in 0u16..=60,
        outputs in prop::collection::vec((-0.2..1.2f64, 0u8..20), 1..200),
    ) {
        let profile = random_profile(start, &steps, max_level, rise, spare_us);
        prop_assume!(profile.is_some());
        let Some(profile) = profile else { return Ok(()) };
        let limits = profile.limits.clone();
        let table = profile.channels[0].levels.clone();
        let allowed = profile.allowed_pulses(0);
        let mut gate = SafetyGate::new(profile);
        let mut previous = 0.0;
        for (u, event) in outputs {
            if event == 0 {
                gate.delivered_off();
                previous = 0.0;
            }
            let d = gate.step(&[u], ok_sensor(40.0), 0.1);
            prop_assert!(!d.stopped);
            let s = d.stimulus[0];
            let position = s.position();
            prop_assert!(position <= f64::from(limits.max_level));
            prop_assert!(position <= previous + f64::from(limits.max_rise_per_step), "{previous} -> {position}");
            prop_assert_eq!(s.fraction(), position / 20.0);
            if let Stimulus::Pulse { level, intensity: i, sublevel } = s {
                let k = usize::from(level.get());
                prop_assert!((1..=usize::from(limits.max_level)).contains(&k));
                let own = table[k - 1];
                prop_assert_eq!(i.current_ma, own.current_ma, "the lower level's current");
                prop_assert!(i.charge_nc() >= own.charge_nc());
                prop_assert!((0.0..1.0).contains(&sublevel));
                if sublevel > 0.0 {
                    let next = table[k];
                    prop_assert!(k < usize::from(limits.max_level));
                    prop_assert!(i.charge_nc() < next.charge_nc());
                    let expected = f64::from(i.charge_nc() - own.charge_nc())
                        / f64::from(next.charge_nc() - own.charge_nc());
                    prop_assert_eq!(sublevel, expected);
                } else {
                    prop_assert_eq!(i, own);
                }
                prop_assert!(i.current_ma <= limits.max_current_ma && i.pulse_width_us <= limits.max_pulse_width_us);
                prop_assert!(crate::units::device_current_ok(i.current_ma) && crate::units::device_pulse_width_ok(i.pulse_width_us) && i.pulse_width_us > 0);
                prop_assert!(allowed.iter().any(|a| a.contains(i)), "the rig takes {:?}", i);
            } else {
                prop_assert!(s.is_off() && u < 0.5 / 20.0);
            }
            previous = position;
        }
    }
}
