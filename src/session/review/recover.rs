//! Recovering a recording cut off anywhere (a killed process, a full disk): a tolerant scan keeps
//! every whole record and writes them into a complete MCAP (`stimloop review --recover`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::records::{self, MessageHeader, Metadata, Record, op};
use serde::Serialize;

use super::{MAGIC, ReviewError, check_magic};
use crate::session::format;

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
pub(super) fn next_record(buf: &[u8], pos: usize) -> Option<(u8, &[u8], usize)> {
    let head = buf.get(pos..pos.checked_add(9)?)?;
    let opcode = head[0];
    let len = u64::from_le_bytes(head[1..9].try_into().ok()?);
    let start = pos + 9;
    let end = start.checked_add(usize::try_from(len).ok()?)?;
    let body = buf.get(start..end)?;
    Some((opcode, body, end))
}

/// A cut chunk's compression and the records bytes present.
pub(super) fn cut_chunk_records(body: &[u8]) -> Option<(String, &[u8])> {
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

/// The session info of a file cut off anywhere, if its metadata arrived (the recorder writes it
/// first, before any message): whose session a cut-off file was, for the course.
pub(super) fn salvaged_info(bytes: &[u8]) -> Option<crate::session::events::SessionInfo> {
    let s = scan(bytes);
    let meta = s
        .metadata
        .iter()
        .find(|m| m.name == format::METADATA_RECORDING)?;
    serde_json::from_str(meta.metadata.get("session_info")?).ok()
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
    let mut w =
        crate::session::recorder::write_options(&format!("{library} (recovered by stimloop)"))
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
