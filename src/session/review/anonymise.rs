//! A copy of a recording to share with researchers (`stimloop review FILE --anonymise OUT.mcap`,
//! the Review page's "Anonymise for research..."): the patient's name and every free text about
//! them removed, everything else as recorded.
//!
//! What identifies a patient in a recording is the profile it ran with, which is in three places:
//! the session info in the `stimloop.recording` metadata, the profile's TOML in the
//! `stimloop.profile` metadata, and the `/session` "started" message. Of the profile, `name`,
//! `notes` and each channel's `electrodes` (free text) are emptied; the pseudonymous `id` stays.
//! Every other message, every channel, schema, attachment, metadata record, log and publish time
//! and sequence number is copied as it is (byte for byte), and a `stimloop.anonymised` metadata
//! record says what was removed. The notes file beside the recording is not copied.
//!
//! The copy is written to a temporary file, read back, and only then given its name: an error
//! leaves no file, and an existing file (the input above all) is never overwritten.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use mcap::records::{Metadata, Record};
use serde::Serialize;

use super::{MAGIC, Recording, ReviewError, check_magic};
use crate::output::PendingFile;
use crate::profile::{ChannelProfile, Profile};
use crate::session::events::{SessionEvent, SessionInfo};
use crate::session::format::{self, Topic};

/// What was removed, in words (the metadata record and the command's report say it).
pub const REMOVED: &str = "profile name, profile notes, electrode placement (free text)";

/// What [`anonymise`] wrote.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnonymiseReport {
    pub out: PathBuf,
    /// Messages copied (one of them, the session's start, with the profile anonymised).
    pub messages: u64,
    pub attachments: usize,
    pub removed: &'static str,
}

/// The profile without what identifies the patient beyond the pseudonymous id. Destructured
/// field by field, with no `..`: a field added to the profile does not compile here until it is
/// decided whether it identifies the patient.
pub fn anonymised_profile(profile: &Profile) -> Profile {
    let Profile {
        id,
        name: _,
        notes: _,
        plant,
        frequency_hz,
        resolution,
        channels,
        limits,
        controller,
    } = profile.clone();
    let channels = channels
        .into_iter()
        .map(|c| {
            let ChannelProfile {
                group,
                stimulator_channel,
                electrodes: _,
                levels,
            } = c;
            ChannelProfile {
                group,
                stimulator_channel,
                electrodes: String::new(),
                levels,
            }
        })
        .collect();
    Profile {
        id,
        name: String::new(),
        notes: String::new(),
        plant,
        frequency_hz,
        resolution,
        channels,
        limits,
        controller,
    }
}

/// The session info with its profile anonymised. Destructured without `..` as above: the task
/// (a built-in name or a trajectory file's path) and the policy folder are kept.
pub fn anonymised_info(info: &SessionInfo) -> SessionInfo {
    let SessionInfo {
        profile,
        plant,
        channels,
        controller,
        policy,
        simulated,
        task,
        episodes,
        episode_s,
        rest_s,
        software_version,
        started_unix_ns,
        fatigue_estimate_after_s,
        profile_version,
    } = info.clone();
    SessionInfo {
        profile: anonymised_profile(&profile),
        plant,
        channels,
        controller,
        policy,
        simulated,
        task,
        episodes,
        episode_s,
        rest_s,
        software_version,
        started_unix_ns,
        fatigue_estimate_after_s,
        profile_version,
    }
}

/// Writes `out`, an anonymised copy of the complete recording `input` (see the module's doc).
/// Refuses an `out` that exists, the input itself above all; writes nothing on any error.
pub fn anonymise(input: &Path, out: &Path) -> Result<AnonymiseReport, ReviewError> {
    if out.symlink_metadata().is_ok() {
        let same = matches!(
            (input.canonicalize(), out.canonicalize()),
            (Ok(a), Ok(b)) if a == b
        );
        return Err(if same {
            ReviewError::OutputIsInput(out.to_owned())
        } else {
            ReviewError::OutputExists(out.to_owned())
        });
    }
    // Reading it whole first: the copy starts only from a recording that reads.
    let original = Recording::open(input)?;
    let bytes = std::fs::read(input).map_err(|source| ReviewError::Io {
        path: input.to_owned(),
        source,
    })?;
    check_magic(input, &bytes)?;
    if !bytes.ends_with(MAGIC) {
        return Err(ReviewError::Incomplete(input.to_owned()));
    }
    let io_out = |source| ReviewError::Io {
        path: out.to_owned(),
        source,
    };
    let mut pending = PendingFile::beside(out).map_err(io_out)?;
    let file = pending.file().try_clone().map_err(io_out)?;
    let report = copy(
        input,
        &bytes,
        std::io::BufWriter::new(file),
        out,
        &original.info,
    )?;
    // Read back before it takes its name: the copy holds the same events, the profile
    // anonymised.
    let copied = Recording::open(pending.temp_path()).map_err(|e| ReviewError::Corrupt {
        path: out.to_owned(),
        why: format!("the copy does not read back: {e}"),
    })?;
    if copied.events.len() != original.events.len()
        || copied.info != anonymised_info(&original.info)
    {
        return Err(ReviewError::Corrupt {
            path: out.to_owned(),
            why: "the copy does not read back as the recording".into(),
        });
    }
    pending.create_new().map_err(|source| {
        if source.kind() == std::io::ErrorKind::AlreadyExists {
            ReviewError::OutputExists(out.to_owned())
        } else {
            io_out(source)
        }
    })?;
    Ok(report)
}

/// Copies every record of the data section into `w`, in order, with the profile anonymised in
/// the three places it is (`info`: the input's session info).
fn copy<W: std::io::Write + std::io::Seek>(
    input: &Path,
    bytes: &[u8],
    sink: W,
    out: &Path,
    info: &SessionInfo,
) -> Result<AnonymiseReport, ReviewError> {
    let mcap_in = |source| ReviewError::Mcap {
        path: input.to_owned(),
        source,
    };
    let mcap_out = |source| ReviewError::Mcap {
        path: out.to_owned(),
        source,
    };
    let corrupt = |why: &str| ReviewError::Corrupt {
        path: input.to_owned(),
        why: why.to_owned(),
    };
    let info = anonymised_info(info);
    let mut sink = Some(sink);
    let mut writer = None;
    let (mut schemas, mut channels) = (BTreeSet::new(), BTreeMap::new());
    let (mut messages, mut attachments) = (0, 0);
    for record in mcap::read::ChunkFlattener::new(bytes).map_err(mcap_in)? {
        let record = record.map_err(mcap_in)?;
        if let Record::Header(h) = &record {
            let sink = sink.take().ok_or_else(|| corrupt("two MCAP headers"))?;
            let options = crate::session::recorder::write_options(&h.library);
            writer = Some(
                options
                    .profile(h.profile.clone())
                    .create(sink)
                    .map_err(mcap_out)?,
            );
            continue;
        }
        if matches!(record, Record::DataEnd(_)) {
            break; // the summary after it: the writer writes its own
        }
        let w = writer
            .as_mut()
            .ok_or_else(|| corrupt("no MCAP header before its records"))?;
        match record {
            Record::Schema { header, data } if schemas.insert(header.id) => {
                w.add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                    .map_err(mcap_out)?;
            }
            Record::Channel(c) if !channels.contains_key(&c.id) => {
                w.add_channel_with_id(
                    c.id,
                    c.schema_id,
                    &c.topic,
                    &c.message_encoding,
                    &c.metadata,
                )
                .map_err(mcap_out)?;
                channels.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                let session = channels
                    .get(&header.channel_id)
                    .is_some_and(|t| t == Topic::Session.name());
                let data = if session {
                    session_message(input, &data, &info)?.map_or(data, Into::into)
                } else {
                    data
                };
                w.write_to_known_channel(&header, &data).map_err(mcap_out)?;
                messages += 1;
            }
            Record::Attachment { header, data, .. } => {
                w.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .map_err(mcap_out)?;
                attachments += 1;
            }
            Record::Metadata(m) => {
                w.write_metadata(&metadata(input, m, &info)?)
                    .map_err(mcap_out)?;
            }
            _ => {} // chunk and message indexes: the writer makes its own
        }
    }
    let mut w = writer.ok_or_else(|| corrupt("no MCAP header"))?;
    w.write_metadata(&Metadata {
        name: format::METADATA_ANONYMISED.into(),
        metadata: BTreeMap::from([
            ("removed".into(), REMOVED.into()),
            ("software_version".into(), env!("CARGO_PKG_VERSION").into()),
        ]),
    })
    .map_err(mcap_out)?;
    w.finish().map_err(mcap_out)?;
    Ok(AnonymiseReport {
        out: out.to_owned(),
        messages,
        attachments,
        removed: REMOVED,
    })
}

/// The "started" message with `info` in it (the anonymised info); None for every other
/// `/session` message, which is copied as it is.
fn session_message(
    input: &Path,
    data: &[u8],
    info: &SessionInfo,
) -> Result<Option<Vec<u8>>, ReviewError> {
    let event = format::decode_event(Topic::Session, data).map_err(|e| ReviewError::Corrupt {
        path: input.to_owned(),
        why: format!("a /session message does not read ({e}): it may hold the profile"),
    })?;
    if !matches!(event, SessionEvent::Started(_)) {
        return Ok(None);
    }
    let started = SessionEvent::Started(Box::new(info.clone()));
    let json =
        format::encode(&started, info.plant.tracking()).map_err(|e| ReviewError::Corrupt {
            path: input.to_owned(),
            why: format!("encoding the session info: {e}"),
        })?;
    Ok(json.into_iter().next().map(|(_, data)| data))
}

/// A metadata record of the copy: the two that hold the profile rewritten with `info` (the
/// anonymised info) as the recorder writes them, any other as it is.
fn metadata(input: &Path, mut m: Metadata, info: &SessionInfo) -> Result<Metadata, ReviewError> {
    let encoding = |what: &str, e: &dyn std::fmt::Display| ReviewError::Corrupt {
        path: input.to_owned(),
        why: format!("encoding the {what}: {e}"),
    };
    match m.name.as_str() {
        format::METADATA_RECORDING => {
            m.metadata.insert(
                "session_info".into(),
                serde_json::to_string(info).map_err(|e| encoding("session info", &e))?,
            );
        }
        format::METADATA_PROFILE => {
            let toml =
                toml::to_string_pretty(&info.profile).map_err(|e| encoding("profile", &e))?;
            m.metadata.insert("toml".into(), toml);
        }
        _ => {}
    }
    Ok(m)
}
