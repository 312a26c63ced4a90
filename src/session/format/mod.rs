//! The recording format, in one place: MCAP topics, their JSON messages and JSON Schemas, the
//! metadata records, and the mapping between [`SessionEvent`]s and messages both ways.
//!
//! A recording is an MCAP file. Every message is JSON (`json` message encoding) with a JSON Schema
//! (`jsonschema` schema encoding), so Foxglove opens it and plots any numeric field. The schemas
//! are derived from the message types (`messages.rs`, with `schemars`), so they cannot drift from
//! what is written. Log time and publish time are wall-clock Unix time in ns: the session's start
//! ([`SessionInfo::started_unix_ns`]) plus the event's session time ([`log_time_ns`]); the session
//! time itself (s, from the session's start, rests included) is in every message as `time_s`.
//! Files written before that have log times from 0 (the session time); readers take either
//! ([`session_time_s`]).
//!
//! | topic                | from                                   | fields                          |
//! |----------------------|----------------------------------------|---------------------------------|
//! | `/session`           | Started, Paused, Resumed, Ended        | `kind`, then per kind           |
//! | `/elbow`             | Step, on an arm                        | angle, velocity                 |
//! | `/target`            | Step, on an arm                        | target                          |
//! | `/crank`             | Step, on the bike                      | crank angle, cadence (rpm)      |
//! | `/crank/target`      | Step, on the bike                      | target cadence (rpm)            |
//! | `/stimulation`       | Step                                   | level, current, pulse width     |
//! | `/fatigue/estimated` | Step, when the controller estimates it | fatigue per channel             |
//! | `/fatigue/true`      | Step, when the patient is simulated    | fatigue per channel             |
//! | `/controller`        | Step                                   | action, hidden state, timing    |
//! | `/safety`            | Safety                                 | the gate's event and its reason |
//! | `/episode`           | EpisodeStarted, EpisodeEnded, Rest     | `kind`, then per kind           |
//! | `/learner`           | Learner                                | losses, alpha, transitions      |
//!
//! A recording has the channels of its plant's topics only: `/elbow` and `/target` on an arm,
//! `/crank` and `/crank/target` on the bike ([`Topic::used_by`]).
//!
//! A step is split over the step topics; its messages are written one after another in the order
//! of the table and share the MCAP sequence number (a step counter), which is how the reader joins
//! them back into one [`StepSample`]. Arrays are in the profile's channel order.
//!
//! Metadata records: `stimloop.recording` (format version, software version, the session info as
//! JSON), `stimloop.profile` (the profile as TOML), in a recovered file `stimloop.recovered`, and
//! in an anonymised copy `stimloop.anonymised`.
//! Attachments: the files of the policy folder.
//!
//! Numbers that are not finite (a controller that output NaN) are written as JSON `null` and read
//! back as NaN, in the step and metrics fields where that can happen (number-or-null in the
//! schemas).
//!
//! Files: `messages` (the message types), `schemas` (their JSON Schemas), `encode` (events to
//! messages), `decode` (messages to events, [`StepAssembler`]).

mod decode;
mod encode;
mod messages;
mod schemas;

use std::collections::BTreeMap;

pub use decode::{DecodeError, StepAssembler, decode_event};
pub use encode::{encode, event_time_s};
pub use messages::{
    ControllerMsg, CrankMsg, CrankTargetMsg, ElbowMsg, EndKind, EpisodeMsg, FatigueMsg, LearnerMsg,
    MetricsMsg, SafetyKind, SafetyMsg, SessionMsg, StimulationMsg, TargetMsg,
};

use crate::units::Tracking;

#[cfg(doc)]
use super::events::{SessionEvent, SessionInfo, StepSample};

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
/// Metadata record of an anonymised copy (`review::anonymise`): `removed` (what, in words) and
/// `software_version`.
pub const METADATA_ANONYMISED: &str = "stimloop.anonymised";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    Session,
    Elbow,
    Target,
    Crank,
    CrankTarget,
    Stimulation,
    FatigueEstimated,
    FatigueTrue,
    Controller,
    Safety,
    Episode,
    Learner,
}

impl Topic {
    pub const ALL: [Topic; 12] = [
        Topic::Session,
        Topic::Elbow,
        Topic::Target,
        Topic::Crank,
        Topic::CrankTarget,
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
            Topic::Crank => "/crank",
            Topic::CrankTarget => "/crank/target",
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
                | Topic::Crank
                | Topic::CrankTarget
                | Topic::Stimulation
                | Topic::FatigueEstimated
                | Topic::FatigueTrue
                | Topic::Controller
        )
    }

    /// Whether a session of a plant tracking `tracking` writes this topic: the elbow's on an
    /// arm, the crank's on the bike, the others on both.
    pub fn used_by(self, tracking: Tracking) -> bool {
        match self {
            Topic::Elbow | Topic::Target => tracking == Tracking::ElbowAngle,
            Topic::Crank | Topic::CrankTarget => tracking == Tracking::Cadence,
            _ => true,
        }
    }

    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::Session => "stimloop.Session",
            Topic::Elbow => "stimloop.Elbow",
            Topic::Target => "stimloop.Target",
            Topic::Crank => "stimloop.Crank",
            Topic::CrankTarget => "stimloop.CrankTarget",
            Topic::Stimulation => "stimloop.Stimulation",
            // Both fatigue topics share one schema.
            Topic::FatigueEstimated | Topic::FatigueTrue => "stimloop.Fatigue",
            Topic::Controller => "stimloop.Controller",
            Topic::Safety => "stimloop.Safety",
            Topic::Episode => "stimloop.Episode",
            Topic::Learner => "stimloop.Learner",
        }
    }

    /// The JSON Schema of the topic's messages (JSON text), derived from its message type and
    /// generated once.
    pub fn schema(self) -> &'static str {
        schemas::schema(self)
    }
}

/// Log time (and publish time) of an event: the session's wall-clock start plus the event's
/// session time, Unix ns. A negative or NaN session time counts as 0.
pub fn log_time_ns(started_unix_ns: u64, time_s: f64) -> u64 {
    let ns = (time_s * 1e9).round();
    let since_start = if ns > 0.0 { ns as u64 } else { 0 };
    started_unix_ns.saturating_add(since_start)
}

/// Session time of a message's log time, s: the log time less the session's start, or for files
/// written before log times were wall-clock (their log times start at 0, below the start) the log
/// time itself. `started_unix_ns`: from the recording's metadata (None when it is not there).
pub fn session_time_s(log_time_ns: u64, started_unix_ns: Option<u64>) -> f64 {
    match started_unix_ns {
        Some(start) if log_time_ns >= start => (log_time_ns - start) as f64 * 1e-9,
        _ => log_time_ns as f64 * 1e-9,
    }
}

/// `started_unix_ns` of the session info in a `stimloop.recording` metadata record.
pub fn started_unix_ns(recording_metadata: &BTreeMap<String, String>) -> Option<u64> {
    let info: serde_json::Value =
        serde_json::from_str(recording_metadata.get("session_info")?).ok()?;
    info.get("started_unix_ns")?.as_u64()
}

/// Unix ns as `YYYY-MM-DD hh:mm:ss UTC`.
pub fn utc(unix_ns: u64) -> String {
    let secs = unix_ns / 1_000_000_000;
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Days to civil date (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02} UTC",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests;
