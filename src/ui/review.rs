//! Review: placeholder until the recording reader lands.

use std::path::PathBuf;

use eframe::egui::Ui;

use super::app::{Command, Shared};
use super::session_view::SessionView;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    A,
    B,
}

pub enum Action {
    Open(Slot, PathBuf),
}

pub struct Opened {
    pub path: PathBuf,
    pub view: SessionView,
}

pub struct ReviewPage {
    pub a: Option<Opened>,
    pub message: Option<String>,
}

impl ReviewPage {
    pub fn new(_shared: &Shared) -> Self {
        Self {
            a: None,
            message: None,
        }
    }
    pub fn poll(&mut self, _shared: &mut Shared) {}
    pub fn apply(&mut self, action: Action, _shared: &mut Shared) {
        match action {
            Action::Open(_, path) => {
                self.message = Some(format!(
                    "{}: the recording reader is not in yet",
                    path.display()
                ))
            }
        }
    }
    pub fn ui(&mut self, ui: &mut Ui, _shared: &Shared, _out: &mut Vec<Command>) {
        ui.label("Review");
    }
}
