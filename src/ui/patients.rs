//! Patients: list, search, create, edit, duplicate and archive profiles. The editor works on a
//! draft; saving is atomic and only of a valid profile; leaving with unsaved edits asks first.

use std::path::PathBuf;

use eframe::egui::{self, RichText, Ui};

use super::app::{Command, Page, Shared};
use super::connect::Connection;
use super::profile_store::{Entry, ProfileStore, template};
use super::widgets::{field_error, labelled, number_field, text_field, warn_text};
use crate::control::ControllerKind;
use crate::model::arm::Plant;
use crate::profile::{self, Profile};
use crate::session::calibration::{self, Burst, BurstHandle};
use crate::session::runner::RigChoice;

pub enum Action {
    Refresh,
    Select(PathBuf),
    New(Plant),
    Duplicate,
    Archive,
    Save,
    Discard,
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
}

/// Guided calibration state of one channel.
#[derive(Debug, Clone, Default)]
pub struct ChannelCalibration {
    pub level: u8,
    pub first: Option<u8>,
    pub max: Option<u8>,
    /// Each burst tried: its level and what it did.
    pub tried: Vec<(u8, Result<Burst, String>)>,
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

/// The profile being edited.
pub struct Editor {
    pub path: PathBuf,
    /// As saved (None: new, not saved yet).
    pub saved: Option<Profile>,
    pub draft: Profile,
}

impl Editor {
    pub fn dirty(&self) -> bool {
        self.saved.as_ref() != Some(&self.draft)
    }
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
    /// The burst under way: (channel, level, its thread).
    burst: Option<(usize, u8, BurstHandle)>,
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

    fn refresh(&mut self) {
        match self.store.list() {
            Ok(entries) => self.entries = entries,
            Err(e) => self.message = Some(format!("cannot list profiles: {e}")),
        }
    }

    fn open(&mut self, path: PathBuf) {
        let Some(entry) = self.entries.iter().find(|e| e.path == path) else {
            return;
        };
        match &entry.profile {
            Ok(p) => {
                self.calibration.clear();
                self.editor = Some(Editor {
                    path,
                    saved: Some(p.clone()),
                    draft: p.clone(),
                });
                self.message = None;
            }
            Err(e) => {
                self.editor = None;
                self.message = Some(e.clone());
            }
        }
    }

    fn new_profile(&mut self, plant: Plant) {
        let id = self.store.free_id("new-patient");
        self.calibration.clear();
        self.editor = Some(Editor {
            path: self.store.path_of(&id),
            saved: None,
            draft: template(&id, plant),
        });
    }

    /// Saves the draft; the file is named after the id (a renamed id moves the file).
    fn save(&mut self, shared: &mut Shared) -> bool {
        let Some(editor) = &mut self.editor else {
            return false;
        };
        if let Some(problem) = editor.draft.problem() {
            self.message = Some(format!("not saved: {problem}"));
            return false;
        }
        let path = self.store.path_of(&editor.draft.id);
        if path != editor.path && path.exists() {
            self.message = Some(format!(
                "not saved: a profile {:?} exists already",
                editor.draft.id
            ));
            return false;
        }
        if let Err(e) = editor.draft.save(&path) {
            self.message = Some(e.to_string());
            return false;
        }
        if path != editor.path && editor.saved.is_some() {
            let _ = std::fs::remove_file(&editor.path);
        }
        editor.path = path.clone();
        editor.saved = Some(editor.draft.clone());
        if shared
            .profile
            .as_ref()
            .is_some_and(|p| p.id == editor.draft.id)
        {
            shared.profile = Some(editor.draft.clone());
        }
        self.message = Some(format!("saved {}", path.display()));
        self.refresh();
        true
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
            Action::Discard => {
                if let Some(e) = &mut self.editor {
                    match &e.saved {
                        Some(saved) => e.draft = saved.clone(),
                        None => self.editor = None,
                    }
                }
            }
            Action::Duplicate => {
                let Some(e) = &self.editor else { return };
                match self.store.duplicate(&e.draft) {
                    Ok((path, _)) => {
                        self.refresh();
                        self.open(path);
                    }
                    Err(e) => self.message = Some(e.to_string()),
                }
            }
            Action::Archive => {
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
            Action::Use => {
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
            Action::Resolve(answer) => self.resolve(answer, shared),
            Action::Burst { channel, level } => {
                let Some(e) = &self.editor else { return };
                if self.burst.is_some() {
                    return;
                }
                if let Some(problem) = e.draft.problem() {
                    self.message = Some(format!("fix the profile before calibrating: {problem}"));
                    return;
                }
                let ctx = shared.ctx.clone();
                let handle = BurstHandle::spawn(
                    e.draft.clone(),
                    calibration_rig(shared),
                    channel,
                    level,
                    move || ctx.request_repaint(),
                );
                self.burst = Some((channel, level, handle));
            }
            Action::MarkFirst { channel, level } => {
                self.calibration_of(channel).first = Some(level)
            }
            Action::MarkMax { channel, level } => self.calibration_of(channel).max = Some(level),
            Action::ApplyCalibration { channel } => {
                let c = self.calibration_of(channel).clone();
                let Some(e) = &mut self.editor else { return };
                let (Some(first), Some(max)) = (c.first, c.max) else {
                    self.message = Some("mark the first contraction and the maximum first".into());
                    return;
                };
                self.message = Some(
                    match calibration::respace(&mut e.draft, channel, first, max) {
                        Ok(()) => format!(
                            "channel {}: table re-spaced from level {first} to {max}; review and save",
                            channel + 1
                        ),
                        Err(why) => why,
                    },
                );
            }
        }
    }

    fn calibration_of(&mut self, channel: usize) -> &mut ChannelCalibration {
        if self.calibration.len() <= channel {
            self.calibration.resize(
                channel + 1,
                ChannelCalibration {
                    level: 1,
                    ..Default::default()
                },
            );
        }
        &mut self.calibration[channel]
    }

    /// A calibration burst is under way (the emergency stop is shown and armed).
    pub fn burst_running(&self) -> bool {
        self.burst.is_some()
    }

    /// Stops the burst under way now.
    pub fn emergency_stop(&self) {
        if let Some((_, _, handle)) = &self.burst {
            handle.emergency_stop();
        }
    }

    /// Burst results from the calibration thread.
    pub fn poll(&mut self) {
        let Some((channel, level, handle)) = &self.burst else {
            return;
        };
        if let Ok(result) = handle.result.try_recv() {
            let (channel, level) = (*channel, *level);
            self.burst = None;
            self.calibration_of(channel).tried.push((level, result));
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
        let act = |out: &mut Vec<Command>, a| out.push(Command::Patients(a));
        egui::Panel::left("patient-list")
            .resizable(true)
            .default_size(260.0)
            .show(ui, |ui| {
                text_field(ui, "Search", &mut self.search);
                ui.horizontal_wrapped(|ui| {
                    if ui.button("New patient").clicked() {
                        act(out, Action::New(Plant::VerticalArm));
                    }
                    if ui.button("New (arm on table)").clicked() {
                        act(out, Action::New(Plant::HorizontalArm));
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
            });
        egui::CentralPanel::default().show(ui, |ui| {
            if let Some(m) = &self.message {
                ui.label(m.as_str());
            }
            let Some(editor) = &mut self.editor else {
                ui.label("Choose a patient on the left, or create one.");
                return;
            };
            let problem = editor.draft.problem();
            ui.horizontal(|ui| {
                let can_save = editor.dirty() && problem.is_none();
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
            match &problem {
                Some(p) => warn_text(ui, format!("Cannot be saved: {p}")),
                None if editor.dirty() => warn_text(ui, "Unsaved changes"),
                None => {
                    ui.label("Saved");
                }
            }
            ui.separator();
            let target = match &shared.connection {
                Some(c @ Connection::Hardware { .. }) => format!("Bursts go to the {c}."),
                _ => "Bursts go to the simulated patient (connect a stimulator on the Connect \
                      page to calibrate on it)."
                    .to_owned(),
            };
            let running = self.burst.as_ref().map(|(c, l, _)| (*c, *l));
            let calibration = &mut self.calibration;
            // Each channel's calibration sits above the table it re-spaces.
            let mut calibrate = |ui: &mut Ui, c: usize| {
                if calibration.len() <= c {
                    calibration.resize(
                        c + 1,
                        ChannelCalibration {
                            level: 1,
                            ..Default::default()
                        },
                    );
                }
                calibration_ui(ui, c, &mut calibration[c], &target, running, out);
            };
            egui::ScrollArea::vertical().show(ui, |ui| {
                edit_profile(ui, &mut editor.draft, problem.as_deref(), &mut calibrate);
            });
        });
    }
}

/// Where calibration bursts go: the accepted hardware connection, else the simulated patient.
fn calibration_rig(shared: &Shared) -> RigChoice {
    match &shared.connection {
        Some(Connection::Hardware { stimulator, sensor }) => RigChoice::Hardware {
            stimulator: stimulator.into(),
            sensor: sensor.into(),
        },
        _ => RigChoice::Simulated {
            patient: crate::model::patient::PatientParams::typical(),
        },
    }
}

fn edit_profile(
    ui: &mut Ui,
    p: &mut Profile,
    problem: Option<&str>,
    calibrate: &mut dyn FnMut(&mut Ui, usize),
) {
    ui.heading("Patient");
    text_field(ui, "Pseudonymous id", &mut p.id);
    field_error(ui, problem, "id");
    text_field(ui, "Name", &mut p.name);
    labelled(ui, "Notes", |ui| ui.text_edit_multiline(&mut p.notes));
    ui.label(format!("Arm: {}", p.plant));
    field_error(ui, problem, "channels:");
    number_field(
        ui,
        "Stimulation frequency",
        &mut p.frequency_hz,
        profile::FREQUENCY_HZ,
        " Hz",
    );
    field_error(ui, problem, "frequency_hz");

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
    number_field(
        ui,
        "Elbow min",
        &mut l.elbow_min_deg,
        profile::ELBOW_DEG,
        " deg",
    );
    number_field(
        ui,
        "Elbow max",
        &mut l.elbow_max_deg,
        profile::ELBOW_DEG,
        " deg",
    );
    field_error(ui, problem, "limits.elbow_min_deg");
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
                calibrate(ui, c);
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

fn calibration_ui(
    ui: &mut Ui,
    c: usize,
    cal: &mut ChannelCalibration,
    target: &str,
    running: Option<(usize, u8)>,
    out: &mut Vec<Command>,
) {
    let act = |out: &mut Vec<Command>, a| out.push(Command::Patients(a));
    egui::CollapsingHeader::new(format!("Calibrate channel {}", c + 1)).show(ui, |ui| {
        ui.label(
            "Try single levels, one second each, from level 1 up; mark the first level with a \
             visible contraction and the highest level the patient tolerates, then apply. Each \
             burst goes through the safety gate with this profile's limits; the emergency stop \
             (or space) ends it at once.",
        );
        ui.label(target);
        number_field(
            ui,
            &format!("Channel {} level to try", c + 1),
            &mut cal.level,
            1..=20,
            "",
        );
        let level = cal.level;
        ui.horizontal(|ui| {
            if ui
                .add_enabled(
                    running.is_none(),
                    egui::Button::new(format!("Stimulate level {level} for 1 s")),
                )
                .clicked()
            {
                act(out, Action::Burst { channel: c, level });
            }
            if ui.button("Next level").clicked() && cal.level < 20 {
                cal.level += 1;
            }
            if ui
                .button(format!("Mark level {level} as first visible contraction"))
                .clicked()
            {
                act(out, Action::MarkFirst { channel: c, level });
            }
            if ui
                .button(format!("Mark level {level} as maximum tolerated"))
                .clicked()
            {
                act(out, Action::MarkMax { channel: c, level });
            }
        });
        if let Some((channel, l)) = running
            && channel == c
        {
            ui.label(format!("● stimulating level {l}…"));
        }
        for (l, result) in &cal.tried {
            match result {
                Ok(b) => match &b.stopped {
                    None => {
                        ui.label(format!("level {l}: elbow rose {:.1} deg", b.rise_deg()));
                    }
                    Some(why) => warn_text(
                        ui,
                        format!(
                            "level {l}: stopped ({why}), elbow rose {:.1} deg",
                            b.rise_deg()
                        ),
                    ),
                },
                Err(e) => warn_text(ui, format!("level {l}: not stimulated: {e}")),
            }
        }
        let mark = |m: Option<u8>| m.map_or("not marked".to_owned(), |l| format!("level {l}"));
        ui.label(format!(
            "first visible contraction: {} · maximum tolerated: {}",
            mark(cal.first),
            mark(cal.max)
        ));
        if ui
            .add_enabled(
                cal.first.is_some() && cal.max.is_some(),
                egui::Button::new("Apply to the table"),
            )
            .clicked()
        {
            act(out, Action::ApplyCalibration { channel: c });
        }
    });
}
