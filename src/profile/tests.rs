use super::*;

fn demo() -> Profile {
    Profile::demo()
}

fn refused(edit: impl FnOnce(&mut Profile), field: &str) {
    let mut p = demo();
    edit(&mut p);
    let problem = p.problem().expect("refused");
    assert!(problem.starts_with(field), "{problem}");
}

#[test]
fn demo_profile_is_valid_and_maps_outputs_to_levels() {
    let p = demo();
    assert_eq!(p.channels[0].levels.len(), LEVELS);
    assert_eq!(p.intensity(0, Level::nearest(0.0)), None, "0 is off");
    assert_eq!(
        p.intensity(0, Level::nearest(0.02)),
        None,
        "rounds to level 0"
    );
    assert_eq!(
        p.intensity(0, Level::nearest(0.05)),
        Some(p.channels[0].levels[0])
    );
    let top = usize::from(p.limits.max_level) - 1;
    assert_eq!(
        p.intensity(0, Level::nearest(1.0)),
        Some(p.channels[0].levels[top]),
        "capped at max_level"
    );
}

#[test]
fn invalid_profiles_name_the_field() {
    refused(
        |p| p.channels[0].levels.swap(3, 4),
        "channels[0].levels[4] (level 5)",
    );
    refused(
        |p| p.channels[0].levels[2].current_ma = 31,
        "channels[0].levels[2] (level 3).current_ma",
    );
    refused(
        |p| p.channels[0].levels[19].pulse_width_us = 600,
        "channels[0].levels[19] (level 20).pulse_width_us",
    );
    refused(
        |p| p.channels[0].levels.pop().map(drop).unwrap_or(()),
        "channels[0].levels",
    );
    refused(|p| p.limits.max_current_ma = 128, "limits.max_current_ma");
    refused(
        |p| p.limits.elbow_min_deg = Some(120.0),
        "limits.elbow_min_deg/elbow_max_deg",
    );
    refused(|p| p.limits.max_level = 0, "limits.max_level");
    refused(|p| p.frequency_hz = 200.0, "frequency_hz");
    refused(
        |p| p.channels[0].stimulator_channel = 9,
        "channels[0].stimulator_channel",
    );
    refused(|p| p.plant = Plant::HorizontalArm, "channels");
    // A limit below the table's own values is a contradiction too.
    refused(|p| p.limits.max_current_ma = 20, "channels[0].levels");
}

fn accepted(edit: impl FnOnce(&mut Profile)) {
    let mut p = demo();
    edit(&mut p);
    assert_eq!(p.problem(), None);
}

/// Each bound at its edge: the last value inside is accepted, the first outside refused
/// with a message naming the field.
#[test]
fn each_bound_accepts_its_edge_and_refuses_just_past_it() {
    accepted(|p| p.frequency_hz = 10.0);
    accepted(|p| p.frequency_hz = 50.0);
    refused(
        |p| p.frequency_hz = 9.9,
        "frequency_hz: must be within 10..50 Hz",
    );
    refused(|p| p.frequency_hz = 50.1, "frequency_hz");
    refused(|p| p.frequency_hz = f64::NAN, "frequency_hz");

    accepted(|p| p.limits.max_level = 1);
    accepted(|p| p.limits.max_level = 20);
    refused(
        |p| p.limits.max_level = 21,
        "limits.max_level: must be within 1..20, got 21",
    );

    accepted(|p| p.limits.max_current_ma = 126);
    refused(|p| p.limits.max_current_ma = 51, "limits.max_current_ma");

    accepted(|p| p.limits.max_pulse_width_us = 500);
    refused(
        |p| p.limits.max_pulse_width_us = 501,
        "limits.max_pulse_width_us",
    );

    accepted(|p| p.limits.max_rise_per_step = 1);
    accepted(|p| p.limits.max_rise_per_step = 5);
    refused(
        |p| p.limits.max_rise_per_step = 0,
        "limits.max_rise_per_step",
    );
    refused(
        |p| p.limits.max_rise_per_step = 6,
        "limits.max_rise_per_step: must be within 1..5 levels per step, got 6",
    );

    accepted(|p| (p.limits.elbow_min_deg, p.limits.elbow_max_deg) = (Some(-10.0), Some(140.0)));
    accepted(|p| (p.limits.elbow_min_deg, p.limits.elbow_max_deg) = (Some(20.0), Some(20.5)));
    let elbow = "limits.elbow_min_deg/elbow_max_deg";
    refused(|p| p.limits.elbow_min_deg = Some(-10.1), elbow);
    refused(|p| p.limits.elbow_max_deg = Some(140.1), elbow);
    refused(|p| p.limits.elbow_max_deg = p.limits.elbow_min_deg, elbow);
    refused(|p| p.limits.elbow_max_deg = Some(f64::NAN), elbow);
    refused(|p| p.limits.elbow_max_deg = None, elbow);

    let continuous = "limits.max_continuous_stimulation_s";
    accepted(|p| p.limits.max_continuous_stimulation_s = 1.0);
    accepted(|p| p.limits.max_continuous_stimulation_s = 600.0);
    refused(|p| p.limits.max_continuous_stimulation_s = 0.9, continuous);
    refused(
        |p| p.limits.max_continuous_stimulation_s = 600.1,
        continuous,
    );
    refused(
        |p| p.limits.max_continuous_stimulation_s = f64::NAN,
        continuous,
    );

    accepted(|p| p.limits.max_saturated_s = 0.5);
    accepted(|p| p.limits.max_saturated_s = 60.0);
    refused(|p| p.limits.max_saturated_s = 0.4, "limits.max_saturated_s");
    refused(
        |p| p.limits.max_saturated_s = 60.1,
        "limits.max_saturated_s",
    );

    accepted(|p| p.limits.sensor_timeout_ms = 50);
    accepted(|p| p.limits.sensor_timeout_ms = 500);
    refused(
        |p| p.limits.sensor_timeout_ms = 49,
        "limits.sensor_timeout_ms",
    );
    refused(
        |p| p.limits.sensor_timeout_ms = 501,
        "limits.sensor_timeout_ms: must be within 50..500 ms, got 501",
    );

    let lead = |lead_s| move |p: &mut Profile| p.controller.pid.as_mut().unwrap().lead_s = lead_s;
    accepted(lead(0.0));
    accepted(lead(0.6));
    refused(lead(0.61), "controller.pid.lead_s");
    refused(lead(f64::NAN), "controller.pid.lead_s");
}

#[test]
fn no_level_is_more_than_half_again_as_strong_as_the_one_below() {
    // Level 2 is 14 mA x 210 us = 2940 nC; level 3 (16 mA x 200 us) stays above it.
    let level = |current_ma, pulse_width_us| Intensity {
        current_ma,
        pulse_width_us,
    };
    let with_first = |first: Intensity| {
        move |p: &mut Profile| {
            p.channels[0].levels[0] = first;
            p.channels[0].levels[1] = level(14, 210);
        }
    };
    // 1960 nC x 1.5 = 2940 nC: exactly the largest step.
    accepted(with_first(level(10, 196)));
    refused(
        with_first(level(10, 195)),
        "channels[0].levels[1] (level 2): must be at most 1.5x the charge of level 1 \
         (1950 nC), got 2940 nC",
    );
    // Any pair of adjacent levels, the top one too.
    refused(
        |p| p.channels[0].levels[19] = level(50, 300),
        "channels[0].levels[19] (level 20)",
    );
}

/// A cycling profile has six leg channels and the crank's limits; it has no elbow range, and one
/// given is refused by name, as a missing one is on an arm.
#[test]
fn the_demo_cyclist_pedals_with_crank_limits_and_no_elbow_range() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/demo-cycling.toml");
    let cyclist = Profile::load(&path).expect("the demo cyclist is valid");
    assert_eq!(cyclist.plant, Plant::Cycling);
    let groups: Vec<MuscleGroup> = cyclist.channels.iter().map(|c| c.group).collect();
    assert_eq!(groups, MuscleGroup::LEGS);
    assert_eq!(cyclist.limits.elbow_range(), None);
    assert_eq!(cyclist.limits.max_cadence_rpm, 60.0);
    assert_eq!(cyclist.limits.max_stall_s, 3.0);
    assert!(cyclist.channels.iter().all(|c| !c.electrodes.is_empty()));
    let elbow = "limits.elbow_min_deg/elbow_max_deg: a cycling profile has no elbow limits";
    for (min, max) in [(Some(-5.0), Some(120.0)), (None, Some(120.0))] {
        let mut p = cyclist.clone();
        (p.limits.elbow_min_deg, p.limits.elbow_max_deg) = (min, max);
        assert!(p.problem().expect("refused").starts_with(elbow));
    }
    let mut p = cyclist.clone();
    p.controller.fine_tune = true;
    assert!(
        p.problem()
            .expect("refused")
            .starts_with("controller.fine_tune: not available")
    );
    let mut p = cyclist.clone();
    p.channels.truncate(2);
    assert!(
        p.problem()
            .expect("refused")
            .starts_with("channels: the cycling needs")
    );
    let mut arm = demo();
    arm.limits.elbow_min_deg = None;
    let problem = arm.problem().expect("refused");
    assert!(problem.contains("got missing..120"), "{problem}");
    // It round-trips without the elbow fields.
    let text = cyclist.to_toml();
    assert!(!text.contains("elbow"), "{text}");
    assert_eq!(
        Profile::from_toml(&path, &text).expect("reads back"),
        cyclist
    );
}

#[test]
fn every_shipped_profile_is_valid() {
    let mut checked = 0;
    for entry in std::fs::read_dir("profiles").unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|x| x == "toml") {
            Profile::load(&path).unwrap_or_else(|e| panic!("{e}"));
            checked += 1;
        }
    }
    assert!(checked >= 1, "profiles/demo.toml at least");
}

#[test]
fn saved_profiles_read_back_equal_and_invalid_ones_are_not_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("demo.toml");
    let mut p = demo();
    p.notes = "edited \"quoted\"\nsecond line".into();
    p.save(&path).unwrap();
    assert_eq!(Profile::load(&path).unwrap(), p);
    p.limits.max_level = 0;
    assert!(matches!(p.save(&path), Err(SaveError::Invalid(_))));
    assert_ne!(Profile::load(&path).unwrap(), p, "the valid file is kept");
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(names.len(), 1, "no temporary file left behind");
}

#[test]
fn toml_errors_have_a_line() {
    let bad = DEMO_TOML.replacen("frequency_hz", "frequency", 1);
    let e = Profile::from_toml(Path::new("p.toml"), &bad).expect_err("unknown key");
    assert!(e.to_string().starts_with("p.toml:"), "{e}");
}

#[test]
fn pid_gains_are_read_and_checked() {
    let p = demo();
    let gains = p.controller.pid.expect("the demo profile holds PID gains");
    assert!(gains.kp > 0.0 && gains.ki > 0.0);
    let text = toml::to_string(&p).unwrap();
    let back: Profile = toml::from_str(&text).unwrap();
    assert_eq!(back.controller.pid, Some(gains), "saved and read back");
    refused(
        |p| p.controller.pid.as_mut().unwrap().kp = -0.1,
        "controller.pid.kp",
    );
    refused(
        |p| p.controller.pid.as_mut().unwrap().kd = f64::NAN,
        "controller.pid.kd",
    );
}

#[test]
fn the_pid_lead_reads_as_none_when_absent_and_is_refused_beyond_the_preview() {
    // The demo leads by 0.2 s; the same profile as written before the lead existed has none,
    // and loads as 0.
    assert_eq!(demo().controller.pid.map(|g| g.lead_s), Some(0.2));
    let before_lead = DEMO_TOML.replacen("\nlead_s = 0.2", "", 1);
    assert!(!before_lead.contains("lead_s"));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lead.toml");
    std::fs::write(&path, &before_lead).unwrap();
    assert_eq!(
        Profile::load(&path)
            .unwrap()
            .controller
            .pid
            .map(|g| g.lead_s),
        Some(0.0)
    );
    let with_lead = |lead: &str| DEMO_TOML.replacen("lead_s = 0.2", &format!("lead_s = {lead}"), 1);
    std::fs::write(&path, with_lead("0.3")).unwrap();
    let p = Profile::load(&path).unwrap();
    assert_eq!(p.controller.pid.map(|g| g.lead_s), Some(0.3));
    assert_eq!(
        Profile::from_toml(&path, &p.to_toml()).unwrap(),
        p,
        "written and read back"
    );
    std::fs::write(&path, with_lead("0.9")).unwrap();
    let e = Profile::load(&path).expect_err("a lead beyond the preview");
    assert!(
        e.to_string()
            .ends_with("controller.pid.lead_s: must be within 0..0.6 s, got 0.9"),
        "{e}"
    );
    refused(
        |p| p.controller.pid.as_mut().unwrap().lead_s = -0.1,
        "controller.pid.lead_s: must be within 0..0.6 s, got -0.1",
    );
}

#[test]
fn resolution_is_named_in_its_error_and_defaults_to_levels() {
    assert_eq!(
        demo().resolution,
        Resolution::PulseWidth,
        "the demo turns it on"
    );
    let old = DEMO_TOML.replacen("resolution = \"pulse-width\"", "", 1);
    let p = Profile::from_toml(Path::new("p.toml"), &old).unwrap();
    assert_eq!(
        p.resolution,
        Resolution::Levels,
        "profiles without the key keep levels"
    );
    assert!(p.delivery_summary().ends_with("rise 3 per step"));
    assert!(
        demo()
            .delivery_summary()
            .ends_with("pulse-width resolution")
    );
    let bad = DEMO_TOML.replacen("\"pulse-width\"", "\"fine\"", 1);
    let e = Profile::from_toml(Path::new("p.toml"), &bad).expect_err("bad resolution");
    let text = e.to_string();
    assert!(
        text.contains("resolution: must be \"levels\" or \"pulse-width\", got \"fine\""),
        "{text}"
    );
    // Written and read back as it is.
    let text = demo().to_toml();
    assert!(text.contains("resolution = \"pulse-width\""), "{text}");
    assert_eq!(
        Profile::from_toml(Path::new("p.toml"), &text).unwrap(),
        demo()
    );
    // The rig's pulses: level 10 (30 mA, 200 us) up to below level 11's 6400 nC; the top
    // level only its own pulse; levels only without the setting.
    let allowed = demo().allowed_pulses(0);
    assert_eq!(allowed.len(), 18);
    assert_eq!(allowed[9].current_ma, 30);
    assert_eq!(allowed[9].pulse_width_us, 200..=213);
    assert_eq!(allowed[17].pulse_width_us, 200..=200);
    assert!(
        p.allowed_pulses(0)
            .iter()
            .all(|a| a.pulse_width_us == (200..=200))
    );
}
