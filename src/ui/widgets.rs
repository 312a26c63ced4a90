//! Small widgets shared by the pages: labelled fields (the label is the control's accessible
//! name), field errors next to the field, the emergency-stop button.

use eframe::egui::{self, Color32, Response, RichText, Ui};

/// A row with `label` and the control `add` makes; the label names the control for screen
/// readers (and for the tests, which find controls by label).
pub fn labelled(ui: &mut Ui, label: &str, add: impl FnOnce(&mut Ui) -> Response) -> Response {
    ui.horizontal(|ui| {
        let name = ui.label(label);
        add(ui).labelled_by(name.id)
    })
    .inner
}

pub fn text_field(ui: &mut Ui, label: &str, value: &mut String) -> Response {
    labelled(ui, label, |ui| ui.text_edit_singleline(value))
}

pub fn number_field<N: egui::emath::Numeric>(
    ui: &mut Ui,
    label: &str,
    value: &mut N,
    range: std::ops::RangeInclusive<N>,
    unit: &str,
) -> Response {
    labelled(ui, label, |ui| {
        ui.add(egui::DragValue::new(value).range(range).suffix(unit))
    })
}

/// The validation message for `field`, shown under it in red, when the profile's problem names it.
pub fn field_error(ui: &mut Ui, problem: Option<&str>, field: &str) {
    if let Some(p) = problem.filter(|p| p.starts_with(field)) {
        ui.label(RichText::new(format!("⚠ {p}")).color(error_colour(ui)));
    }
}

pub fn error_colour(ui: &Ui) -> Color32 {
    ui.visuals().error_fg_color
}

pub fn warn_text(ui: &mut Ui, text: impl Into<String>) {
    ui.label(RichText::new(text.into()).color(ui.visuals().warn_fg_color));
}

/// A button, disabled when there is a reason not to press it: the reason is its tooltip and its
/// accessible description (what a screen reader, and the tests, read).
pub fn button_unless(
    ui: &mut Ui,
    why_not: Option<&str>,
    text: impl Into<egui::WidgetText>,
) -> Response {
    let response = ui.add_enabled(why_not.is_none(), egui::Button::new(text));
    let Some(why) = why_not else {
        return response;
    };
    response
        .ctx
        .accesskit_node_builder(response.id, |node| node.set_description(why));
    response.on_disabled_hover_text(why)
}

/// Label of the emergency-stop button (the tests press it by this name).
pub const EMERGENCY_STOP: &str = "EMERGENCY STOP (space)";

/// The large red emergency-stop button.
pub fn emergency_stop_button(ui: &mut Ui) -> Response {
    let text = RichText::new(EMERGENCY_STOP)
        .size(26.0)
        .strong()
        .color(Color32::WHITE);
    ui.add_sized(
        [ui.available_width().min(420.0), 64.0],
        egui::Button::new(text).fill(Color32::from_rgb(200, 20, 20)),
    )
}
