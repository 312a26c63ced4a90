//! Patients: list, search, create, edit, duplicate and archive profiles. The editor works on a
//! draft; saving is atomic and only of a valid profile; leaving with unsaved edits asks first.

use std::path::PathBuf;

use eframe::egui::{self, Response, RichText, Ui};

use super::app::{Command, Page, Shared};
use super::connect::Connection;
use super::profile_store::{Entry, ProfileStore, template};
use super::widgets::{field_error, labelled, number_field, text_field, warn_text};
use crate::profile::{self, Profile, SafetyLimits};
use crate::safety::deliverable_level;
use crate::session::calibration::{self, Burst, BurstHandle};
use crate::session::runner::RigChoice;
use crate::units::CONTROL_PERIOD_S;
use crate::units::ControllerKind;
use crate::units::Plant;
use crate::units::{Intensity, LEVELS, Level};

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
    /// Forget the channel's bursts and marks (a stopped level stays refused until then).
    ClearCalibration {
        channel: usize,
    },
}

/// One calibration burst as the page keeps it.
#[derive(Debug, Clone)]
pub struct Tried {
    pub level: u8,
    /// The table's intensity at `level` when the burst started: what the gate could send.
    pub intensity: Intensity,
    /// The highest level the gate's ramp (`max_rise_per_step`) lets the burst reach in its
    /// second.
    pub reached: u8,
    pub outcome: Result<Burst, String>,
}

impl Tried {
    /// Why the burst stopped, when the gate cut it short.
    fn stopped(&self) -> Option<&crate::safety::StopReason> {
        self.outcome.as_ref().ok()?.stopped.as_ref()
    }
}

/// Guided calibration state of one channel.
#[derive(Debug, Clone, Default)]
pub struct ChannelCalibration {
    pub level: u8,
    pub first: Option<u8>,
    pub max: Option<u8>,
    /// Every burst of this calibration, in order.
    pub tried: Vec<Tried>,
}

impl ChannelCalibration {
    fn new() -> Self {
        Self {
            level: 1,
            ..Default::default()
        }
    }

    /// The intensity the patient tolerated at `level` of `table` (the channel's table as it is
    /// now), or why `level` cannot be marked as the maximum tolerated. It can when it is within
    /// `max_level`, a burst of this calibration stimulated it at its present intensity, reached
    /// it and ended by itself, and no burst at that charge or below was stopped (a stop, the
    /// emergency stop or the gate's, means the patient did not tolerate it).
    pub fn tolerated(
        &self,
        level: u8,
        table: &[Intensity],
        max_level: u8,
    ) -> Result<Intensity, String> {
        let intensity = level
            .checked_sub(1)
            .and_then(|i| table.get(usize::from(i)))
            .copied()
            .ok_or_else(|| format!("there is no level {level}"))?;
        if level > max_level {
            return Err(format!(
                "level {level} is above limits.max_level ({max_level})"
            ));
        }
        if let Some((t, why)) = self
            .tried
            .iter()
            .filter(|t| t.intensity.charge_nc() <= intensity.charge_nc())
            .find_map(|t| Some((t, t.stopped()?)))
        {
            return Err(format!("the burst at level {} was stopped: {why}", t.level));
        }
        let mut here = self.tried.iter().filter(|t| t.level == level).peekable();
        if here.peek().is_none() {
            return Err(format!("stimulate level {level} first"));
        }
        let mut current = here.filter(|t| t.intensity == intensity).peekable();
        if current.peek().is_none() {
            return Err(format!(
                "level {level} changed in the table since its burst: stimulate it again"
            ));
        }
        // No burst at this intensity was stopped (above): each either ran or failed to.
        let mut last_error = None;
        for t in current {
            match &t.outcome {
                Ok(_) if t.reached >= level => return Ok(intensity),
                Ok(_) => {
                    return Err(format!(
                        "the burst at level {level} reached level {} only: raise \
                         limits.max_rise_per_step to try it",
                        t.reached
                    ));
                }
                Err(e) => last_error = Some(e),
            }
        }
        Err(format!(
            "the burst at level {level} did not run: {}",
            last_error.map_or("no result", String::as_str)
        ))
    }
}

/// The highest level a burst asking for `level` reaches in its second: the gate raises a
/// channel by at most `max_rise_per_step` levels per step, the same rule it applies in the burst.
fn burst_reach(limits: &SafetyLimits, level: u8) -> u8 {
    let steps = (calibration::BURST_S / CONTROL_PERIOD_S).round() as usize;
    let u = f64::from(level) / LEVELS as f64;
    (0..steps).fold(0, |sent, _| {
        deliverable_level(u, Level::new(sent).unwrap_or(Level::OFF), limits)
            .0
            .get()
    })
}

const MARK_BOTH: &str = "mark the first visible contraction and the maximum tolerated first";

/// Re-spaces `channel`'s table between the marked levels, and lowers `limits.max_level` so that
/// nothing becomes stronger than it was allowed to be: the calibrated channel's strongest
/// allowed level no stronger (in charge) than its tolerated burst, every other channel's no
/// stronger than before (`max_level` is the profile's, shared by all channels). Returns the new
/// `max_level`; the profile is unchanged when refused.
pub fn apply_calibration(
    profile: &mut Profile,
    cal: &ChannelCalibration,
    channel: usize,
) -> Result<u8, String> {
    let (Some(first), Some(max)) = (cal.first, cal.max) else {
        return Err(MARK_BOTH.into());
    };
    let max_level = profile.limits.max_level;
    let table = &profile
        .channels
        .get(channel)
        .ok_or_else(|| format!("no channel {}", channel + 1))?
        .levels;
    let tolerated = cal
        .tolerated(max, table, max_level)
        .map_err(|why| format!("not applied: level {max} is not a tolerated maximum: {why}"))?;
    let caps: Vec<u32> = profile
        .channels
        .iter()
        .enumerate()
        .map(|(c, ch)| match c == channel {
            true => tolerated.charge_nc(),
            false => strongest_charge(&ch.levels, max_level),
        })
        .collect();
    let mut candidate = profile.clone();
    calibration::respace(&mut candidate, channel, first, max)?;
    let within_caps = |level: usize| {
        candidate
            .channels
            .iter()
            .zip(&caps)
            .all(|(ch, &cap)| strongest_charge(&ch.levels, level as u8) <= cap)
    };
    let new_max = (1..=usize::from(candidate.limits.max_level))
        .rev()
        .find(|&level| within_caps(level))
        .ok_or("not applied: even level 1 would be stronger than the tolerated maximum")?;
    candidate.limits.max_level = new_max as u8;
    if let Some(problem) = candidate.problem() {
        return Err(format!("not applied: {problem}"));
    }
    *profile = candidate;
    Ok(new_max as u8)
}

/// Charge of the strongest level up to `max_level` of a table, nC.
fn strongest_charge(table: &[Intensity], max_level: u8) -> u32 {
    table
        .iter()
        .take(usize::from(max_level))
        .map(|l| l.charge_nc())
        .max()
        .unwrap_or(0)
}

/// The burst under way and what the record needs of it.
struct Running {
    channel: usize,
    level: u8,
    intensity: Intensity,
    reached: u8,
    handle: BurstHandle,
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
    /// The burst under way, for the patient open in the editor.
    burst: Option<Running>,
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
        let profile = entry.profile.clone();
        self.forget_calibration();
        match profile {
            Ok(p) => {
                self.editor = Some(Editor {
                    path,
                    saved: Some(p.clone()),
                    draft: p,
                });
                self.message = None;
            }
            Err(e) => {
                self.editor = None;
                self.message = Some(e);
            }
        }
    }

    fn new_profile(&mut self, plant: Plant) {
        let id = self.store.free_id("new-patient");
        self.forget_calibration();
        self.editor = Some(Editor {
            path: self.store.path_of(&id),
            saved: None,
            draft: template(&id, plant),
        });
    }

    /// A calibration belongs to the patient it was made with: another patient starts afresh, and
    /// a burst still under way is stopped (dropping its handle presses its emergency stop) and
    /// not recorded.
    fn forget_calibration(&mut self) {
        self.calibration.clear();
        self.burst = None;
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
                let Some(&intensity) = level
                    .checked_sub(1)
                    .and_then(|i| e.draft.channels.get(channel)?.levels.get(usize::from(i)))
                else {
                    self.message = Some(format!("channel {} has no level {level}", channel + 1));
                    return;
                };
                let reached = burst_reach(&e.draft.limits, level);
                let ctx = shared.ctx.clone();
                let handle = BurstHandle::spawn(
                    e.draft.clone(),
                    calibration_rig(shared),
                    channel,
                    level,
                    move || ctx.request_repaint(),
                );
                self.burst = Some(Running {
                    channel,
                    level,
                    intensity,
                    reached,
                    handle,
                });
            }
            Action::MarkFirst { channel, level } => {
                self.calibration_of(channel).first = Some(level)
            }
            // Re-checked here, not only by the button: the table may have changed since.
            Action::MarkMax { channel, level } => match self.tolerated(channel, level) {
                Ok(_) => self.calibration_of(channel).max = Some(level),
                Err(why) => {
                    self.message = Some(format!(
                        "level {level} not marked as the maximum tolerated: {why}"
                    ))
                }
            },
            Action::ApplyCalibration { channel } => {
                let c = self.calibration_of(channel).clone();
                let Some(e) = &mut self.editor else { return };
                self.message = Some(match apply_calibration(&mut e.draft, &c, channel) {
                    Ok(max_level) => {
                        let (first, max) = (c.first.unwrap_or(0), c.max.unwrap_or(0));
                        // The marks and the bursts name levels of the old table.
                        *self.calibration_of(channel) = ChannelCalibration::new();
                        format!(
                            "channel {}: table re-spaced from level {first} to {max}, max level \
                             now {max_level}; review and save",
                            channel + 1
                        )
                    }
                    Err(why) => why,
                });
            }
            Action::ClearCalibration { channel } => {
                *self.calibration_of(channel) = ChannelCalibration::new()
            }
        }
    }

    fn calibration_of(&mut self, channel: usize) -> &mut ChannelCalibration {
        if self.calibration.len() <= channel {
            self.calibration
                .resize(channel + 1, ChannelCalibration::new());
        }
        &mut self.calibration[channel]
    }

    /// [`ChannelCalibration::tolerated`] for the profile being edited.
    fn tolerated(&self, channel: usize, level: u8) -> Result<Intensity, String> {
        let e = self.editor.as_ref().ok_or("no profile open")?;
        let table = &e
            .draft
            .channels
            .get(channel)
            .ok_or_else(|| format!("no channel {}", channel + 1))?
            .levels;
        let fresh = ChannelCalibration::new();
        let cal = self.calibration.get(channel).unwrap_or(&fresh);
        cal.tolerated(level, table, e.draft.limits.max_level)
    }

    /// A calibration burst is under way (the emergency stop is shown and armed).
    pub fn burst_running(&self) -> bool {
        self.burst.is_some()
    }

    /// Stops the burst under way now.
    pub fn emergency_stop(&self) {
        if let Some(running) = &self.burst {
            running.handle.emergency_stop();
        }
    }

    /// Burst results from the calibration thread.
    pub fn poll(&mut self) {
        let Some(running) = &self.burst else {
            return;
        };
        if let Ok(outcome) = running.handle.result.try_recv()
            && let Some(r) = self.burst.take()
        {
            self.calibration_of(r.channel).tried.push(Tried {
                level: r.level,
                intensity: r.intensity,
                reached: r.reached,
                outcome,
            });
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
    calibrate: &mut dyn FnMut(&mut Ui, &Channel),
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

/// The channel a calibration section is for, as the table stands now.
struct Channel<'a> {
    index: usize,
    table: &'a [Intensity],
    max_level: u8,
}

/// A button, disabled when there is a reason not to press it: the reason is its tooltip and its
/// accessible description (what a screen reader, and the tests, read).
fn button_unless(ui: &mut Ui, why_not: Option<&str>, text: String) -> Response {
    let response = ui.add_enabled(why_not.is_none(), egui::Button::new(text));
    let Some(why) = why_not else {
        return response;
    };
    response
        .ctx
        .accesskit_node_builder(response.id, |node| node.set_description(why));
    response.on_disabled_hover_text(why)
}

fn calibration_ui(
    ui: &mut Ui,
    channel: &Channel,
    cal: &mut ChannelCalibration,
    target: &str,
    running: Option<(usize, u8)>,
    out: &mut Vec<Command>,
) {
    let act = |out: &mut Vec<Command>, a| out.push(Command::Patients(a));
    let c = channel.index;
    let tolerated =
        |cal: &ChannelCalibration, level| cal.tolerated(level, channel.table, channel.max_level);
    egui::CollapsingHeader::new(format!("Calibrate channel {}", c + 1)).show(ui, |ui| {
        ui.label(
            "Try single levels, one second each, from level 1 up; mark the first level with a \
             visible contraction and the highest level the patient tolerates (a level whose \
             burst ran to its end), then apply. Each burst goes through the safety gate with \
             this profile's limits; the emergency stop (or space) ends it at once.",
        );
        ui.label(target);
        number_field(
            ui,
            &format!("Channel {} level to try", c + 1),
            &mut cal.level,
            1..=LEVELS as u8,
            "",
        );
        let level = cal.level;
        let cannot_mark = tolerated(cal, level).err();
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
            if ui.button("Next level").clicked() && usize::from(cal.level) < LEVELS {
                cal.level += 1;
            }
            if ui
                .button(format!("Mark level {level} as first visible contraction"))
                .clicked()
            {
                act(out, Action::MarkFirst { channel: c, level });
            }
            let text = format!("Mark level {level} as maximum tolerated");
            if button_unless(ui, cannot_mark.as_deref(), text).clicked() {
                act(out, Action::MarkMax { channel: c, level });
            }
        });
        if let Some((channel, l)) = running
            && channel == c
        {
            ui.label(format!("● stimulating level {l}…"));
        }
        for t in &cal.tried {
            let l = t.level;
            match &t.outcome {
                Ok(b) => match &b.stopped {
                    None if t.reached < l => warn_text(
                        ui,
                        format!(
                            "level {l}: elbow rose {:.1} deg, but the ramp reached level {} only \
                             (limits.max_rise_per_step)",
                            b.rise_deg(),
                            t.reached
                        ),
                    ),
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
        let cannot_apply = match (cal.first, cal.max) {
            (Some(_), Some(max)) => tolerated(cal, max)
                .err()
                .map(|why| format!("level {max} is no longer a tolerated maximum: {why}")),
            _ => Some(MARK_BOTH.into()),
        };
        ui.horizontal(|ui| {
            if button_unless(ui, cannot_apply.as_deref(), "Apply to the table".into()).clicked() {
                act(out, Action::ApplyCalibration { channel: c });
            }
            if ui
                .add_enabled(
                    running.is_none()
                        && !(cal.tried.is_empty() && cal.first.is_none() && cal.max.is_none()),
                    egui::Button::new(format!("Start channel {} calibration over", c + 1)),
                )
                .clicked()
            {
                act(out, Action::ClearCalibration { channel: c });
            }
        });
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safety::StopReason;
    use crate::ui::profile_store::template;

    /// A table that can be re-spaced between nearby levels: 20 mA, 100..480 us in 20 us steps
    /// (the demo's 2 mA steps at one pulse width are too coarse for that).
    fn fine_profile(plant: Plant) -> Profile {
        let mut p = template("fine", plant);
        p.limits.max_pulse_width_us = 500;
        for channel in &mut p.channels {
            for (i, level) in channel.levels.iter_mut().enumerate() {
                *level = Intensity {
                    current_ma: 20,
                    pulse_width_us: 100 + 20 * i as u16,
                };
            }
        }
        assert_eq!(p.problem(), None);
        p
    }

    fn burst_of(p: &Profile, level: u8, outcome: Result<Option<StopReason>, &str>) -> Tried {
        Tried {
            level,
            intensity: p.channels[0].levels[usize::from(level) - 1],
            reached: burst_reach(&p.limits, level),
            outcome: outcome
                .map(|stopped| Burst {
                    channel: 0,
                    level,
                    start_deg: 0.0,
                    peak_deg: 10.0,
                    stopped,
                })
                .map_err(str::to_owned),
        }
    }

    fn tolerated(p: &Profile, cal: &ChannelCalibration, level: u8) -> Result<Intensity, String> {
        cal.tolerated(level, &p.channels[0].levels, p.limits.max_level)
    }

    #[test]
    fn only_a_level_whose_burst_ran_to_its_end_can_be_the_maximum_tolerated() {
        let p = fine_profile(Plant::VerticalArm);
        let mut cal = ChannelCalibration::new();
        assert_eq!(
            tolerated(&p, &cal, 6),
            Err("stimulate level 6 first".into())
        );
        cal.tried
            .push(burst_of(&p, 6, Err("sensor: no sample in 2 s")));
        assert_eq!(
            tolerated(&p, &cal, 6),
            Err("the burst at level 6 did not run: sensor: no sample in 2 s".into())
        );
        cal.tried.push(burst_of(&p, 6, Ok(None)));
        assert_eq!(tolerated(&p, &cal, 6), Ok(p.channels[0].levels[5]));
        assert_eq!(
            tolerated(&p, &cal, 7),
            Err("stimulate level 7 first".into()),
            "a weaker level's burst says nothing of a stronger one"
        );
        // The table changed since the burst: what was tolerated is not this level any more.
        let mut edited = p.clone();
        edited.channels[0].levels[5].pulse_width_us += 1;
        assert_eq!(
            tolerated(&edited, &cal, 6),
            Err("level 6 changed in the table since its burst: stimulate it again".into())
        );
        let mut lowered = p.clone();
        lowered.limits.max_level = 5;
        assert_eq!(
            tolerated(&lowered, &cal, 6),
            Err("level 6 is above limits.max_level (5)".into())
        );
    }

    #[test]
    fn a_stopped_burst_refuses_its_level_and_every_stronger_one() {
        let p = fine_profile(Plant::VerticalArm);
        let mut cal = ChannelCalibration::new();
        for level in [4, 5, 7] {
            cal.tried.push(burst_of(&p, level, Ok(None)));
        }
        cal.tried
            .push(burst_of(&p, 6, Ok(Some(StopReason::EmergencyStop))));
        let stopped = Err("the burst at level 6 was stopped: emergency stop".to_owned());
        assert_eq!(tolerated(&p, &cal, 6), stopped);
        assert_eq!(
            tolerated(&p, &cal, 7),
            stopped,
            "stronger than a stopped one"
        );
        assert!(tolerated(&p, &cal, 5).is_ok(), "weaker: still tolerated");
        // A clean retry does not undo the stop; starting the calibration over does.
        cal.tried.push(burst_of(&p, 6, Ok(None)));
        assert_eq!(tolerated(&p, &cal, 6), stopped);
        let angle = StopReason::AngleOutOfRange { angle_deg: 125.0 };
        let mut cal = ChannelCalibration::new();
        cal.tried.push(burst_of(&p, 6, Ok(Some(angle))));
        assert_eq!(
            tolerated(&p, &cal, 6),
            Err(
                "the burst at level 6 was stopped: elbow at 125.0 deg, outside the profile's range"
                    .into()
            ),
            "any gate stop, not only the emergency stop"
        );
    }

    #[test]
    fn a_level_the_ramp_did_not_reach_in_the_burst_is_not_tolerated() {
        let mut p = fine_profile(Plant::VerticalArm);
        p.limits.max_rise_per_step = 1;
        p.limits.max_level = 20;
        assert_eq!(
            (burst_reach(&p.limits, 10), burst_reach(&p.limits, 15)),
            (10, 10)
        );
        let mut cal = ChannelCalibration::new();
        cal.tried.push(burst_of(&p, 10, Ok(None)));
        cal.tried.push(burst_of(&p, 15, Ok(None)));
        assert!(tolerated(&p, &cal, 10).is_ok());
        assert_eq!(
            tolerated(&p, &cal, 15),
            Err(
                "the burst at level 15 reached level 10 only: raise limits.max_rise_per_step \
                 to try it"
                    .into()
            )
        );
    }

    #[test]
    fn applying_allows_nothing_stronger_than_the_tolerated_burst() {
        let mut p = fine_profile(Plant::VerticalArm);
        let mut cal = ChannelCalibration::new();
        cal.first = Some(1);
        cal.max = Some(6);
        let before = p.clone();
        assert!(
            apply_calibration(&mut p, &cal, 0)
                .unwrap_err()
                .contains("stimulate level 6 first")
        );
        assert_eq!(p, before, "refused: unchanged");
        cal.tried.push(burst_of(&p, 6, Ok(None)));
        let tolerated = p.channels[0].levels[5];
        let max_level = apply_calibration(&mut p, &cal, 0).unwrap();
        // Re-spaced: the old level 6 is the new level 20, so all 20 levels are allowed, none
        // stronger than what the patient tolerated.
        assert_eq!(max_level, 20);
        assert_eq!(p.limits.max_level, max_level);
        assert_eq!(p.channels[0].levels[19], tolerated);
        assert_eq!(p.channels[0].levels[0], before.channels[0].levels[0]);
        assert_eq!(
            strongest_charge(&p.channels[0].levels, max_level),
            tolerated.charge_nc()
        );
        assert_eq!(p.problem(), None);
        // The old burst named the old table's level 6: applying again is refused.
        assert!(apply_calibration(&mut p, &cal, 0).is_err());
    }

    #[test]
    fn a_re_spacing_that_would_step_more_than_1_5x_is_refused() {
        // Each level up to 10 about 1.5x the one below (4..126 mA at 200 us), then wider
        // pulses: valid, but spread evenly from level 1 to 10, level 2 would be 2.5x level 1.
        let mut p = template("wide", Plant::VerticalArm);
        (p.limits.max_current_ma, p.limits.max_level) = (126, 20);
        let currents = [4, 6, 8, 12, 18, 26, 38, 56, 84, 126];
        for (i, level) in p.channels[0].levels.iter_mut().enumerate() {
            *level = match currents.get(i) {
                Some(&current_ma) => Intensity {
                    current_ma,
                    pulse_width_us: 200,
                },
                None => Intensity {
                    current_ma: 126,
                    pulse_width_us: 200 + 10 * (i as u16 - 9),
                },
            };
        }
        assert_eq!(p.problem(), None);
        let mut cal = ChannelCalibration::new();
        (cal.first, cal.max) = (Some(1), Some(10));
        cal.tried.push(burst_of(&p, 10, Ok(None)));
        let before = p.clone();
        let why = apply_calibration(&mut p, &cal, 0).unwrap_err();
        assert!(
            why.contains("(level 2): must be at most 1.5x the charge of level 1"),
            "{why}"
        );
        assert_eq!(p, before, "refused: unchanged");
    }

    #[test]
    fn applying_to_one_channel_unlocks_nothing_on_the_others() {
        let mut p = fine_profile(Plant::HorizontalArm);
        assert_eq!(p.channels.len(), 2);
        let old_max = p.limits.max_level;
        let mut cal = ChannelCalibration::new();
        (cal.first, cal.max) = (Some(1), Some(6));
        cal.tried.push(burst_of(&p, 6, Ok(None)));
        let (tolerated, triceps) = (p.channels[0].levels[5], p.channels[1].clone());
        let max_level = apply_calibration(&mut p, &cal, 0).unwrap();
        assert!(max_level <= old_max, "{max_level} > {old_max}");
        assert_eq!(p.channels[1], triceps);
        assert!(strongest_charge(&p.channels[0].levels, max_level) <= tolerated.charge_nc());
    }
}
