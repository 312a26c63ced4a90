//! Scripted run for the README screenshots and the screenshot test (placeholder).

use std::path::PathBuf;

pub struct Script {
    pub dir: PathBuf,
}

impl Script {
    pub fn new(dir: PathBuf) -> Self {
        Self { dir }
    }
}

impl Script {
    pub fn frame_time(&mut self, _ms: f64) {}
    pub fn step(&mut self, _app: &mut super::app::StimLoopApp, _ctx: &eframe::egui::Context) {}
}
