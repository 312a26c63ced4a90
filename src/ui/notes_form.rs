//! The session notes form (Run, after a session; Review, for the opened recording): the
//! patient's comfort, the skin check, electrode changes and a comment, saved to the notes file
//! beside the recording (`session::notes`). A notes file that does not read is reported here and
//! left as it is: saving over it is refused, with the reason shown.

use std::path::{Path, PathBuf};

use eframe::egui::{self, Ui};

use super::widgets::{error_colour, labelled, text_field, warn_text};
use crate::session::notes::{Comfort, SessionNotes, SkinCheck};

/// Label of the comfort control (the tests choose by it).
pub const COMFORT: &str = "Patient's comfort (0 = intolerable, 10 = fully comfortable)";
pub const SAVE_NOTES: &str = "Save notes";

/// The notes of one recording, being edited.
#[derive(Debug, Clone)]
pub struct NotesForm {
    recording: PathBuf,
    /// What the form shows and edits.
    pub notes: SessionNotes,
    /// As on disk (loaded or last saved): the form is dirty when `notes` differs.
    saved: SessionNotes,
    /// Why the notes file does not read (it stays as it is).
    pub problem: Option<String>,
    /// The last save's outcome.
    pub message: Option<String>,
}

impl NotesForm {
    /// The form for `recording`'s notes, as they are on disk (empty when there are none).
    pub fn open(recording: &Path) -> Self {
        let (notes, problem) = match SessionNotes::load(recording) {
            Ok(notes) => (notes.unwrap_or_default(), None),
            Err(e) => (SessionNotes::default(), Some(e.to_string())),
        };
        Self {
            recording: recording.to_owned(),
            saved: notes.clone(),
            notes,
            problem,
            message: None,
        }
    }

    pub fn recording(&self) -> &Path {
        &self.recording
    }

    /// Edited since loaded or saved.
    pub fn dirty(&self) -> bool {
        self.notes != self.saved
    }

    /// Saves the notes now (stamped with the local time); the outcome is also in `message`.
    pub fn save(&mut self) -> Result<(), String> {
        let at = chrono::Local::now().fixed_offset();
        match self.notes.save_at(&self.recording, at) {
            Ok(()) => {
                self.notes.saved_at = Some(at);
                self.saved = self.notes.clone();
                self.problem = None;
                self.message = Some(format!("notes saved at {}", at.format("%H:%M")));
                Ok(())
            }
            Err(e) => {
                let why = e.to_string();
                self.message = Some(why.clone());
                Err(why)
            }
        }
    }

    /// Draws the form; true when Save was clicked. `id` keeps two forms apart (Review's slots).
    pub fn ui(&mut self, ui: &mut Ui, id: &str) -> bool {
        let file = SessionNotes::path_for(&self.recording);
        ui.label(format!(
            "Notes file: {}",
            file.file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
        ));
        if let Some(p) = &self.problem {
            ui.colored_label(error_colour(ui), format!("⚠ {p}"));
        }
        let n = &mut self.notes;
        labelled(ui, COMFORT, |ui| {
            egui::ComboBox::from_id_salt((id, "comfort"))
                .selected_text(comfort_text(n.comfort))
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut n.comfort, None, comfort_text(None));
                    for c in (0..=Comfort::MAX).filter_map(Comfort::new) {
                        ui.selectable_value(&mut n.comfort, Some(c), comfort_text(Some(c)));
                    }
                })
                .response
        });
        labelled(ui, "Skin check", |ui| {
            egui::ComboBox::from_id_salt((id, "skin"))
                .selected_text(n.skin.label())
                .show_ui(ui, |ui| {
                    for s in SkinCheck::ALL {
                        ui.selectable_value(&mut n.skin, s, s.label());
                    }
                })
                .response
        });
        text_field(ui, "Skin: where, how much", &mut n.skin_detail);
        text_field(ui, "Electrode changes", &mut n.electrode_changes);
        labelled(ui, "Comment", |ui| {
            ui.add(
                egui::TextEdit::multiline(&mut n.comment)
                    .desired_rows(3)
                    .desired_width(420.0),
            )
        });
        if n.skin == SkinCheck::BlisterOrBurn {
            warn_text(
                ui,
                "A blister or burn is an adverse event: report it as your clinic requires.",
            );
        }
        let mut save = false;
        ui.horizontal(|ui| {
            save = ui.button(SAVE_NOTES).clicked();
            if let Some(m) = &self.message {
                ui.label(m.as_str());
            } else if self.dirty() {
                warn_text(ui, "unsaved changes");
            } else if let Some(at) = self.notes.saved_at {
                ui.label(format!("saved {}", at.format("%Y-%m-%d %H:%M")));
            }
        });
        if self.dirty()
            && self
                .message
                .as_deref()
                .is_some_and(|m| m.starts_with("notes saved"))
        {
            self.message = None; // edited after saving: "unsaved changes" again
        }
        save
    }
}

fn comfort_text(c: Option<Comfort>) -> String {
    match c {
        None => "not asked".into(),
        Some(c) => format!("{} of {}", c.get(), Comfort::MAX),
    }
}
