//! A profile's audit trail: every saved version of `profiles/ID.toml` in `profiles/ID.history.jsonl`
//! beside it, one JSON object per line and per version (number, time, reason, the changes from
//! the version before, and the whole profile as saved, so that any version can be restored
//! exactly). The file is only ever appended to (fsynced), never rewritten; a file that does not
//! read is reported and left alone, and no save goes ahead until it is repaired.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use serde::{Deserialize, Serialize};

use super::diff::{Change, diff};
use super::{Profile, SaveError};

/// Reason of the version a first recorded save keeps of the profile as it was before.
pub const FIRST_SEEN: &str = "the profile as it was before its first recorded change";
/// Reason of the version kept when the file on disk differs from the last recorded version.
pub const CHANGED_OUTSIDE: &str = "changed outside StimLoop (the file as found before this save)";

/// One saved version of a profile: a line of the history file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Version {
    /// 1, 2, 3, ... in the order saved.
    pub version: u32,
    /// When it was saved, UTC, RFC 3339 (`2026-12-17T14:03:05Z`).
    pub time: String,
    /// Why, as the clinician typed it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// What differs from the version before (none for version 1).
    pub changes: Vec<Change>,
    /// The profile as saved.
    pub profile: Profile,
}

impl Version {
    /// `time` as `2026-12-17 14:03:05 UTC`.
    pub fn time_shown(&self) -> String {
        format!(
            "{} UTC",
            self.time.trim_end_matches('Z').replacen('T', " ", 1)
        )
    }
}

#[derive(Debug, thiserror::Error)]
pub enum HistoryError {
    #[error(
        "{}: line {line}: {message}. The profile's history does not read: it is left as it is, \
         and the profile cannot be saved until the history is repaired or moved away",
        path.display()
    )]
    Corrupt {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// The history file of the profile at `profile_path`: `ID.toml` -> `ID.history.jsonl`.
pub fn path_of(profile_path: &Path) -> PathBuf {
    let stem = profile_path
        .file_stem()
        .unwrap_or_default()
        .to_string_lossy();
    profile_path.with_file_name(format!("{stem}.history.jsonl"))
}

/// Every recorded version of one profile, oldest first.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct History {
    pub versions: Vec<Version>,
}

impl History {
    /// The history beside the profile at `profile_path`; none yet is an empty history.
    pub fn load(profile_path: &Path) -> Result<Self, HistoryError> {
        let path = path_of(profile_path);
        match std::fs::read_to_string(&path) {
            Ok(text) => Self::parse(&path, &text),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Self::default()),
            Err(source) => Err(HistoryError::Io { path, source }),
        }
    }

    fn parse(path: &Path, text: &str) -> Result<Self, HistoryError> {
        let mut versions: Vec<Version> = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let corrupt = |message: String| HistoryError::Corrupt {
                path: path.to_owned(),
                line: i + 1,
                message,
            };
            if line.trim().is_empty() {
                continue;
            }
            let version: Version =
                serde_json::from_str(line).map_err(|e| corrupt(e.to_string()))?;
            let expected = versions.len() as u32 + 1;
            if version.version != expected {
                return Err(corrupt(format!(
                    "expected version {expected}, found version {}",
                    version.version
                )));
            }
            versions.push(version);
        }
        Ok(Self { versions })
    }

    pub fn latest(&self) -> Option<&Version> {
        self.versions.last()
    }

    pub fn version(&self, number: u32) -> Option<&Version> {
        self.versions.iter().find(|v| v.version == number)
    }

    /// The newest version equal to `profile`: the version a session with it runs (None when the
    /// profile was never recorded as it is).
    pub fn version_of(&self, profile: &Profile) -> Option<u32> {
        let found = self.versions.iter().rev().find(|v| v.profile == *profile);
        found.map(|v| v.version)
    }

    /// The versions that saving `profile` over `on_disk` adds: the file as found when the
    /// history does not hold it yet (its first save, or an edit outside StimLoop), then the
    /// profile itself unless it is what was recorded last.
    fn versions_to_add(
        &self,
        on_disk: Option<Profile>,
        profile: &Profile,
        reason: Option<&str>,
        time: &str,
    ) -> Vec<Version> {
        let mut last = self.latest().map(|v| (v.version, v.profile.clone()));
        let mut added = Vec::new();
        let mut add =
            |profile: Profile, reason: Option<&str>, last: &mut Option<(u32, Profile)>| {
                let (version, changes) = match last {
                    Some((n, before)) => (*n + 1, diff(before, &profile)),
                    None => (1, Vec::new()),
                };
                added.push(Version {
                    version,
                    time: time.to_owned(),
                    reason: reason.map(str::to_owned),
                    changes,
                    profile: profile.clone(),
                });
                *last = Some((version, profile));
            };
        if let Some(disk) = on_disk
            && last.as_ref().is_none_or(|(_, p)| *p != disk)
        {
            let why = if last.is_none() {
                FIRST_SEEN
            } else {
                CHANGED_OUTSIDE
            };
            add(disk, Some(why), &mut last);
        }
        if last.as_ref().is_none_or(|(_, p)| p != profile) {
            add(profile.clone(), reason, &mut last);
        }
        added
    }
}

/// The version of `profile` recorded beside `profile_path` (see [`History::version_of`]).
pub fn version_of(profile_path: &Path, profile: &Profile) -> Result<Option<u32>, HistoryError> {
    Ok(History::load(profile_path)?.version_of(profile))
}

/// `time` as RFC 3339 in UTC, whole seconds.
pub fn rfc3339(at: SystemTime) -> String {
    let secs = at
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64);
    chrono::DateTime::<chrono::Utc>::from_timestamp(secs, 0)
        .map(|t| t.to_rfc3339_opts(chrono::SecondsFormat::Secs, true))
        .unwrap_or_else(|| "1970-01-01T00:00:00Z".into())
}

/// Saves a valid `profile` to `path` and records it in its history; returns its version. The
/// history is read first: one that does not read refuses the save and nothing is written. The
/// new versions are appended and synced before the profile is replaced (atomically), and taken
/// off again if that fails, so the history never claims a version the file did not get.
pub fn save(
    profile: &Profile,
    path: &Path,
    reason: Option<&str>,
    time: SystemTime,
) -> Result<u32, SaveError> {
    if let Some(problem) = profile.problem() {
        return Err(SaveError::Invalid(problem));
    }
    let history = History::load(path)?;
    let on_disk = match path.exists() {
        true => Some(Profile::load(path).map_err(|e| SaveError::Unreadable(e.to_string()))?),
        false => None,
    };
    let added = history.versions_to_add(on_disk, profile, reason, &rfc3339(time));
    let Some(version) = added.last().map(|v| v.version) else {
        // Unchanged: the file already holds this version.
        return Ok(history.latest().map_or(1, |v| v.version));
    };
    let history_path = path_of(path);
    let appended = append(&history_path, &added)?;
    if let Err(e) = profile.save(path) {
        if let Err(undo) = appended.undo() {
            tracing::error!("{}: cannot take back {undo}", history_path.display());
        }
        return Err(e);
    }
    Ok(version)
}

/// Lines appended to a history file, and how to take them back.
struct Appended {
    path: PathBuf,
    length_before: u64,
}

impl Appended {
    fn undo(&self) -> std::io::Result<()> {
        let file = std::fs::OpenOptions::new().write(true).open(&self.path)?;
        file.set_len(self.length_before)?;
        file.sync_all()
    }
}

fn append(path: &Path, versions: &[Version]) -> Result<Appended, HistoryError> {
    let io = |source| HistoryError::Io {
        path: path.to_owned(),
        source,
    };
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .read(true)
        .open(path)
        .map_err(io)?;
    let length_before = file.metadata().map_err(io)?.len();
    let mut text = String::new();
    if length_before > 0 && !ends_with_newline(&mut file).map_err(io)? {
        text.push('\n');
    }
    for v in versions {
        // Plain data with string keys, finite numbers (a valid profile): cannot fail.
        text.push_str(&serde_json::to_string(v).unwrap_or_default());
        text.push('\n');
    }
    file.write_all(text.as_bytes()).map_err(io)?;
    file.sync_all().map_err(io)?;
    if length_before == 0 {
        sync_folder(path);
    }
    Ok(Appended {
        path: path.to_owned(),
        length_before,
    })
}

fn ends_with_newline(file: &mut std::fs::File) -> std::io::Result<bool> {
    use std::io::{Read, Seek, SeekFrom};
    file.seek(SeekFrom::End(-1))?;
    let mut last = [0u8];
    file.read_exact(&mut last)?;
    Ok(last[0] == b'\n')
}

/// Makes a new file's name durable (its folder's entry), best effort.
fn sync_folder(path: &Path) {
    if let Some(dir) = path.parent().and_then(|d| std::fs::File::open(d).ok()) {
        let _ = dir.sync_all();
    }
}

#[cfg(test)]
mod tests;
