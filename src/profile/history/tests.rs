use std::time::{Duration, SystemTime};

use super::*;

/// 2026-12-17 14:03:05 UTC plus `s` seconds.
fn at(s: u64) -> SystemTime {
    SystemTime::UNIX_EPOCH + Duration::from_secs(1_797_516_185 + s)
}

/// A folder holding the demo profile, as the app's profiles folder does.
fn folder() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("demo.toml");
    Profile::demo().save(&path).unwrap();
    (dir, path)
}

/// `p` with level 20 made 10 us wider (still valid twice over).
fn raised(p: &Profile) -> Profile {
    let mut p = p.clone();
    p.channels[0].levels[19].pulse_width_us += 10;
    p
}

#[test]
fn times_are_rfc3339_utc() {
    assert_eq!(rfc3339(at(0)), "2026-12-17T14:03:05Z");
    assert_eq!(rfc3339(SystemTime::UNIX_EPOCH), "1970-01-01T00:00:00Z");
}

#[test]
fn the_first_save_keeps_the_profile_as_it_was_then_each_save_adds_a_version() {
    let (_dir, path) = folder();
    assert_eq!(History::load(&path).unwrap(), History::default());
    assert_eq!(version_of(&path, &Profile::demo()).unwrap(), None);

    let v2 = raised(&Profile::demo());
    assert_eq!(save(&v2, &path, Some("tolerated more"), at(0)).unwrap(), 2);
    let mut v3 = v2.clone();
    v3.limits.elbow_max_deg = Some(100.0);
    assert_eq!(save(&v3, &path, None, at(60)).unwrap(), 3);

    let history = History::load(&path).unwrap();
    let numbers: Vec<u32> = history.versions.iter().map(|v| v.version).collect();
    assert_eq!(numbers, [1, 2, 3]);
    let [first, second, third] = &history.versions[..] else {
        panic!("three versions")
    };
    assert_eq!(first.profile, Profile::demo());
    assert_eq!(first.reason.as_deref(), Some(FIRST_SEEN));
    assert!(first.changes.is_empty());
    assert_eq!(second.time, "2026-12-17T14:03:05Z");
    assert_eq!(second.time_shown(), "2026-12-17 14:03:05 UTC");
    assert_eq!(second.reason.as_deref(), Some("tolerated more"));
    assert_eq!(second.changes.len(), 1);
    assert_eq!(second.changes[0].field, "biceps: level 20 pulse width");
    assert_eq!(second.profile, v2);
    assert_eq!(third.time, "2026-12-17T14:04:05Z");
    assert_eq!(third.reason, None);
    assert_eq!(third.changes[0].field, "limits: elbow max");
    assert_eq!(Profile::load(&path).unwrap(), v3);
    assert_eq!(version_of(&path, &v3).unwrap(), Some(3));
    assert_eq!(version_of(&path, &v2).unwrap(), Some(2));

    // Saving what is saved already adds nothing.
    let before = std::fs::read(path_of(&path)).unwrap();
    assert_eq!(save(&v3, &path, Some("again"), at(90)).unwrap(), 3);
    assert_eq!(std::fs::read(path_of(&path)).unwrap(), before);
}

#[test]
fn a_new_profile_starts_at_version_1() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p1.toml");
    let mut p = Profile::demo();
    p.id = "p1".into();
    assert_eq!(save(&p, &path, Some("created"), at(0)).unwrap(), 1);
    let history = History::load(&path).unwrap();
    assert_eq!(history.versions.len(), 1);
    assert_eq!(history.versions[0].reason.as_deref(), Some("created"));
    assert_eq!(history.versions[0].profile, p);
}

#[test]
fn an_edit_outside_stimloop_is_kept_before_the_next_save() {
    let (_dir, path) = folder();
    let v2 = raised(&Profile::demo());
    save(&v2, &path, None, at(0)).unwrap();
    let mut by_hand = v2.clone();
    by_hand.notes = "edited in a text editor".into();
    by_hand.save(&path).unwrap();
    assert_eq!(version_of(&path, &by_hand).unwrap(), None);
    let mut v4 = by_hand.clone();
    v4.limits.max_level = 10;
    assert_eq!(save(&v4, &path, Some("lower cap"), at(10)).unwrap(), 4);
    let history = History::load(&path).unwrap();
    let outside = history.version(3).unwrap();
    assert_eq!(outside.reason.as_deref(), Some(CHANGED_OUTSIDE));
    assert_eq!(outside.profile, by_hand);
    assert_eq!(outside.changes[0].field, "notes");
    assert_eq!(history.version(4).unwrap().changes.len(), 1);
}

#[test]
fn a_history_that_does_not_read_refuses_the_save_and_both_files_stay_as_they_were() {
    let (_dir, path) = folder();
    save(&raised(&Profile::demo()), &path, None, at(0)).unwrap();
    let history_path = path_of(&path);
    let mut spoiled = std::fs::read(&history_path).unwrap();
    spoiled.extend_from_slice(b"{\"version\": 3, \"time\": \"cut off");
    std::fs::write(&history_path, &spoiled).unwrap();
    let profile_before = std::fs::read(&path).unwrap();

    let err = History::load(&path).unwrap_err();
    assert!(
        matches!(err, HistoryError::Corrupt { line: 3, .. }),
        "{err}"
    );
    let mut next = raised(&raised(&Profile::demo()));
    next.limits.max_level = 9;
    let err = save(&next, &path, Some("more"), at(5)).unwrap_err();
    let message = err.to_string();
    assert!(message.contains("demo.history.jsonl: line 3"), "{message}");
    assert!(message.contains("left as it is"), "{message}");
    assert_eq!(std::fs::read(&history_path).unwrap(), spoiled);
    assert_eq!(std::fs::read(&path).unwrap(), profile_before);
    assert!(version_of(&path, &next).is_err());
}

#[test]
fn versions_out_of_order_are_refused() {
    let (_dir, path) = folder();
    save(&raised(&Profile::demo()), &path, None, at(0)).unwrap();
    let text = std::fs::read_to_string(path_of(&path)).unwrap();
    let first = text.lines().next().unwrap();
    std::fs::write(path_of(&path), format!("{first}\n{first}\n")).unwrap();
    let err = History::load(&path).unwrap_err().to_string();
    assert!(
        err.contains("line 2: expected version 2, found version 1"),
        "{err}"
    );
}

#[test]
fn restoring_an_old_version_saves_it_as_a_new_version() {
    let (_dir, path) = folder();
    let v2 = raised(&Profile::demo());
    save(&v2, &path, None, at(0)).unwrap();
    let v1 = History::load(&path).unwrap().version(1).unwrap().clone();
    let n = save(&v1.profile, &path, Some("restored version 1"), at(30)).unwrap();
    assert_eq!(n, 3);
    assert_eq!(Profile::load(&path).unwrap(), Profile::demo());
    let history = History::load(&path).unwrap();
    assert_eq!(history.versions.len(), 3);
    let restored = history.latest().unwrap();
    assert_eq!(restored.reason.as_deref(), Some("restored version 1"));
    assert_eq!(restored.profile, v1.profile);
    assert_eq!(restored.changes[0].to_string(), {
        let c = &v2.channels[0].levels[19];
        format!(
            "biceps: level 20 pulse width: {} us -> {} us",
            c.pulse_width_us,
            c.pulse_width_us - 10
        )
    });
    // The newest version equal to the file is the one sessions record.
    assert_eq!(version_of(&path, &Profile::demo()).unwrap(), Some(3));
}

#[test]
fn an_invalid_profile_is_refused_before_anything_is_written() {
    let (_dir, path) = folder();
    let mut bad = Profile::demo();
    bad.limits.max_level = 0;
    assert!(matches!(
        save(&bad, &path, None, at(0)),
        Err(SaveError::Invalid(_))
    ));
    assert!(!path_of(&path).exists());
}

#[test]
fn a_profile_that_cannot_be_written_takes_its_versions_back() {
    let (dir, path) = folder();
    save(&raised(&Profile::demo()), &path, None, at(0)).unwrap();
    let history_before = std::fs::read(path_of(&path)).unwrap();
    // The save's temporary file cannot be made: a folder is in its place.
    std::fs::create_dir(dir.path().join(".demo.toml.tmp")).unwrap();
    let mut next = raised(&raised(&Profile::demo()));
    next.limits.max_level = 9;
    assert!(matches!(
        save(&next, &path, None, at(5)),
        Err(SaveError::Io { .. })
    ));
    assert_eq!(std::fs::read(path_of(&path)).unwrap(), history_before);
    assert_eq!(Profile::load(&path).unwrap(), raised(&Profile::demo()));
}

#[test]
fn a_line_cut_before_its_newline_is_not_glued_to_the_next() {
    let (_dir, path) = folder();
    save(&raised(&Profile::demo()), &path, None, at(0)).unwrap();
    let text = std::fs::read_to_string(path_of(&path)).unwrap();
    std::fs::write(path_of(&path), text.trim_end()).unwrap();
    let mut next = raised(&raised(&Profile::demo()));
    next.limits.max_level = 9;
    assert_eq!(save(&next, &path, None, at(5)).unwrap(), 3);
    assert_eq!(History::load(&path).unwrap().versions.len(), 3);
}

/// A history written before the PID had a lead reads as lead 0, so the first lead saved is the
/// one change listed (not a lead appearing from nothing beside it).
#[test]
fn versions_saved_before_the_lead_read_as_no_lead() {
    let (_dir, path) = folder();
    // A demo without a lead (the shipped one leads by 0.2 s), on disk and saved once.
    let mut v1 = Profile::demo();
    v1.controller.pid.as_mut().unwrap().lead_s = 0.0;
    v1.save(&path).unwrap();
    let v2 = raised(&v1);
    save(&v2, &path, None, at(0)).unwrap();
    let history_path = path_of(&path);
    let text = std::fs::read_to_string(&history_path).unwrap();
    assert!(text.contains(",\"lead_s\":0.0"), "{text}");
    // As written before the lead existed.
    let before_lead = text.replace(",\"lead_s\":0.0", "");
    assert!(!before_lead.contains("lead_s"), "{before_lead}");
    std::fs::write(&history_path, before_lead).unwrap();
    let old = History::load(&path).unwrap();
    assert_eq!(old.latest().map(|v| &v.profile), Some(&v2));

    let mut v3 = v2.clone();
    v3.controller.pid.as_mut().unwrap().lead_s = 0.2;
    assert_eq!(save(&v3, &path, Some("lead"), at(60)).unwrap(), 3);
    let history = History::load(&path).unwrap();
    let changes: Vec<String> = history.versions[2]
        .changes
        .iter()
        .map(ToString::to_string)
        .collect();
    assert_eq!(changes, ["controller: PID lead: 0.0 s -> 0.2 s"]);
}
