use super::*;
use chrono::TimeZone;

fn at() -> DateTime<FixedOffset> {
    FixedOffset::east_opt(3600)
        .and_then(|tz| tz.with_ymd_and_hms(2026, 12, 15, 15, 40, 0).single())
        .expect("a valid time")
}

/// A recording file in a temp dir (its content does not matter to the notes).
fn recording() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("demo 2026-12-15 15-15.mcap");
    std::fs::write(&path, b"\x89MCAP0\r\n").expect("write");
    (dir, path)
}

fn full() -> SessionNotes {
    SessionNotes {
        saved_at: None,
        comfort: Comfort::new(7),
        skin: SkinCheck::Redness,
        skin_detail: "faint, under the distal electrode; gone after 10 min".into(),
        electrode_changes: "distal electrode moved 1 cm proximal after episode 1".into(),
        comment: "Tired in the second episode.\n\"Felt fine\", she said; = # [x] ''' \"\"\"".into(),
    }
}

#[test]
fn the_notes_file_sits_beside_the_recording() {
    assert_eq!(
        SessionNotes::path_for(Path::new("/r/demo 2026-12-15 15-15.mcap")),
        PathBuf::from("/r/demo 2026-12-15 15-15.notes.toml")
    );
    assert_eq!(
        SessionNotes::path_for(Path::new("s.recovered.mcap")),
        PathBuf::from("s.recovered.notes.toml")
    );
}

#[test]
fn saved_notes_load_back_exactly_with_the_time_saved() {
    let (_dir, rec) = recording();
    assert_eq!(SessionNotes::load(&rec).expect("no file"), None);
    let before = std::fs::read(&rec).expect("read");
    full().save_at(&rec, at()).expect("save");
    let loaded = SessionNotes::load(&rec).expect("reads").expect("some");
    assert_eq!(
        loaded,
        SessionNotes {
            saved_at: Some(at()),
            ..full()
        }
    );
    assert_eq!(
        std::fs::read(&rec).expect("read"),
        before,
        "recording untouched"
    );
    let text = std::fs::read_to_string(SessionNotes::path_for(&rec)).expect("text");
    for line in [
        "format_version = 1",
        "comfort = 7",
        "skin = \"redness\"",
        "saved_at = \"2026-12-15T15:40:00+01:00\"",
    ] {
        assert!(text.lines().any(|l| l == line), "{line:?} in\n{text}");
    }
    // Saving again replaces the notes; the folder holds no temporary file afterwards.
    let edited = SessionNotes {
        comfort: None,
        comment: "second thoughts".into(),
        ..loaded
    };
    edited.save_at(&rec, at()).expect("save again");
    assert_eq!(
        SessionNotes::load(&rec)
            .expect("reads")
            .expect("some")
            .comment,
        "second thoughts"
    );
    let files = std::fs::read_dir(rec.parent().expect("dir"))
        .expect("dir")
        .count();
    assert_eq!(files, 2, "the recording and its notes");
}

#[test]
fn a_hand_written_file_without_a_version_reads() {
    let notes = SessionNotes::from_toml("comment = \"ok\"\nskin = \"ok\"\n").expect("reads");
    assert_eq!(notes.comment, "ok");
    assert_eq!(notes.skin, SkinCheck::Ok);
    assert_eq!(
        SessionNotes::from_toml("").expect("empty"),
        SessionNotes::default()
    );
}

#[test]
fn bad_files_are_refused_with_the_reason() {
    for (text, why) in [
        ("comfort = 11\n", "comfort: must be 0..10, got 11"),
        ("skin = \"purple\"\n", "purple"),
        ("mood = \"good\"\n", "mood"),
        ("comment = \"unterminated\n", "line 1"),
        ("format_version = 2\n", "newer StimLoop"),
        ("format_version = \"one\"\n", "format_version"),
    ] {
        let e = SessionNotes::from_toml(text).expect_err(text);
        assert!(e.contains(why), "{text:?}: {e}");
    }
}

/// The one rule that protects what a person wrote: a notes file that does not read is reported,
/// and saving over it is refused, the file left byte for byte as it was.
#[test]
fn an_unreadable_notes_file_is_reported_and_never_overwritten() {
    let (_dir, rec) = recording();
    let path = SessionNotes::path_for(&rec);
    let bytes = b"comment = \"written by hand, then\ncomfort = 12 # broken\n".to_vec();
    std::fs::write(&path, &bytes).expect("write");
    let e = SessionNotes::load(&rec).expect_err("does not read");
    assert!(matches!(e, NotesError::Invalid { .. }), "{e}");
    assert!(e.to_string().contains("left as it is"), "{e}");
    let e = full().save_at(&rec, at()).expect_err("refused");
    assert!(
        matches!(e, NotesError::WouldOverwriteUnreadable { .. }),
        "{e}"
    );
    assert!(e.to_string().contains("never overwritten"), "{e}");
    assert_eq!(std::fs::read(&path).expect("read"), bytes);
}

#[test]
fn notes_need_their_recording() {
    let dir = tempfile::tempdir().expect("dir");
    let rec = dir.path().join("gone.mcap");
    let e = full().save_at(&rec, at()).expect_err("no recording");
    assert!(matches!(e, NotesError::NoRecording { .. }), "{e}");
    assert!(!SessionNotes::path_for(&rec).exists());
}

#[test]
fn lines_leave_out_what_is_empty() {
    assert!(SessionNotes::default().lines().is_empty());
    assert!(SessionNotes::default().is_empty());
    let lines = SessionNotes {
        saved_at: Some(at()),
        ..full()
    }
    .lines();
    let labels: Vec<&str> = lines.iter().map(|(l, _)| *l).collect();
    assert_eq!(
        labels,
        ["comfort", "skin", "electrodes", "comment", "saved"]
    );
    assert_eq!(lines[0].1, "7 of 10");
    assert!(lines[1].1.starts_with("redness: faint"));
    assert_eq!(lines[4].1, "2026-12-15 15:40 +01:00");
}

#[test]
fn an_export_carries_the_notes_and_never_overwrites_other_notes() {
    let (dir, rec) = recording();
    let csv = dir.path().join("out/s.csv");
    std::fs::create_dir_all(csv.parent().expect("dir")).expect("mkdir");
    assert_eq!(SessionNotes::copy_beside(&rec, &csv).expect("none"), None);
    full().save_at(&rec, at()).expect("save");
    let copied = SessionNotes::copy_beside(&rec, &csv)
        .expect("copied")
        .expect("some");
    assert_eq!(copied, dir.path().join("out/s.notes.toml"));
    assert_eq!(
        std::fs::read(&copied).expect("copy"),
        std::fs::read(SessionNotes::path_for(&rec)).expect("notes")
    );
    // Again: the same notes are there already.
    assert!(SessionNotes::copy_beside(&rec, &csv).is_ok());
    // Beside the recording itself: the recording's own notes file.
    let beside = rec.with_extension("csv");
    assert_eq!(
        SessionNotes::copy_beside(&rec, &beside)
            .expect("same")
            .as_deref(),
        Some(SessionNotes::path_for(&rec).as_path())
    );
    // Other notes at the export's place stay.
    std::fs::write(&copied, "comment = \"another session\"\n").expect("write");
    let e = SessionNotes::copy_beside(&rec, &csv).expect_err("refused");
    assert!(matches!(e, NotesError::ExportExists(_)), "{e}");
    assert_eq!(
        std::fs::read_to_string(&copied).expect("read"),
        "comment = \"another session\"\n"
    );
}
