//! Patients: list, search, create, edit, duplicate and archive profiles. The editor works on a
//! draft; saving is atomic and only of a valid profile; leaving with unsaved edits asks first.
//!
//! `list` is the patient list and the folder's files, `editor` the profile editor, `history` its
//! saved versions, `calibration` the guided calibration's bursts and section, `calibration_rules`
//! what they may mark and apply, `course` the patient's therapy course (their recordings) and
//! `course_trends` its plots.

mod calibration;
mod calibration_rules;
mod course;
mod course_trends;
mod editor;
mod history;
mod list;

use std::path::PathBuf;

use eframe::egui::{self, Ui};

use super::app::{Command, Page, Shared};
use crate::services::profile_store::{Entry, ProfileStore};
use crate::units::Plant;
use calibration::{KeptCalibration, Running};

pub use calibration_rules::{ChannelCalibration, Tried, apply_calibration};
pub use course::{Action as CourseAction, Course};
pub use course_trends::Trends;
pub use editor::Editor;
pub use history::PROFILE_HISTORY;

pub enum Action {
    Refresh,
    Select(PathBuf),
    New(Plant),
    Duplicate,
    Archive,
    Save,
    Discard,
    /// Save this older version of the open profile again, as its newest version.
    Restore(u32),
    /// Sessions run for this patient: on to Connect.
    Use,
    /// Answer to the unsaved-changes question.
    Resolve(Resolution),
    /// Guided calibration: try one level for a second on the connected stimulator (or the
    /// simulated patient).
    Burst {
        channel: usize,
        level: u8,
    },
    MarkFirst {
        channel: usize,
        level: u8,
    },
    MarkMax {
        channel: usize,
        level: u8,
    },
    /// Re-space the channel's table between the marked levels.
    ApplyCalibration {
        channel: usize,
    },
    /// Forget the channel's bursts and marks (a stopped level stays refused until then).
    ClearCalibration {
        channel: usize,
    },
    /// The therapy course of the open patient.
    Course(CourseAction),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resolution {
    Save,
    Discard,
    Cancel,
}

/// What waits for the unsaved-changes answer.
enum Pending {
    Select(PathBuf),
    New(Plant),
    Leave(Page),
    Close,
}

pub struct PatientsPage {
    store: ProfileStore,
    pub entries: Vec<Entry>,
    pub search: String,
    pub editor: Option<Editor>,
    pending: Option<Pending>,
    page_after: Option<Page>,
    pub message: Option<String>,
    pub calibration: Vec<ChannelCalibration>,
    /// The burst under way, for the patient open in the editor.
    burst: Option<Running>,
    /// Their bursts so far, as kept on disk.
    kept: Option<KeptCalibration>,
    pub course: Course,
}

impl PatientsPage {
    pub fn new(shared: &mut Shared) -> Self {
        let mut page = Self {
            store: ProfileStore::new(shared.paths.profiles.clone()),
            entries: Vec::new(),
            search: String::new(),
            editor: None,
            pending: None,
            page_after: None,
            message: None,
            calibration: Vec::new(),
            burst: None,
            kept: None,
            course: Course::default(),
        };
        page.refresh();
        // Reopen the last patient (or the only one).
        let last = shared.settings.last_profile.clone();
        let pick = page
            .entries
            .iter()
            .find(|e| {
                e.profile
                    .as_ref()
                    .is_ok_and(|p| Some(&p.id) == last.as_ref())
            })
            .or_else(|| (page.entries.len() == 1).then(|| &page.entries[0]))
            .map(|e| e.path.clone());
        if let Some(path) = pick {
            page.open(path);
        }
        page
    }

    pub fn dirty(&self) -> bool {
        self.editor.as_ref().is_some_and(Editor::dirty)
    }

    /// True when leaving must wait for the unsaved-changes answer.
    pub fn guard_leave(&mut self, page: Page) -> bool {
        if self.dirty() {
            self.pending = Some(Pending::Leave(page));
            return true;
        }
        false
    }

    pub fn ask_before_close(&mut self) {
        self.pending = Some(Pending::Close);
    }

    pub fn take_pending_page(&mut self) -> Option<Page> {
        self.page_after.take()
    }

    pub fn apply(&mut self, action: Action, shared: &mut Shared) {
        match action {
            Action::Refresh => self.refresh(),
            Action::Select(path) if self.dirty() => self.pending = Some(Pending::Select(path)),
            Action::Select(path) => self.open(path),
            Action::New(plant) if self.dirty() => self.pending = Some(Pending::New(plant)),
            Action::New(plant) => self.new_profile(plant),
            Action::Save => {
                self.save(shared);
            }
            Action::Discard => self.discard(),
            Action::Restore(version) => self.restore(version, shared),
            Action::Duplicate => self.duplicate(),
            Action::Archive => self.archive(shared),
            Action::Use => self.use_patient(shared),
            Action::Resolve(answer) => self.resolve(answer, shared),
            Action::Burst { channel, level } => self.start_burst(channel, level, shared),
            Action::MarkFirst { channel, level } => {
                self.calibration_of(channel).first = Some(level)
            }
            Action::MarkMax { channel, level } => self.mark_max(channel, level),
            Action::ApplyCalibration { channel } => self.apply_to_table(channel),
            Action::ClearCalibration { channel } => {
                *self.calibration_of(channel) = ChannelCalibration::new()
            }
            Action::Course(a) => self.course.apply(a, shared),
        }
    }

    fn resolve(&mut self, answer: Resolution, shared: &mut Shared) {
        let Some(pending) = self.pending.take() else {
            return;
        };
        match answer {
            Resolution::Cancel => return,
            Resolution::Save => {
                if !self.save(shared) {
                    return;
                }
            }
            Resolution::Discard => self.apply(Action::Discard, shared),
        }
        match pending {
            Pending::Select(path) => self.open(path),
            Pending::New(plant) => self.new_profile(plant),
            Pending::Leave(page) => self.page_after = Some(page),
            Pending::Close => shared.ctx.send_viewport_cmd(egui::ViewportCommand::Close),
        }
    }

    /// The unsaved-changes question, when one is pending.
    pub fn modal(&mut self, ui: &mut Ui, out: &mut Vec<Command>) {
        if self.pending.is_none() {
            return;
        }
        egui::Modal::new(egui::Id::unique("unsaved")).show(ui.ctx(), |ui| {
            ui.heading("Save changes to this profile?");
            ui.label("This profile has changes that are not saved.");
            ui.horizontal(|ui| {
                for (label, answer) in [
                    ("Save and continue", Resolution::Save),
                    ("Discard and continue", Resolution::Discard),
                    ("Stay here", Resolution::Cancel),
                ] {
                    if ui.button(label).clicked() {
                        out.push(Command::Patients(Action::Resolve(answer)));
                    }
                }
            });
        });
    }

    pub fn ui(&mut self, ui: &mut Ui, shared: &Shared, out: &mut Vec<Command>) {
        egui::Panel::left("patient-list")
            .resizable(true)
            .default_size(260.0)
            .show(ui, |ui| self.list_ui(ui, out));
        egui::CentralPanel::default().show(ui, |ui| {
            // The saved id: the one the patient's recordings carry.
            let patient = self
                .editor
                .as_ref()
                .map(|e| e.saved.as_ref().unwrap_or(&e.draft).id.clone());
            let Some(patient) = patient else {
                return self.editor_ui(ui, shared, out);
            };
            ui.horizontal(|ui| {
                let course = self.course.shown;
                if ui.selectable_label(!course, "Profile").clicked() && course {
                    act(out, Action::Course(CourseAction::Hide));
                }
                if ui.selectable_label(course, "Therapy course").clicked() && !course {
                    act(out, Action::Course(CourseAction::Show));
                }
            });
            ui.separator();
            if self.course.shown {
                self.course.ui(ui, &patient, out);
            } else {
                self.editor_ui(ui, shared, out);
            }
        });
    }
}

/// Queues a page action.
fn act(out: &mut Vec<Command>, action: Action) {
    out.push(Command::Patients(action));
}
