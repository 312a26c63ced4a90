//! The profile editor: the draft of the patient open on the page, its fields, limits and
//! intensity tables with the validation messages beside them, and saving it.

use std::path::PathBuf;

use eframe::egui::{self, RichText, Ui};

use std::time::SystemTime;

use super::calibration::{Channel, calibration_ui};
use super::calibration_rules::ChannelCalibration;
use super::history::history_ui;
use super::{Action, PatientsPage, act};
use crate::profile::history::History;
use crate::profile::{self, Profile, Resolution};
use crate::services::profile_store::ProfileStore;
use crate::ui::app::{Command, Shared};
use crate::ui::connect::Connection;
use crate::ui::widgets::{field_error, labelled, number_field, text_field, warn_text};
use crate::units::ControllerKind;

/// The profile being edited.
pub struct Editor {
    pub path: PathBuf,
    /// As saved (None: new, not saved yet).
    pub saved: Option<Profile>,
    pub draft: Profile,
    /// Why the clinician changes it (the history keeps it with the next save).
    pub reason: String,
    /// The saved versions (an error when the history file does not read).
    pub history: Result<History, String>,
}

impl Editor {
    /// The profile at `path` (`saved`: as on disk, None for a new one) with its history.
    pub fn new(
        store: &ProfileStore,
        path: PathBuf,
        saved: Option<Profile>,
        draft: Profile,
    ) -> Self {
        let history = match saved {
            Some(_) => store.history(&path),
            None => Ok(History::default()),
        };
        Self {
            path,
            saved,
            draft,
            reason: String::new(),
            history,
        }
    }

    pub fn dirty(&self) -> bool {
        self.saved.as_ref() != Some(&self.draft)
    }
}

impl PatientsPage {
    /// Saves the draft with its reason, recording a new version in the profile's history; the
    /// file is named after the id (a renamed id moves the file and its history).
    pub(super) fn save(&mut self, shared: &mut Shared) -> bool {
        let Some(editor) = &mut self.editor else {
            return false;
        };
        if let Some(problem) = editor.draft.problem() {
            self.message = Some(format!("not saved: {problem}"));
            return false;
        }
        let from = editor.saved.is_some().then_some(editor.path.as_path());
        let saved = self
            .store
            .save(&editor.draft, from, &editor.reason, SystemTime::now());
        let (path, version) = match saved {
            Ok(saved) => saved,
            Err(e) => {
                self.message = Some(e.to_string());
                return false;
            }
        };
        editor.path = path.clone();
        editor.saved = Some(editor.draft.clone());
        editor.reason.clear();
        editor.history = self.store.history(&path);
        if shared
            .profile
            .as_ref()
            .is_some_and(|p| p.id == editor.draft.id)
        {
            shared.profile = Some(editor.draft.clone());
        }
        self.message = Some(format!("saved {} (version {version})", path.display()));
        self.refresh();
        true
    }

    /// Saves an older version again as the newest, through the same checks as any save.
    pub(super) fn restore(&mut self, version: u32, shared: &mut Shared) {
        let Some(editor) = &mut self.editor else {
            return;
        };
        if editor.dirty() {
            self.message = Some("save or discard the changes first, then restore".into());
            return;
        }
        let Some(old) = editor
            .history
            .as_ref()
            .ok()
            .and_then(|h| h.version(version))
        else {
            return;
        };
        editor.draft = old.profile.clone();
        let typed = editor.reason.trim();
        editor.reason = match typed.is_empty() {
            true => format!("restored version {version}"),
            false => format!("restored version {version}: {typed}"),
        };
        self.save(shared);
    }

    /// Back to the saved profile; a new one not saved yet is dropped.
    pub(super) fn discard(&mut self) {
        if let Some(e) = &mut self.editor {
            match &e.saved {
                Some(saved) => e.draft = saved.clone(),
                None => self.editor = None,
            }
        }
    }

    /// The central panel: the open profile's actions, its state and the editor.
    pub(super) fn editor_ui(&mut self, ui: &mut Ui, shared: &Shared, out: &mut Vec<Command>) {
        if let Some(m) = &self.message {
            ui.label(m.as_str());
        }
        let Some(editor) = &mut self.editor else {
            ui.label("Choose a patient on the left, or create one.");
            return;
        };
        let problem = editor.draft.problem();
        let history_reads = editor.history.is_ok();
        ui.horizontal(|ui| {
            let can_save = editor.dirty() && problem.is_none() && history_reads;
            if ui
                .add_enabled(can_save, egui::Button::new("Save"))
                .clicked()
            {
                act(out, Action::Save);
            }
            if ui
                .add_enabled(editor.dirty(), egui::Button::new("Discard changes"))
                .clicked()
            {
                act(out, Action::Discard);
            }
            if ui.button("Duplicate").clicked() {
                act(out, Action::Duplicate);
            }
            if ui
                .add_enabled(editor.saved.is_some(), egui::Button::new("Archive"))
                .clicked()
            {
                act(out, Action::Archive);
            }
            let ready = !editor.dirty() && editor.saved.is_some();
            if ui
                .add_enabled(
                    ready,
                    egui::Button::new(RichText::new("Use this patient ▶").strong()),
                )
                .clicked()
            {
                act(out, Action::Use);
            }
        });
        text_field(ui, "Reason for the change (optional)", &mut editor.reason);
        match (&problem, &editor.history) {
            (Some(p), _) => warn_text(ui, format!("Cannot be saved: {p}")),
            (None, Err(e)) => warn_text(ui, format!("Cannot be saved: {e}")),
            (None, Ok(_)) if editor.dirty() => warn_text(ui, "Unsaved changes"),
            (None, Ok(_)) => {
                ui.label("Saved");
            }
        }
        history_ui(ui, editor, out);
        ui.separator();
        let target = match &shared.connection {
            Some(c @ Connection::Hardware { .. }) => format!("Bursts go to the {c}."),
            _ => "Bursts go to the simulated patient (connect a stimulator on the Connect \
                  page to calibrate on it)."
                .to_owned(),
        };
        let running = self.burst.as_ref().map(|r| (r.channel, r.level));
        let calibration = &mut self.calibration;
        // Each channel's calibration sits above the table it re-spaces.
        let mut calibrate = |ui: &mut Ui, channel: &Channel| {
            let c = channel.index;
            if calibration.len() <= c {
                calibration.resize(c + 1, ChannelCalibration::new());
            }
            calibration_ui(ui, channel, &mut calibration[c], &target, running, out);
        };
        egui::ScrollArea::vertical().show(ui, |ui| {
            edit_profile(ui, &mut editor.draft, problem.as_deref(), &mut calibrate);
        });
    }
}

fn edit_profile(
    ui: &mut Ui,
    p: &mut Profile,
    problem: Option<&str>,
    calibrate: &mut dyn FnMut(&mut Ui, &Channel),
) {
    ui.heading("Patient");
    text_field(ui, "Pseudonymous id", &mut p.id);
    field_error(ui, problem, "id");
    text_field(ui, "Name", &mut p.name);
    labelled(ui, "Notes", |ui| ui.text_edit_multiline(&mut p.notes));
    ui.label(format!("Task: {}", p.plant));
    field_error(ui, problem, "channels:");
    number_field(
        ui,
        "Stimulation frequency",
        &mut p.frequency_hz,
        profile::FREQUENCY_HZ,
        " Hz",
    );
    field_error(ui, problem, "frequency_hz");
    ui.horizontal(|ui| {
        ui.label("Between levels:");
        ui.radio_value(&mut p.resolution, Resolution::Levels, "Nearest level");
        ui.radio_value(
            &mut p.resolution,
            Resolution::PulseWidth,
            "Lower level's current, pulse width in 1 us steps",
        )
        .on_hover_text(
            "The charge follows the controller's output between two adjacent levels of the \
             table, never outside them; the gate checks every pulse against the two levels.",
        );
    });

    ui.heading("Session defaults");
    let c = &mut p.controller;
    ui.horizontal(|ui| {
        ui.label("Controller:");
        ui.radio_value(&mut c.kind, ControllerKind::Pid, "PID");
        ui.radio_value(&mut c.kind, ControllerKind::Rl, "Learning policy");
    });
    let mut policy = c
        .policy
        .as_ref()
        .map_or(String::new(), |p| p.display().to_string());
    if text_field(ui, "Policy folder", &mut policy).changed() {
        c.policy = (!policy.trim().is_empty()).then(|| PathBuf::from(policy.trim()));
    }
    field_error(ui, problem, "controller.policy");
    number_field(ui, "Episodes per session", &mut c.episodes, 1..=50, "");
    field_error(ui, problem, "controller.episodes");
    number_field(ui, "Episode length", &mut c.episode_s, 1.0..=3600.0, " s");
    number_field(
        ui,
        "Rest between episodes",
        &mut c.rest_s,
        0.0..=3600.0,
        " s",
    );
    ui.checkbox(&mut c.fine_tune, "Fine-tune the policy between episodes");

    ui.heading("Safety limits");
    let l = &mut p.limits;
    number_field(ui, "Max level", &mut l.max_level, profile::MAX_LEVEL, "");
    field_error(ui, problem, "limits.max_level");
    number_field(ui, "Max current", &mut l.max_current_ma, 0..=126, " mA");
    field_error(ui, problem, "limits.max_current_ma");
    number_field(
        ui,
        "Max pulse width",
        &mut l.max_pulse_width_us,
        0..=500,
        " us",
    );
    field_error(ui, problem, "limits.max_pulse_width_us");
    number_field(
        ui,
        "Max level rise per step",
        &mut l.max_rise_per_step,
        profile::MAX_RISE_PER_STEP,
        "",
    );
    field_error(ui, problem, "limits.max_rise_per_step");
    joint_limits(ui, l, problem);
    number_field(
        ui,
        "Max continuous stimulation",
        &mut l.max_continuous_stimulation_s,
        profile::MAX_CONTINUOUS_STIMULATION_S,
        " s",
    );
    field_error(ui, problem, "limits.max_continuous_stimulation_s");
    number_field(
        ui,
        "Sensor timeout",
        &mut l.sensor_timeout_ms,
        profile::SENSOR_TIMEOUT_MS,
        " ms",
    );
    field_error(ui, problem, "limits.sensor_timeout_ms");
    number_field(
        ui,
        "Max time at max level",
        &mut l.max_saturated_s,
        profile::MAX_SATURATED_S,
        " s",
    );
    field_error(ui, problem, "limits.max_saturated_s");

    let max_level = p.limits.max_level;
    for (c, channel) in p.channels.iter_mut().enumerate() {
        let at = format!("channels[{c}]");
        egui::CollapsingHeader::new(format!("Channel {} — {:?}", c + 1, channel.group))
            .default_open(c == 0)
            .show(ui, |ui| {
                number_field(
                    ui,
                    &format!("Channel {} stimulator output", c + 1),
                    &mut channel.stimulator_channel,
                    1..=8,
                    "",
                );
                field_error(ui, problem, &format!("{at}.stimulator_channel"));
                text_field(
                    ui,
                    &format!("Channel {} electrode placement", c + 1),
                    &mut channel.electrodes,
                );
                let table = Channel {
                    index: c,
                    table: &channel.levels,
                    max_level,
                };
                calibrate(ui, &table);
                ui.label("Intensity table (level 0 is off):");
                field_error(ui, problem, &format!("{at}.levels"));
                egui::Grid::new(format!("levels-{c}"))
                    .striped(true)
                    .show(ui, |ui| {
                        ui.label("Level");
                        ui.label("Current");
                        ui.label("Pulse width");
                        ui.label("Charge");
                        ui.end_row();
                        for (i, level) in channel.levels.iter_mut().enumerate() {
                            ui.label(format!("{}", i + 1));
                            ui.add(
                                egui::DragValue::new(&mut level.current_ma)
                                    .range(0..=126)
                                    .suffix(" mA"),
                            )
                            .accessible_name(format!(
                                "Channel {} level {} current",
                                c + 1,
                                i + 1
                            ));
                            ui.add(
                                egui::DragValue::new(&mut level.pulse_width_us)
                                    .range(0..=500)
                                    .suffix(" us"),
                            )
                            .accessible_name(format!(
                                "Channel {} level {} pulse width",
                                c + 1,
                                i + 1
                            ));
                            ui.label(format!("{} nC", level.charge_nc()));
                            ui.end_row();
                        }
                    });
            });
    }
}

/// The joint's limits: the elbow's range on an arm, the crank's cadence and stall time on the
/// bike.
fn joint_limits(ui: &mut Ui, l: &mut profile::SafetyLimits, problem: Option<&str>) {
    if let (Some(min), Some(max)) = (&mut l.elbow_min_deg, &mut l.elbow_max_deg) {
        number_field(ui, "Elbow min", min, profile::ELBOW_DEG, " deg");
        number_field(ui, "Elbow max", max, profile::ELBOW_DEG, " deg");
        field_error(ui, problem, "limits.elbow_min_deg");
    } else {
        number_field(
            ui,
            "Max cadence",
            &mut l.max_cadence_rpm,
            profile::MAX_CADENCE_RPM,
            " rpm",
        );
        field_error(ui, problem, "limits.max_cadence_rpm");
        number_field(
            ui,
            "Max stall while stimulating",
            &mut l.max_stall_s,
            profile::MAX_STALL_S,
            " s",
        );
        field_error(ui, problem, "limits.max_stall_s");
    }
}
