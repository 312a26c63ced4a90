//! "Anonymise for research..." on the Review page: an output path (by default beside the
//! recording, `X anonymised.mcap`) and the copy without the patient's name and free text
//! (`session::review::anonymise`), written on a thread of its own.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, channel};

use eframe::egui::{self, Ui};

use super::file_dialog::{PathField, Pick};

pub const ANONYMISE: &str = "Anonymise for research...";
pub const OUTPUT: &str = "Anonymised copy";
pub const WRITE: &str = "Write anonymised copy";

/// The panel of one opened recording.
#[derive(Default)]
pub struct AnonymisePanel {
    /// The output path field; None while the panel is closed.
    pub out: Option<PathField>,
    running: Option<Receiver<Result<String, String>>>,
    pub message: Option<String>,
}

/// `X.mcap` -> `X anonymised.mcap`, beside it.
pub fn default_output(recording: &Path) -> PathBuf {
    let stem = recording
        .file_stem()
        .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
    recording.with_file_name(format!("{stem} anonymised.mcap"))
}

impl AnonymisePanel {
    pub fn running(&self) -> bool {
        self.running.is_some()
    }

    /// Picks up the finished copy's outcome.
    pub fn poll(&mut self) {
        if let Some(rx) = &self.running {
            match rx.try_recv() {
                Ok(r) => {
                    self.message = Some(r.unwrap_or_else(|e| e));
                    self.running = None;
                }
                Err(std::sync::mpsc::TryRecvError::Empty) => {}
                Err(_) => self.running = None,
            }
        }
    }

    /// Writes the copy of `recording` to the path in the field, on a thread; `wake` repaints.
    pub fn start(&mut self, recording: &Path, wake: impl FnOnce() + Send + 'static) {
        let Some(out) = self.out.as_ref().map(PathField::path) else {
            return;
        };
        if out.as_os_str().is_empty() || self.running() {
            return;
        }
        let input = recording.to_owned();
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            let r = crate::session::review::anonymise(&input, &out)
                .map(|r| {
                    format!(
                        "wrote {} ({} messages as recorded; removed: {})",
                        r.out.display(),
                        r.messages,
                        r.removed
                    )
                })
                .map_err(|e| e.to_string());
            let _ = tx.send(r);
            wake();
        });
        self.message = None;
        self.running = Some(rx);
    }

    /// Draws the button or the open panel (`native`: desktop dialogs exist); true when the copy
    /// should be written.
    pub fn ui(&mut self, ui: &mut Ui, recording: &Path, native: bool) -> bool {
        let (mut write, mut cancel) = (false, false);
        match &mut self.out {
            None => {
                if ui.button(ANONYMISE).clicked() {
                    let default = default_output(recording).display().to_string();
                    let pick = Pick::Save {
                        what: "MCAP recording",
                        extensions: &["mcap"],
                    };
                    self.out = Some(PathField::new(OUTPUT, pick, default));
                    self.message = None;
                }
            }
            Some(field) => {
                ui.label(
                    "A copy without the patient's name, the profile's notes and the electrode \
                     placement, for sharing with researchers. Everything else stays as recorded \
                     (the pseudonymous id, dates and times included); the session notes are \
                     not copied.",
                );
                let start = field.path();
                field.ui(ui, native, &start);
                ui.horizontal(|ui| {
                    write = ui
                        .add_enabled(self.running.is_none(), egui::Button::new(WRITE))
                        .clicked();
                    cancel = ui.button("Cancel").clicked();
                    if self.running.is_some() {
                        ui.spinner();
                    }
                });
            }
        }
        if cancel {
            self.out = None;
        }
        if let Some(m) = &self.message {
            ui.label(m.as_str());
        }
        write
    }
}
