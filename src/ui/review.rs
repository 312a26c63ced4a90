//! Review: a finished session (the one just run, or a recording opened from a path, the recent
//! list or the recordings folder), the same plots as Run with zoom and linked axes, the metrics,
//! a second session side by side, the session notes (`notes_form`), export to CSV, a PNG plot and
//! the PDF report into a folder of the clinician's choice (the notes file copied beside an export
//! made elsewhere), and an anonymised copy for research (`anonymise_panel`). Paths are typed or
//! picked with the desktop's dialogs (`file_dialog`). Recordings are read on a background thread;
//! the session just run is reviewed from memory.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, channel};

use eframe::egui::{self, Ui};

use super::anonymise_panel::AnonymisePanel;
use super::app::{Command, Shared};
use super::file_dialog::{PathField, Pick};
use super::notes_form::NotesForm;
use super::plots::{TimeWindow, session_plots};
use super::review_exports::{episode_log, export_path, notes_beside, write_csv, write_pdf_report};
use super::widgets::warn_text;
use crate::session::view::SessionView;
use crate::task::metrics::Metrics;

/// The two places a recording can be opened in (B is the comparison).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    A,
    B,
}

pub enum Action {
    Open(Slot, PathBuf),
    /// A session already in memory (the one just run), with its recording's path if any.
    Show(Slot, Option<PathBuf>, Box<SessionView>),
    Close(Slot),
    ExportCsv(Slot),
    ExportPng(Slot),
    ExportReport(Slot),
    SaveNotes(Slot),
    /// Write the anonymised copy to the path in the slot's panel.
    Anonymise(Slot),
    RefreshFolder,
}

/// One session under review.
pub struct Opened {
    /// Its recording, if it has one (exports are written beside it).
    pub path: Option<PathBuf>,
    pub name: String,
    pub view: SessionView,
    /// The notes of its recording (None: a session without a recording).
    pub notes: Option<NotesForm>,
    pub share: AnonymisePanel,
    /// Where exports go: the recording's folder unless the clinician picks another.
    pub export_to: PathField,
}

impl Opened {
    /// `path`'s session, its notes read from disk.
    fn new(path: Option<PathBuf>, name: String, view: SessionView, recordings: &Path) -> Self {
        let folder = path
            .as_deref()
            .and_then(Path::parent)
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(recordings);
        Self {
            export_to: PathField::new(EXPORT_FOLDER, Pick::Folder, folder.display().to_string()),
            notes: path.as_deref().map(NotesForm::open),
            path,
            name,
            view,
            share: AnonymisePanel::default(),
        }
    }
}

/// The events of a recording, read back.
fn read_recording(path: &Path) -> Result<SessionView, String> {
    crate::session::review::Recording::open(path)
        .map(|r| SessionView::from_events(&r.events))
        .map_err(|e| e.to_string())
}

type Loaded = Result<Opened, String>;

/// The field for the folder exports go to.
pub const EXPORT_FOLDER: &str = "Export folder";
pub const RECORDING_PATH: &str = "Recording path";
pub const EXPORT_REPORT: &str = "Export report";

pub struct ReviewPage {
    pub a: Option<Opened>,
    pub b: Option<Opened>,
    loading: Vec<(Slot, Receiver<Loaded>)>,
    pub open_field: PathField,
    pub folder: Vec<PathBuf>,
    pub message: Option<String>,
}

impl ReviewPage {
    pub fn new(shared: &Shared) -> Self {
        let mut page = Self {
            a: None,
            b: None,
            loading: Vec::new(),
            open_field: PathField::new(
                RECORDING_PATH,
                Pick::Open {
                    what: "StimLoop recording",
                    extensions: &["mcap"],
                },
                "",
            ),
            folder: Vec::new(),
            message: None,
        };
        page.refresh(shared);
        page
    }

    fn refresh(&mut self, shared: &Shared) {
        let mut found: Vec<PathBuf> = std::fs::read_dir(&shared.paths.recordings)
            .map(|d| {
                d.filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                    .collect()
            })
            .unwrap_or_default();
        found.sort();
        found.reverse();
        self.folder = found;
    }

    pub fn loading(&self) -> bool {
        !self.loading.is_empty()
    }

    pub fn slot(&self, slot: Slot) -> Option<&Opened> {
        match slot {
            Slot::A => self.a.as_ref(),
            Slot::B => self.b.as_ref(),
        }
    }

    pub fn slot_mut(&mut self, slot: Slot) -> Option<&mut Opened> {
        match slot {
            Slot::A => self.a.as_mut(),
            Slot::B => self.b.as_mut(),
        }
    }

    pub fn poll(&mut self, shared: &mut Shared) {
        for o in self.a.iter_mut().chain(self.b.iter_mut()) {
            o.share.poll();
        }
        let mut done = Vec::new();
        self.loading.retain(|(slot, rx)| match rx.try_recv() {
            Ok(r) => {
                done.push((*slot, r));
                false
            }
            Err(std::sync::mpsc::TryRecvError::Empty) => true,
            Err(_) => false,
        });
        for (slot, result) in done {
            match result {
                Ok(opened) => {
                    if let Some(p) = &opened.path {
                        shared.settings.remember_recording(p.clone());
                    }
                    self.message = None;
                    match slot {
                        Slot::A => self.a = Some(opened),
                        Slot::B => self.b = Some(opened),
                    }
                }
                Err(e) => self.message = Some(e),
            }
        }
    }

    pub fn apply(&mut self, action: Action, shared: &mut Shared) {
        match action {
            Action::Open(slot, path) => {
                let (tx, rx) = channel();
                let (ctx, recordings) = (shared.ctx.clone(), shared.paths.recordings.clone());
                std::thread::spawn(move || {
                    let r = read_recording(&path).map(|view| {
                        Opened::new(Some(path.clone()), file_name(&path), view, &recordings)
                    });
                    let _ = tx.send(r);
                    ctx.request_repaint();
                });
                self.loading.push((slot, rx));
            }
            Action::Show(slot, path, view) => {
                let name = path
                    .as_deref()
                    .map_or("session just run".to_owned(), file_name);
                if let Some(p) = &path {
                    shared.settings.remember_recording(p.clone());
                }
                let opened = Opened::new(path, name, *view, &shared.paths.recordings);
                match slot {
                    Slot::A => self.a = Some(opened),
                    Slot::B => self.b = Some(opened),
                }
            }
            Action::Close(Slot::A) => self.a = self.b.take(),
            Action::Close(Slot::B) => self.b = None,
            Action::ExportCsv(slot) => {
                let Some(o) = self.slot(slot) else { return };
                let to = export_path(o, "csv");
                self.message = Some(match write_csv(&o.view, &to) {
                    Ok(()) => format!("wrote {}{}", to.display(), notes_beside(o, &to)),
                    Err(e) => format!("cannot write {}: {e}", to.display()),
                });
            }
            Action::ExportPng(slot) => {
                let Some(o) = self.slot(slot) else { return };
                let to = export_path(o, "png");
                let log = episode_log(&o.view);
                let title = o.name.clone();
                self.message = Some(
                    match crate::report::plot_runs(&to, &title, &[("session", &log)]) {
                        Ok(()) => format!("wrote {}{}", to.display(), notes_beside(o, &to)),
                        Err(e) => e.to_string(),
                    },
                );
            }
            Action::ExportReport(slot) => {
                let Some(o) = self.slot(slot) else { return };
                let Some(recording) = &o.path else { return };
                let to = export_path(o, "pdf");
                self.message = Some(match write_pdf_report(recording, &to) {
                    Ok(pages) => format!(
                        "wrote {} ({pages} pages){}",
                        to.display(),
                        notes_beside(o, &to)
                    ),
                    Err(e) => e,
                });
            }
            Action::SaveNotes(slot) => {
                if let Some(form) = self.slot_mut(slot).and_then(|o| o.notes.as_mut()) {
                    // The outcome is shown in the form.
                    let _ = form.save();
                }
            }
            Action::Anonymise(slot) => {
                let ctx = shared.ctx.clone();
                if let Some(o) = self.slot_mut(slot)
                    && let Some(path) = &o.path
                {
                    o.share.start(path, move || ctx.request_repaint());
                }
            }
            Action::RefreshFolder => self.refresh(shared),
        }
    }

    pub fn ui(&mut self, ui: &mut Ui, shared: &Shared, out: &mut Vec<Command>) {
        let act = |out: &mut Vec<Command>, a| out.push(Command::Review(a));
        ui.heading("Review recordings");
        ui.horizontal(|ui| {
            let (_, picked) =
                self.open_field
                    .ui(ui, shared.native_dialogs, &shared.paths.recordings);
            let path = self.open_field.path();
            if ui.button("Open").clicked() || picked {
                act(out, Action::Open(Slot::A, path.clone()));
            }
            if ui
                .add_enabled(self.a.is_some(), egui::Button::new("Open to compare"))
                .clicked()
            {
                act(out, Action::Open(Slot::B, path));
            }
            if self.loading() {
                ui.spinner();
            }
        });
        if let Some(m) = &self.message {
            warn_text(ui, m.as_str());
        }
        egui::CollapsingHeader::new("Recent and recorded sessions")
            .default_open(self.a.is_none())
            .show(ui, |ui| {
                if ui.button("Refresh recordings").clicked() {
                    act(out, Action::RefreshFolder);
                }
                let recent = shared.settings.recent_recordings.iter();
                let mut seen = std::collections::HashSet::new();
                for path in recent
                    .chain(&self.folder)
                    .filter(|p| seen.insert(p.to_path_buf()))
                {
                    ui.horizontal(|ui| {
                        ui.label(path.display().to_string());
                        if ui.button(format!("Open {}", file_name(path))).clicked() {
                            act(out, Action::Open(Slot::A, path.clone()));
                        }
                        if self.a.is_some()
                            && ui.button(format!("Compare {}", file_name(path))).clicked()
                        {
                            act(out, Action::Open(Slot::B, path.clone()));
                        }
                    });
                }
            });
        let Some(a) = &mut self.a else {
            ui.label("Open a recording to review it.");
            return;
        };
        let height = if self.b.is_some() { 150.0 } else { 200.0 };
        let native = shared.native_dialogs;
        egui::ScrollArea::vertical().show(ui, |ui| match &mut self.b {
            None => recording_ui(ui, a, Slot::A, height, native, out),
            Some(b) => {
                ui.columns(2, |cols| {
                    recording_ui(&mut cols[0], a, Slot::A, height, native, out);
                    recording_ui(&mut cols[1], b, Slot::B, height, native, out);
                });
            }
        });
    }
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map_or(String::new(), |n| n.to_string_lossy().into_owned())
}

fn recording_ui(
    ui: &mut Ui,
    o: &mut Opened,
    slot: Slot,
    height: f32,
    native_dialogs: bool,
    out: &mut Vec<Command>,
) {
    let act = |out: &mut Vec<Command>, a| out.push(Command::Review(a));
    let tag = slot_tag(slot);
    ui.horizontal(|ui| {
        ui.strong(o.name.as_str());
        if ui.button(format!("Export CSV{tag}")).clicked() {
            act(out, Action::ExportCsv(slot));
        }
        if ui.button(format!("Export PNG plot{tag}")).clicked() {
            act(out, Action::ExportPng(slot));
        }
        if ui
            .add_enabled(o.path.is_some(), egui::Button::new(format!("{EXPORT_REPORT}{tag}")))
            .on_hover_text("A PDF: the patient's id, the limits, the metrics, the safety events, the notes and the plots")
            .on_disabled_hover_text("Only a recorded session has a report")
            .clicked()
        {
            act(out, Action::ExportReport(slot));
        }
        if ui.button(format!("Close{tag}")).clicked() {
            act(out, Action::Close(slot));
        }
    });
    o.export_to.label = format!("{EXPORT_FOLDER}{tag}");
    let start = o.export_to.path();
    o.export_to.ui(ui, native_dialogs, &start);
    if let Some(info) = &o.view.info {
        let version = info
            .profile_version
            .map_or_else(|| "version not recorded".into(), |v| format!("version {v}"));
        ui.label(format!(
            "patient {} · profile {version} · {} · {} · task {} · {} episodes{}",
            info.profile.id,
            info.plant,
            info.controller,
            info.task,
            info.episodes,
            if info.simulated { " · simulated" } else { "" }
        ));
    }
    if let Some(why) = o.view.stop_unconfirmed() {
        ui.colored_label(
            ui.visuals().error_fg_color,
            format!("This session's final Stop was never acknowledged by the stimulator ({why})."),
        );
    }
    let limits = o.view.limits();
    if limits.total() > 0 {
        ui.label(format!("Limits applied as designed: {limits}"));
    }
    metrics_table(ui, &o.view, slot);
    if let Some(form) = &mut o.notes {
        egui::CollapsingHeader::new(format!("Session notes{}", slot_tag(slot)))
            .id_salt(("notes", slot as u8))
            .default_open(true)
            .show(ui, |ui| {
                if form.ui(ui, &format!("review-notes-{slot:?}")) {
                    act(out, Action::SaveNotes(slot));
                }
            });
    }
    if let Some(path) = &o.path
        && o.share.ui(ui, path, native_dialogs)
    {
        act(out, Action::Anonymise(slot));
    }
    // Plots of both slots share one link group: zoom one, the others follow.
    session_plots(
        ui,
        &o.view,
        &format!("review-{slot:?}"),
        TimeWindow::Review,
        height,
    );
}

/// Tells the compared session's buttons apart.
fn slot_tag(slot: Slot) -> &'static str {
    if slot == Slot::A { "" } else { " (compared)" }
}

fn metrics_table(ui: &mut Ui, view: &SessionView, slot: Slot) {
    let versions = &view.policy_versions;
    let rows: Vec<(String, Metrics, Option<String>)> = view
        .episode_metrics()
        .into_iter()
        .map(|(episode, metrics)| {
            let version = versions.of_episode(episode).map(|v| v.to_string());
            (format!("episode {}", episode + 1), metrics, version)
        })
        .chain(std::iter::once((
            "whole session".to_owned(),
            view.metrics(),
            None,
        )))
        .collect();
    let policy = rows.iter().any(|r| r.2.is_some());
    let unit = view.tracking().unit();
    egui::Grid::new(("metrics", slot as u8))
        .striped(true)
        .show(ui, |ui| {
            for h in [
                "",
                "RMSE",
                "1st half",
                "2nd half",
                "overshoots",
                "mean",
                "max",
            ] {
                ui.strong(h);
            }
            if policy {
                ui.strong("policy");
            }
            ui.end_row();
            for (name, m, version) in rows {
                ui.label(name);
                ui.label(format!("{:.2} {unit}", m.rmse_deg));
                ui.label(format!("{:.2}", m.rmse_first_half_deg));
                ui.label(format!("{:.2}", m.rmse_second_half_deg));
                ui.label(format!("{}", m.overshoot_count));
                ui.label(format!("{:.1}", m.overshoot_mean_deg));
                ui.label(format!("{:.1}", m.overshoot_max_deg));
                if let Some(version) = version {
                    ui.label(version);
                }
                ui.end_row();
            }
        });
}
