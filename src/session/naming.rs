//! Names a person can read for what a patient's sessions leave on disk, in local time to the
//! minute: recordings `<patient id> YYYY-MM-DD HH-MM.mcap` (`demo 2026-12-15 15-15.mcap`),
//! calibration records `calibration <patient id> YYYY-MM-DD HH-MM.json` and policies
//! pre-trained in the app `<patient id> YYYY-MM-DD HH-MM (N episodes)`. When the name is
//! taken (two in the same minute) ` (2)`, ` (3)`, ... is added: a name in use is never returned,
//! so nothing is overwritten. Hyphens, not colons, in the time: the names are valid on every
//! desktop file system.
//!
//! The time is passed in (the app passes `chrono::Local::now()`), so the names are testable.

use std::path::{Path, PathBuf};

use chrono::{DateTime, TimeZone};

use super::calibration_record::CALIBRATION_PREFIX;
use super::notes::SessionNotes;

/// Extension of a recording.
pub const RECORDING_EXTENSION: &str = "mcap";

/// `<patient id> YYYY-MM-DD HH-MM` at `at` in its own time zone.
pub fn stem<Tz: TimeZone>(patient_id: &str, at: &DateTime<Tz>) -> String
where
    Tz::Offset: std::fmt::Display,
{
    format!("{patient_id} {}", at.format("%Y-%m-%d %H-%M"))
}

/// A new recording's path in `folder`: `<stem>.mcap`, or `<stem> (N).mcap` with the lowest N
/// from 2 whose recording and notes file are both free (so old notes never attach to a new
/// recording).
pub fn new_recording<Tz: TimeZone>(folder: &Path, patient_id: &str, at: &DateTime<Tz>) -> PathBuf
where
    Tz::Offset: std::fmt::Display,
{
    let path = |name: &str| folder.join(format!("{name}.{RECORDING_EXTENSION}"));
    let name = first_free(&stem(patient_id, at), |name| {
        let recording = path(name);
        exists(&recording) || exists(&SessionNotes::path_for(&recording))
    });
    path(&name)
}

/// A new policy folder in `folder`: `<stem> (N episodes)`, or `<stem> (N episodes) (K)` with
/// the lowest free K from 2.
pub fn new_policy_folder<Tz: TimeZone>(
    folder: &Path,
    patient_id: &str,
    episodes: usize,
    at: &DateTime<Tz>,
) -> PathBuf
where
    Tz::Offset: std::fmt::Display,
{
    let plural = if episodes == 1 { "" } else { "s" };
    let base = format!("{} ({episodes} episode{plural})", stem(patient_id, at));
    folder.join(first_free(&base, |name| exists(&folder.join(name))))
}

/// A new calibration record's path in `folder`: `calibration <stem>.json`, or `calibration
/// <stem> (N).json` with the lowest free N from 2.
pub fn new_calibration<Tz: TimeZone>(folder: &Path, patient_id: &str, at: &DateTime<Tz>) -> PathBuf
where
    Tz::Offset: std::fmt::Display,
{
    let path = |name: &str| folder.join(format!("{name}.json"));
    let base = format!("{CALIBRATION_PREFIX}{}", stem(patient_id, at));
    path(&first_free(&base, |name| exists(&path(name))))
}

/// Anything at `path`, a dangling link included.
fn exists(path: &Path) -> bool {
    path.symlink_metadata().is_ok()
}

/// `base`, or `base (N)` for the lowest N from 2 that is not `taken`.
fn first_free(base: &str, taken: impl Fn(&str) -> bool) -> String {
    if !taken(base) {
        return base.to_owned();
    }
    (2u64..)
        .map(|n| format!("{base} ({n})"))
        .find(|name| !taken(name))
        .unwrap_or_else(|| base.to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;
    use chrono::FixedOffset;

    /// 2026-12-15 15:15:42 at UTC+1 (14:15 UTC).
    fn afternoon() -> DateTime<FixedOffset> {
        FixedOffset::east_opt(3600)
            .and_then(|tz| tz.with_ymd_and_hms(2026, 12, 15, 15, 15, 42).single())
            .expect("a valid time")
    }

    fn name(path: &Path) -> String {
        path.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    }

    #[test]
    fn the_stem_is_local_time_to_the_minute() {
        assert_eq!(stem("demo", &afternoon()), "demo 2026-12-15 15-15");
        // The same instant in UTC is another wall-clock time: the zone passed in is the one used.
        assert_eq!(
            stem("demo", &afternoon().with_timezone(&chrono::Utc)),
            "demo 2026-12-15 14-15"
        );
    }

    #[test]
    fn a_second_recording_in_the_same_minute_gets_a_number_and_nothing_is_overwritten() {
        let dir = tempfile::tempdir().expect("dir");
        let at = afternoon();
        let first = new_recording(dir.path(), "demo", &at);
        assert_eq!(name(&first), "demo 2026-12-15 15-15.mcap");
        assert_eq!(first.parent(), Some(dir.path()));
        std::fs::write(&first, "one").expect("write");
        let second = new_recording(dir.path(), "demo", &at);
        assert_eq!(name(&second), "demo 2026-12-15 15-15 (2).mcap");
        std::fs::write(&second, "two").expect("write");
        assert_eq!(
            name(&new_recording(dir.path(), "demo", &at)),
            "demo 2026-12-15 15-15 (3).mcap"
        );
        assert_eq!(std::fs::read_to_string(&first).expect("read"), "one");
        // Another patient or another minute is free.
        assert_eq!(
            name(&new_recording(dir.path(), "p07", &at)),
            "p07 2026-12-15 15-15.mcap"
        );
        let later = at + chrono::TimeDelta::minutes(1);
        assert_eq!(
            name(&new_recording(dir.path(), "demo", &later)),
            "demo 2026-12-15 15-16.mcap"
        );
    }

    #[test]
    fn notes_left_without_their_recording_keep_the_name_taken() {
        let dir = tempfile::tempdir().expect("dir");
        let at = afternoon();
        let orphan = dir.path().join("demo 2026-12-15 15-15.mcap");
        std::fs::write(SessionNotes::path_for(&orphan), "comment = \"old\"\n").expect("write");
        assert_eq!(
            name(&new_recording(dir.path(), "demo", &at)),
            "demo 2026-12-15 15-15 (2).mcap"
        );
    }

    #[test]
    fn policy_folders_say_how_many_episodes_and_never_reuse_a_folder() {
        let dir = tempfile::tempdir().expect("dir");
        let at = afternoon();
        let first = new_policy_folder(dir.path(), "demo", 30, &at);
        assert_eq!(name(&first), "demo 2026-12-15 15-15 (30 episodes)");
        std::fs::create_dir(&first).expect("mkdir");
        assert_eq!(
            name(&new_policy_folder(dir.path(), "demo", 30, &at)),
            "demo 2026-12-15 15-15 (30 episodes) (2)"
        );
        assert_eq!(
            name(&new_policy_folder(dir.path(), "demo", 1, &at)),
            "demo 2026-12-15 15-15 (1 episode)"
        );
    }

    #[test]
    fn calibrations_are_named_for_the_patient_and_never_replace_one() {
        let dir = tempfile::tempdir().expect("dir");
        let at = afternoon();
        let first = new_calibration(dir.path(), "demo", &at);
        assert_eq!(name(&first), "calibration demo 2026-12-15 15-15.json");
        std::fs::write(&first, "{}").expect("write");
        assert_eq!(
            name(&new_calibration(dir.path(), "demo", &at)),
            "calibration demo 2026-12-15 15-15 (2).json"
        );
    }
}
