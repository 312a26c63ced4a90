//! Review's exports of an opened session: the step CSV, the PNG plot and the PDF report, into its
//! export folder, named as its recording, with the recording's notes copied beside an export made
//! elsewhere.

use std::path::{Path, PathBuf};

use super::review::Opened;
use crate::session::view::SessionView;
use crate::task::episode::{EpisodeLog, StepRecord, write_steps_csv};

/// In the export folder, named as the recording (`session` for a session without one).
pub fn export_path(o: &Opened, extension: &str) -> PathBuf {
    let stem = o
        .path
        .as_deref()
        .and_then(Path::file_stem)
        .map_or_else(|| "session".into(), |s| s.to_string_lossy().into_owned());
    o.export_to.path().join(format!("{stem}.{extension}"))
}

/// The recording's PDF report at `to` (read again from disk, with its notes as saved); its
/// page count.
pub fn write_pdf_report(recording: &Path, to: &Path) -> Result<usize, String> {
    use crate::session::review::{Recording, write_report};
    let r = Recording::open(recording).map_err(|e| e.to_string())?;
    let notes = crate::session::notes::SessionNotes::load(recording);
    write_report(&r, &notes, to)
        .map(|w| w.pages)
        .map_err(|e| e.to_string())
}

/// ", notes beside it: ..." when the recording's notes were copied beside an export `to` made
/// elsewhere (beside the recording, the export shares its notes file), or why they were not.
pub fn notes_beside(o: &Opened, to: &Path) -> String {
    let Some(recording) = &o.path else {
        return String::new();
    };
    match crate::session::notes::SessionNotes::copy_beside(recording, to) {
        Ok(Some(notes)) if notes != crate::session::notes::SessionNotes::path_for(recording) => {
            format!("; notes beside it: {}", notes.display())
        }
        Ok(_) => String::new(),
        Err(e) => format!("; {e}"),
    }
}

/// The steps as the one step CSV (as `stimloop review --csv` writes it).
pub fn write_csv(view: &SessionView, path: &Path) -> std::io::Result<()> {
    let records: Vec<StepRecord> = view
        .records
        .iter()
        .flat_map(|(_, records)| records.iter().cloned())
        .collect();
    let rows: Vec<_> = view
        .samples
        .iter()
        .zip(&records)
        .map(|(s, r)| s.csv_row(r))
        .collect();
    write_steps_csv(path, view.channels(), &rows)
}

/// The recording's steps as one log, for the PNG report.
pub fn episode_log(view: &SessionView) -> EpisodeLog {
    let mut log = EpisodeLog::new(view.channels().to_vec());
    for (_, records) in &view.records {
        let offset = log.records.len();
        log.records.extend(records.iter().map(|r| StepRecord {
            step: offset + r.step,
            ..r.clone()
        }));
    }
    log
}
