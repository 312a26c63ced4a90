//! Review: placeholder until the recording reader lands.

use eframe::egui::Ui;

use super::app::{Command, Shared};

pub enum Action {}

pub struct ReviewPage {}

impl ReviewPage {
    pub fn new(_shared: &Shared) -> Self {
        Self {}
    }
    pub fn poll(&mut self, _shared: &mut Shared) {}
    pub fn apply(&mut self, action: Action, _shared: &mut Shared) {
        match action {}
    }
    pub fn ui(&mut self, ui: &mut Ui, _shared: &Shared, _out: &mut Vec<Command>) {
        ui.label("Review");
    }
}
