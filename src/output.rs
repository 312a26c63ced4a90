//! Writing files a user keeps, never half-written: the content goes into a temporary file in the
//! destination's folder (so the final rename stays on one file system), is synced, and only then
//! takes the destination's name. An error or a crash before that leaves the destination as it
//! was; the temporary file is removed when a [`PendingFile`] is dropped uncommitted.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A file being written; it takes its name only at [`replace`](Self::replace) or
/// [`create_new`](Self::create_new).
pub struct PendingFile {
    temp: tempfile::NamedTempFile,
    path: PathBuf,
}

impl PendingFile {
    /// A temporary file beside `path` (hidden: `.NAME.XXXXXX.tmp`).
    pub fn beside(path: &Path) -> std::io::Result<Self> {
        let folder = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let name = path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        let temp = tempfile::Builder::new()
            .prefix(&format!(".{name}."))
            .suffix(".tmp")
            .tempfile_in(folder)?;
        Ok(Self {
            temp,
            path: path.to_owned(),
        })
    }

    /// The temporary file, to write into.
    pub fn file(&mut self) -> &mut File {
        self.temp.as_file_mut()
    }

    /// Where the content is until it is committed (to read it back before committing).
    pub fn temp_path(&self) -> &Path {
        self.temp.path()
    }

    /// Syncs the content and renames it over the destination (an existing file is replaced in
    /// one step: readers see the old or the new content, never a mix).
    pub fn replace(mut self) -> std::io::Result<()> {
        self.temp.as_file_mut().flush()?;
        self.temp.as_file().sync_all()?;
        self.temp.persist(&self.path).map_err(|e| e.error)?;
        Ok(())
    }

    /// Syncs the content and gives it the destination's name only if no file has it: an existing
    /// file is never replaced (error kind `AlreadyExists`), even one created meanwhile.
    pub fn create_new(mut self) -> std::io::Result<()> {
        self.temp.as_file_mut().flush()?;
        self.temp.as_file().sync_all()?;
        self.temp
            .persist_noclobber(&self.path)
            .map_err(|e| e.error)?;
        Ok(())
    }
}

/// Writes `bytes` to `path` atomically, replacing what was there.
pub fn replace(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut pending = PendingFile::beside(path)?;
    pending.file().write_all(bytes)?;
    pending.replace()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .expect("dir")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn replace_swaps_the_content_and_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("a.toml");
        std::fs::write(&path, "old").expect("write");
        replace(&path, b"new").expect("replace");
        assert_eq!(std::fs::read_to_string(&path).expect("read"), "new");
        assert_eq!(names(dir.path()), ["a.toml"]);
    }

    #[test]
    fn create_new_never_replaces_and_an_uncommitted_file_leaves_nothing() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("out.mcap");
        std::fs::write(&path, "keep").expect("write");
        let mut pending = PendingFile::beside(&path).expect("temp");
        pending.file().write_all(b"other").expect("write");
        let e = pending.create_new().expect_err("exists");
        assert_eq!(e.kind(), std::io::ErrorKind::AlreadyExists);
        assert_eq!(std::fs::read_to_string(&path).expect("read"), "keep");
        assert_eq!(names(dir.path()), ["out.mcap"], "temporary file removed");

        let fresh = dir.path().join("fresh.mcap");
        let mut pending = PendingFile::beside(&fresh).expect("temp");
        pending.file().write_all(b"half").expect("write");
        assert!(
            names(dir.path()).len() == 2,
            "the temporary file exists meanwhile"
        );
        drop(pending); // an error before committing
        assert_eq!(names(dir.path()), ["out.mcap"]);
    }
}
