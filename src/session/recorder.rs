//! Records a session's event stream to an MCAP file (the layout is in [`super::format`]).
//!
//! Crash safety: messages go into small chunks, and a chunk is closed, written and synced to disk
//! at least every [`FLUSH_INTERVAL`] (of wall-clock time or of session time, whichever passes
//! first), and at once after a safety stop, an episode's end and the session's end. A chunk is
//! written whole (the writer buffers it, it does not seek back into the file), so a file whose
//! process was killed holds every chunk flushed before the kill plus at most a torn last record;
//! `stimloop review --recover` (`review::recover`) turns it into a complete file.
//! Metadata (profile, software version, session info) and the attachments (the policy folder's
//! files) are written and synced first, before any message.
//!
//! Times: a message's log time and publish time are both the wall clock of its event, Unix ns:
//! the session's start (`SessionInfo::started_unix_ns`) plus the event's session time
//! ([`format::log_time_ns`]): when the event happened, not when the recorder got to it. An
//! attachment's log time and create time are the session's start.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};
use mcap::records::{MessageHeader, Metadata};

use super::events::{SessionEvent, SessionInfo};
use super::format::{self, FORMAT_VERSION, MESSAGE_ENCODING, SCHEMA_ENCODING, Topic};
use crate::safety::SafetyEvent;
use crate::units::Tracking;

/// Longest time unflushed messages stay in memory (wall clock or session time).
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(500);

/// A file stored in the recording (a file of the policy folder).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Attachment {
    pub name: String,
    pub data: Vec<u8>,
}

impl Attachment {
    /// The files directly in `folder` (not its subfolders), by name.
    pub fn read_folder(folder: &Path) -> Result<Vec<Attachment>, RecordError> {
        let io = |source| RecordError::Io {
            path: folder.to_owned(),
            source,
        };
        let mut out = Vec::new();
        for entry in std::fs::read_dir(folder).map_err(io)? {
            let entry = entry.map_err(io)?;
            if !entry.file_type().map_err(io)?.is_file() {
                continue;
            }
            let path = entry.path();
            let data = std::fs::read(&path).map_err(|source| RecordError::Io {
                path: path.clone(),
                source,
            })?;
            out.push(Attachment {
                name: entry.file_name().to_string_lossy().into_owned(),
                data,
            });
        }
        out.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(out)
    }

    /// Media type from the file name's extension.
    pub fn media_type(&self) -> &'static str {
        match self.name.rsplit_once('.').map(|(_, e)| e) {
            Some("json") => "application/json",
            Some("csv") => "text/csv",
            Some("md" | "txt") => "text/plain",
            Some("toml") => "application/toml",
            Some("png") => "image/png",
            _ => "application/octet-stream",
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: a file of this name exists already (a recording is never overwritten)", .0.display())]
    Exists(PathBuf),
    #[error("{}: MCAP: {source}", path.display())]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("encoding an event as JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("the profile as TOML: {0}")]
    Toml(#[from] toml::ser::Error),
}

/// What was recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSummary {
    pub path: PathBuf,
    pub events: u64,
    pub steps: u64,
    pub messages: u64,
    /// Chunks written (one per flush with new messages).
    pub flushes: u64,
    /// Session time of the last event, s.
    pub last_time_s: f64,
    /// Size of the finished file, bytes.
    pub bytes: u64,
}

/// Writes one session's events to an MCAP file. Used on one thread (see [`spawn_recorder`]).
pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    /// The same file, to sync it to disk after each flush.
    file: File,
    channels: BTreeMap<Topic, u16>,
    /// Per-topic sequence numbers; the step topics share the step counter instead.
    sequences: BTreeMap<Topic, u32>,
    steps: u64,
    events: u64,
    messages: u64,
    flushes: u64,
    /// Messages written since the last flush.
    unflushed: bool,
    last_flush: Instant,
    /// Session time of the newest event in the last flushed chunk.
    flushed_s: Option<f64>,
    last_time_s: f64,
    /// Wall-clock start of the session, Unix ns: log time 0 of session time.
    started_unix_ns: u64,
    /// What the session's joint topics carry: the elbow, or the crank.
    tracking: Tracking,
}

impl Recorder {
    /// Creates `path` (refusing to overwrite a file) and writes the metadata (profile as TOML,
    /// software version, session info) and the attachments, synced to disk before returning.
    pub fn create(
        path: &Path,
        info: &SessionInfo,
        attachments: &[Attachment],
    ) -> Result<Self, RecordError> {
        let file = File::create_new(path).map_err(|source| {
            if source.kind() == std::io::ErrorKind::AlreadyExists {
                RecordError::Exists(path.to_owned())
            } else {
                RecordError::Io {
                    path: path.to_owned(),
                    source,
                }
            }
        })?;
        let io = |source| RecordError::Io {
            path: path.to_owned(),
            source,
        };
        let sync = file.try_clone().map_err(io)?;
        let mcap_err = |source| RecordError::Mcap {
            path: path.to_owned(),
            source,
        };
        let library = format!("stimloop {} (mcap-rs)", info.software_version);
        let mut writer = write_options(&library)
            .create(BufWriter::with_capacity(1 << 16, file))
            .map_err(mcap_err)?;
        writer
            .write_metadata(&Metadata {
                name: format::METADATA_RECORDING.into(),
                metadata: BTreeMap::from([
                    ("format_version".into(), FORMAT_VERSION.to_string()),
                    ("software_version".into(), info.software_version.clone()),
                    ("session_info".into(), serde_json::to_string(info)?),
                ]),
            })
            .map_err(mcap_err)?;
        writer
            .write_metadata(&Metadata {
                name: format::METADATA_PROFILE.into(),
                metadata: BTreeMap::from([
                    ("id".into(), info.profile.id.clone()),
                    ("toml".into(), toml::to_string_pretty(&info.profile)?),
                ]),
            })
            .map_err(mcap_err)?;
        for a in attachments {
            writer
                .attach(&mcap::Attachment {
                    log_time: info.started_unix_ns,
                    create_time: info.started_unix_ns,
                    name: a.name.clone(),
                    media_type: a.media_type().into(),
                    data: std::borrow::Cow::Borrowed(&a.data),
                })
                .map_err(mcap_err)?;
        }
        let mut channels = BTreeMap::new();
        let tracking = info.plant.tracking();
        for topic in Topic::ALL.into_iter().filter(|t| t.used_by(tracking)) {
            let schema = writer
                .add_schema(
                    topic.schema_name(),
                    SCHEMA_ENCODING,
                    topic.schema().as_bytes(),
                )
                .map_err(mcap_err)?;
            let id = writer
                .add_channel(schema, topic.name(), MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(mcap_err)?;
            channels.insert(topic, id);
        }
        let mut recorder = Self {
            path: path.to_owned(),
            writer,
            file: sync,
            channels,
            sequences: BTreeMap::new(),
            steps: 0,
            events: 0,
            messages: 0,
            flushes: 0,
            unflushed: true,
            last_flush: Instant::now(),
            flushed_s: None,
            last_time_s: 0.0,
            started_unix_ns: info.started_unix_ns,
            tracking,
        };
        recorder.flush()?;
        Ok(recorder)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes one event; flushes when due (see the module's doc).
    pub fn record(&mut self, event: &SessionEvent) -> Result<(), RecordError> {
        let time_s = format::event_time_s(event).unwrap_or(0.0);
        let log_time = format::log_time_ns(self.started_unix_ns, time_s);
        let step = matches!(event, SessionEvent::Step(_));
        for (topic, data) in format::encode(event, self.tracking)? {
            let sequence = if step {
                self.steps as u32
            } else {
                let s = self.sequences.entry(topic).or_insert(0);
                *s = s.wrapping_add(1);
                *s
            };
            let header = MessageHeader {
                channel_id: self.channels[&topic],
                sequence,
                log_time,
                publish_time: log_time,
            };
            self.writer
                .write_to_known_channel(&header, &data)
                .map_err(|source| RecordError::Mcap {
                    path: self.path.clone(),
                    source,
                })?;
            self.messages += 1;
        }
        if step {
            self.steps += 1;
        }
        self.events += 1;
        self.unflushed = true;
        if time_s.is_finite() {
            self.last_time_s = time_s;
        }
        let urgent = matches!(
            event,
            SessionEvent::Safety {
                event: SafetyEvent::Stopped(_),
                ..
            } | SessionEvent::EpisodeEnded { .. }
                | SessionEvent::Ended { .. }
                | SessionEvent::Started(_)
        );
        let session_due = self
            .flushed_s
            .is_none_or(|f| self.last_time_s - f >= FLUSH_INTERVAL.as_secs_f64());
        if urgent || session_due {
            self.flush()?;
        } else {
            self.flush_if_due()?;
        }
        Ok(())
    }

    /// When unflushed messages must be flushed at the latest (None: nothing is pending).
    pub fn flush_deadline(&self) -> Option<Instant> {
        self.unflushed.then(|| self.last_flush + FLUSH_INTERVAL)
    }

    /// Flushes if unflushed messages are [`FLUSH_INTERVAL`] old; true if it flushed.
    pub fn flush_if_due(&mut self) -> Result<bool, RecordError> {
        if self.flush_deadline().is_some_and(|d| Instant::now() >= d) {
            self.flush()?;
            return Ok(true);
        }
        Ok(false)
    }

    /// Closes the current chunk, writes it and syncs the file to disk.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        if !self.unflushed {
            return Ok(());
        }
        self.writer.flush().map_err(|source| RecordError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        self.file.sync_data().map_err(|source| RecordError::Io {
            path: self.path.clone(),
            source,
        })?;
        self.unflushed = false;
        self.last_flush = Instant::now();
        self.flushes += 1;
        if self.events > 0 {
            self.flushed_s = Some(self.last_time_s);
        }
        Ok(())
    }

    /// Flushes so far (each wrote a chunk and synced the file).
    pub fn flushes(&self) -> u64 {
        self.flushes
    }

    /// Session time of the newest event that is on disk, s (None before the first).
    pub fn flushed_until_s(&self) -> Option<f64> {
        self.flushed_s
    }

    /// Writes the summary and footer: the file is complete.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        let mcap_err = |source| RecordError::Mcap {
            path: self.path.clone(),
            source,
        };
        // Writes the summary, footer and magic, and flushes the buffer.
        self.writer.finish().map_err(mcap_err)?;
        self.file.sync_all().map_err(|source| RecordError::Io {
            path: self.path.clone(),
            source,
        })?;
        let bytes = self.file.metadata().map(|m| m.len()).unwrap_or(0);
        Ok(RecordSummary {
            path: self.path.clone(),
            events: self.events,
            steps: self.steps,
            messages: self.messages,
            flushes: self.flushes,
            last_time_s: self.last_time_s,
            bytes,
        })
    }

    /// Records the events from `rx` on a thread named `recorder` until the channel closes (every
    /// sender dropped), then finishes the file. Flushes on time even while no event arrives. On
    /// an error the thread stops at once: the senders' next `send` fails, and `join` gives the
    /// error.
    pub fn spawn(
        self,
        rx: Receiver<SessionEvent>,
    ) -> JoinHandle<Result<RecordSummary, RecordError>> {
        std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || self.run(&rx))
            .expect("spawning the recorder thread")
    }

    fn run(mut self, rx: &Receiver<SessionEvent>) -> Result<RecordSummary, RecordError> {
        loop {
            let event = match self.flush_deadline() {
                Some(deadline) => rx.recv_deadline(deadline),
                None => rx.recv().map_err(|_| RecvTimeoutError::Disconnected),
            };
            match event {
                Ok(event) => self.record(&event)?,
                Err(RecvTimeoutError::Timeout) => {
                    self.flush_if_due()?;
                }
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        self.finish()
    }
}

/// Chunked (small chunks, written whole: no seeking back), zstd-compressed on the writing thread,
/// without message indexes (16 bytes a message, 40 % of a compressed file; readers find messages
/// through the chunk indexes in the summary). `recover` writes with the same options.
pub(crate) fn write_options(library: &str) -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .library(library)
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .use_chunks(true)
        .disable_seeking(true)
        .emit_message_indexes(false)
}

/// [`Recorder::create`] and [`Recorder::spawn`] in one, on the recorder thread: an error creating
/// the file comes from `join` (call them one by one to see it at once).
pub fn spawn_recorder(
    path: impl Into<PathBuf>,
    info: SessionInfo,
    attachments: Vec<Attachment>,
    rx: Receiver<SessionEvent>,
) -> JoinHandle<Result<RecordSummary, RecordError>> {
    let path = path.into();
    std::thread::Builder::new()
        .name("recorder".into())
        .spawn(move || Recorder::create(&path, &info, &attachments)?.run(&rx))
        .expect("spawning the recorder thread")
}
