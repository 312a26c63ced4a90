//! The clinician's notes on a session: a comment, the patient's comfort, the skin check and
//! electrode changes. They live in a TOML file beside the recording (`X.mcap` ->
//! `X.notes.toml`), so the recording stays exactly as it was recorded; the format is in the
//! README ("Session notes").
//!
//! A notes file that does not read is reported and never replaced or deleted: [`SessionNotes::save`]
//! refuses to write over it, so what a person wrote there is not lost to a bug or a newer version.

use std::path::{Path, PathBuf};

use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};

/// Layout version of the notes file; a file with a newer one is refused (and left alone).
pub const NOTES_FORMAT_VERSION: u32 = 1;

/// The patient's comfort during the session, 0 (intolerable) to 10 (fully comfortable).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub struct Comfort(u8);

impl Comfort {
    pub const MAX: u8 = 10;

    pub fn new(value: u8) -> Option<Comfort> {
        (value <= Self::MAX).then_some(Comfort(value))
    }

    pub fn get(self) -> u8 {
        self.0
    }
}

impl TryFrom<u8> for Comfort {
    type Error = String;

    fn try_from(value: u8) -> Result<Self, Self::Error> {
        Comfort::new(value).ok_or_else(|| format!("comfort: must be 0..10, got {value}"))
    }
}

impl From<Comfort> for u8 {
    fn from(c: Comfort) -> u8 {
        c.0
    }
}

/// The skin under the electrodes, looked at after the session.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SkinCheck {
    #[default]
    NotChecked,
    /// Intact, no redness.
    Ok,
    /// Redness under an electrode (say where and whether it faded in the detail).
    Redness,
    /// A blister or burn: an adverse event.
    BlisterOrBurn,
    /// Anything else (in the detail).
    Other,
}

impl SkinCheck {
    pub const ALL: [SkinCheck; 5] = [
        SkinCheck::NotChecked,
        SkinCheck::Ok,
        SkinCheck::Redness,
        SkinCheck::BlisterOrBurn,
        SkinCheck::Other,
    ];

    /// The wording shown to people (the app, `stimloop review`, reports).
    pub fn label(self) -> &'static str {
        match self {
            SkinCheck::NotChecked => "not checked",
            SkinCheck::Ok => "intact, no redness",
            SkinCheck::Redness => "redness",
            SkinCheck::BlisterOrBurn => "blister or burn",
            SkinCheck::Other => "other",
        }
    }
}

/// The notes on one session. Every field may be empty.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SessionNotes {
    /// When the notes were last saved (local time with its offset; written by `save`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub saved_at: Option<DateTime<FixedOffset>>,
    /// None: not asked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub comfort: Option<Comfort>,
    pub skin: SkinCheck,
    /// Where, how much, whether it faded (free text).
    pub skin_detail: String,
    /// Electrodes moved, replaced or re-wetted (free text).
    pub electrode_changes: String,
    /// The clinician's comment (free text, several lines).
    pub comment: String,
}

#[derive(Debug, thiserror::Error)]
pub enum NotesError {
    #[error("{}: cannot read the notes: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: the notes do not read ({why}); the file is left as it is", path.display())]
    Invalid { path: PathBuf, why: String },
    #[error(
        "{}: not saved: the notes file there does not read ({why}) and is never overwritten; \
         move or fix it, then save again",
        path.display()
    )]
    WouldOverwriteUnreadable { path: PathBuf, why: String },
    #[error(
        "{}: not saved: there is no recording {} for these notes",
        path.display(),
        recording.display()
    )]
    NoRecording { path: PathBuf, recording: PathBuf },
    #[error(
        "{}: not written: a different notes file is there already (never overwritten)",
        .0.display()
    )]
    ExportExists(PathBuf),
    #[error("{}: cannot write the notes: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl SessionNotes {
    /// The notes file of `recording`: `X.mcap` -> `X.notes.toml`, in the same folder.
    pub fn path_for(recording: &Path) -> PathBuf {
        recording.with_extension("notes.toml")
    }

    /// The notes of `recording`: None when it has no notes file; an error for a file that does
    /// not read (which stays as it is).
    pub fn load(recording: &Path) -> Result<Option<SessionNotes>, NotesError> {
        let path = Self::path_for(recording);
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(NotesError::Read { path, source }),
        };
        Self::from_toml(&text)
            .map(Some)
            .map_err(|why| NotesError::Invalid { path, why })
    }

    /// Parses a notes file's text; the error says what is wrong.
    pub fn from_toml(text: &str) -> Result<SessionNotes, String> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        match table.remove("format_version") {
            None => {} // written by hand: the first layout
            Some(toml::Value::Integer(v)) if v == i64::from(NOTES_FORMAT_VERSION) => {}
            Some(toml::Value::Integer(v)) if v > i64::from(NOTES_FORMAT_VERSION) => {
                return Err(format!(
                    "format_version {v}: written by a newer StimLoop (this one reads {NOTES_FORMAT_VERSION})"
                ));
            }
            Some(v) => {
                return Err(format!(
                    "format_version: expected {NOTES_FORMAT_VERSION}, got {v}"
                ));
            }
        }
        toml::Value::Table(table)
            .try_into::<SessionNotes>()
            .map_err(|e| e.to_string().trim().to_owned())
    }

    /// The file's text: a comment line, the format version, then the fields.
    pub fn to_toml(&self) -> String {
        let fields = toml::to_string_pretty(self).unwrap_or_else(|e| {
            // Every field is a string, a number, an enum or a date: unreachable.
            format!("# could not write the notes: {e}\n")
        });
        format!(
            "# StimLoop session notes for the recording of the same name beside this file.\n\
             format_version = {NOTES_FORMAT_VERSION}\n{fields}"
        )
    }

    /// Saves the notes beside `recording`, stamped with the current local time.
    pub fn save(&self, recording: &Path) -> Result<(), NotesError> {
        self.save_at(recording, chrono::Local::now().fixed_offset())
    }

    /// Saves the notes beside `recording` with `saved_at` = `at`: atomically (a temporary file
    /// renamed over the old notes), and never over a notes file that does not read.
    pub fn save_at(&self, recording: &Path, at: DateTime<FixedOffset>) -> Result<(), NotesError> {
        let path = Self::path_for(recording);
        if !recording.is_file() {
            return Err(NotesError::NoRecording {
                path,
                recording: recording.to_owned(),
            });
        }
        match Self::load(recording) {
            Ok(_) => {}
            Err(NotesError::Invalid { path, why }) => {
                return Err(NotesError::WouldOverwriteUnreadable { path, why });
            }
            Err(e) => return Err(e),
        }
        let stamped = SessionNotes {
            saved_at: Some(at),
            ..self.clone()
        };
        crate::output::replace(&path, stamped.to_toml().as_bytes())
            .map_err(|source| NotesError::Write { path, source })
    }

    /// Copies the notes of `recording`, byte for byte, beside an export of it (`OUT.csv` ->
    /// `OUT.notes.toml`), so the export carries them. Returns where they are, or None when the
    /// recording has no notes. Nothing to do when the export sits beside the recording (the same
    /// notes file) or the same notes are there; a different file there is never overwritten. A
    /// notes file that does not read is copied too (it is the clinician's text), but first
    /// reported by [`load`](Self::load) wherever the notes are shown.
    pub fn copy_beside(recording: &Path, export: &Path) -> Result<Option<PathBuf>, NotesError> {
        let from = Self::path_for(recording);
        let to = Self::path_for(export);
        let bytes = match std::fs::read(&from) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(NotesError::Read { path: from, source }),
        };
        if to == from {
            return Ok(Some(to));
        }
        match std::fs::read(&to) {
            Ok(there) if there == bytes => return Ok(Some(to)),
            Ok(_) => return Err(NotesError::ExportExists(to)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(NotesError::Read { path: to, source }),
        }
        let write = |source| NotesError::Write {
            path: to.clone(),
            source,
        };
        let mut pending = crate::output::PendingFile::beside(&to).map_err(write)?;
        std::io::Write::write_all(pending.file(), &bytes).map_err(write)?;
        pending.create_new().map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                NotesError::ExportExists(to.clone())
            } else {
                write(e)
            }
        })?;
        Ok(Some(to))
    }

    /// Nothing written in them (a new, untouched form).
    pub fn is_empty(&self) -> bool {
        SessionNotes {
            saved_at: None,
            ..self.clone()
        } == SessionNotes::default()
    }

    /// The notes as `label: value` lines, empty fields left out (summaries and reports).
    pub fn lines(&self) -> Vec<(&'static str, String)> {
        let mut lines = Vec::new();
        if let Some(c) = self.comfort {
            lines.push(("comfort", format!("{} of {}", c.get(), Comfort::MAX)));
        }
        if self.skin != SkinCheck::NotChecked || !self.skin_detail.is_empty() {
            let detail = if self.skin_detail.is_empty() {
                String::new()
            } else {
                format!(": {}", self.skin_detail)
            };
            lines.push(("skin", format!("{}{detail}", self.skin.label())));
        }
        if !self.electrode_changes.is_empty() {
            lines.push(("electrodes", self.electrode_changes.clone()));
        }
        if !self.comment.is_empty() {
            lines.push(("comment", self.comment.clone()));
        }
        if let Some(at) = self.saved_at {
            lines.push(("saved", at.format("%Y-%m-%d %H:%M %:z").to_string()));
        }
        lines
    }
}

#[cfg(test)]
mod tests;
