//! The patient list: the profiles folder listed and searched, opening a patient, new patients
//! from a template, duplicates, archiving, and choosing the patient sessions run for.

use std::path::PathBuf;

use eframe::egui::{self, Ui};

use super::editor::Editor;
use super::{Action, PatientsPage, act};
use crate::services::profile_store::template;
use crate::ui::app::{Command, Page, Shared};
use crate::ui::widgets::text_field;
use crate::units::Plant;

impl PatientsPage {
    pub(super) fn refresh(&mut self) {
        match self.store.list() {
            Ok(entries) => self.entries = entries,
            Err(e) => self.message = Some(format!("cannot list profiles: {e}")),
        }
    }

    pub(super) fn open(&mut self, path: PathBuf) {
        let Some(entry) = self.entries.iter().find(|e| e.path == path) else {
            return;
        };
        let profile = entry.profile.clone();
        self.forget_calibration();
        match profile {
            Ok(p) => {
                self.editor = Some(Editor::new(&self.store, path, Some(p.clone()), p));
                self.message = None;
            }
            Err(e) => {
                self.editor = None;
                self.message = Some(e);
            }
        }
    }

    pub(super) fn new_profile(&mut self, plant: Plant) {
        let id = self.store.free_id("new-patient");
        self.forget_calibration();
        let path = self.store.path_of(&id);
        self.editor = Some(Editor::new(&self.store, path, None, template(&id, plant)));
    }

    /// A copy of the open profile under a new id, opened.
    pub(super) fn duplicate(&mut self) {
        let Some(e) = &self.editor else { return };
        match self.store.duplicate(&e.draft, std::time::SystemTime::now()) {
            Ok((path, _)) => {
                self.refresh();
                self.open(path);
            }
            Err(e) => self.message = Some(e.to_string()),
        }
    }

    /// Moves the open, saved profile into the archive (never a delete).
    pub(super) fn archive(&mut self, shared: &mut Shared) {
        let Some(e) = self.editor.take_if(|e| e.saved.is_some()) else {
            return;
        };
        match self.store.archive(&e.path) {
            Ok(to) => self.message = Some(format!("archived to {}", to.display())),
            Err(err) => self.message = Some(err.to_string()),
        }
        if shared.profile.as_ref().is_some_and(|p| p.id == e.draft.id) {
            shared.profile = None;
        }
        self.refresh();
    }

    /// Sessions run for the open, saved patient: on to Connect.
    pub(super) fn use_patient(&mut self, shared: &mut Shared) {
        let Some(e) = &self.editor else { return };
        if e.dirty() || e.saved.is_none() {
            self.message = Some("save the profile first".into());
            return;
        }
        shared.profile = e.saved.clone();
        shared.settings.last_profile = Some(e.draft.id.clone());
        shared.defaults_changed = true;
        shared.page = Page::Connect;
    }

    /// The left panel: search, new patients and the list.
    pub(super) fn list_ui(&mut self, ui: &mut Ui, out: &mut Vec<Command>) {
        text_field(ui, "Search", &mut self.search);
        ui.horizontal_wrapped(|ui| {
            if ui.button("New patient").clicked() {
                act(out, Action::New(Plant::VerticalArm));
            }
            if ui.button("New (arm on table)").clicked() {
                act(out, Action::New(Plant::HorizontalArm));
            }
            if ui.button("New cyclist").clicked() {
                act(out, Action::New(Plant::Cycling));
            }
            if ui.button("Refresh list").clicked() {
                act(out, Action::Refresh);
            }
        });
        ui.separator();
        egui::ScrollArea::vertical().show(ui, |ui| {
            for entry in self.entries.iter().filter(|e| e.matches(&self.search)) {
                let open = self.editor.as_ref().is_some_and(|e| e.path == entry.path);
                let mut title = entry.title();
                if entry.profile.is_err() {
                    title.push_str(" (invalid)");
                }
                if ui.selectable_label(open, title).clicked() {
                    act(out, Action::Select(entry.path.clone()));
                }
            }
        });
    }
}
