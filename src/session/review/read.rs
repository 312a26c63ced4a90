//! Reading a complete recording: the file's records turned back into the session info, the exact
//! event stream that was recorded (the GUI replays it as it shows a live session), the profile and
//! the attachments.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata, Record};
use serde::Serialize;

use super::{MAGIC, ReviewError, check_magic};
use crate::session::events::{SessionEvent, SessionInfo};
use crate::session::format::{self, FORMAT_VERSION, StepAssembler, Topic};
use crate::session::recorder::Attachment;

/// Notes of a file written by [`recover`](super::recover) (its `stimloop.recovered` metadata).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecoveredFrom {
    pub source: String,
    pub messages: u64,
    pub last_log_time_ns: Option<u64>,
}

/// One recording, read whole.
#[derive(Debug, Clone)]
pub struct Recording {
    pub path: PathBuf,
    pub info: SessionInfo,
    /// Every event, in the order recorded.
    pub events: Vec<SessionEvent>,
    pub format_version: u32,
    pub software_version: String,
    /// The profile as it was, TOML.
    pub profile_toml: String,
    /// The policy folder's files.
    pub attachments: Vec<Attachment>,
    pub recovered: Option<RecoveredFrom>,
    /// Messages that could not be turned back into events (with where and why); the rest of the
    /// file is read. Empty for a healthy recording.
    pub problems: Vec<String>,
}

impl Recording {
    /// Reads a complete recording. A cut-off file is refused with a pointer to `--recover`.
    pub fn open(path: &Path) -> Result<Recording, ReviewError> {
        let bytes = std::fs::read(path).map_err(|source| ReviewError::Io {
            path: path.to_owned(),
            source,
        })?;
        check_magic(path, &bytes)?;
        if bytes.len() < 2 * MAGIC.len() || !bytes.ends_with(MAGIC) {
            return Err(ReviewError::Incomplete(path.to_owned()));
        }
        let mut reader = Reader::new(path);
        let records =
            mcap::read::ChunkFlattener::new(&bytes).map_err(|source| ReviewError::Mcap {
                path: path.to_owned(),
                source,
            })?;
        for record in records {
            let record = record.map_err(|source| ReviewError::Mcap {
                path: path.to_owned(),
                source,
            })?;
            if matches!(record, Record::DataEnd(_)) {
                break;
            }
            reader.record(record)?;
        }
        reader.finish()
    }
}

/// Turns records into a [`Recording`].
struct Reader {
    path: PathBuf,
    topics: HashMap<u16, String>,
    recording_meta: Option<BTreeMap<String, String>>,
    profile_meta: Option<BTreeMap<String, String>>,
    recovered_meta: Option<BTreeMap<String, String>>,
    attachments: Vec<Attachment>,
    events: Vec<SessionEvent>,
    step: Option<StepAssembler>,
    problems: Vec<String>,
}

impl Reader {
    fn new(path: &Path) -> Self {
        Self {
            path: path.to_owned(),
            topics: HashMap::new(),
            recording_meta: None,
            profile_meta: None,
            recovered_meta: None,
            attachments: Vec::new(),
            events: Vec::new(),
            step: None,
            problems: Vec::new(),
        }
    }

    fn record(&mut self, record: Record<'_>) -> Result<(), ReviewError> {
        match record {
            Record::Channel(c) => {
                self.topics.insert(c.id, c.topic);
            }
            Record::Metadata(m) => self.metadata(m)?,
            Record::Attachment { header, data, .. } => self.attachments.push(Attachment {
                name: header.name,
                data: data.into_owned(),
            }),
            Record::Message { header, data } => self.message(&header, &data),
            _ => {}
        }
        Ok(())
    }

    fn metadata(&mut self, m: Metadata) -> Result<(), ReviewError> {
        match m.name.as_str() {
            format::METADATA_RECORDING => {
                let version = m.metadata.get("format_version").map(String::as_str);
                let found: u32 =
                    version
                        .and_then(|v| v.parse().ok())
                        .ok_or_else(|| ReviewError::Corrupt {
                            path: self.path.clone(),
                            why: format!("format_version {version:?} in {}", m.name),
                        })?;
                if found > FORMAT_VERSION {
                    return Err(ReviewError::NewerFormat {
                        path: self.path.clone(),
                        found,
                        supported: FORMAT_VERSION,
                    });
                }
                self.recording_meta = Some(m.metadata);
            }
            format::METADATA_PROFILE => self.profile_meta = Some(m.metadata),
            format::METADATA_RECOVERED => self.recovered_meta = Some(m.metadata),
            _ => {}
        }
        Ok(())
    }

    fn message(&mut self, header: &MessageHeader, data: &[u8]) {
        let Some(topic) = self
            .topics
            .get(&header.channel_id)
            .and_then(|t| Topic::from_name(t))
        else {
            return; // a topic this build does not know: not an event
        };
        let at = |meta: &Option<BTreeMap<String, String>>, problem: String| {
            let started = meta.as_ref().and_then(format::started_unix_ns);
            format!(
                "{} at {:.3} s: {problem}",
                topic.name(),
                format::session_time_s(header.log_time, started)
            )
        };
        if topic.is_step() {
            let next = self
                .step
                .as_ref()
                .is_none_or(|s| s.sequence != header.sequence || s.has(topic));
            if next {
                self.finish_step();
                self.step = Some(StepAssembler::new(header.sequence));
            }
            if let Some(step) = self.step.as_mut()
                && let Err(e) = step.add(topic, data)
            {
                self.problems.push(at(&self.recording_meta, e.to_string()));
            }
            return;
        }
        self.finish_step();
        match format::decode_event(topic, data) {
            Ok(event) => self.events.push(event),
            Err(e) => self.problems.push(at(&self.recording_meta, e.to_string())),
        }
    }

    fn finish_step(&mut self) {
        if let Some(step) = self.step.take() {
            match step.finish() {
                Ok(s) => self.events.push(SessionEvent::Step(s)),
                Err(e) => self.problems.push(e.to_string()),
            }
        }
    }

    fn finish(mut self) -> Result<Recording, ReviewError> {
        self.finish_step();
        let path = self.path.clone();
        if !self.topics.values().any(|t| t == Topic::Session.name()) {
            let mut topics: Vec<&str> = self.topics.values().map(String::as_str).collect();
            topics.sort_unstable();
            return Err(ReviewError::NotStimloop {
                path,
                why: format!("no /session channel; its channels: {}", topics.join(", ")),
            });
        }
        let Some(meta) = self.recording_meta else {
            return Err(ReviewError::NotStimloop {
                path,
                why: format!("no {} metadata", format::METADATA_RECORDING),
            });
        };
        let corrupt = |why: String| ReviewError::Corrupt {
            path: path.clone(),
            why,
        };
        let info: SessionInfo = meta
            .get("session_info")
            .ok_or_else(|| corrupt("no session_info in the recording's metadata".into()))
            .and_then(|j| {
                serde_json::from_str(j).map_err(|e| corrupt(format!("session_info: {e}")))
            })?;
        let recovered = self.recovered_meta.map(|m| RecoveredFrom {
            source: m.get("source").cloned().unwrap_or_default(),
            messages: m.get("messages").and_then(|v| v.parse().ok()).unwrap_or(0),
            last_log_time_ns: m.get("last_log_time_ns").and_then(|v| v.parse().ok()),
        });
        Ok(Recording {
            path,
            format_version: meta
                .get("format_version")
                .and_then(|v| v.parse().ok())
                .unwrap_or(0),
            software_version: meta.get("software_version").cloned().unwrap_or_default(),
            profile_toml: self
                .profile_meta
                .and_then(|m| m.get("toml").cloned())
                .unwrap_or_default(),
            info,
            events: self.events,
            attachments: self.attachments,
            recovered,
            problems: self.problems,
        })
    }
}
