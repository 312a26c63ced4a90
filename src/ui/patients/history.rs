//! The open profile's history on the Patients page: every saved version, newest first, with its
//! time, reason and changes (old -> new), and restoring an older one as a new version.

use eframe::egui::{self, RichText, Ui};

use super::editor::Editor;
use super::{Action, act};
use crate::ui::app::Command;
use crate::ui::widgets::error_colour;

/// Label of the section's header (the tests open it by this name).
pub const PROFILE_HISTORY: &str = "Profile history";

pub(super) fn history_ui(ui: &mut Ui, editor: &Editor, out: &mut Vec<Command>) {
    let history = match &editor.history {
        Ok(history) => history,
        Err(e) => {
            ui.label(RichText::new(format!("⚠ {e}")).color(error_colour(ui)));
            return;
        }
    };
    let title = match history.versions.len() {
        0 => format!("{PROFILE_HISTORY} (none saved yet)"),
        n => format!("{PROFILE_HISTORY} ({n} versions)"),
    };
    egui::CollapsingHeader::new(title)
        .id_salt("profile-history")
        .show(ui, |ui| {
            if history.versions.is_empty() {
                ui.label("Each save is kept here, with its reason, from the next save on.");
                return;
            }
            let current = history.latest().map(|v| v.version);
            egui::ScrollArea::vertical()
                .id_salt("profile-history-versions")
                .max_height(320.0)
                .show(ui, |ui| {
                    for v in history.versions.iter().rev() {
                        ui.separator();
                        let mut title = format!("Version {} · {}", v.version, v.time_shown());
                        if Some(v.version) == current {
                            title.push_str(" · current");
                        }
                        ui.label(RichText::new(title).strong());
                        if let Some(reason) = &v.reason {
                            ui.label(format!("Reason: {reason}"));
                        }
                        if v.changes.is_empty() && v.version == 1 {
                            ui.label("The profile as first recorded.");
                        }
                        for change in &v.changes {
                            ui.label(format!("• {change}"));
                        }
                        if Some(v.version) != current {
                            let restorable =
                                !editor.dirty() && editor.saved.as_ref() != Some(&v.profile);
                            let button =
                                egui::Button::new(format!("Restore version {}", v.version));
                            let response = ui.add_enabled(restorable, button);
                            let response = match editor.dirty() {
                                true => response
                                    .on_disabled_hover_text("Save or discard the changes first."),
                                false => response
                                    .on_disabled_hover_text("This is the profile as saved now."),
                            };
                            if response.clicked() {
                                act(out, Action::Restore(v.version));
                            }
                        }
                    }
                });
        });
}
