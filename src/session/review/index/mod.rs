//! The recordings folder as the therapy course sees it: every `*.mcap` file with its
//! [`SessionSummary`], or why it could not be read (cut off, not a recording). What was read is
//! kept in a cache file in the folder ([`cache`]), keyed by file name, size and modification
//! time, so opening a folder of thousands of recordings reads only the new and changed ones.
//!
//! [`RecordingsIndex::build`] does the file work on the calling thread, reporting progress and
//! stopping when asked; the app runs it on a thread of its own (`services::recordings_index`).

mod cache;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::UNIX_EPOCH;

use serde::{Deserialize, Serialize};

use super::summary::SessionSummary;
use super::{Recording, ReviewError, recover};

pub use cache::CACHE_FILE;

/// One file of the folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IndexEntry {
    pub path: PathBuf,
    /// Size and modification time (ns since the Unix epoch) when read: a file that differs in
    /// either is read again.
    pub size: u64,
    pub modified_ns: u64,
    pub content: Content,
}

/// What a file held.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Content {
    Session(Box<SessionSummary>),
    Unreadable(Unreadable),
}

/// A file the reader refused, with its reason and, where the file got that far, whose session
/// it was.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unreadable {
    /// Cut off by a crash (no MCAP footer): `stimloop review --recover` can repair it.
    pub cut_off: bool,
    /// The reader's error, in the words `stimloop review` prints (a cut-off file's names the
    /// `--recover` command).
    pub error: String,
    /// From the session info a cut-off file's metadata still holds.
    pub patient_id: Option<String>,
    pub started_unix_ns: Option<u64>,
}

impl IndexEntry {
    pub fn file_name(&self) -> String {
        self.path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
    }

    pub fn session(&self) -> Option<&SessionSummary> {
        match &self.content {
            Content::Session(s) => Some(s),
            Content::Unreadable(_) => None,
        }
    }

    /// Whose recording it is, if that could be read.
    pub fn patient_id(&self) -> Option<&str> {
        match &self.content {
            Content::Session(s) => Some(&s.patient_id),
            Content::Unreadable(u) => u.patient_id.as_deref(),
        }
    }

    /// When it started (its modification time where the file does not say), Unix ns: the
    /// course's order.
    pub fn started_unix_ns(&self) -> u64 {
        match &self.content {
            Content::Session(s) => s.started_unix_ns,
            Content::Unreadable(u) => u.started_unix_ns.unwrap_or(self.modified_ns),
        }
    }
}

/// Where a build has got to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Progress {
    /// Recordings in the folder.
    pub files: usize,
    /// Of those, new or changed since the cache: read now.
    pub to_read: usize,
    /// Read so far.
    pub read: usize,
}

/// Every recording in a folder.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordingsIndex {
    pub folder: PathBuf,
    /// By file name.
    pub entries: Vec<IndexEntry>,
    /// Entries taken from the cache and read from their files.
    pub reused: usize,
    pub read: usize,
    /// Why the cache could not be read or written (the index is whole all the same).
    pub cache_problem: Option<String>,
    /// Why the folder could not be listed (None for a folder that does not exist yet: no
    /// recordings).
    pub folder_problem: Option<String>,
    /// The build was cancelled before every file was read.
    pub cancelled: bool,
}

impl RecordingsIndex {
    /// Lists `folder`, takes unchanged files from the cache, reads the others and writes the cache
    /// back when anything changed. `progress` is called after the listing and after each file
    /// read; `cancel` stops the reading (the files read so far are kept, in the cache too).
    pub fn build(
        folder: &Path,
        progress: &mut dyn FnMut(Progress),
        cancel: &AtomicBool,
    ) -> RecordingsIndex {
        let mut index = RecordingsIndex {
            folder: folder.to_owned(),
            ..Default::default()
        };
        let files = match list(folder) {
            Ok(files) => files,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => {
                index.folder_problem = Some(format!("{}: {e}", folder.display()));
                Vec::new()
            }
        };
        let (mut cached, problem) = cache::load(folder);
        index.cache_problem = problem;
        let mut pending = Vec::new();
        for (path, size, modified_ns) in files {
            match cached.remove(&path) {
                Some(e) if e.size == size && e.modified_ns == modified_ns => {
                    index.entries.push(IndexEntry { path, ..e });
                    index.reused += 1;
                }
                _ => pending.push((path, size, modified_ns)),
            }
        }
        let mut at = Progress {
            files: index.entries.len() + pending.len(),
            to_read: pending.len(),
            read: 0,
        };
        progress(at);
        for (path, size, modified_ns) in pending {
            if cancel.load(Ordering::Relaxed) {
                index.cancelled = true;
                break;
            }
            index.entries.push(IndexEntry {
                content: read(&path),
                path,
                size,
                modified_ns,
            });
            index.read += 1;
            at.read += 1;
            progress(at);
        }
        index.entries.sort_by(|a, b| a.path.cmp(&b.path));
        // Files gone since the last build leave `cached` non-empty: write without them.
        if (index.read > 0 || !cached.is_empty())
            && let Err(e) = cache::save(folder, &index.entries)
        {
            index.cache_problem = Some(e);
        }
        index
    }

    /// The patient's recordings (cut-off ones whose metadata names them included), newest
    /// first.
    pub fn of_patient(&self, patient_id: &str) -> Vec<&IndexEntry> {
        let mut of: Vec<&IndexEntry> = self
            .entries
            .iter()
            .filter(|e| e.patient_id() == Some(patient_id))
            .collect();
        of.sort_by(|a, b| {
            b.started_unix_ns()
                .cmp(&a.started_unix_ns())
                .then_with(|| b.path.cmp(&a.path))
        });
        of
    }

    /// Files that could not be read and do not say whose they are.
    pub fn unattributed(&self) -> impl Iterator<Item = &IndexEntry> {
        self.entries.iter().filter(|e| e.patient_id().is_none())
    }
}

/// The `*.mcap` files directly in `folder`, with size and modification time.
fn list(folder: &Path) -> std::io::Result<Vec<(PathBuf, u64, u64)>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(folder)? {
        let entry = entry?;
        let path = entry.path();
        if path.extension().is_none_or(|x| x != "mcap") {
            continue;
        }
        let Ok(meta) = entry.metadata() else { continue };
        if !meta.is_file() {
            continue;
        }
        out.push((path, meta.len(), modified_ns(&meta)));
    }
    Ok(out)
}

fn modified_ns(meta: &std::fs::Metadata) -> u64 {
    meta.modified()
        .ok()
        .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// One file's content, or why it has none.
fn read(path: &Path) -> Content {
    match Recording::open(path) {
        Ok(r) => Content::Session(Box::new(SessionSummary::of(&r))),
        Err(e) => {
            let cut_off = matches!(e, ReviewError::Incomplete(_));
            // A cut-off file still holds its metadata (written first): whose session it was.
            let info = cut_off
                .then(|| std::fs::read(path).ok())
                .flatten()
                .and_then(|bytes| recover::salvaged_info(&bytes));
            Content::Unreadable(Unreadable {
                cut_off,
                error: e.to_string(),
                patient_id: info.as_ref().map(|i| i.profile.id.clone()),
                started_unix_ns: info.as_ref().map(|i| i.started_unix_ns),
            })
        }
    }
}

#[cfg(test)]
mod tests;
