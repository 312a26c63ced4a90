//! Prepare: choose the controller. PID is always available; a saved policy (shipped or trained
//! here) is loaded and checked on a background thread; or a new one is pre-trained in simulation
//! for this patient's arm, with progress, a learning curve and cancel; personalised, around a
//! twin fitted to the patient's own recordings.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, channel};

use eframe::egui::{self, Ui};
use egui_plot::{Line, Plot, PlotPoints};

use super::app::{Command, Page, Shared};
use super::file_dialog::{PathField, Pick};
use super::widgets::{number_field, warn_text};
use crate::control::rl::agent::{Agent, Manifest};
use crate::control::rl::config::RlConfig;
use crate::services::learner::{Personalise, TrainJob, TrainMsg, Training, twin_candidates};
use crate::services::recordings_index::IndexJob;
use crate::session::controller::pid_gains;
use crate::session::review::index::RecordingsIndex;
use crate::units::Plant;

mod personalise;
use personalise::twin_fit_text;

/// The controller sessions will use.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerPick {
    Pid,
    Policy(PathBuf),
}

impl std::fmt::Display for ControllerPick {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ControllerPick::Pid => write!(f, "PID"),
            ControllerPick::Policy(p) => write!(f, "policy {}", p.display()),
        }
    }
}

/// A policy folder found on disk.
#[derive(Debug, Clone)]
pub struct PolicyEntry {
    pub dir: PathBuf,
    pub plant: Plant,
    pub episodes: usize,
}

pub enum Action {
    UsePid,
    Load(PathBuf),
    /// Tick or untick "Personalise from this patient's recordings" (ticking indexes them).
    Personalise(bool),
    StartTraining,
    CancelTraining,
    Refresh,
    Continue,
}

pub struct PreparePage {
    pub policies: Vec<PolicyEntry>,
    loading: Option<(PathBuf, Receiver<Result<(), String>>)>,
    pub training: Option<Training>,
    /// Mean absolute tracking error per training episode, deg (rpm on the bike).
    pub curve: Vec<f64>,
    pub episodes: usize,
    /// Learning settings of a pre-training (tests shorten them), before the plant's reward
    /// recipe ([`RlConfig::recipe_for`]) and, on an arm, residual learning on the profile's PID
    /// ([`RlConfig::residual_on_arms`]).
    pub config: RlConfig,
    /// Episodes the fatigue estimate is calibrated on after a pre-training.
    pub probe_episodes: usize,
    /// Episodes the fatigue head is refitted on after a pre-training, before its calibration.
    pub head_refit_episodes: usize,
    pub message: Option<String>,
    /// A policy folder elsewhere (another computer's training, a colleague's).
    pub other: PathField,
    /// Pre-train around a twin fitted to the patient's recordings.
    pub personalise: bool,
    /// Replays the twin's fit may use (tests shorten it).
    pub twin_evaluations: usize,
    /// How the last personalised pre-training's twin fitted.
    pub twin_fit: Option<String>,
    /// The recordings folder, indexed when personalising is ticked or refreshed (only new
    /// files are read).
    index_job: Option<IndexJob>,
    index: Option<RecordingsIndex>,
    /// The patient's newest calibration in the recordings folder, looked for with the index.
    pub calibration: Option<PathBuf>,
}

pub const OTHER_POLICY: &str = "Policy folder";
pub const PERSONALISE: &str = "Personalise from this patient's recordings";

impl PreparePage {
    pub fn new(shared: &Shared) -> Self {
        let mut page = Self {
            policies: Vec::new(),
            loading: None,
            training: None,
            curve: Vec::new(),
            episodes: 30,
            config: RlConfig::default(),
            probe_episodes: 10,
            head_refit_episodes: crate::control::rl::fatigue_estimate::REFIT_EPISODES,
            message: None,
            other: PathField::new(OTHER_POLICY, Pick::Folder, ""),
            personalise: false,
            twin_evaluations: 1500,
            twin_fit: None,
            index_job: None,
            index: None,
            calibration: None,
        };
        page.refresh(shared);
        page
    }

    /// Policy folders (with a readable manifest) in the shipped and the trained folders.
    fn refresh(&mut self, shared: &Shared) {
        let mut found = Vec::new();
        for root in [&shared.paths.shipped_policies, &shared.paths.policies] {
            let Ok(dirs) = std::fs::read_dir(root) else {
                continue;
            };
            for dir in dirs.filter_map(|d| d.ok().map(|d| d.path())) {
                if let Some(m) = read_manifest(&dir) {
                    found.push(PolicyEntry {
                        dir,
                        plant: m.plant,
                        episodes: m.training.episodes,
                    });
                }
            }
        }
        found.sort_by(|a, b| a.dir.cmp(&b.dir));
        self.policies = found;
    }

    fn index_recordings(&mut self, shared: &Shared) {
        let ctx = shared.ctx.clone();
        let folder = shared.paths.recordings.clone();
        let wake = move || ctx.request_repaint();
        self.index_job = Some(match &shared.profile {
            Some(p) => IndexJob::start_with_calibration(folder, p.id.clone(), p.plant, wake),
            None => IndexJob::start(folder, wake),
        });
    }

    /// The patient's recordings that stimulated, newest first: what a twin can be fitted to
    /// (the learner passes over those of another plant).
    pub fn twin_recordings(&self, patient_id: &str) -> Vec<PathBuf> {
        self.index
            .as_ref()
            .map_or_else(Vec::new, |index| twin_candidates(index, patient_id))
    }

    /// The recordings folder is being indexed for personalising.
    pub fn indexing(&self) -> bool {
        self.index_job.is_some()
    }

    pub fn busy(&self) -> bool {
        self.training.is_some() || self.loading.is_some()
    }

    pub fn poll(&mut self, shared: &mut Shared) {
        if let Some(job) = &mut self.index_job
            && let Some(index) = job.poll()
        {
            self.index = Some(index);
            self.calibration = job.calibration.take();
            self.index_job = None;
        }
        if let Some((dir, rx)) = &self.loading
            && let Ok(result) = rx.try_recv()
        {
            match result {
                Ok(()) => {
                    shared.controller = ControllerPick::Policy(dir.clone());
                    self.message = Some(format!("loaded {}", dir.display()));
                }
                Err(e) => self.message = Some(format!("cannot use {}: {e}", dir.display())),
            }
            self.loading = None;
        }
        let Some(training) = &self.training else {
            return;
        };
        let mut finished = false;
        for m in training.rx.try_iter() {
            match m {
                TrainMsg::Episode {
                    mean_abs_error_deg, ..
                } => self.curve.push(mean_abs_error_deg),
                TrainMsg::Twin(fitted) => self.twin_fit = Some(twin_fit_text(&fitted)),
                TrainMsg::Saved(dir) => {
                    self.message = Some(format!("trained and saved {}", dir.display()));
                    shared.controller = ControllerPick::Policy(dir);
                    finished = true;
                }
                TrainMsg::Cancelled => {
                    self.message = Some("training cancelled; nothing saved".into());
                    finished = true;
                }
                TrainMsg::Failed(e) => {
                    self.message = Some(format!("training failed: {e}"));
                    finished = true;
                }
            }
        }
        if finished {
            self.training = None;
            self.refresh(shared);
        }
    }

    pub fn apply(&mut self, action: Action, shared: &mut Shared) {
        match action {
            Action::UsePid => shared.controller = ControllerPick::Pid,
            Action::Refresh => {
                self.refresh(shared);
                if self.personalise {
                    self.index_recordings(shared);
                }
            }
            Action::Load(dir) => {
                let Some(profile) = &shared.profile else {
                    return;
                };
                let (tx, rx) = channel();
                let (plant, ctx, path) = (profile.plant, shared.ctx.clone(), dir.clone());
                // Loading builds the networks (tch): off the UI thread.
                std::thread::spawn(move || {
                    let r = Agent::load(&path, Some(plant))
                        .map(drop)
                        .map_err(|e| e.to_string());
                    let _ = tx.send(r);
                    ctx.request_repaint();
                });
                self.loading = Some((dir, rx));
            }
            Action::Personalise(on) => {
                self.personalise = on;
                if on {
                    self.index_recordings(shared);
                }
            }
            Action::StartTraining => {
                let Some(profile) = &shared.profile else {
                    return;
                };
                if self.training.is_some() {
                    return;
                }
                let personalise = if self.personalise && profile.plant != Plant::Cycling {
                    if self.twin_recordings(&profile.id).is_empty() && self.calibration.is_none() {
                        self.message = Some(format!(
                            "no recording or calibration of {} with stimulation to personalise \
                             from",
                            profile.id
                        ));
                        return;
                    }
                    Some(Personalise {
                        recordings: shared.paths.recordings.clone(),
                        patient_id: profile.id.clone(),
                        evaluations: self.twin_evaluations,
                        continue_from: continued_policy(self, shared, profile.plant),
                    })
                } else {
                    None
                };
                let stamp = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_secs());
                let job = TrainJob {
                    plant: profile.plant,
                    config: self
                        .config
                        .clone()
                        .recipe_for(profile.plant)
                        .residual_on_arms(profile.plant, pid_gains(profile)),
                    episodes: self.episodes,
                    seed: stamp,
                    out_dir: crate::session::naming::new_policy_folder(
                        &shared.paths.policies,
                        &profile.id,
                        self.episodes,
                        &chrono::Local::now(),
                    ),
                    profile: profile.clone(),
                    probe_episodes: self.probe_episodes,
                    head_refit_episodes: self.head_refit_episodes,
                    personalise,
                };
                self.curve.clear();
                self.message = None;
                self.twin_fit = None;
                let ctx = shared.ctx.clone();
                self.training = Some(Training::spawn(job, move || ctx.request_repaint()));
            }
            Action::CancelTraining => {
                if let Some(t) = &self.training {
                    t.cancel();
                }
            }
            Action::Continue => shared.page = Page::Run,
        }
    }

    pub fn ui(&mut self, ui: &mut Ui, shared: &Shared, out: &mut Vec<Command>) {
        let act = |out: &mut Vec<Command>, a| out.push(Command::Prepare(a));
        ui.heading("Prepare the controller");
        let Some(profile) = &shared.profile else {
            warn_text(ui, "Choose a patient first (Patients page).");
            return;
        };
        ui.label(format!("In use: {}", shared.controller));
        if let Some(m) = &self.message {
            ui.label(m.as_str());
        }
        ui.separator();
        if ui
            .radio(
                shared.controller == ControllerPick::Pid,
                "PID (always available)",
            )
            .clicked()
        {
            act(out, Action::UsePid);
        }
        ui.label("Saved policies:");
        for p in &self.policies {
            let fits = p.plant == profile.plant;
            let chosen = shared.controller == ControllerPick::Policy(p.dir.clone());
            let text = format!("{} ({}, {} episodes)", p.dir.display(), p.plant, p.episodes);
            let button = ui.add_enabled(fits && !self.busy(), egui::RadioButton::new(chosen, text));
            if button.clicked() {
                act(out, Action::Load(p.dir.clone()));
            }
        }
        if self.loading.is_some() {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label("loading policy…");
            });
        }
        ui.horizontal(|ui| {
            let (_, picked) = self
                .other
                .ui(ui, shared.native_dialogs, &shared.paths.policies);
            let path = self.other.path();
            let usable = !path.as_os_str().is_empty() && !self.busy();
            if ui
                .add_enabled(usable, egui::Button::new("Use this policy"))
                .clicked()
                || (picked && usable)
            {
                act(out, Action::Load(path));
            }
        });
        if ui.button("Refresh policies").clicked() {
            act(out, Action::Refresh);
        }
        ui.separator();
        ui.label(format!(
            "Pre-train a new policy in simulation for the {}, stimulating through this \
             patient's levels and limits as sessions do:",
            profile.plant
        ));
        match &self.training {
            None => {
                number_field(ui, "Training episodes", &mut self.episodes, 1..=500, "");
                let continued = continued_policy(self, shared, profile.plant);
                let ready = self.personalise_ui(ui, profile, continued.as_deref(), out);
                if ui
                    .add_enabled(
                        ready && !self.busy(),
                        egui::Button::new("Start pre-training"),
                    )
                    .clicked()
                {
                    act(out, Action::StartTraining);
                }
            }
            Some(t) => {
                let done = self.curve.len() as f32 / t.job.episodes.max(1) as f32;
                let text = if self.curve.len() < t.job.episodes {
                    format!("episode {} of {}", self.curve.len(), t.job.episodes)
                } else {
                    // The head's refit and the calibration run after the last episode.
                    format!(
                        "{} episodes done: fitting and measuring the fatigue estimate",
                        t.job.episodes
                    )
                };
                ui.add(egui::ProgressBar::new(done).text(text));
                if ui.button("Cancel training").clicked() {
                    act(out, Action::CancelTraining);
                }
            }
        }
        if let Some(fit) = &self.twin_fit {
            ui.label(fit.as_str());
        }
        if !self.curve.is_empty() {
            let unit = shared
                .profile
                .as_ref()
                .map_or("deg", |p| p.plant.tracking().unit());
            let points: Vec<[f64; 2]> = self
                .curve
                .iter()
                .enumerate()
                .map(|(i, e)| [i as f64 + 1.0, *e])
                .collect();
            Plot::new("learning-curve")
                .height(200.0)
                .x_axis_label("episode")
                .y_axis_label(format!("mean |error|, {unit}"))
                .show(ui, |plot| {
                    plot.line(Line::new("learning curve", PlotPoints::new(points)));
                });
        }
        ui.separator();
        if ui.button("Continue to Run ▶").clicked() {
            act(out, Action::Continue);
        }
    }
}

/// The policy personalising goes on training: the one in use, where it is for `plant` (one
/// found on disk, or else its manifest read).
fn continued_policy(page: &PreparePage, shared: &Shared, plant: Plant) -> Option<PathBuf> {
    let ControllerPick::Policy(dir) = &shared.controller else {
        return None;
    };
    let found = match page.policies.iter().find(|p| p.dir == *dir) {
        Some(p) => p.plant,
        None => read_manifest(dir)?.plant,
    };
    (found == plant).then(|| dir.clone())
}

fn read_manifest(dir: &Path) -> Option<Manifest> {
    let text = std::fs::read_to_string(dir.join("manifest.json")).ok()?;
    serde_json::from_str(&text).ok()
}
