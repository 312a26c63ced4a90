//! The clinician's desktop app (eframe + egui_plot): Patients, Connect, Prepare, Run, Review.
//!
//! The UI thread only draws and sends messages: the session, the learner, connection checks and
//! file loading run on their own threads (the non-drawing work lives in `crate::services`),
//! report through channels and wake the UI with `request_repaint`. User actions become `app::Command`s applied after the UI pass. Nothing
//! outside `ui/` imports egui.
pub mod anonymise_panel;
pub mod app;
pub mod connect;
pub mod file_dialog;
pub mod notes_form;
pub mod patients;
pub mod plots;
pub mod prepare;
pub mod review;
pub mod review_exports;
pub mod run;
pub mod screenshots;
pub mod settings;
pub mod widgets;

pub use app::{AppPaths, StimLoopApp};

/// Opens the app window; returns when it is closed.
pub fn run_native(
    paths: AppPaths,
    script: Option<screenshots::Script>,
) -> Result<(), eframe::Error> {
    let options = eframe::NativeOptions {
        viewport: eframe::egui::ViewportBuilder::default()
            .with_title("StimLoop")
            .with_inner_size([1280.0, 860.0])
            .with_min_inner_size([900.0, 600.0]),
        renderer: eframe::Renderer::Glow,
        ..Default::default()
    };
    eframe::run_native(
        "StimLoop",
        options,
        Box::new(move |cc| {
            let mut app = StimLoopApp::new(cc, paths);
            app.script = script;
            Ok(Box::new(app))
        }),
    )
}
