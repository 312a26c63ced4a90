//! Run: placeholder until the session runner lands.

use eframe::egui::Ui;

use super::app::{Command, Shared};
use super::review::ReviewPage;

pub enum Action {}

#[derive(Default)]
pub struct RunPage {}

impl RunPage {
    pub fn session_live(&self) -> bool {
        false
    }
    pub fn emergency_stop(&mut self) {}
    pub fn poll(&mut self, _shared: &mut Shared) {}
    pub fn apply(&mut self, action: Action, _shared: &mut Shared, _review: &mut ReviewPage) {
        match action {}
    }
    pub fn ui(&mut self, ui: &mut Ui, _shared: &Shared, _out: &mut Vec<Command>) {
        ui.label("Run");
    }
    pub fn shutdown(&mut self) {}
}
