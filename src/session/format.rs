//! The recording format, in one place: MCAP topics, their JSON messages and JSON Schemas, the
//! metadata records, and the mapping between [`SessionEvent`]s and messages both ways.
//!
//! A recording is an MCAP file. Every message is JSON (`json` message encoding) with a JSON Schema
//! (`jsonschema` schema encoding), so Foxglove opens it and plots any numeric field. Log time is
//! the session time in ns (from the session's start, rests included); publish time is the wall
//! clock (Unix ns) at which the recorder wrote the message.
//!
//! | topic                | from                                   | fields                          |
//! |----------------------|----------------------------------------|---------------------------------|
//! | `/session`           | Started, Paused, Resumed, Ended        | `kind`, then per kind           |
//! | `/elbow`             | Step                                   | angle, velocity                 |
//! | `/target`            | Step                                   | target                          |
//! | `/stimulation`       | Step                                   | level, current, pulse width     |
//! | `/fatigue/estimated` | Step, when the controller estimates it | fatigue per channel             |
//! | `/fatigue/true`      | Step, when the patient is simulated    | fatigue per channel             |
//! | `/controller`        | Step                                   | action, hidden state, timing    |
//! | `/safety`            | Safety                                 | the gate's event and its reason |
//! | `/episode`           | EpisodeStarted, EpisodeEnded, Rest     | `kind`, then per kind           |
//! | `/learner`           | Learner                                | losses, alpha, transitions      |
//!
//! A step is split over the step topics; its messages are written one after another in the order
//! of the table and share the MCAP sequence number (a step counter), which is how the reader joins
//! them back into one [`StepSample`]. Arrays are in the profile's channel order.
//!
//! Metadata records: `stimloop.recording` (format version, software version, the session info as
//! JSON), `stimloop.profile` (the profile as TOML), and in a recovered file `stimloop.recovered`.
//! Attachments: the files of the policy folder.
//!
//! Numbers that are not finite (a controller that output NaN) are written as JSON `null` and read
//! back as NaN, in the step and metrics fields where that can happen.

use serde::{Deserialize, Serialize};

use super::events::{
    EndReason, FinalStop, LearnerUpdate, SessionEvent, SessionInfo, StepSample, Timing,
};
use crate::safety::{LimitCounts, SafetyEvent};
use crate::task::metrics::Metrics;
use crate::units::Intensity;

/// Version of this layout. A reader refuses files with a newer one.
pub const FORMAT_VERSION: u32 = 1;
pub const MESSAGE_ENCODING: &str = "json";
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// Metadata record: `format_version`, `software_version`, `session_info` (JSON of [`SessionInfo`]).
pub const METADATA_RECORDING: &str = "stimloop.recording";
/// Metadata record: `id` and `toml` (the profile as TOML text).
pub const METADATA_PROFILE: &str = "stimloop.profile";
/// Metadata record of a file written by `recover`: `source`, `messages`, `last_log_time_ns`.
pub const METADATA_RECOVERED: &str = "stimloop.recovered";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    Session,
    Elbow,
    Target,
    Stimulation,
    FatigueEstimated,
    FatigueTrue,
    Controller,
    Safety,
    Episode,
    Learner,
}

impl Topic {
    pub const ALL: [Topic; 10] = [
        Topic::Session,
        Topic::Elbow,
        Topic::Target,
        Topic::Stimulation,
        Topic::FatigueEstimated,
        Topic::FatigueTrue,
        Topic::Controller,
        Topic::Safety,
        Topic::Episode,
        Topic::Learner,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Topic::Session => "/session",
            Topic::Elbow => "/elbow",
            Topic::Target => "/target",
            Topic::Stimulation => "/stimulation",
            Topic::FatigueEstimated => "/fatigue/estimated",
            Topic::FatigueTrue => "/fatigue/true",
            Topic::Controller => "/controller",
            Topic::Safety => "/safety",
            Topic::Episode => "/episode",
            Topic::Learner => "/learner",
        }
    }

    pub fn from_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Part of a control step.
    pub fn is_step(self) -> bool {
        matches!(
            self,
            Topic::Elbow
                | Topic::Target
                | Topic::Stimulation
                | Topic::FatigueEstimated
                | Topic::FatigueTrue
                | Topic::Controller
        )
    }

    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::Session => "stimloop.Session",
            Topic::Elbow => "stimloop.Elbow",
            Topic::Target => "stimloop.Target",
            Topic::Stimulation => "stimloop.Stimulation",
            // Both fatigue topics share one schema.
            Topic::FatigueEstimated | Topic::FatigueTrue => "stimloop.Fatigue",
            Topic::Controller => "stimloop.Controller",
            Topic::Safety => "stimloop.Safety",
            Topic::Episode => "stimloop.Episode",
            Topic::Learner => "stimloop.Learner",
        }
    }

    /// The JSON Schema of the topic's messages.
    pub fn schema(self) -> &'static str {
        match self {
            Topic::Session => SESSION_SCHEMA,
            Topic::Elbow => ELBOW_SCHEMA,
            Topic::Target => TARGET_SCHEMA,
            Topic::Stimulation => STIMULATION_SCHEMA,
            Topic::FatigueEstimated | Topic::FatigueTrue => FATIGUE_SCHEMA,
            Topic::Controller => CONTROLLER_SCHEMA,
            Topic::Safety => SAFETY_SCHEMA,
            Topic::Episode => EPISODE_SCHEMA,
            Topic::Learner => LEARNER_SCHEMA,
        }
    }
}

// ---- JSON Schemas -------------------------------------------------------------------------------
// Hand-written. `time_s` is in every message (the session time, s; the log time is the same in ns).

const SESSION_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "stimloop.Session",
  "description": "Session start (with how it was started), pause, resume and end.",
  "type": "object",
  "required": ["kind"],
  "properties": {
    "kind": {"enum": ["started", "paused", "resumed", "ended"]},
    "time_s": {"type": "number", "description": "session time, s (not in started)"},
    "info": {
      "type": "object",
      "description": "started: the session info (profile, plant, channels, controller, policy, simulated, task, episodes, episode_s, rest_s, software_version, started_unix_ns)",
      "properties": {
        "profile": {"type": "object"},
        "plant": {"type": "string"},
        "channels": {"type": "array", "items": {"type": "string"}},
        "controller": {"type": "string"},
        "policy": {"type": ["string", "null"]},
        "simulated": {"type": "boolean"},
        "task": {"type": "string"},
        "episodes": {"type": "integer"},
        "episode_s": {"type": "number"},
        "rest_s": {"type": "number"},
        "software_version": {"type": "string"},
        "started_unix_ns": {"type": "integer"}
      }
    },
    "reason": {"enum": ["completed", "stopped_by_user", "safety", "fault"], "description": "ended: why"},
    "detail": {"type": ["string", "null"], "description": "ended: the safety stop or fault, as text"},
    "stop_unconfirmed": {"type": ["string", "null"], "description": "ended: why the stimulator did not acknowledge the final Stop (it may have kept stimulating); null when it did"},
    "timing": {
      "type": "object",
      "description": "ended: p50/p99 over the session's steps, us",
      "properties": {
        "steps": {"type": "integer"},
        "latency_p50_us": {"type": "integer"}, "latency_p99_us": {"type": "integer"},
        "jitter_p50_us": {"type": "integer"}, "jitter_p99_us": {"type": "integer"},
        "sensor_age_p50_us": {"type": "integer"}, "sensor_age_p99_us": {"type": "integer"},
        "missed_ticks": {"type": "integer", "description": "control deadlines skipped because a step was late"}
      }
    }
  }
}"#;

const ELBOW_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "stimloop.Elbow",
  "description": "The elbow as the controller saw it at the start of the step.",
  "type": "object",
  "required": ["time_s", "episode", "angle_deg", "velocity_deg_s"],
  "properties": {
    "time_s": {"type": "number"},
    "episode": {"type": "integer"},
    "angle_deg": {"type": ["number", "null"]},
    "velocity_deg_s": {"type": ["number", "null"]}
  }
}"#;

const TARGET_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "stimloop.Target",
  "description": "The target angle asked for the step.",
  "type": "object",
  "required": ["time_s", "episode", "target_deg"],
  "properties": {
    "time_s": {"type": "number"},
    "episode": {"type": "integer"},
    "target_deg": {"type": ["number", "null"]}
  }
}"#;

const STIMULATION_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "stimloop.Stimulation",
  "description": "What the safety gate sent, per channel: the profile level (0 = off) and its intensity (null = no pulse).",
  "type": "object",
  "required": ["time_s", "episode", "levels", "current_ma", "pulse_width_us"],
  "properties": {
    "time_s": {"type": "number"},
    "episode": {"type": "integer"},
    "levels": {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 20}},
    "current_ma": {"type": "array", "items": {"type": ["integer", "null"]}},
    "pulse_width_us": {"type": "array", "items": {"type": ["integer", "null"]}}
  }
}"#;

const FATIGUE_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "stimloop.Fatigue",
  "description": "Fatigue per channel, 0 (fresh) .. 1 (exhausted): /fatigue/estimated from the controller's probe, /fatigue/true from the simulated patient (1 - force capacity).",
  "type": "object",
  "required": ["time_s", "episode", "fatigue"],
  "properties": {
    "time_s": {"type": "number"},
    "episode": {"type": "integer"},
    "fatigue": {"type": "array", "items": {"type": ["number", "null"]}}
  }
}"#;

const CONTROLLER_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "stimloop.Controller",
  "description": "Controller internals: its output per channel (0..1, before the safety gate), the GRU hidden state (learning controller), and the step's timing.",
  "type": "object",
  "required": ["time_s", "episode", "action", "latency_us", "jitter_us"],
  "properties": {
    "time_s": {"type": "number"},
    "episode": {"type": "integer"},
    "action": {"type": "array", "items": {"type": ["number", "null"]}},
    "hidden": {"type": ["array", "null"], "items": {"type": ["number", "null"]}},
    "latency_us": {"type": "integer", "description": "taking the sensor sample to the stimulator's ack, us"},
    "sensor_age_us": {"type": "integer", "description": "age of that sensor sample when taken, us"},
    "jitter_us": {"type": "integer", "description": "step start minus its scheduled time, us"}
  }
}"#;

const SAFETY_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "stimloop.Safety",
  "description": "Stimulation stopped (stopped, latched until re-armed), with its reason. Files written before limits were counted per episode also hold levels lowered by a limit (limited).",
  "type": "object",
  "required": ["time_s", "kind", "text", "event"],
  "properties": {
    "time_s": {"type": "number"},
    "kind": {"enum": ["limited", "stopped"]},
    "text": {"type": "string", "description": "the event in words"},
    "event": {
      "description": "the event: {\"Limited\": {channel, requested, sent, why}} or {\"Stopped\": reason}",
      "type": "object"
    }
  }
}"#;

const EPISODE_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "stimloop.Episode",
  "description": "Episode boundaries (started, ended with its metrics) and rests between episodes.",
  "type": "object",
  "required": ["kind", "time_s"],
  "properties": {
    "kind": {"enum": ["started", "ended", "rest"]},
    "time_s": {"type": "number"},
    "episode": {"type": "integer"},
    "seconds": {"type": "number", "description": "rest: its length, s"},
    "metrics": {
      "type": "object",
      "description": "ended: tracking metrics of the episode (deg)",
      "properties": {
        "steps": {"type": "integer"},
        "rmse_deg": {"type": ["number", "null"]},
        "mae_deg": {"type": ["number", "null"]},
        "rmse_first_half_deg": {"type": ["number", "null"]},
        "rmse_second_half_deg": {"type": ["number", "null"]},
        "overshoot_count": {"type": "integer"},
        "overshoot_mean_deg": {"type": ["number", "null"]},
        "overshoot_max_deg": {"type": ["number", "null"]},
        "mean_stimulation": {"type": ["number", "null"]},
        "mean_stimulation_change": {"type": ["number", "null"]}
      }
    },
    "limits": {
      "type": "object",
      "description": "ended: channel-steps whose level a limit lowered as designed (the ramp, the max_level cap)",
      "properties": {
        "rise": {"type": "integer"},
        "max_level": {"type": "integer"}
      }
    }
  }
}"#;

const LEARNER_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "stimloop.Learner",
  "description": "A learner round between two episodes (online fine-tuning).",
  "type": "object",
  "required": ["time_s", "after_episode", "model_loss", "critic_loss", "alpha", "transitions", "learning_s"],
  "properties": {
    "time_s": {"type": "number"},
    "after_episode": {"type": "integer"},
    "model_loss": {"type": ["number", "null"]},
    "critic_loss": {"type": ["number", "null"]},
    "alpha": {"type": ["number", "null"]},
    "transitions": {"type": "integer"},
    "learning_s": {"type": ["number", "null"]}
  }
}"#;

// ---- Messages -----------------------------------------------------------------------------------

/// f64 that may be non-finite: written as a number or null, null read back as NaN.
mod nan_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

mod nan_null_vec {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|x| x.is_finite().then_some(*x)))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<Option<f64>>::deserialize(d)?
            .into_iter()
            .map(|x| x.unwrap_or(f64::NAN))
            .collect())
    }
}

mod nan_null_vec_f32 {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &Option<Vec<f32>>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            None => s.serialize_none(),
            Some(v) => s.collect_seq(v.iter().map(|x| x.is_finite().then_some(*x))),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<f32>>, D::Error> {
        Ok(Option::<Vec<Option<f32>>>::deserialize(d)?
            .map(|v| v.into_iter().map(|x| x.unwrap_or(f32::NAN)).collect()))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SessionMsg {
    Started {
        info: Box<SessionInfo>,
    },
    Paused {
        time_s: f64,
    },
    Resumed {
        time_s: f64,
    },
    Ended {
        time_s: f64,
        reason: EndKind,
        detail: Option<String>,
        /// Step latency, jitter and sensor age over the session (absent in older files).
        #[serde(default)]
        timing: Timing,
        /// Why the final Stop was not acknowledged; None when it was (absent in older files).
        #[serde(default)]
        stop_unconfirmed: Option<String>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndKind {
    Completed,
    StoppedByUser,
    Safety,
    Fault,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ElbowMsg {
    pub time_s: f64,
    pub episode: usize,
    #[serde(with = "nan_null")]
    pub angle_deg: f64,
    #[serde(with = "nan_null")]
    pub velocity_deg_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetMsg {
    pub time_s: f64,
    pub episode: usize,
    #[serde(with = "nan_null")]
    pub target_deg: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StimulationMsg {
    pub time_s: f64,
    pub episode: usize,
    pub levels: Vec<u8>,
    pub current_ma: Vec<Option<u8>>,
    pub pulse_width_us: Vec<Option<u16>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FatigueMsg {
    pub time_s: f64,
    pub episode: usize,
    #[serde(with = "nan_null_vec")]
    pub fatigue: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerMsg {
    pub time_s: f64,
    pub episode: usize,
    #[serde(with = "nan_null_vec")]
    pub action: Vec<f64>,
    #[serde(with = "nan_null_vec_f32", default)]
    pub hidden: Option<Vec<f32>>,
    pub latency_us: u64,
    #[serde(default)]
    pub sensor_age_us: u64,
    pub jitter_us: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SafetyMsg {
    pub time_s: f64,
    pub kind: SafetyKind,
    pub text: String,
    pub event: SafetyEvent,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyKind {
    Limited,
    Stopped,
}

/// [`Metrics`] with non-finite numbers as null.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MetricsMsg {
    pub steps: usize,
    #[serde(with = "nan_null")]
    pub rmse_deg: f64,
    #[serde(with = "nan_null")]
    pub mae_deg: f64,
    #[serde(with = "nan_null")]
    pub rmse_first_half_deg: f64,
    #[serde(with = "nan_null")]
    pub rmse_second_half_deg: f64,
    pub overshoot_count: usize,
    #[serde(with = "nan_null")]
    pub overshoot_mean_deg: f64,
    #[serde(with = "nan_null")]
    pub overshoot_max_deg: f64,
    #[serde(with = "nan_null")]
    pub mean_stimulation: f64,
    #[serde(with = "nan_null")]
    pub mean_stimulation_change: f64,
}

impl From<Metrics> for MetricsMsg {
    fn from(m: Metrics) -> Self {
        let Metrics {
            steps,
            rmse_deg,
            mae_deg,
            rmse_first_half_deg,
            rmse_second_half_deg,
            overshoot_count,
            overshoot_mean_deg,
            overshoot_max_deg,
            mean_stimulation,
            mean_stimulation_change,
        } = m;
        Self {
            steps,
            rmse_deg,
            mae_deg,
            rmse_first_half_deg,
            rmse_second_half_deg,
            overshoot_count,
            overshoot_mean_deg,
            overshoot_max_deg,
            mean_stimulation,
            mean_stimulation_change,
        }
    }
}

impl From<MetricsMsg> for Metrics {
    fn from(m: MetricsMsg) -> Self {
        let MetricsMsg {
            steps,
            rmse_deg,
            mae_deg,
            rmse_first_half_deg,
            rmse_second_half_deg,
            overshoot_count,
            overshoot_mean_deg,
            overshoot_max_deg,
            mean_stimulation,
            mean_stimulation_change,
        } = m;
        Self {
            steps,
            rmse_deg,
            mae_deg,
            rmse_first_half_deg,
            rmse_second_half_deg,
            overshoot_count,
            overshoot_mean_deg,
            overshoot_max_deg,
            mean_stimulation,
            mean_stimulation_change,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EpisodeMsg {
    Started {
        time_s: f64,
        episode: usize,
    },
    Ended {
        time_s: f64,
        episode: usize,
        metrics: MetricsMsg,
        /// Absent in older files (which logged each limit as a safety event instead).
        #[serde(default)]
        limits: LimitCounts,
    },
    Rest {
        time_s: f64,
        seconds: f64,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnerMsg {
    pub time_s: f64,
    pub after_episode: usize,
    #[serde(with = "nan_null")]
    pub model_loss: f64,
    #[serde(with = "nan_null")]
    pub critic_loss: f64,
    #[serde(with = "nan_null")]
    pub alpha: f64,
    pub transitions: i64,
    #[serde(with = "nan_null")]
    pub learning_s: f64,
}

// ---- Events to messages -------------------------------------------------------------------------

/// Session time of an event, s (None for Started, which is at 0).
pub fn event_time_s(event: &SessionEvent) -> Option<f64> {
    match event {
        SessionEvent::Started(_) => None,
        SessionEvent::Step(s) => Some(s.time_s),
        SessionEvent::EpisodeStarted { time_s, .. }
        | SessionEvent::Safety { time_s, .. }
        | SessionEvent::EpisodeEnded { time_s, .. }
        | SessionEvent::RestStarted { time_s, .. }
        | SessionEvent::Learner { time_s, .. }
        | SessionEvent::Paused { time_s }
        | SessionEvent::Resumed { time_s }
        | SessionEvent::Ended { time_s, .. } => Some(*time_s),
    }
}

/// Log time of a session time: ns, clamped at 0 (and 0 for NaN).
pub fn log_time_ns(time_s: f64) -> u64 {
    let ns = (time_s * 1e9).round();
    if ns > 0.0 { ns as u64 } else { 0 }
}

/// The messages of one event, as (topic, JSON), in the order they are written.
pub fn encode(event: &SessionEvent) -> serde_json::Result<Vec<(Topic, Vec<u8>)>> {
    let one = |topic, json: serde_json::Result<Vec<u8>>| json.map(|j| vec![(topic, j)]);
    match event {
        SessionEvent::Started(info) => one(
            Topic::Session,
            serde_json::to_vec(&SessionMsg::Started { info: info.clone() }),
        ),
        SessionEvent::Paused { time_s } => one(
            Topic::Session,
            serde_json::to_vec(&SessionMsg::Paused { time_s: *time_s }),
        ),
        SessionEvent::Resumed { time_s } => one(
            Topic::Session,
            serde_json::to_vec(&SessionMsg::Resumed { time_s: *time_s }),
        ),
        SessionEvent::Ended {
            time_s,
            reason,
            timing,
            stop,
        } => {
            let (reason, detail) = match reason {
                EndReason::Completed => (EndKind::Completed, None),
                EndReason::StoppedByUser => (EndKind::StoppedByUser, None),
                EndReason::Safety(why) => (EndKind::Safety, Some(why.clone())),
                EndReason::Fault(why) => (EndKind::Fault, Some(why.clone())),
            };
            one(
                Topic::Session,
                serde_json::to_vec(&SessionMsg::Ended {
                    time_s: *time_s,
                    reason,
                    detail,
                    timing: *timing,
                    stop_unconfirmed: match stop {
                        FinalStop::Confirmed => None,
                        FinalStop::Unconfirmed(why) => Some(why.clone()),
                    },
                }),
            )
        }
        SessionEvent::EpisodeStarted { time_s, episode } => one(
            Topic::Episode,
            serde_json::to_vec(&EpisodeMsg::Started {
                time_s: *time_s,
                episode: *episode,
            }),
        ),
        SessionEvent::EpisodeEnded {
            time_s,
            episode,
            metrics,
            limits,
        } => one(
            Topic::Episode,
            serde_json::to_vec(&EpisodeMsg::Ended {
                time_s: *time_s,
                episode: *episode,
                metrics: (*metrics).into(),
                limits: *limits,
            }),
        ),
        SessionEvent::RestStarted { time_s, seconds } => one(
            Topic::Episode,
            serde_json::to_vec(&EpisodeMsg::Rest {
                time_s: *time_s,
                seconds: *seconds,
            }),
        ),
        SessionEvent::Learner { time_s, update } => one(
            Topic::Learner,
            serde_json::to_vec(&LearnerMsg {
                time_s: *time_s,
                after_episode: update.after_episode,
                model_loss: update.model_loss,
                critic_loss: update.critic_loss,
                alpha: update.alpha,
                transitions: update.transitions,
                learning_s: update.learning_s,
            }),
        ),
        SessionEvent::Safety { time_s, event } => {
            let kind = match event {
                SafetyEvent::Limited { .. } => SafetyKind::Limited,
                SafetyEvent::Stopped(_) => SafetyKind::Stopped,
            };
            let text = event.to_string();
            one(
                Topic::Safety,
                serde_json::to_vec(&SafetyMsg {
                    time_s: *time_s,
                    kind,
                    text,
                    event: event.clone(),
                }),
            )
        }
        SessionEvent::Step(s) => encode_step(s),
    }
}

fn encode_step(s: &StepSample) -> serde_json::Result<Vec<(Topic, Vec<u8>)>> {
    let (time_s, episode) = (s.time_s, s.episode);
    let mut out = Vec::with_capacity(6);
    out.push((
        Topic::Elbow,
        serde_json::to_vec(&ElbowMsg {
            time_s,
            episode,
            angle_deg: s.angle_deg,
            velocity_deg_s: s.velocity_deg_s,
        })?,
    ));
    out.push((
        Topic::Target,
        serde_json::to_vec(&TargetMsg {
            time_s,
            episode,
            target_deg: s.target_deg,
        })?,
    ));
    out.push((
        Topic::Stimulation,
        serde_json::to_vec(&StimulationMsg {
            time_s,
            episode,
            levels: s.levels.clone(),
            current_ma: s
                .intensities
                .iter()
                .map(|i| i.map(|i| i.current_ma))
                .collect(),
            pulse_width_us: s
                .intensities
                .iter()
                .map(|i| i.map(|i| i.pulse_width_us))
                .collect(),
        })?,
    ));
    for (topic, fatigue) in [
        (Topic::FatigueEstimated, &s.estimated_fatigue),
        (Topic::FatigueTrue, &s.true_fatigue),
    ] {
        if let Some(fatigue) = fatigue {
            out.push((
                topic,
                serde_json::to_vec(&FatigueMsg {
                    time_s,
                    episode,
                    fatigue: fatigue.clone(),
                })?,
            ));
        }
    }
    out.push((
        Topic::Controller,
        serde_json::to_vec(&ControllerMsg {
            time_s,
            episode,
            action: s.action.clone(),
            hidden: s.hidden.clone(),
            latency_us: s.latency_us,
            sensor_age_us: s.sensor_age_us,
            jitter_us: s.jitter_us,
        })?,
    ));
    Ok(out)
}

// ---- Messages to events -------------------------------------------------------------------------

/// Why a message could not be turned back into an event.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("{topic}: {error}")]
    Json { topic: &'static str, error: String },
    #[error("{0}")]
    Step(String),
}

fn parse<'a, T: Deserialize<'a>>(topic: Topic, data: &'a [u8]) -> Result<T, DecodeError> {
    serde_json::from_slice(data).map_err(|e| DecodeError::Json {
        topic: topic.name(),
        error: e.to_string(),
    })
}

/// The event of a message on a topic that is not a step topic.
pub fn decode_event(topic: Topic, data: &[u8]) -> Result<SessionEvent, DecodeError> {
    Ok(match topic {
        Topic::Session => match parse::<SessionMsg>(topic, data)? {
            SessionMsg::Started { info } => SessionEvent::Started(info),
            SessionMsg::Paused { time_s } => SessionEvent::Paused { time_s },
            SessionMsg::Resumed { time_s } => SessionEvent::Resumed { time_s },
            SessionMsg::Ended {
                time_s,
                reason,
                detail,
                timing,
                stop_unconfirmed,
            } => SessionEvent::Ended {
                time_s,
                timing,
                stop: stop_unconfirmed.map_or(FinalStop::Confirmed, FinalStop::Unconfirmed),
                reason: match reason {
                    EndKind::Completed => EndReason::Completed,
                    EndKind::StoppedByUser => EndReason::StoppedByUser,
                    EndKind::Safety => EndReason::Safety(detail.unwrap_or_default()),
                    EndKind::Fault => EndReason::Fault(detail.unwrap_or_default()),
                },
            },
        },
        Topic::Episode => match parse::<EpisodeMsg>(topic, data)? {
            EpisodeMsg::Started { time_s, episode } => {
                SessionEvent::EpisodeStarted { time_s, episode }
            }
            EpisodeMsg::Ended {
                time_s,
                episode,
                metrics,
                limits,
            } => SessionEvent::EpisodeEnded {
                time_s,
                episode,
                metrics: metrics.into(),
                limits,
            },
            EpisodeMsg::Rest { time_s, seconds } => SessionEvent::RestStarted { time_s, seconds },
        },
        Topic::Learner => {
            let m: LearnerMsg = parse(topic, data)?;
            SessionEvent::Learner {
                time_s: m.time_s,
                update: LearnerUpdate {
                    after_episode: m.after_episode,
                    model_loss: m.model_loss,
                    critic_loss: m.critic_loss,
                    alpha: m.alpha,
                    transitions: m.transitions,
                    learning_s: m.learning_s,
                },
            }
        }
        Topic::Safety => {
            let m: SafetyMsg = parse(topic, data)?;
            SessionEvent::Safety {
                time_s: m.time_s,
                event: m.event,
            }
        }
        step => {
            return Err(DecodeError::Step(format!(
                "{} is part of a step",
                step.name()
            )));
        }
    })
}

/// Joins the messages of one step back into a [`StepSample`].
#[derive(Debug, Default)]
pub struct StepAssembler {
    /// MCAP sequence number shared by the step's messages.
    pub sequence: u32,
    elbow: Option<ElbowMsg>,
    target: Option<TargetMsg>,
    stimulation: Option<StimulationMsg>,
    estimated: Option<Vec<f64>>,
    true_fatigue: Option<Vec<f64>>,
    controller: Option<ControllerMsg>,
}

impl StepAssembler {
    pub fn new(sequence: u32) -> Self {
        Self {
            sequence,
            ..Self::default()
        }
    }

    /// Whether this step already has a message on `topic` (a second one starts the next step).
    pub fn has(&self, topic: Topic) -> bool {
        match topic {
            Topic::Elbow => self.elbow.is_some(),
            Topic::Target => self.target.is_some(),
            Topic::Stimulation => self.stimulation.is_some(),
            Topic::FatigueEstimated => self.estimated.is_some(),
            Topic::FatigueTrue => self.true_fatigue.is_some(),
            Topic::Controller => self.controller.is_some(),
            _ => false,
        }
    }

    pub fn add(&mut self, topic: Topic, data: &[u8]) -> Result<(), DecodeError> {
        match topic {
            Topic::Elbow => self.elbow = Some(parse(topic, data)?),
            Topic::Target => self.target = Some(parse(topic, data)?),
            Topic::Stimulation => self.stimulation = Some(parse(topic, data)?),
            Topic::FatigueEstimated => {
                self.estimated = Some(parse::<FatigueMsg>(topic, data)?.fatigue)
            }
            Topic::FatigueTrue => {
                self.true_fatigue = Some(parse::<FatigueMsg>(topic, data)?.fatigue)
            }
            Topic::Controller => self.controller = Some(parse(topic, data)?),
            other => {
                return Err(DecodeError::Step(format!(
                    "{} is not part of a step",
                    other.name()
                )));
            }
        }
        Ok(())
    }

    /// The step, or which of its messages are missing.
    pub fn finish(self) -> Result<StepSample, DecodeError> {
        let missing: Vec<&str> = [
            (self.elbow.is_none(), Topic::Elbow),
            (self.target.is_none(), Topic::Target),
            (self.stimulation.is_none(), Topic::Stimulation),
            (self.controller.is_none(), Topic::Controller),
        ]
        .into_iter()
        .filter(|(m, _)| *m)
        .map(|(_, t)| t.name())
        .collect();
        let (Some(elbow), Some(target), Some(stimulation), Some(controller)) =
            (self.elbow, self.target, self.stimulation, self.controller)
        else {
            return Err(DecodeError::Step(format!(
                "step #{} lacks {}",
                self.sequence,
                missing.join(", ")
            )));
        };
        let intensities = stimulation
            .current_ma
            .iter()
            .zip(&stimulation.pulse_width_us)
            .map(|(c, p)| match (c, p) {
                (Some(current_ma), Some(pulse_width_us)) => Some(Intensity {
                    current_ma: *current_ma,
                    pulse_width_us: *pulse_width_us,
                }),
                _ => None,
            })
            .collect();
        Ok(StepSample {
            time_s: elbow.time_s,
            episode: elbow.episode,
            angle_deg: elbow.angle_deg,
            velocity_deg_s: elbow.velocity_deg_s,
            target_deg: target.target_deg,
            action: controller.action,
            levels: stimulation.levels,
            intensities,
            estimated_fatigue: self.estimated,
            true_fatigue: self.true_fatigue,
            hidden: controller.hidden,
            latency_us: controller.latency_us,
            sensor_age_us: controller.sensor_age_us,
            jitter_us: controller.jitter_us,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_are_json_and_named_like_their_title() {
        for topic in Topic::ALL {
            let schema: serde_json::Value =
                serde_json::from_str(topic.schema()).expect("schema is JSON");
            assert_eq!(schema["title"], topic.schema_name(), "{}", topic.name());
            assert_eq!(Topic::from_name(topic.name()), Some(topic));
        }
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
    fn log_time_is_session_ns() {
        assert_eq!(log_time_ns(1.5), 1_500_000_000);
        assert_eq!(log_time_ns(0.1), 100_000_000);
        assert_eq!(log_time_ns(-1.0), 0);
        assert_eq!(log_time_ns(f64::NAN), 0);
    }
}
