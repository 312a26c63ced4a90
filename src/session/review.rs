//! Reading recordings back: the session info, the exact event stream that was recorded (the GUI
//! replays it as it shows a live session), metrics recomputed from the steps, the safety events,
//! CSV export; and `recover`, which turns a file cut off anywhere (a killed process, a full disk)
//! into a complete MCAP holding every whole message.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

use mcap::records::{self, MessageHeader, Metadata, Record, op};
use serde::Serialize;

use super::events::{EndReason, FinalStop, SessionEvent, SessionInfo, StepSample};
use super::format::{self, FORMAT_VERSION, StepAssembler, Topic};
use super::recorder::Attachment;
use crate::safety::{LimitCounts, SafetyEvent};
use crate::task::metrics::Metrics;

/// The MCAP magic; byte 5 is the format's major version.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

#[derive(Debug, thiserror::Error)]
pub enum ReviewError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: not an MCAP file (it does not start with the MCAP magic bytes)", .0.display())]
    NotMcap(PathBuf),
    #[error(
        "{}: MCAP major version {found:?}; this build reads version 0 (a newer StimLoop may read it)",
        path.display()
    )]
    McapVersion { path: PathBuf, found: char },
    #[error(
        "{}: the file ends without its MCAP footer: it was cut off (the recording process was killed or the disk filled); `stimloop review --recover {}` writes a complete copy with every whole message",
        .0.display(), .0.display()
    )]
    Incomplete(PathBuf),
    #[error("{}: not a StimLoop recording ({why})", path.display())]
    NotStimloop { path: PathBuf, why: String },
    #[error(
        "{}: recording format version {found}; this build reads up to {supported}: open it with a newer StimLoop",
        path.display()
    )]
    NewerFormat {
        path: PathBuf,
        found: u32,
        supported: u32,
    },
    #[error("{}: MCAP: {source}", path.display())]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{}: {why}", path.display())]
    Corrupt { path: PathBuf, why: String },
    #[error(
        "{}: exists already; recover never overwrites a file (choose another --out)",
        .0.display()
    )]
    OutputExists(PathBuf),
}

/// Notes of a file written by [`recover`] (its `stimloop.recovered` metadata).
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

/// An episode as the recording shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeReview {
    pub episode: usize,
    pub started_s: Option<f64>,
    pub ended_s: Option<f64>,
    /// Control steps recorded in it.
    pub steps: usize,
    /// Recomputed from the steps ([`metrics_of_steps`]).
    pub metrics: Metrics,
    /// As the session computed them at the episode's end, if it got there.
    pub recorded: Option<Metrics>,
}

/// Metrics of consecutive steps of one episode with [`Metrics::compute`]: the error of period k is
/// the angle seen at the start of step k+1 (the end of period k) against the target asked in step
/// k, so n steps give n - 1 errors; stimulation is the level sent (level / 20) per channel.
pub fn metrics_of_steps(steps: &[&StepSample]) -> Metrics {
    let n = steps.len().saturating_sub(1);
    let targets: Vec<f64> = steps[..n].iter().map(|s| s.target_deg).collect();
    let angles: Vec<f64> = steps.iter().skip(1).map(|s| s.angle_deg).collect();
    let stimulation: Vec<Vec<f64>> = steps
        .iter()
        .map(|s| {
            s.levels
                .iter()
                .map(|l| f64::from(*l) / crate::profile::LEVELS as f64)
                .collect()
        })
        .collect();
    Metrics::compute(&targets, &angles, &stimulation)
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

    pub fn steps(&self) -> impl Iterator<Item = &StepSample> {
        self.events.iter().filter_map(|e| match e {
            SessionEvent::Step(s) => Some(s),
            _ => None,
        })
    }

    /// The safety gate's events with their session time, s.
    pub fn safety_events(&self) -> Vec<(f64, &SafetyEvent)> {
        self.events
            .iter()
            .filter_map(|e| match e {
                SessionEvent::Safety { time_s, event } => Some((*time_s, event)),
                _ => None,
            })
            .collect()
    }

    /// How the session ended, if the recording got there.
    pub fn end(&self) -> Option<(f64, &EndReason)> {
        self.events.iter().rev().find_map(|e| match e {
            SessionEvent::Ended { time_s, reason, .. } => Some((*time_s, reason)),
            _ => None,
        })
    }

    /// What became of the final Stop, if the recording got to the end.
    pub fn final_stop(&self) -> Option<&FinalStop> {
        self.events.iter().rev().find_map(|e| match e {
            SessionEvent::Ended { stop, .. } => Some(stop),
            _ => None,
        })
    }

    /// Limits applied as designed over every episode that ended.
    pub fn limits(&self) -> LimitCounts {
        let mut total = LimitCounts::default();
        for e in &self.events {
            if let SessionEvent::EpisodeEnded { limits, .. } = e {
                total.add(*limits);
            }
        }
        total
    }

    /// Session time of the last event, s.
    pub fn duration_s(&self) -> f64 {
        self.events
            .iter()
            .filter_map(format::event_time_s)
            .filter(|t| t.is_finite())
            .fold(0.0, f64::max)
    }

    /// Episodes in order of their first event, with metrics recomputed from their steps.
    pub fn episodes(&self) -> Vec<EpisodeReview> {
        #[derive(Default)]
        struct Acc<'a> {
            started_s: Option<f64>,
            ended_s: Option<f64>,
            steps: Vec<&'a StepSample>,
            recorded: Option<Metrics>,
        }
        let mut order: Vec<usize> = Vec::new();
        let mut by_episode: HashMap<usize, Acc> = HashMap::new();
        for event in &self.events {
            let episode = match event {
                SessionEvent::EpisodeStarted { episode, .. }
                | SessionEvent::EpisodeEnded { episode, .. } => *episode,
                SessionEvent::Step(s) => s.episode,
                _ => continue,
            };
            let acc = by_episode.entry(episode).or_insert_with(|| {
                order.push(episode);
                Acc::default()
            });
            match event {
                SessionEvent::EpisodeStarted { time_s, .. } => acc.started_s = Some(*time_s),
                SessionEvent::Step(s) => acc.steps.push(s),
                SessionEvent::EpisodeEnded {
                    time_s, metrics, ..
                } => {
                    acc.ended_s = Some(*time_s);
                    acc.recorded = Some(*metrics);
                }
                _ => {}
            }
        }
        order
            .into_iter()
            .map(|episode| {
                let acc = &by_episode[&episode];
                EpisodeReview {
                    episode,
                    started_s: acc.started_s,
                    ended_s: acc.ended_s,
                    steps: acc.steps.len(),
                    metrics: metrics_of_steps(&acc.steps),
                    recorded: acc.recorded,
                }
            })
            .collect()
    }

    /// Writes one row per step. Columns: `time_s, episode, angle_deg, velocity_deg_s,
    /// target_deg, error_deg` (angle - target of the same step), then per channel `<group>`:
    /// `action_<group>` (controller output 0..1), `level_<group>` (0 = off), `current_ma_<group>`
    /// and `pulse_width_us_<group>` (empty when off), then `estimated_fatigue_<group>` and
    /// `true_fatigue_<group>` where the recording has them (empty in steps without), then
    /// `latency_us, jitter_us`. The hidden state is left out (it is in the MCAP file).
    pub fn write_csv(&self, path: &Path) -> Result<(), ReviewError> {
        let io = |source| ReviewError::Io {
            path: path.to_owned(),
            source,
        };
        let mut out = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
        let groups: Vec<&str> = self.info.channels.iter().map(|g| g.name()).collect();
        let estimated = self.steps().any(|s| s.estimated_fatigue.is_some());
        let true_fatigue = self.steps().any(|s| s.true_fatigue.is_some());
        let mut header: Vec<String> = [
            "time_s",
            "episode",
            "angle_deg",
            "velocity_deg_s",
            "target_deg",
            "error_deg",
        ]
        .map(String::from)
        .into();
        for prefix in ["action", "level", "current_ma", "pulse_width_us"] {
            header.extend(groups.iter().map(|g| format!("{prefix}_{g}")));
        }
        if estimated {
            header.extend(groups.iter().map(|g| format!("estimated_fatigue_{g}")));
        }
        if true_fatigue {
            header.extend(groups.iter().map(|g| format!("true_fatigue_{g}")));
        }
        header.extend(["latency_us".into(), "jitter_us".into()]);
        writeln!(out, "{}", header.join(",")).map_err(io)?;
        let n = groups.len();
        let cell = |v: Option<String>| v.unwrap_or_default();
        for s in self.steps() {
            let mut row = vec![
                s.time_s.to_string(),
                s.episode.to_string(),
                s.angle_deg.to_string(),
                s.velocity_deg_s.to_string(),
                s.target_deg.to_string(),
                (s.angle_deg - s.target_deg).to_string(),
            ];
            row.extend((0..n).map(|c| cell(s.action.get(c).map(f64::to_string))));
            row.extend((0..n).map(|c| cell(s.levels.get(c).map(u8::to_string))));
            let pulse = |c: usize, field: fn(crate::profile::Intensity) -> String| {
                cell(s.intensities.get(c).copied().flatten().map(field))
            };
            row.extend((0..n).map(|c| pulse(c, |i| i.current_ma.to_string())));
            row.extend((0..n).map(|c| pulse(c, |i| i.pulse_width_us.to_string())));
            for (present, values) in [
                (estimated, &s.estimated_fatigue),
                (true_fatigue, &s.true_fatigue),
            ] {
                if present {
                    row.extend(
                        (0..n).map(|c| {
                            cell(values.as_ref().and_then(|v| v.get(c)).map(f64::to_string))
                        }),
                    );
                }
            }
            row.extend([s.latency_us.to_string(), s.jitter_us.to_string()]);
            writeln!(out, "{}", row.join(",")).map_err(io)?;
        }
        out.flush().map_err(io)
    }
}

fn check_magic(path: &Path, bytes: &[u8]) -> Result<(), ReviewError> {
    if bytes.len() >= MAGIC.len() && bytes.starts_with(b"\x89MCAP") && bytes[6..8] == MAGIC[6..8] {
        if bytes[5] != MAGIC[5] {
            return Err(ReviewError::McapVersion {
                path: path.to_owned(),
                found: char::from(bytes[5]),
            });
        }
        return Ok(());
    }
    Err(ReviewError::NotMcap(path.to_owned()))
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

// ---- Recovery -----------------------------------------------------------------------------------

/// What [`recover`] kept.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecoverReport {
    pub out: PathBuf,
    /// Whole messages kept (all of them: none is dropped on purpose).
    pub messages: u64,
    /// Of those, read from a chunk that was cut off.
    pub from_cut_chunk: u64,
    /// Log time of the newest message kept, ns (Unix time for a StimLoop recording; session
    /// time in one written before log times were wall-clock).
    pub last_log_time_ns: Option<u64>,
    /// Its session time, s (the log time less the session's start).
    pub last_time_s: Option<f64>,
    pub attachments: usize,
    pub metadata: usize,
    /// The input had its footer (it was complete already).
    pub was_complete: bool,
    pub bytes_in: u64,
    /// Bytes of the input after the last whole record (the torn end), dropped.
    pub bytes_dropped: u64,
    /// Why the scan stopped before the end of the file, if it did (a damaged record).
    pub stopped_at: Option<String>,
}

/// What a tolerant scan of an MCAP file found.
#[derive(Default)]
struct Salvage {
    header: Option<records::Header>,
    schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    channels: BTreeMap<u16, records::Channel>,
    messages: Vec<(MessageHeader, Vec<u8>)>,
    attachments: Vec<mcap::Attachment<'static>>,
    metadata: Vec<Metadata>,
    orphans: u64,
    from_cut_chunk: u64,
    complete: bool,
    end: usize,
    stopped_at: Option<String>,
}

impl Salvage {
    fn take(&mut self, record: Record<'_>) {
        match record {
            Record::Header(h) => self.header = Some(h),
            Record::Schema { header, data } => {
                self.schemas.entry(header.id).or_insert((
                    header.name,
                    header.encoding,
                    data.into_owned(),
                ));
            }
            Record::Channel(c) => {
                self.channels.entry(c.id).or_insert(c);
            }
            Record::Message { header, data } => {
                if self.channels.contains_key(&header.channel_id) {
                    self.messages.push((header, data.into_owned()));
                } else {
                    self.orphans += 1;
                }
            }
            Record::Attachment { header, data, .. } => self.attachments.push(mcap::Attachment {
                log_time: header.log_time,
                create_time: header.create_time,
                name: header.name,
                media_type: header.media_type,
                data: std::borrow::Cow::Owned(data.into_owned()),
            }),
            Record::Metadata(m) => self.metadata.push(m),
            _ => {}
        }
    }

    /// Records of a byte run (op u8, length u64 LE, body), whole ones only; returns how many
    /// bytes they spanned.
    fn take_records(&mut self, buf: &[u8], from_cut_chunk: bool) -> usize {
        let mut pos = 0;
        while let Some((opcode, body, next)) = next_record(buf, pos) {
            match mcap::parse_record(opcode, body) {
                Ok(record) => {
                    if from_cut_chunk && matches!(record, Record::Message { .. }) {
                        self.from_cut_chunk += 1;
                    }
                    self.take(record);
                }
                Err(_) => break,
            }
            pos = next;
        }
        pos
    }

    /// Whole records of a chunk that was cut off: its header, then as much of its (decompressed)
    /// records as arrived.
    fn take_cut_chunk(&mut self, body: &[u8]) {
        let Some((compression, records)) = cut_chunk_records(body) else {
            return;
        };
        let data = match compression.as_str() {
            "" => records.to_vec(),
            "zstd" => {
                use std::io::Read;
                let mut out = Vec::new();
                if let Ok(mut d) = zstd::stream::read::Decoder::new(records) {
                    // Reads up to where the stream was cut; the error there is expected.
                    let mut buf = [0u8; 1 << 14];
                    loop {
                        match d.read(&mut buf) {
                            Ok(0) | Err(_) => break,
                            Ok(n) => out.extend_from_slice(&buf[..n]),
                        }
                    }
                }
                out
            }
            _ => return,
        };
        self.take_records(&data, true);
    }
}

/// The record at `pos`: (opcode, body, position after it), if it is whole.
fn next_record(buf: &[u8], pos: usize) -> Option<(u8, &[u8], usize)> {
    let head = buf.get(pos..pos.checked_add(9)?)?;
    let opcode = head[0];
    let len = u64::from_le_bytes(head[1..9].try_into().ok()?);
    let start = pos + 9;
    let end = start.checked_add(usize::try_from(len).ok()?)?;
    let body = buf.get(start..end)?;
    Some((opcode, body, end))
}

/// A cut chunk's compression and the records bytes present.
fn cut_chunk_records(body: &[u8]) -> Option<(String, &[u8])> {
    // message_start_time u64, message_end_time u64, uncompressed_size u64, uncompressed_crc u32,
    // compression (u32 length + bytes), records length u64, records.
    let mut at = 8 + 8 + 8 + 4;
    let len = u32::from_le_bytes(body.get(at..at + 4)?.try_into().ok()?) as usize;
    at += 4;
    let compression = std::str::from_utf8(body.get(at..at + len)?)
        .ok()?
        .to_owned();
    at += len + 8;
    Some((compression, body.get(at..)?))
}

/// Scans an MCAP file record by record, tolerating a cut anywhere: no footer, a torn record or
/// chunk at the end. Stops at the data end (the summary repeats what came before).
fn scan(bytes: &[u8]) -> Salvage {
    let mut s = Salvage::default();
    let mut pos = MAGIC.len();
    s.end = pos;
    loop {
        let Some((opcode, body, next)) = next_record(bytes, pos) else {
            // Cut here. A chunk's header may be whole and its records partly there.
            if bytes.get(pos) == Some(&op::CHUNK) && bytes.len() > pos + 9 {
                s.take_cut_chunk(&bytes[pos + 9..]);
            }
            break;
        };
        match opcode {
            op::FOOTER => {
                s.complete = true;
                s.end = next;
                break;
            }
            op::DATA_END => {
                s.complete = bytes.ends_with(MAGIC);
                s.end = if s.complete { bytes.len() } else { next };
                break;
            }
            0 => {
                s.stopped_at = Some(format!("byte {pos}: opcode 0 (zeroed or damaged data)"));
                break;
            }
            _ => {}
        }
        match mcap::parse_record(opcode, body) {
            Ok(Record::Chunk { header, data }) => {
                let records = match mcap::read::ChunkReader::new(header, &data) {
                    Ok(r) => r,
                    Err(e) => {
                        s.stopped_at = Some(format!("byte {pos}: chunk: {e}"));
                        break;
                    }
                };
                let mut damaged = None;
                for record in records {
                    match record {
                        Ok(r) => s.take(r),
                        Err(e) => {
                            damaged = Some(format!("byte {pos}: inside a chunk: {e}"));
                            break;
                        }
                    }
                }
                if damaged.is_some() {
                    s.stopped_at = damaged;
                    break;
                }
            }
            Ok(record) => s.take(record),
            Err(e) => {
                s.stopped_at = Some(format!("byte {pos}: opcode {opcode:#04x}: {e}"));
                break;
            }
        }
        pos = next;
        s.end = pos;
    }
    s
}

/// Reads `damaged` (a recording cut off anywhere, or any MCAP file) and writes `out`, a complete
/// MCAP with every whole message, attachment and metadata record found, in their order, and a
/// `stimloop.recovered` metadata record. Never overwrites a file.
pub fn recover(damaged: &Path, out: &Path) -> Result<RecoverReport, ReviewError> {
    let bytes = std::fs::read(damaged).map_err(|source| ReviewError::Io {
        path: damaged.to_owned(),
        source,
    })?;
    check_magic(damaged, &bytes)?;
    let s = scan(&bytes);
    let file = std::fs::File::create_new(out).map_err(|source| {
        if source.kind() == std::io::ErrorKind::AlreadyExists {
            ReviewError::OutputExists(out.to_owned())
        } else {
            ReviewError::Io {
                path: out.to_owned(),
                source,
            }
        }
    })?;
    let mcap_err = |source| ReviewError::Mcap {
        path: out.to_owned(),
        source,
    };
    let (profile, library) = s
        .header
        .as_ref()
        .map(|h| (h.profile.clone(), h.library.clone()))
        .unwrap_or_default();
    let mut w = super::recorder::write_options(&format!("{library} (recovered by stimloop)"))
        .profile(profile)
        .create(std::io::BufWriter::new(file))
        .map_err(mcap_err)?;
    let last_log_time_ns = s.messages.iter().map(|(h, _)| h.log_time).max();
    let started = s
        .metadata
        .iter()
        .find(|m| m.name == format::METADATA_RECORDING)
        .and_then(|m| format::started_unix_ns(&m.metadata));
    for m in &s.metadata {
        w.write_metadata(m).map_err(mcap_err)?;
    }
    w.write_metadata(&Metadata {
        name: format::METADATA_RECOVERED.into(),
        metadata: BTreeMap::from([
            ("source".into(), damaged.display().to_string()),
            ("messages".into(), s.messages.len().to_string()),
            (
                "last_log_time_ns".into(),
                last_log_time_ns.map_or_else(String::new, |t| t.to_string()),
            ),
        ]),
    })
    .map_err(mcap_err)?;
    for a in &s.attachments {
        w.attach(a).map_err(mcap_err)?;
    }
    for (id, (name, encoding, data)) in &s.schemas {
        w.add_schema_with_id(*id, name, encoding, data)
            .map_err(mcap_err)?;
    }
    for (id, c) in &s.channels {
        let schema = if s.schemas.contains_key(&c.schema_id) {
            c.schema_id
        } else {
            0
        };
        w.add_channel_with_id(*id, schema, &c.topic, &c.message_encoding, &c.metadata)
            .map_err(mcap_err)?;
    }
    for (header, data) in &s.messages {
        w.write_to_known_channel(header, data).map_err(mcap_err)?;
    }
    w.finish().map_err(mcap_err)?;
    drop(w);
    Ok(RecoverReport {
        out: out.to_owned(),
        messages: s.messages.len() as u64,
        from_cut_chunk: s.from_cut_chunk,
        last_log_time_ns,
        last_time_s: last_log_time_ns.map(|t| format::session_time_s(t, started)),
        attachments: s.attachments.len(),
        metadata: s.metadata.len(),
        was_complete: s.complete,
        bytes_in: bytes.len() as u64,
        bytes_dropped: (bytes.len() - s.end.min(bytes.len())) as u64,
        stopped_at: s.stopped_at,
    })
}
