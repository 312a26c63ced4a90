use proptest::prelude::*;
use serde_json::json;

use super::*;
use crate::units::{MuscleGroup, PidGains, Plant};

fn demo() -> Profile {
    Profile::demo()
}

#[test]
fn a_level_and_a_limit_are_named_as_the_clinician_reads_them() {
    let old = demo();
    let mut new = old.clone();
    new.channels[0].levels[6].current_ma += 2;
    new.limits.elbow_max_deg = Some(100.0);
    new.channels[0].electrodes = "moved 1 cm distal".into();
    let changes = diff(&old, &new);
    let shown: Vec<String> = changes.iter().map(Change::to_string).collect();
    assert_eq!(
        shown,
        [
            format!(
                "biceps: electrode placement: {:?} -> \"moved 1 cm distal\"",
                old.channels[0].electrodes
            ),
            format!(
                "biceps: level 7 current: {} mA -> {} mA",
                old.channels[0].levels[6].current_ma, new.channels[0].levels[6].current_ma
            ),
            format!(
                "limits: elbow max: {} deg -> 100.0 deg",
                json!(old.limits.elbow_max_deg)
            ),
        ]
    );
    assert_eq!(changes[1].path, "channels[0].levels[6].current_ma");
    assert_eq!(changes[2].path, "limits.elbow_max_deg");
    assert_eq!(changes[2].new, json!(100.0));
}

#[test]
fn gains_set_for_the_first_time_are_listed_one_by_one() {
    let mut old = demo();
    old.controller.pid = None;
    let mut new = old.clone();
    new.controller.pid = Some(PidGains {
        kp: 0.5,
        ki: 1.0,
        kd: 0.1,
        lead_s: 0.2,
    });
    let shown: Vec<String> = diff(&old, &new).iter().map(Change::to_string).collect();
    assert_eq!(
        shown,
        [
            "controller: PID kd: none -> 0.1",
            "controller: PID ki: none -> 1.0",
            "controller: PID kp: none -> 0.5",
            "controller: PID lead: none -> 0.2 s",
        ]
    );
    assert_eq!(diff(&new, &old).len(), 4, "and taken away");
}

#[test]
fn a_new_lead_is_listed_with_its_unit() {
    let mut old = demo();
    old.controller
        .pid
        .as_mut()
        .expect("the demo has gains")
        .lead_s = 0.0;
    let mut new = old.clone();
    new.controller
        .pid
        .as_mut()
        .expect("the demo has gains")
        .lead_s = 0.3;
    let changes = diff(&old, &new);
    let shown: Vec<String> = changes.iter().map(Change::to_string).collect();
    assert_eq!(shown, ["controller: PID lead: 0.0 s -> 0.3 s"]);
    assert_eq!(changes[0].path, "controller.pid.lead_s");
}

#[test]
fn channels_of_another_arm_are_named_by_number() {
    let old = demo();
    let mut new = old.clone();
    new.plant = Plant::HorizontalArm;
    new.channels[0].group = MuscleGroup::Triceps;
    new.channels.push(old.channels[0].clone());
    let fields: Vec<String> = diff(&old, &new).into_iter().map(|c| c.field).collect();
    assert!(fields.contains(&"arm".to_owned()), "{fields:?}");
    assert!(
        fields.contains(&"channel 1: muscle group".to_owned()),
        "{fields:?}"
    );
    assert!(fields.contains(&"channel 2".to_owned()), "{fields:?}");
}

/// Valid or not: the diff is structural, so any values will do.
fn arb_profile() -> impl Strategy<Value = Profile> {
    (
        proptest::collection::vec((0u8..=126, 0u16..=500), 20),
        1u8..=20,
        -10.0f64..140.0,
        proptest::option::of((0.0f64..20.0, 0.0f64..20.0, 0.0f64..20.0, 0.0f64..0.6)),
        "[a-z ]{0,8}",
        any::<bool>(),
    )
        .prop_map(|(levels, max_level, elbow, pid, notes, fine_tune)| {
            let mut p = Profile::demo();
            for (level, (current_ma, pulse_width_us)) in p.channels[0].levels.iter_mut().zip(levels)
            {
                *level = crate::units::Intensity {
                    current_ma,
                    pulse_width_us,
                };
            }
            p.limits.max_level = max_level;
            p.limits.elbow_max_deg = Some(elbow);
            p.controller.pid = pid.map(|(kp, ki, kd, lead_s)| PidGains { kp, ki, kd, lead_s });
            p.controller.fine_tune = fine_tune;
            p.notes = notes;
            p
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn the_diff_is_empty_exactly_when_the_profiles_are_equal(a in arb_profile(), b in arb_profile()) {
        prop_assert_eq!(diff(&a, &b).is_empty(), a == b);
        prop_assert!(diff(&a, &a).is_empty());
    }

    #[test]
    fn applying_the_changes_to_the_old_profile_gives_the_new(a in arb_profile(), b in arb_profile()) {
        // Each change's path and new value are all it takes to get from a to b.
        let mut value = as_value(&a);
        for change in diff(&a, &b) {
            let pointer = format!(
                "/{}",
                change.path.replace(['.', '['], "/").replace(']', "")
            );
            match value.pointer_mut(&pointer) {
                Some(slot) => *slot = change.new.clone(),
                None => {
                    // A field absent before (PID gains set): make its table, then the field.
                    let (parent, key) = pointer.rsplit_once('/').unwrap();
                    let table = value.pointer_mut(parent).unwrap();
                    if table.is_null() {
                        *table = json!({});
                    }
                    table[key] = change.new.clone();
                }
            }
        }
        collapse_empty_tables(&mut value);
        let rebuilt: Profile = serde_json::from_value(value).unwrap();
        prop_assert_eq!(rebuilt, b);
    }
}

/// A table whose every field was taken away (PID gains removed) is itself absent.
fn collapse_empty_tables(value: &mut Value) {
    match value {
        Value::Object(map) => {
            map.values_mut().for_each(collapse_empty_tables);
            if !map.is_empty() && map.values().all(Value::is_null) {
                *value = Value::Null;
            }
        }
        Value::Array(items) => items.iter_mut().for_each(collapse_empty_tables),
        _ => {}
    }
}
