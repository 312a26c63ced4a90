//! The index's cache file, `.stimloop-index.json` in the recordings folder: each file's name,
//! size, modification time and what was read from it. Written to a temporary file and renamed
//! over the old one, so a crash leaves the old cache or the new one, never half of one. A cache
//! of another version or build, or one that does not parse, is ignored (every file is read again).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Content, IndexEntry};

/// The cache's name in the recordings folder.
pub const CACHE_FILE: &str = ".stimloop-index.json";

/// Raised when what is cached changes meaning
/// ([`SessionSummary`](crate::session::review::summary::SessionSummary)'s
/// fields or how they are computed).
const CACHE_VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
struct CacheFile {
    version: u32,
    /// The build that wrote it: another build may compute a figure differently.
    software_version: String,
    entries: Vec<CachedEntry>,
}

#[derive(Serialize, Deserialize)]
struct CachedEntry {
    /// The file's name in the folder (the folder may move).
    file: String,
    size: u64,
    modified_ns: u64,
    content: Content,
}

/// The cached entries by path, and why there are none when the cache could not be used.
pub(super) fn load(folder: &Path) -> (HashMap<PathBuf, IndexEntry>, Option<String>) {
    let path = folder.join(CACHE_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return (HashMap::new(), None),
        Err(e) => return (HashMap::new(), Some(format!("{}: {e}", path.display()))),
    };
    let cache: CacheFile = match serde_json::from_str(&text) {
        Ok(c) => c,
        Err(e) => {
            let why = format!("{}: {e}; every recording is read again", path.display());
            return (HashMap::new(), Some(why));
        }
    };
    if cache.version != CACHE_VERSION || cache.software_version != env!("CARGO_PKG_VERSION") {
        return (HashMap::new(), None);
    }
    let entries = cache
        .entries
        .into_iter()
        .map(|e| {
            let path = folder.join(&e.file);
            let entry = IndexEntry {
                path: path.clone(),
                size: e.size,
                modified_ns: e.modified_ns,
                content: e.content,
            };
            (path, entry)
        })
        .collect();
    (entries, None)
}

/// Writes the cache of `entries` (atomically: a temporary file renamed over the old cache).
pub(super) fn save(folder: &Path, entries: &[IndexEntry]) -> Result<(), String> {
    let cache = CacheFile {
        version: CACHE_VERSION,
        software_version: env!("CARGO_PKG_VERSION").into(),
        entries: entries
            .iter()
            .map(|e| CachedEntry {
                file: e.file_name(),
                size: e.size,
                modified_ns: e.modified_ns,
                content: e.content.clone(),
            })
            .collect(),
    };
    let path = folder.join(CACHE_FILE);
    let temporary = folder.join(format!("{CACHE_FILE}.tmp"));
    let fail = |e: &dyn std::fmt::Display| format!("cannot write {}: {e}", path.display());
    let json = serde_json::to_vec(&cache).map_err(|e| fail(&e))?;
    std::fs::write(&temporary, json).map_err(|e| fail(&e))?;
    std::fs::rename(&temporary, &path).map_err(|e| fail(&e))
}
