use std::collections::BTreeSet;

use serde_json::Value;

use super::*;
use crate::closed_loop::RigFault;
use crate::profile::Profile;
use crate::safety::{LimitCounts, SafetyEvent, StopReason};
use crate::session::events::{
    EndReason, FinalStop, LearnerUpdate, SessionEvent, SessionInfo, StepSample, Timing,
};
use crate::task::metrics::Metrics;
use crate::units::{ControllerKind, DEG_S_PER_RPM, Tracking};
use crate::units::{Intensity, Level};

#[test]
fn schemas_are_json_and_named_like_their_title() {
    for topic in Topic::ALL {
        let schema: Value = serde_json::from_str(topic.schema()).expect("schema is JSON");
        assert_eq!(schema["title"], topic.schema_name(), "{}", topic.name());
        assert_eq!(
            schema["$schema"],
            "https://json-schema.org/draft/2020-12/schema"
        );
        assert_eq!(schema["type"], "object", "{}", topic.name());
        assert!(
            !topic.schema().contains("$ref"),
            "{}: self-contained",
            topic.name()
        );
        jsonschema::meta::validate(&schema)
            .unwrap_or_else(|e| panic!("{}: not a valid JSON Schema: {e}", topic.name()));
        assert_eq!(Topic::from_name(topic.name()), Some(topic));
    }
    // The tagged enums say at the root what every variant requires.
    let session: Value = serde_json::from_str(Topic::Session.schema()).expect("JSON");
    assert_eq!(session["required"], serde_json::json!(["kind"]));
}

#[test]
fn non_finite_numbers_are_null_and_come_back_as_nan() {
    let m = ControllerMsg {
        time_s: 1.0,
        episode: 0,
        action: vec![f64::NAN, 0.5],
        hidden: Some(vec![f32::INFINITY, 1.0]),
        latency_us: 3,
        sensor_age_us: 2,
        jitter_us: 0,
    };
    let json = serde_json::to_string(&m).expect("json");
    assert!(json.contains(r#""action":[null,0.5]"#), "{json}");
    let back: ControllerMsg = serde_json::from_str(&json).expect("back");
    assert!(back.action[0].is_nan() && back.action[1] == 0.5);
    assert!(back.hidden.as_ref().is_some_and(|h| h[0].is_nan()));
}

#[test]
fn log_time_is_wall_clock_ns_from_the_sessions_start() {
    let start = 1_765_000_000_123_456_789;
    assert_eq!(log_time_ns(start, 1.5), start + 1_500_000_000);
    assert_eq!(log_time_ns(start, 0.1), start + 100_000_000);
    assert_eq!(log_time_ns(start, -1.0), start);
    assert_eq!(log_time_ns(start, f64::NAN), start);
    assert_eq!(log_time_ns(u64::MAX, 1.0), u64::MAX);
    assert_eq!(log_time_ns(0, 1.5), 1_500_000_000);
    // And back; files written before log times were wall-clock have them from 0.
    assert_eq!(session_time_s(start + 1_500_000_000, Some(start)), 1.5);
    assert_eq!(session_time_s(1_500_000_000, Some(start)), 1.5);
    assert_eq!(session_time_s(1_500_000_000, None), 1.5);
    let meta = BTreeMap::from([(
        "session_info".to_string(),
        serde_json::to_string(&info(None)).expect("json"),
    )]);
    assert_eq!(started_unix_ns(&meta), Some(info(None).started_unix_ns));
    assert_eq!(started_unix_ns(&BTreeMap::new()), None);
}

// ---- Every payload against its schema -----------------------------------------------------------

fn info(policy: Option<&str>) -> SessionInfo {
    let profile = Profile::demo();
    SessionInfo {
        plant: profile.plant,
        channels: profile.channels.iter().map(|c| c.group).collect(),
        profile,
        controller: ControllerKind::Rl,
        policy: policy.map(Into::into),
        simulated: true,
        task: "periodic".into(),
        episodes: 2,
        episode_s: 30.0,
        rest_s: 5.0,
        software_version: "0.1.0".into(),
        started_unix_ns: 1_765_000_000_123_456_789,
        fatigue_estimate_after_s: None,
        profile_version: Some(3),
    }
}

fn step(full: bool) -> StepSample {
    StepSample {
        time_s: 1.2,
        episode: 1,
        angle_deg: if full { 42.5 } else { f64::NAN },
        velocity_deg_s: -3.0,
        target_deg: 40.0,
        action: vec![0.25, f64::NAN],
        levels: [3, 0].map(|l| Level::new(l).unwrap()).to_vec(),
        intensities: vec![
            Some(Intensity {
                current_ma: 20,
                pulse_width_us: 200,
            }),
            None,
        ],
        // Level 3's current with a longer pulse (a sub-level), in the full step.
        sublevels: if full { vec![0.375, 0.0] } else { Vec::new() },
        estimated_fatigue: full.then(|| vec![0.1, f64::INFINITY]),
        true_fatigue: full.then(|| vec![0.2, 0.3]),
        hidden: full.then(|| vec![0.5, f32::NAN]),
        latency_us: 1200,
        sensor_age_us: 4000,
        jitter_us: 15,
    }
}

fn metrics(x: f64) -> Metrics {
    Metrics {
        steps: 300,
        rmse_deg: x,
        mae_deg: x,
        rmse_first_half_deg: x,
        rmse_second_half_deg: x,
        overshoot_count: 2,
        overshoot_mean_deg: x,
        overshoot_max_deg: x,
        mean_stimulation: x,
        mean_stimulation_change: x,
    }
}

/// Every stop reason. A new one fails to compile in `stop_reason_index`: add it here too.
fn stop_reasons() -> Vec<StopReason> {
    vec![
        StopReason::EmergencyStop,
        StopReason::AngleOutOfRange { angle_deg: 131.5 },
        StopReason::CadenceTooHigh { rpm: 64.5 },
        StopReason::CrankStalled { seconds: 3.1 },
        StopReason::SensorStale { age_ms: 320 },
        StopReason::SensorMissing,
        StopReason::SensorInvalid,
        StopReason::SensorFault,
        StopReason::SensorWrongMode { crank_needed: true },
        StopReason::SensorUncalibrated,
        StopReason::SensorFrozen { ms: 600 },
        StopReason::SensorDegraded { ms: 800 },
        StopReason::ContinuousStimulation {
            channel: 1,
            seconds: 30.5,
        },
        StopReason::Saturated {
            channel: 0,
            seconds: 5.0,
        },
        StopReason::Stimulator("NAK".into()),
        StopReason::StimulatorLink("no ack within 50 ms".into()),
        StopReason::StimulatorRefused("NAK".into()),
        StopReason::SensorLost("the port closed".into()),
        StopReason::BadOutput("2 outputs for 1 channel".into()),
        StopReason::Signal("SIGTERM".into()),
        StopReason::SessionEnded,
    ]
}

fn stop_reason_index(r: &StopReason) -> usize {
    match r {
        StopReason::EmergencyStop => 0,
        StopReason::AngleOutOfRange { .. } => 1,
        StopReason::SensorStale { .. } => 2,
        StopReason::SensorMissing => 3,
        StopReason::SensorInvalid => 4,
        StopReason::SensorFault => 5,
        StopReason::SensorUncalibrated => 6,
        StopReason::SensorFrozen { .. } => 7,
        StopReason::SensorDegraded { .. } => 8,
        StopReason::ContinuousStimulation { .. } => 9,
        StopReason::Saturated { .. } => 10,
        StopReason::Stimulator(_) => 11,
        StopReason::BadOutput(_) => 12,
        StopReason::Signal(_) => 13,
        StopReason::SessionEnded => 14,
        StopReason::StimulatorLink(_) => 15,
        StopReason::StimulatorRefused(_) => 16,
        StopReason::SensorLost(_) => 17,
        StopReason::CadenceTooHigh { .. } => 18,
        StopReason::CrankStalled { .. } => 19,
        StopReason::SensorWrongMode { .. } => 20,
    }
}

/// Which variant an event is (exhaustive: a new event fails to compile here).
fn event_index(e: &SessionEvent) -> usize {
    match e {
        SessionEvent::Started(_) => 0,
        SessionEvent::EpisodeStarted { .. } => 1,
        SessionEvent::Step(_) => 2,
        SessionEvent::Safety { .. } => 3,
        SessionEvent::EpisodeEnded { .. } => 4,
        SessionEvent::RestStarted { .. } => 5,
        SessionEvent::Learner { .. } => 6,
        SessionEvent::Paused { .. } => 7,
        SessionEvent::Resumed { .. } => 8,
        SessionEvent::Ended { .. } => 9,
    }
}

/// A representative event of every kind, with every variant of what they hold (end reasons,
/// final stops, safety events, stop reasons, present and absent options, non-finite numbers).
fn every_event() -> Vec<SessionEvent> {
    let mut events = vec![
        SessionEvent::Started(Box::new(info(None))),
        SessionEvent::Started(Box::new(info(Some("policies/vertical-arm")))),
        SessionEvent::EpisodeStarted {
            time_s: 0.0,
            episode: 0,
        },
        SessionEvent::Step(step(true)),
        SessionEvent::Step(step(false)),
        SessionEvent::Safety {
            time_s: 2.0,
            event: SafetyEvent::Limited {
                channel: 0,
                requested: 9,
                sent: 6,
                why: "max_rise_per_step".into(),
            },
        },
        SessionEvent::EpisodeEnded {
            time_s: 30.0,
            episode: 0,
            metrics: metrics(3.5),
            limits: LimitCounts {
                rise: 4,
                max_level: 1,
            },
        },
        SessionEvent::EpisodeEnded {
            time_s: 30.0,
            episode: 0,
            metrics: metrics(f64::NAN),
            limits: LimitCounts::default(),
        },
        SessionEvent::RestStarted {
            time_s: 30.0,
            seconds: 5.0,
        },
        SessionEvent::Paused { time_s: 31.0 },
        SessionEvent::Resumed { time_s: 32.0 },
    ];
    for (x, accepted) in [(0.25, true), (f64::NAN, false)] {
        events.push(SessionEvent::Learner {
            time_s: 33.0,
            update: LearnerUpdate {
                after_episode: 0,
                model_loss: x,
                critic_loss: x,
                alpha: x,
                transitions: 3000,
                learning_s: x,
                accepted,
                trusted: !accepted,
                current_twin_rmse_deg: x,
                candidate_twin_rmse_deg: 2.0 * x,
                twin: accepted.then(crate::model::patient::PatientParams::typical),
            },
        });
    }
    for reason in stop_reasons() {
        events.push(SessionEvent::Safety {
            time_s: 40.0,
            event: SafetyEvent::Stopped(reason),
        });
    }
    let timing = Timing {
        steps: 600,
        latency_p50_us: 900,
        latency_p99_us: 2500,
        jitter_p50_us: 20,
        jitter_p99_us: 400,
        sensor_age_p50_us: 5000,
        sensor_age_p99_us: 9900,
        missed_ticks: 1,
    };
    for reason in [
        EndReason::Completed,
        EndReason::StoppedByUser,
        EndReason::Safety("emergency stop".into()),
        EndReason::Fault("link lost".into()),
        EndReason::Rig(RigFault::Link("no ack within 50 ms".into())),
        EndReason::Rig(RigFault::Refused("NAK".into())),
        EndReason::Rig(RigFault::Sensor("the port closed".into())),
    ] {
        for stop in [
            FinalStop::Confirmed,
            FinalStop::Unconfirmed("no ack".into()),
        ] {
            events.push(SessionEvent::Ended {
                time_s: 65.0,
                reason: reason.clone(),
                timing,
                stop,
            });
        }
    }
    events
}

/// Keys in `value` (recursively, as JSON pointers) that `schema` does not declare: an object's
/// keys must be properties of the schema or of an alternative (`oneOf`, `anyOf`, `allOf`) that the
/// value matches; an array's items are checked against `items`.
fn undeclared(schema: &Value, value: &Value, at: &str, out: &mut Vec<String>) {
    // The schema and the alternatives this value takes.
    let mut schemas = vec![schema];
    let mut k = 0;
    while k < schemas.len() {
        let s = schemas[k];
        for key in ["oneOf", "anyOf"] {
            for alt in s[key].as_array().into_iter().flatten() {
                if jsonschema::is_valid(alt, value) {
                    schemas.push(alt);
                }
            }
        }
        schemas.extend(s["allOf"].as_array().into_iter().flatten());
        k += 1;
    }
    match value {
        Value::Object(map) => {
            for (key, v) in map {
                let at = format!("{at}/{key}");
                let declared = schemas
                    .iter()
                    .find_map(|s| s["properties"].as_object().and_then(|p| p.get(key)))
                    .or_else(|| {
                        // A map type: its values' schema.
                        (schemas.iter())
                            .map(|s| &s["additionalProperties"])
                            .find(|a| a.is_object())
                    });
                match declared {
                    Some(sub) => undeclared(sub, v, &at, out),
                    None => out.push(at),
                }
            }
        }
        Value::Array(items) => {
            for (i, v) in items.iter().enumerate() {
                for s in &schemas {
                    if s["items"].is_object() {
                        undeclared(&s["items"], v, &format!("{at}/{i}"), out);
                    }
                }
            }
        }
        _ => {}
    }
}

#[test]
fn every_message_of_every_topic_matches_its_schema_and_declares_every_key() {
    let events = every_event();
    let kinds: BTreeSet<usize> = events.iter().map(event_index).collect();
    assert_eq!(kinds.len(), 10, "an event of every kind");
    let reasons: BTreeSet<usize> = stop_reasons().iter().map(stop_reason_index).collect();
    assert_eq!(
        reasons.len(),
        stop_reasons().len(),
        "every stop reason once"
    );

    let validators: BTreeMap<Topic, jsonschema::Validator> = Topic::ALL
        .into_iter()
        .map(|t| {
            let schema: Value = serde_json::from_str(t.schema()).expect("JSON");
            (
                t,
                jsonschema::validator_for(&schema).expect("a valid schema"),
            )
        })
        .collect();
    let mut seen = BTreeSet::new();
    let mut problems = Vec::new();
    let both = [Tracking::ElbowAngle, Tracking::Cadence];
    for (event, tracking) in events.iter().flat_map(|e| both.map(|t| (e, t))) {
        for (topic, data) in encode(event, tracking).expect("encodes") {
            assert!(topic.used_by(tracking), "{}", topic.name());
            seen.insert(topic);
            let payload: Value = serde_json::from_slice(&data).expect("JSON");
            for e in validators[&topic].iter_errors(&payload) {
                problems.push(format!(
                    "{}: {e} at {} in {payload}",
                    topic.name(),
                    e.instance_path()
                ));
            }
            let schema: Value = serde_json::from_str(topic.schema()).expect("JSON");
            let mut keys = Vec::new();
            undeclared(&schema, &payload, "", &mut keys);
            for key in keys {
                problems.push(format!(
                    "{}: {key} is not in the schema: {payload}",
                    topic.name()
                ));
            }
        }
    }
    assert_eq!(seen.len(), Topic::ALL.len(), "a message on every topic");
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// The checks above catch a schema that says less than the message: an undeclared key, a
/// number-or-null field declared as a number.
#[test]
fn the_checks_catch_a_schema_that_drifted() {
    let payload = serde_json::json!({"time_s": 1.0, "episode": 0, "angle_deg": null, "extra": 1});
    let mut schema: Value = serde_json::from_str(Topic::Elbow.schema()).expect("JSON");
    let mut keys = Vec::new();
    undeclared(&schema, &payload, "", &mut keys);
    assert_eq!(keys, ["/extra"]);
    let angle = &mut schema["properties"]["angle_deg"];
    assert_eq!(angle["type"], serde_json::json!(["number", "null"]));
    *angle = serde_json::json!({"type": "number"});
    assert!(!jsonschema::is_valid(&schema, &payload));
    // Nested, inside an alternative (the variant of /session): the session info.
    let mut started: Value = serde_json::from_slice(
        &encode(
            &SessionEvent::Started(Box::new(info(None))),
            Tracking::ElbowAngle,
        )
        .expect("encodes")[0]
            .1,
    )
    .expect("JSON");
    started["info"]["extra"] = 1.into();
    let schema: Value = serde_json::from_str(Topic::Session.schema()).expect("JSON");
    let mut keys = Vec::new();
    undeclared(&schema, &started, "", &mut keys);
    assert_eq!(keys, ["/info/extra"]);
}

/// On the bike a step's joint goes to `/crank` and `/crank/target` in rpm, and comes back as the
/// step it was (cadence and target as deg/s).
#[test]
fn a_cycling_step_is_written_on_the_crank_topics_in_rpm_and_read_back() {
    let mut s = step(true);
    (s.angle_deg, s.velocity_deg_s, s.target_deg) = (271.5, 33.0 * DEG_S_PER_RPM, 35.0 * 6.0);
    let messages = encode(&SessionEvent::Step(s.clone()), Tracking::Cadence).expect("encodes");
    let topics: Vec<&str> = messages.iter().map(|(t, _)| t.name()).collect();
    assert_eq!(&topics[..2], ["/crank", "/crank/target"]);
    assert!(!topics.contains(&"/elbow") && !topics.contains(&"/target"));
    let crank: Value = serde_json::from_slice(&messages[0].1).expect("JSON");
    assert_eq!(crank["crank_deg"], 271.5);
    assert!((crank["cadence_rpm"].as_f64().unwrap() - 33.0).abs() < 1e-12);
    let target: Value = serde_json::from_slice(&messages[1].1).expect("JSON");
    assert!((target["target_rpm"].as_f64().unwrap() - 35.0).abs() < 1e-12);
    let mut assembler = StepAssembler::new(7);
    for (topic, data) in &messages {
        assert!(!assembler.has(*topic));
        assembler.add(*topic, data).expect("adds");
        assert!(assembler.has(*topic));
    }
    let back = assembler.finish().expect("a whole step");
    assert_eq!(back.angle_deg, 271.5);
    assert!((back.velocity_deg_s - s.velocity_deg_s).abs() < 1e-9);
    assert!((back.target_deg - s.target_deg).abs() < 1e-9);
    assert_eq!((back.levels, back.intensities), (s.levels, s.intensities));
}

#[test]
fn utc_dates() {
    assert_eq!(utc(0), "1970-01-01 00:00:00 UTC");
    // 2024-02-29 12:34:56 UTC
    assert_eq!(utc(1_709_210_096_000_000_000), "2024-02-29 12:34:56 UTC");
}
