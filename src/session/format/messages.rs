//! The JSON message of each topic. The JSON Schemas are derived from these types (`schemars`):
//! doc comments become the schemas' descriptions, and a field written through a custom serde
//! helper names its schema with `#[schemars(schema_with = ...)]`.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::safety::{LimitCounts, SafetyEvent};
use crate::session::events::{SessionInfo, Timing};
use crate::task::metrics::Metrics;

/// f64 that may be non-finite: written as a number or null, null read back as NaN.
pub(super) mod nan_null {
    use schemars::{Schema, SchemaGenerator, json_schema};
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

    /// Number or null (null: not finite).
    pub fn schema(_: &mut SchemaGenerator) -> Schema {
        json_schema!({"type": ["number", "null"]})
    }
}

/// Vec<f64> whose items may be non-finite (each a number or null).
pub(super) mod nan_null_vec {
    use schemars::{Schema, SchemaGenerator, json_schema};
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

    /// Array of number-or-null.
    pub fn schema(_: &mut SchemaGenerator) -> Schema {
        json_schema!({"type": "array", "items": {"type": ["number", "null"]}})
    }
}

/// Option<Vec<f32>> whose items may be non-finite: null, or an array of number-or-null.
pub(super) mod nan_null_vec_f32 {
    use schemars::{Schema, SchemaGenerator, json_schema};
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

    /// Null, or an array of number-or-null.
    pub fn schema(_: &mut SchemaGenerator) -> Schema {
        json_schema!({"type": ["array", "null"], "items": {"type": ["number", "null"]}})
    }
}

/// Session start (with how it was started), pause, resume and end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SessionMsg {
    /// The session started (at session time 0).
    Started {
        /// How the session was started.
        info: Box<SessionInfo>,
    },
    Paused {
        /// Session time, s.
        time_s: f64,
    },
    Resumed {
        /// Session time, s.
        time_s: f64,
    },
    Ended {
        /// Session time, s.
        time_s: f64,
        /// Why it ended.
        reason: EndKind,
        /// The safety stop or fault, as text.
        detail: Option<String>,
        /// Step latency, jitter and sensor age over the session (absent in older files).
        #[serde(default)]
        timing: Timing,
        /// Why the stimulator did not acknowledge the final Stop (it may have kept
        /// stimulating); null when it did (absent in older files).
        #[serde(default)]
        stop_unconfirmed: Option<String>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EndKind {
    Completed,
    StoppedByUser,
    Safety,
    /// A failure other than the rig's (or the rig's, in older recordings).
    Fault,
    /// The stimulator's link failed.
    LinkFault,
    /// The stimulator or the rig refused.
    Refused,
    /// The elbow sensor failed.
    SensorFault,
}

/// The elbow as the controller saw it at the start of the step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ElbowMsg {
    /// Session time, s.
    pub time_s: f64,
    pub episode: usize,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub angle_deg: f64,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub velocity_deg_s: f64,
}

/// Cycling: the crank as the controller saw it at the start of the step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CrankMsg {
    /// Session time, s.
    pub time_s: f64,
    pub episode: usize,
    /// Crank angle, deg, 0..360: forward from the right pedal's top dead centre.
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub crank_deg: f64,
    /// Cadence, rpm (forward positive).
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub cadence_rpm: f64,
}

/// Cycling: the target cadence asked for the step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CrankTargetMsg {
    /// Session time, s.
    pub time_s: f64,
    pub episode: usize,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub target_rpm: f64,
}

/// The target angle asked for the step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TargetMsg {
    /// Session time, s.
    pub time_s: f64,
    pub episode: usize,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub target_deg: f64,
}

/// What the safety gate sent, per channel: the profile level (0 = off), the pulse (null = no
/// pulse), and with `resolution = "pulse-width"` the sub-level (where the pulse's charge lies
/// between the level's and the next level's, 0..1; absent when every channel got a level's own
/// pulse, and in older files).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StimulationMsg {
    /// Session time, s.
    pub time_s: f64,
    pub episode: usize,
    pub levels: Vec<u8>,
    pub current_ma: Vec<Option<u8>>,
    pub pulse_width_us: Vec<Option<u16>>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sublevels: Vec<f64>,
}

/// Fatigue per channel, 0 (fresh) .. 1 (exhausted): /fatigue/estimated from the controller's
/// probe, /fatigue/true from the simulated patient (1 - force capacity).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FatigueMsg {
    /// Session time, s.
    pub time_s: f64,
    pub episode: usize,
    #[serde(with = "nan_null_vec")]
    #[schemars(schema_with = "nan_null_vec::schema")]
    pub fatigue: Vec<f64>,
}

/// Controller internals: its output per channel (0..1, before the safety gate), the GRU hidden
/// state (learning controller), and the step's timing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ControllerMsg {
    /// Session time, s.
    pub time_s: f64,
    pub episode: usize,
    #[serde(with = "nan_null_vec")]
    #[schemars(schema_with = "nan_null_vec::schema")]
    pub action: Vec<f64>,
    #[serde(with = "nan_null_vec_f32", default)]
    #[schemars(schema_with = "nan_null_vec_f32::schema")]
    pub hidden: Option<Vec<f32>>,
    /// From taking the sensor sample to the stimulator's ack, us.
    pub latency_us: u64,
    /// Age of that sensor sample when taken, us (absent in older files).
    #[serde(default)]
    pub sensor_age_us: u64,
    /// Step start minus its scheduled time, us.
    pub jitter_us: u64,
}

/// Stimulation stopped (stopped, latched until re-armed), with its reason. Files written before
/// limits were counted per episode also hold levels lowered by a limit (limited).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SafetyMsg {
    /// Session time, s.
    pub time_s: f64,
    pub kind: SafetyKind,
    /// The event in words.
    pub text: String,
    /// The event: {"Limited": {channel, requested, sent, why}} or {"Stopped": reason}.
    pub event: SafetyEvent,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SafetyKind {
    Limited,
    Stopped,
}

/// Tracking metrics of an episode (deg), with non-finite numbers as null ([`Metrics`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MetricsMsg {
    pub steps: usize,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub rmse_deg: f64,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub mae_deg: f64,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub rmse_first_half_deg: f64,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub rmse_second_half_deg: f64,
    pub overshoot_count: usize,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub overshoot_mean_deg: f64,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub overshoot_max_deg: f64,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub mean_stimulation: f64,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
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

/// Episode boundaries (started, ended with its metrics) and rests between episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EpisodeMsg {
    Started {
        /// Session time, s.
        time_s: f64,
        episode: usize,
    },
    Ended {
        /// Session time, s.
        time_s: f64,
        episode: usize,
        metrics: MetricsMsg,
        /// Channel-steps whose level a limit lowered as designed (the ramp, the max_level cap).
        /// Absent in older files (which logged each limit as a safety event instead).
        #[serde(default)]
        limits: LimitCounts,
    },
    Rest {
        /// Session time, s.
        time_s: f64,
        /// The rest's length, s.
        seconds: f64,
    },
}

/// A learner round between two episodes (online fine-tuning).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LearnerMsg {
    /// Session time, s.
    pub time_s: f64,
    pub after_episode: usize,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub model_loss: f64,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub critic_loss: f64,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub alpha: f64,
    pub transitions: i64,
    #[serde(with = "nan_null")]
    #[schemars(schema_with = "nan_null::schema")]
    pub learning_s: f64,
    /// Whether the round's candidate replaced the policy (recordings from before the learner
    /// judged its candidates: every round did).
    #[serde(default = "yes")]
    pub accepted: bool,
    /// Whether the twin reproduced the last episode well enough to judge by.
    #[serde(default = "yes")]
    pub trusted: bool,
    /// Twin RMSE of the policy before the round and of the candidate, deg (null: not judged).
    #[serde(with = "nan_null", default = "not_judged")]
    #[schemars(schema_with = "nan_null::schema")]
    pub current_twin_rmse_deg: f64,
    #[serde(with = "nan_null", default = "not_judged")]
    #[schemars(schema_with = "nan_null::schema")]
    pub candidate_twin_rmse_deg: f64,
    /// The twin the round refitted and judged on, as a patient file holds it (absent: none, or
    /// a recording from before rounds kept it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twin: Option<crate::model::patient::PatientParams>,
}

fn yes() -> bool {
    true
}

fn not_judged() -> f64 {
    f64::NAN
}
