//! Reading recordings back: the session info, the exact event stream that was recorded (the GUI
//! replays it as it shows a live session), metrics recomputed from the steps, the safety events,
//! CSV export; and `recover`, which turns a file cut off anywhere (a killed process, a full disk)
//! into a complete MCAP holding every whole message.
//!
//! `read` turns a complete file into a [`Recording`], `report` is what a recording tells (episodes,
//! metrics, safety events, summary), `export` its CSV, `recover` the `--recover` path,
//! `anonymise` the copy for research without the patient's name and free text, `digest` the facts
//! `stimloop review` prints and `pdf_report` lays out on paper.
//! `summary` a recording in one line of the therapy course and `index` the recordings folder as
//! those lines, cached; `twin` the patient's twin fitted to recordings (`stimloop twin`).

use std::path::{Path, PathBuf};

mod anonymise;
mod digest;
mod export;
pub mod index;
mod pdf_report;
mod read;
mod recover;
mod report;
pub mod summary;
pub mod twin;

pub use anonymise::{AnonymiseReport, anonymise, anonymised_info, anonymised_profile};
pub use digest::{Digest, LearnerLine, SafetyLine};
pub use pdf_report::{ReportWritten, report_pdf, write_report};
pub use read::{Recording, RecoveredFrom};
pub use recover::{RecoverReport, recover};
pub use report::{EpisodeReview, metrics_of_steps};

/// The MCAP magic; byte 5 is the format's major version.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

#[derive(Debug, thiserror::Error)]
pub enum ReviewError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: not an MCAP file (it does not start with the MCAP magic bytes)", .0.display())]
    NotMcap(PathBuf),
    #[error(
        "{}: MCAP major version {found:?}; this build reads version 0 (a newer StimLoop may read it)",
        path.display()
    )]
    McapVersion { path: PathBuf, found: char },
    #[error(
        "{}: the file ends without its MCAP footer: it was cut off (the recording process was killed or the disk filled); `stimloop review --recover {}` writes a complete copy with every whole message",
        .0.display(), .0.display()
    )]
    Incomplete(PathBuf),
    #[error("{}: not a StimLoop recording ({why})", path.display())]
    NotStimloop { path: PathBuf, why: String },
    #[error(
        "{}: recording format version {found}; this build reads up to {supported}: open it with a newer StimLoop",
        path.display()
    )]
    NewerFormat {
        path: PathBuf,
        found: u32,
        supported: u32,
    },
    #[error("{}: MCAP: {source}", path.display())]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{}: {why}", path.display())]
    Corrupt { path: PathBuf, why: String },
    #[error(
        "{}: exists already; a recording is never overwritten (choose another output file)",
        .0.display()
    )]
    OutputExists(PathBuf),
    #[error(
        "{}: is the recording itself; the copy must go to another file",
        .0.display()
    )]
    OutputIsInput(PathBuf),
}

fn check_magic(path: &Path, bytes: &[u8]) -> Result<(), ReviewError> {
    if bytes.len() >= MAGIC.len() && bytes.starts_with(b"\x89MCAP") && bytes[6..8] == MAGIC[6..8] {
        if bytes[5] != MAGIC[5] {
            return Err(ReviewError::McapVersion {
                path: path.to_owned(),
                found: char::from(bytes[5]),
            });
        }
        return Ok(());
    }
    Err(ReviewError::NotMcap(path.to_owned()))
}

#[cfg(test)]
mod tests;
