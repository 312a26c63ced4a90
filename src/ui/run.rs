//! Run: start, pause and stop a session; the emergency stop (button and space bar, drawn by the
//! shell on every page while a session runs); live plots over a sliding window; episode and rest
//! countdown, fine-tuning status, and every safety event with its reason; once it has ended, the
//! notes form for its recording. The session runs on its own thread (`SessionHandle`); this page
//! only reads its events and sends it commands. Recordings are named by `session::naming`.

use crate::units::Tracking;
use std::path::PathBuf;

use eframe::egui::{self, RichText, Ui};

use super::app::{Command, Page, Shared};
use super::connect::Connection;
use super::notes_form::NotesForm;
use super::plots::{TimeWindow, session_plots, window_picker};
use super::prepare::ControllerPick;
use super::review::{self, ReviewPage};
use super::widgets::{labelled, number_field, warn_text};
use crate::model::patient::PatientSpec;
use crate::safety::EmergencyStop;
use crate::services::profile_store::ProfileStore;
use crate::session::clock::Pace;
use crate::session::events::{EndReason, UNCONFIRMED_STOP_ADVICE};
use crate::session::runner::{
    ControllerChoice, RigChoice, SessionConfig, SessionHandle, TaskChoice,
};
use crate::session::view::{Phase, SessionView};
use crate::task::builtin::TaskName;

pub enum Action {
    Start,
    Pause,
    Resume,
    Stop,
    /// Open the finished session's recording on the Review page.
    Review,
    /// Save the finished session's notes.
    SaveNotes,
}

/// How the next session runs (the clinician's choices on this page).
#[derive(Debug, Clone)]
pub struct RunSettings {
    pub task: TaskName,
    pub episodes: usize,
    pub episode_s: f64,
    pub rest_s: f64,
    pub fine_tune: bool,
    /// The patient starts rested (the fatigue estimate's first episode starts from none).
    pub rested_at_start: bool,
    pub record: bool,
    /// Simulated patient only: run as fast as the computer can (demos, tests).
    pub fast: bool,
    pub window_s: f64,
    pub seed: u64,
}

impl Default for RunSettings {
    fn default() -> Self {
        Self {
            task: TaskName::Periodic,
            episodes: 2,
            episode_s: 60.0,
            rest_s: 20.0,
            fine_tune: false,
            rested_at_start: true,
            record: true,
            fast: false,
            window_s: 60.0,
            seed: 1,
        }
    }
}

/// The session under way (or just ended) and what it published.
pub struct Live {
    pub handle: SessionHandle,
    estop: EmergencyStop,
    pub view: SessionView,
    pub recording: Option<PathBuf>,
    pub emergency_pressed: bool,
    /// The notes of its recording, once the session has ended.
    pub notes: Option<NotesForm>,
}

#[derive(Default)]
pub struct RunPage {
    pub settings: RunSettings,
    pub live: Option<Live>,
    pub message: Option<String>,
}

impl RunPage {
    /// A session is running (the emergency stop is shown and armed): until its thread has
    /// finished, not only until its end was published, since the thread still sends the final
    /// Stop (retried while unacknowledged), closes the recording and releases the ports.
    pub fn session_live(&self) -> bool {
        self.live.as_ref().is_some_and(|l| !l.handle.is_finished())
    }

    /// Presses the emergency stop now, not after the UI pass: the session thread sees it on its
    /// next step and sends Stop.
    pub fn emergency_stop(&mut self) {
        if let Some(live) = &mut self.live {
            live.estop.press();
            live.handle.press_emergency_stop();
            live.emergency_pressed = true;
        }
    }

    pub fn poll(&mut self, _shared: &mut Shared) {
        let ended = !self.session_live();
        if let Some(live) = &mut self.live {
            for event in live.handle.events().try_iter() {
                live.view.apply(&event);
            }
            if ended
                && live.notes.is_none()
                && let Some(recording) = &live.recording
            {
                live.notes = Some(NotesForm::open(recording));
            }
        }
    }

    fn start(&mut self, shared: &mut Shared) -> Result<(), String> {
        let profile = shared.profile.clone().ok_or("choose a patient first")?;
        let connection = shared
            .connection
            .clone()
            .ok_or("connect first (Connect page)")?;
        let s = &self.settings;
        let rig = match connection {
            Connection::Simulated => RigChoice::Simulated {
                patient: PatientSpec::typical(profile.plant),
            },
            // Opened on the session thread: the UI never waits on a port.
            Connection::Hardware { stimulator, sensor } => RigChoice::Hardware {
                stimulator: stimulator.into(),
                sensor: sensor.into(),
            },
        };
        let controller = match &shared.controller {
            ControllerPick::Pid => ControllerChoice::Pid,
            ControllerPick::Policy(dir) => ControllerChoice::Rl {
                policy: dir.clone(),
            },
        };
        let simulated = matches!(rig, RigChoice::Simulated { .. });
        let recording = s.record.then(|| {
            crate::session::naming::new_recording(
                &shared.paths.recordings,
                &profile.id,
                &chrono::Local::now(),
            )
        });
        if let Some(dir) = recording.as_ref().and_then(|r| r.parent()) {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        // The version its history holds, recorded with the session.
        let profile_version = ProfileStore::new(&shared.paths.profiles).version_of(&profile);
        let config = SessionConfig {
            profile,
            profile_version,
            fine_tune: s.fine_tune && matches!(controller, ControllerChoice::Rl { .. }),
            controller,
            task: TaskChoice::Builtin(s.task),
            episodes: s.episodes,
            episode_s: s.episode_s,
            rest_s: s.rest_s,
            rested_at_start: s.rested_at_start,
            pace: if s.fast && simulated {
                Pace::AsFastAsPossible
            } else {
                Pace::RealTime
            },
            record: recording.clone(),
            seed: s.seed,
        };
        let ctx = shared.ctx.clone();
        let handle = SessionHandle::spawn(config, rig, move || ctx.request_repaint())
            .map_err(|e| e.to_string())?;
        if let Some(r) = &recording {
            shared.settings.remember_recording(r.clone());
        }
        self.live = Some(Live {
            estop: handle.emergency_stop(),
            handle,
            view: SessionView::default(),
            recording,
            emergency_pressed: false,
            notes: None,
        });
        Ok(())
    }

    /// The last session's notes, saved if they were edited (a new session replaces the form).
    fn keep_notes(&mut self) -> Result<(), String> {
        match self.live.as_mut().and_then(|l| l.notes.as_mut()) {
            Some(form) if form.dirty() => form
                .save()
                .map_err(|e| format!("the last session's notes are not saved: {e}")),
            _ => Ok(()),
        }
    }

    pub fn apply(&mut self, action: Action, shared: &mut Shared, review: &mut ReviewPage) {
        match action {
            Action::Start => {
                if self.session_live() {
                    return;
                }
                self.message = self.keep_notes().and_then(|()| self.start(shared)).err();
            }
            Action::Pause => self.live.iter().for_each(|l| l.handle.pause()),
            Action::Resume => self.live.iter().for_each(|l| l.handle.resume()),
            Action::Stop => self.live.iter().for_each(|l| l.handle.stop()),
            Action::Review => {
                if let Some(live) = &mut self.live {
                    let view = Box::new(live.view.clone());
                    let show = review::Action::Show(review::Slot::A, live.recording.clone(), view);
                    review.apply(show, shared);
                    // The notes go along, edits not saved yet included (this page reads them
                    // from disk again when it is shown next).
                    if let (Some(form), Some(opened)) = (live.notes.take(), review.a.as_mut()) {
                        opened.notes = Some(form);
                    }
                    shared.page = Page::Review;
                }
            }
            Action::SaveNotes => {
                if let Some(form) = self.live.as_mut().and_then(|l| l.notes.as_mut()) {
                    let _ = form.save(); // the outcome is shown in the form
                }
            }
        }
    }

    /// A new patient's session defaults (episodes, lengths, fine-tuning).
    pub fn take_defaults(&mut self, c: &crate::profile::ControllerSettings) {
        let s = &mut self.settings;
        s.episodes = c.episodes;
        s.episode_s = c.episode_s;
        s.rest_s = c.rest_s;
        s.fine_tune = c.fine_tune;
    }

    /// Ends a running session (window closed): a normal stop, then the session sends Stop.
    pub fn shutdown(&mut self) {
        if let Some(live) = &self.live {
            live.handle.stop();
        }
    }

    pub fn ui(&mut self, ui: &mut Ui, shared: &Shared, out: &mut Vec<Command>) {
        let act = |out: &mut Vec<Command>, a| out.push(Command::Run(a));
        ui.heading("Run a session");
        let live = self.session_live();
        if !live {
            self.settings_ui(ui, shared);
            let ready = shared.profile.is_some() && shared.connection.is_some();
            if !ready {
                warn_text(ui, "Choose a patient and pass the connection check first.");
            }
            if ui
                .add_enabled(
                    ready,
                    egui::Button::new(RichText::new("▶ Start session").strong()),
                )
                .clicked()
            {
                act(out, Action::Start);
            }
        }
        if let Some(m) = &self.message {
            warn_text(ui, m.as_str());
        }
        let Some(session) = &self.live else { return };
        let view = &session.view;
        ui.horizontal(|ui| {
            if live {
                if matches!(view.phase, Phase::Paused) {
                    if ui.button("Resume").clicked() {
                        act(out, Action::Resume);
                    }
                } else if ui.button("Pause").clicked() {
                    act(out, Action::Pause);
                }
                if ui.button("Stop session").clicked() {
                    act(out, Action::Stop);
                }
            } else if ui.button("Review this session").clicked() {
                act(out, Action::Review);
            }
            ui.separator();
            status_line(ui, view, session.emergency_pressed);
        });
        if !live && let Some(form) = self.live.as_mut().and_then(|l| l.notes.as_mut()) {
            egui::CollapsingHeader::new("Session notes")
                .default_open(true)
                .show(ui, |ui| {
                    if form.ui(ui, "run-notes") {
                        act(out, Action::SaveNotes);
                    }
                });
        }
        let Some(session) = &self.live else { return };
        let view = &session.view;
        if let Some((_, u)) = view.learner.last() {
            ui.label(u.describe());
        }
        safety_list(ui, view);
        window_picker(ui, &mut self.settings.window_s);
        let height = ((ui.available_height() - 30.0) / 3.0).clamp(100.0, 260.0);
        session_plots(
            ui,
            view,
            "run",
            TimeWindow::Live {
                seconds: self.settings.window_s,
            },
            height,
        );
    }

    fn settings_ui(&mut self, ui: &mut Ui, shared: &Shared) {
        let s = &mut self.settings;
        // The tasks of the patient's plant only (an elbow trajectory cannot be pedalled).
        let plant = shared.profile.as_ref().map(|p| p.plant);
        if let Some(plant) = plant.filter(|&p| !s.task.fits(p)) {
            s.task = TaskName::default_for(plant);
        }
        labelled(ui, "Task", |ui| {
            egui::ComboBox::from_id_salt("task")
                .selected_text(s.task.name())
                .show_ui(ui, |ui| {
                    let tasks = [
                        TaskName::Periodic,
                        TaskName::Ramps,
                        TaskName::Random,
                        TaskName::Horizontal6Min,
                        TaskName::CadenceSteps,
                        TaskName::CadenceRamps,
                    ];
                    for t in tasks
                        .into_iter()
                        .filter(|t| plant.is_none_or(|p| t.fits(p)))
                    {
                        ui.selectable_value(&mut s.task, t, t.name());
                    }
                })
                .response
        });
        number_field(ui, "Episodes", &mut s.episodes, 1..=50, "");
        number_field(ui, "Episode length", &mut s.episode_s, 10.0..=600.0, " s");
        number_field(
            ui,
            "Rest between episodes",
            &mut s.rest_s,
            0.0..=600.0,
            " s",
        );
        let rl = matches!(shared.controller, ControllerPick::Policy(_));
        let bike = plant == Some(crate::units::Plant::Cycling);
        s.fine_tune &= !bike;
        ui.add_enabled(
            rl && !bike,
            egui::Checkbox::new(&mut s.fine_tune, "Fine-tune the policy between episodes"),
        )
        .on_disabled_hover_text(if bike {
            crate::session::runner::NO_FINE_TUNING_ON_THE_BIKE
        } else {
            "Fine-tuning needs a learning policy (Prepare page)"
        });
        ui.add_enabled(
            rl,
            egui::Checkbox::new(&mut s.rested_at_start, "Patient rested at start"),
        )
        .on_hover_text(
            "No stimulation or exercise of these muscles shortly before: the fatigue estimate \
             starts from none (untick it otherwise; the estimate then waits until it can tell)",
        );
        ui.checkbox(&mut s.record, "Record the session (MCAP)");
        let simulated = matches!(shared.connection, Some(Connection::Simulated));
        ui.add_enabled(
            simulated,
            egui::Checkbox::new(&mut s.fast, "Simulated patient: run faster than real time"),
        );
    }
}

fn status_line(ui: &mut Ui, view: &SessionView, emergency: bool) {
    let countdown = view
        .countdown_s()
        .map_or(String::new(), |s| format!(", {s:.0} s left"));
    let episodes = view.info.as_ref().map_or(0, |i| i.episodes);
    let text = match &view.phase {
        Phase::Waiting => "starting…".to_owned(),
        Phase::Episode { episode, .. } => {
            format!("episode {} of {episodes}{countdown}", episode + 1)
        }
        Phase::Rest { .. } => format!("rest{countdown}"),
        Phase::Paused => "paused (stimulation off)".to_owned(),
        Phase::Ended(EndReason::Completed) => "ended: every episode ran".to_owned(),
        Phase::Ended(EndReason::StoppedByUser) => "ended: stopped by the clinician".to_owned(),
        Phase::Ended(reason @ (EndReason::Safety(_) | EndReason::Rig(_) | EndReason::Fault(_))) => {
            format!("ended: {reason}")
        }
    };
    ui.label(RichText::new(text).strong());
    if let Some(why) = view.stop_unconfirmed() {
        unconfirmed_stop_banner(ui, why);
    } else {
        let (stim, colour) = if view.stimulating() {
            ("● stimulating", egui::Color32::from_rgb(220, 120, 0))
        } else {
            ("○ stimulation off", ui.visuals().text_color())
        };
        ui.colored_label(colour, stim);
        if view.final_stop.is_some() {
            ui.label("(Stop acknowledged by the stimulator)");
        }
    }
    if emergency {
        ui.colored_label(ui.visuals().error_fg_color, "emergency stop pressed");
    }
    match (view.tracking(), view.tracked.last(), view.angle_deg.last()) {
        (Tracking::ElbowAngle, Some(elbow), _) => {
            ui.label(format!("elbow {elbow:.1} deg"));
        }
        (Tracking::Cadence, Some(rpm), Some(crank)) => {
            ui.label(format!("cadence {rpm:.1} rpm, crank {crank:.0} deg"));
        }
        _ => {}
    }
}

/// The final Stop was never acknowledged: nothing on screen may say "off".
fn unconfirmed_stop_banner(ui: &mut Ui, why: &str) {
    egui::Frame::new()
        .fill(egui::Color32::from_rgb(200, 30, 30))
        .inner_margin(8.0)
        .show(ui, |ui| {
            ui.label(
                RichText::new(UNCONFIRMED_STOP_ADVICE)
                    .color(egui::Color32::WHITE)
                    .strong()
                    .size(18.0),
            );
            ui.label(RichText::new(why).color(egui::Color32::WHITE));
        });
}

fn safety_list(ui: &mut Ui, view: &SessionView) {
    let limits = view.limits();
    if limits.total() > 0 {
        ui.label(format!("Limits applied as designed: {limits}"))
            .on_hover_text(
                "Levels the profile's rise limit or max_level lowered: the gate working as \
                 designed, counted per episode.",
            );
    }
    if view.safety.is_empty() {
        return;
    }
    egui::CollapsingHeader::new(format!("Safety events ({})", view.safety.len()))
        .default_open(true)
        .show(ui, |ui| {
            egui::ScrollArea::vertical()
                .max_height(90.0)
                .show(ui, |ui| {
                    for note in view.safety.iter().rev() {
                        let text = format!("{:7.1} s  {}", note.time_s, note.text);
                        if note.stop {
                            ui.colored_label(ui.visuals().error_fg_color, text);
                        } else {
                            warn_text(ui, text);
                        }
                    }
                });
        });
}
