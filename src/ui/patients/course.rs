//! The therapy course of the patient open on the Patients page: every recording of theirs in the
//! recordings folder, newest first, with what each tells (date, duration, controller, task, how
//! it ended, RMSE, highest level, fatigue at the end, time stimulated), trends across the
//! sessions (`course_trends`), opening one in Review and comparing two.
//!
//! The folder is indexed on a thread (`services::recordings_index`, cached in the folder), so
//! the page keeps drawing while thousands of files are read; the last index stays shown until
//! the new one is there.

use std::path::PathBuf;

use eframe::egui::{self, RichText, Ui};

use super::course_trends::{Trends, comparison_ui, trends_ui};
use super::{Action as PatientsAction, act};
use crate::services::recordings_index::IndexJob;
use crate::session::format::utc;
use crate::session::review::index::{Content, IndexEntry, RecordingsIndex, Unreadable};
use crate::session::review::summary::SessionSummary;
use crate::ui::app::{Command, Page, Shared};
use crate::ui::review::{Action as ReviewAction, Slot};
use crate::ui::widgets::{error_colour, warn_text};

pub enum Action {
    /// Show the course (indexes the folder again: only new and changed files are read).
    Show,
    /// Back to the profile editor.
    Hide,
    Refresh,
    /// Pick or unpick a recording to compare (the two picked last are kept).
    ToggleCompare(PathBuf),
}

#[derive(Default)]
pub struct Course {
    /// The course is shown instead of the profile editor.
    pub shown: bool,
    job: Option<IndexJob>,
    /// The last finished index.
    pub index: Option<RecordingsIndex>,
    /// Recordings picked to compare, at most two, in the order picked.
    pub compare: Vec<PathBuf>,
}

/// Column widths of the recordings list, px.
const COLUMNS: [(&str, f32); 11] = [
    ("#", 28.0),
    ("date", 150.0),
    ("duration", 64.0),
    ("controller", 120.0),
    ("task", 80.0),
    ("ended", 170.0),
    ("RMSE", 64.0),
    ("RMSE per episode", 130.0),
    ("highest level", 90.0),
    ("fatigue at end", 140.0),
    ("stimulated", 72.0),
];
const ROW_HEIGHT: f32 = 22.0;
/// Width of the actions after "#" (compare, Open in Review), px.
const ACTIONS_WIDTH: f32 = 190.0;

impl Course {
    pub fn apply(&mut self, action: Action, shared: &Shared) {
        match action {
            Action::Show => {
                self.shown = true;
                self.refresh(shared);
            }
            Action::Hide => self.shown = false,
            Action::Refresh => self.refresh(shared),
            Action::ToggleCompare(path) => {
                if let Some(at) = self.compare.iter().position(|p| *p == path) {
                    self.compare.remove(at);
                } else {
                    self.compare.push(path);
                    if self.compare.len() > 2 {
                        self.compare.remove(0);
                    }
                }
            }
        }
    }

    /// Indexes the recordings folder on a thread (a build under way is cancelled).
    fn refresh(&mut self, shared: &Shared) {
        let ctx = shared.ctx.clone();
        self.job = Some(IndexJob::start(
            shared.paths.recordings.clone(),
            move || {
                ctx.request_repaint();
            },
        ));
    }

    pub fn indexing(&self) -> bool {
        self.job.is_some()
    }

    pub fn poll(&mut self) {
        if let Some(index) = self.job.as_mut().and_then(IndexJob::poll) {
            self.index = Some(index);
            self.job = None;
        }
    }

    /// The patient's recordings, newest first (empty before the first index).
    pub fn recordings(&self, patient_id: &str) -> Vec<&IndexEntry> {
        self.index
            .as_ref()
            .map_or_else(Vec::new, |i| i.of_patient(patient_id))
    }

    /// The patient's trends, session 1 the oldest.
    pub fn trends(&self, patient_id: &str) -> Trends {
        let sessions: Vec<&SessionSummary> = self
            .recordings(patient_id)
            .iter()
            .rev()
            .filter_map(|e| e.session())
            .collect();
        Trends::of(&sessions)
    }

    pub fn ui(&mut self, ui: &mut Ui, patient_id: &str, out: &mut Vec<Command>) {
        self.poll();
        ui.horizontal(|ui| {
            ui.heading(format!("Therapy course of {patient_id}"));
            if ui.button("Refresh recordings").clicked() {
                act(out, PatientsAction::Course(Action::Refresh));
            }
            if let Some(job) = &self.job {
                ui.spinner();
                let p = job.progress;
                ui.label(if p.to_read == 0 {
                    "Listing recordings...".to_owned()
                } else {
                    format!(
                        "Reading recordings: {} of {} ({} from the cache)",
                        p.read,
                        p.to_read,
                        p.files - p.to_read
                    )
                });
            }
        });
        let Some(index) = &self.index else {
            return;
        };
        for problem in [&index.folder_problem, &index.cache_problem]
            .into_iter()
            .flatten()
        {
            warn_text(ui, problem.as_str());
        }
        let rows = index.of_patient(patient_id);
        // Oldest first is session 1: the trends' x axis and the list's "#".
        let sessions: Vec<(usize, &IndexEntry, &SessionSummary)> = rows
            .iter()
            .rev()
            .filter_map(|e| Some((*e, e.session()?)))
            .enumerate()
            .map(|(k, (e, s))| (k + 1, e, s))
            .collect();
        ui.label(format!(
            "{} recordings in {}, newest first; {} could not be read.",
            rows.len(),
            index.folder.display(),
            rows.len() - sessions.len()
        ));
        egui::ScrollArea::vertical()
            .id_salt("course")
            .show(ui, |ui| {
                self.compare_ui(ui, &sessions, out);
                let number = |e: &IndexEntry| {
                    sessions
                        .iter()
                        .find(|(_, s, _)| s.path == e.path)
                        .map(|(k, _, _)| *k)
                };
                list_ui(ui, &rows, &number, &self.compare, out);
                unattributed_ui(ui, index);
                ui.separator();
                let summaries: Vec<&SessionSummary> = sessions.iter().map(|(_, _, s)| *s).collect();
                trends_ui(ui, &Trends::of(&summaries));
            });
    }

    fn compare_ui(
        &self,
        ui: &mut Ui,
        sessions: &[(usize, &IndexEntry, &SessionSummary)],
        out: &mut Vec<Command>,
    ) {
        let picked: Vec<(usize, &IndexEntry, &SessionSummary)> = self
            .compare
            .iter()
            .filter_map(|p| sessions.iter().find(|(_, e, _)| e.path == *p).copied())
            .collect();
        let [a, b] = picked.as_slice() else {
            ui.label("Tick two recordings' \"compare\" boxes to compare them.");
            return;
        };
        // The older one on the left.
        let (a, b) = if a.0 < b.0 { (a, b) } else { (b, a) };
        ui.strong(format!("Comparing session {} and session {}", a.0, b.0));
        comparison_ui(ui, (a.1, a.2), (b.1, b.2));
        if ui.button("Open both in Review").clicked() {
            out.push(Command::Review(ReviewAction::Open(
                Slot::A,
                a.1.path.clone(),
            )));
            out.push(Command::Review(ReviewAction::Open(
                Slot::B,
                b.1.path.clone(),
            )));
            out.push(Command::Goto(Page::Review));
        }
        ui.separator();
    }
}

/// A cell of the list, `width` wide, clipped.
fn cell(ui: &mut Ui, width: f32, add: impl FnOnce(&mut Ui)) {
    ui.allocate_ui_with_layout(
        egui::vec2(width, ROW_HEIGHT),
        egui::Layout::left_to_right(egui::Align::Center),
        |ui| {
            ui.set_width(width);
            ui.set_clip_rect(ui.max_rect().intersect(ui.clip_rect()));
            add(ui);
        },
    );
}

fn list_ui(
    ui: &mut Ui,
    rows: &[&IndexEntry],
    number: &dyn Fn(&IndexEntry) -> Option<usize>,
    compare: &[PathBuf],
    out: &mut Vec<Command>,
) {
    if rows.is_empty() {
        ui.label("No recordings of this patient yet.");
        return;
    }
    // Header and rows scroll sideways together; only the rows in view are laid out, so a course
    // of a thousand sessions draws as fast as one of ten.
    egui::ScrollArea::horizontal()
        .id_salt("course-columns")
        .show(ui, |ui| {
            ui.horizontal(|ui| {
                for (k, (name, width)) in COLUMNS.into_iter().enumerate() {
                    cell(ui, width, |ui| {
                        ui.strong(name);
                    });
                    if k == 0 {
                        cell(ui, ACTIONS_WIDTH, |_| {});
                    }
                }
            });
            egui::ScrollArea::vertical()
                .id_salt("course-list")
                .max_height(ROW_HEIGHT * 12.0)
                .show_rows(ui, ROW_HEIGHT, rows.len(), |ui, range| {
                    for entry in &rows[range] {
                        ui.horizontal(|ui| match &entry.content {
                            Content::Session(s) => {
                                session_row(ui, entry, s, number(entry), compare, out);
                            }
                            Content::Unreadable(u) => unreadable_row(ui, entry, u),
                        });
                    }
                });
        });
}

fn session_row(
    ui: &mut Ui,
    entry: &IndexEntry,
    s: &SessionSummary,
    number: Option<usize>,
    compare: &[PathBuf],
    out: &mut Vec<Command>,
) {
    let texts = row_texts(s);
    cell(ui, COLUMNS[0].1, |ui| {
        ui.label(number.map_or_else(String::new, |k| k.to_string()));
    });
    // The actions first, so they stay in view when the figures scroll sideways.
    cell(ui, ACTIONS_WIDTH, |ui| {
        let mut picked = compare.contains(&entry.path);
        if ui.checkbox(&mut picked, "compare").changed() {
            act(
                out,
                PatientsAction::Course(Action::ToggleCompare(entry.path.clone())),
            );
        }
        if ui.button("Open in Review").clicked() {
            out.push(Command::Review(ReviewAction::Open(
                Slot::A,
                entry.path.clone(),
            )));
            out.push(Command::Goto(Page::Review));
        }
    });
    for (text, (_, width)) in texts.iter().zip(&COLUMNS[1..]) {
        cell(ui, *width, |ui| {
            ui.label(text.as_str()).on_hover_text(entry.file_name());
        });
    }
    // Hook for the session notes (`X.notes.toml` beside `X.mcap`, `session::notes`): the
    // comfort score and a "notes" marker go here, after the figures and before the actions.
}

/// The columns after "#", as text (shared with the comparison).
pub(super) fn row_texts(s: &SessionSummary) -> [String; 10] {
    let number =
        |x: Option<f64>, digits: usize| x.map_or_else(|| "-".into(), |x| format!("{x:.digits$}"));
    let policy = s
        .policy
        .as_ref()
        .and_then(|p| p.file_name())
        .map_or_else(String::new, |n| format!(" {}", n.to_string_lossy()));
    let per_channel = |values: Vec<String>| values.join(" / ");
    [
        utc(s.started_unix_ns),
        format!("{:.1} s", s.duration_s),
        format!("{}{policy}", s.controller.name()),
        s.task.clone(),
        s.ended_text(),
        number(s.rmse_deg, 2),
        s.episodes
            .iter()
            .map(|e| number(e.rmse_deg, 2))
            .collect::<Vec<_>>()
            .join(", "),
        per_channel(s.highest_level.iter().map(u8::to_string).collect()),
        s.fatigue_at_end.as_ref().map_or_else(
            || "-".into(),
            |f| {
                let values = f.per_channel.iter().map(|x| number(*x, 2)).collect();
                format!("{} ({})", per_channel(values), f.source.name())
            },
        ),
        format!("{:.1} s", s.stimulated_s),
    ]
}

fn unreadable_row(ui: &mut Ui, entry: &IndexEntry, u: &Unreadable) {
    cell(ui, COLUMNS[0].1, |_| {});
    cell(ui, ACTIONS_WIDTH, |_| {});
    cell(ui, COLUMNS[1].1, |ui| {
        ui.label(utc(entry.started_unix_ns()));
    });
    let what = if u.cut_off {
        "cut off"
    } else {
        "cannot be read"
    };
    ui.label(RichText::new(format!("{}: {what}", entry.file_name())).color(error_colour(ui)))
        .on_hover_text(u.error.as_str());
    ui.label(RichText::new(u.error.as_str()).small());
}

/// Files that could not be read and do not say whose they are: listed on every patient's
/// course, so that none goes unseen.
fn unattributed_ui(ui: &mut Ui, index: &RecordingsIndex) {
    let bad: Vec<&IndexEntry> = index.unattributed().collect();
    if bad.is_empty() {
        return;
    }
    egui::CollapsingHeader::new(format!(
        "{} files in the recordings folder could not be read",
        bad.len()
    ))
    .id_salt("unattributed")
    .default_open(true)
    .show(ui, |ui| {
        for e in bad {
            if let Content::Unreadable(u) = &e.content {
                ui.label(RichText::new(u.error.as_str()).color(error_colour(ui)));
            }
        }
    });
}
