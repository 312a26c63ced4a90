//! Unit tests of the review module's file checks and the recovery scan's record framing; whole
//! recordings are exercised in `tests/recording.rs`.

use std::collections::BTreeMap;
use std::path::Path;

use mcap::records::MessageHeader;

use super::recover::{cut_chunk_records, next_record};
use super::*;

/// An MCAP file with `n` messages on one (non-StimLoop) channel, footer and all.
fn small_mcap(n: u64) -> Vec<u8> {
    let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
    let channel_id = w.add_channel(0, "/x", "raw", &BTreeMap::new()).unwrap();
    for sequence in 0..n {
        let header = MessageHeader {
            channel_id,
            sequence: sequence as u32,
            log_time: 1_000_000 * sequence,
            publish_time: 1_000_000 * sequence,
        };
        w.write_to_known_channel(&header, &[sequence as u8; 16])
            .unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

#[test]
fn check_magic_tells_other_files_and_versions_apart() {
    let p = Path::new("x.mcap");
    assert!(check_magic(p, MAGIC).is_ok());
    assert!(matches!(
        check_magic(p, b"PK\x03\x04 a zip"),
        Err(ReviewError::NotMcap(_))
    ));
    assert!(matches!(check_magic(p, b""), Err(ReviewError::NotMcap(_))));
    assert!(matches!(
        check_magic(p, b"\x89MCAP1\r\n"),
        Err(ReviewError::McapVersion { found: '1', .. })
    ));
}

#[test]
fn next_record_takes_whole_records_only() {
    // opcode 0x42, length 3, body "abc", then a record whose length runs past the end.
    let mut buf = vec![0x42];
    buf.extend(3u64.to_le_bytes());
    buf.extend(b"abc");
    let torn_at = buf.len();
    buf.push(0x43);
    buf.extend(10u64.to_le_bytes());
    buf.extend(b"short");
    assert_eq!(next_record(&buf, 0), Some((0x42, &b"abc"[..], torn_at)));
    assert_eq!(next_record(&buf, torn_at), None, "body cut off");
    assert_eq!(next_record(&buf[..5], 0), None, "length cut off");
    assert_eq!(next_record(&buf, buf.len()), None, "nothing left");
    let mut huge = vec![0x42];
    huge.extend(u64::MAX.to_le_bytes());
    assert_eq!(next_record(&huge, 0), None, "a length that overflows");
}

#[test]
fn cut_chunk_records_finds_the_compression_and_the_records_present() {
    let mut body = vec![0u8; 8 + 8 + 8 + 4];
    body.extend(4u32.to_le_bytes());
    body.extend(b"zstd");
    body.extend(1000u64.to_le_bytes()); // the records' length as planned, not as arrived
    body.extend(b"partial");
    assert_eq!(
        cut_chunk_records(&body),
        Some(("zstd".to_owned(), &b"partial"[..]))
    );
    assert_eq!(cut_chunk_records(&body[..30]), None, "header cut off");
}

#[test]
fn open_refuses_what_is_not_a_complete_stimloop_recording() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.mcap");
    assert!(matches!(
        Recording::open(&missing),
        Err(ReviewError::Io { .. })
    ));
    let text = write(dir.path(), "notes.txt", b"not a recording");
    assert!(matches!(
        Recording::open(&text),
        Err(ReviewError::NotMcap(_))
    ));
    let bytes = small_mcap(3);
    let cut = write(dir.path(), "cut.mcap", &bytes[..bytes.len() / 2]);
    let e = Recording::open(&cut).unwrap_err();
    assert!(matches!(e, ReviewError::Incomplete(_)), "{e}");
    assert!(e.to_string().contains("--recover"), "{e}");
    let other = write(dir.path(), "other.mcap", &bytes);
    let e = Recording::open(&other).unwrap_err();
    assert!(matches!(e, ReviewError::NotStimloop { .. }), "{e}");
    assert!(
        e.to_string().contains("/x"),
        "names the channels found: {e}"
    );
}

#[test]
fn recover_keeps_every_message_of_a_file_without_its_end() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = small_mcap(3);
    let whole = write(dir.path(), "whole.mcap", &bytes);
    let cut = write(dir.path(), "cut.mcap", &bytes[..bytes.len() - MAGIC.len()]);
    let out = dir.path().join("recovered.mcap");
    let report = recover(&cut, &out).unwrap();
    assert_eq!(report.messages, 3);
    assert_eq!(report.last_log_time_ns, Some(2_000_000));
    assert!(!report.was_complete);
    assert!(report.bytes_dropped > 0);
    assert_eq!(report.stopped_at, None);
    let again = recover(&whole, &dir.path().join("again.mcap")).unwrap();
    assert!(again.was_complete);
    assert_eq!((again.messages, again.bytes_dropped), (3, 0));
    // The copy is complete: it opens (and is refused only for not being StimLoop's).
    assert!(matches!(
        Recording::open(&out),
        Err(ReviewError::NotStimloop { .. })
    ));
    assert!(matches!(
        recover(&cut, &out),
        Err(ReviewError::OutputExists(_))
    ));
}

#[test]
fn recover_of_the_magic_alone_writes_an_empty_complete_file() {
    let dir = tempfile::tempdir().unwrap();
    let magic = write(dir.path(), "magic.mcap", MAGIC);
    let out = dir.path().join("out.mcap");
    let report = recover(&magic, &out).unwrap();
    assert_eq!((report.messages, report.bytes_dropped), (0, 0));
    assert_eq!(report.last_log_time_ns, None);
    let bytes = std::fs::read(&out).unwrap();
    assert!(bytes.starts_with(MAGIC) && bytes.ends_with(MAGIC));
}
