//! A scripted run of the real app in its real window, for the README screenshots and the
//! screenshot test: the demo patient, the simulated patient, the shipped policy (or the PID), a
//! live session (screenshot `run.png`), stop, the recording in Review (`review.png`), the
//! patient's therapy course in the light theme (`course.png`), quit.
//! It queues the same commands the buttons do. Frame times are written to `frames.txt`.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use eframe::egui;

use super::app::{Command, Page, StimLoopApp};
use super::prepare::{self, ControllerPick};
use super::{connect, patients, run};

/// Session time shown in the Run screenshot, s (real time: the session runs at its own pace).
const RUN_SHOT_AT_S: f64 = 24.0;
/// The whole script gives up after this long.
const TIMEOUT: Duration = Duration::from_secs(150);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    OpenPatient,
    Check,
    Accept,
    Controller,
    WaitController,
    Start,
    WaitRun,
    ShootRun,
    Stop,
    OpenReview,
    WaitReview,
    ShootReview,
    OpenCourse,
    WaitCourse,
    ShootCourse,
    Quit,
}

pub struct Script {
    dir: PathBuf,
    stage: Stage,
    started: Instant,
    /// Frames to wait before the next stage (lets layout settle).
    settle: u32,
    shot: Option<Receiver<Result<(), String>>>,
    frame_ms: Vec<f64>,
}

impl Script {
    pub fn new(dir: PathBuf) -> Self {
        Self {
            dir,
            stage: Stage::OpenPatient,
            started: Instant::now(),
            settle: 0,
            shot: None,
            frame_ms: Vec::new(),
        }
    }

    /// Records how long the last frame's UI pass took, ms.
    pub fn frame_time(&mut self, ms: f64) {
        if matches!(self.stage, Stage::WaitRun | Stage::ShootRun) {
            self.frame_ms.push(ms);
        }
    }

    fn fail(&self, ctx: &egui::Context, why: &str) {
        let _ = std::fs::write(self.dir.join("failed.txt"), format!("{why}\n"));
        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
    }

    fn shoot(&mut self, ctx: &egui::Context, name: &str) {
        let (tx, rx) = channel();
        let path = self.dir.join(name);
        let wake = ctx.clone();
        ctx.request_screenshot(move |image| {
            let _ = tx.send(save_png(&path, &image));
            wake.request_repaint();
        });
        self.shot = Some(rx);
    }

    /// The screenshot asked for has been written (or failed).
    fn shot_done(&mut self, ctx: &egui::Context) -> bool {
        let Some(rx) = &self.shot else { return true };
        match rx.try_recv() {
            Ok(Ok(())) => {
                self.shot = None;
                true
            }
            Ok(Err(e)) => {
                self.fail(ctx, &e);
                self.shot = None;
                false
            }
            Err(_) => false,
        }
    }

    /// Asks for screenshot `name` on the first call; true once it has been written.
    fn shot_taken(&mut self, ctx: &egui::Context, name: &str) -> bool {
        if self.shot.is_none() {
            self.shoot(ctx, name);
            return false;
        }
        self.shot_done(ctx)
    }

    pub fn step(&mut self, app: &mut StimLoopApp, ctx: &egui::Context) {
        ctx.request_repaint_after(Duration::from_millis(50));
        if self.started.elapsed() > TIMEOUT {
            return self.fail(ctx, &format!("timed out at stage {:?}", self.stage));
        }
        if self.settle > 0 {
            self.settle -= 1;
            return;
        }
        let next = match self.stage {
            Stage::OpenPatient => {
                let Some(demo) = app
                    .patients
                    .entries
                    .iter()
                    .find(|e| e.path.file_name().is_some_and(|n| n == "demo.toml"))
                else {
                    return self.fail(ctx, "no demo.toml in the profiles folder");
                };
                app.push(Command::Patients(patients::Action::Select(
                    demo.path.clone(),
                )));
                app.push(Command::Patients(patients::Action::Use));
                Stage::Check
            }
            Stage::Check => {
                app.push(Command::Connect(connect::Action::ChooseSimulated(true)));
                app.push(Command::Connect(connect::Action::Check));
                Stage::Accept
            }
            Stage::Accept => {
                if !app.connect.check.as_ref().is_some_and(|c| c.passed()) {
                    return;
                }
                app.push(Command::Connect(connect::Action::Accept));
                Stage::Controller
            }
            Stage::Controller => {
                // The patient's own policy, else any for the arm.
                let profile = app.shared.profile.as_ref();
                let plant = profile.map(|p| p.plant);
                let own = profile.and_then(|p| p.controller.policy.as_ref());
                let policies = &app.prepare.policies;
                let pick = policies
                    .iter()
                    .find(|p| own.is_some_and(|o| o.file_name() == p.dir.file_name()))
                    .or_else(|| policies.iter().find(|p| Some(p.plant) == plant));
                match pick {
                    Some(p) => app.push(Command::Prepare(prepare::Action::Load(p.dir.clone()))),
                    None => app.push(Command::Prepare(prepare::Action::UsePid)),
                }
                Stage::WaitController
            }
            Stage::WaitController => {
                if app.prepare.busy() {
                    return;
                }
                if matches!(app.shared.controller, ControllerPick::Pid)
                    && !app.prepare.policies.is_empty()
                {
                    // Loading failed: the message says why; the PID still makes a session.
                    eprintln!("screenshots: {:?}", app.prepare.message);
                }
                Stage::Start
            }
            Stage::Start => {
                let s = &mut app.run.settings;
                s.episodes = 1;
                s.episode_s = 60.0;
                s.rest_s = 0.0;
                s.window_s = 30.0;
                s.fast = false;
                s.record = true;
                app.push(Command::Goto(Page::Run));
                app.push(Command::Run(run::Action::Start));
                Stage::WaitRun
            }
            Stage::WaitRun => {
                if let Some(m) = &app.run.message {
                    return self.fail(ctx, m);
                }
                let now = app.run.live.as_ref().map_or(0.0, |l| l.view.now_s);
                if now < RUN_SHOT_AT_S {
                    return;
                }
                self.shoot(ctx, "run.png");
                Stage::ShootRun
            }
            Stage::ShootRun => {
                if !self.shot_done(ctx) {
                    return;
                }
                app.push(Command::Run(run::Action::Stop));
                Stage::Stop
            }
            Stage::Stop => {
                if app.run.session_live() {
                    return;
                }
                app.push(Command::Run(run::Action::Review));
                Stage::OpenReview
            }
            Stage::OpenReview => Stage::WaitReview,
            Stage::WaitReview => {
                if app.review.a.is_none() {
                    return;
                }
                self.settle = 10;
                Stage::ShootReview
            }
            Stage::ShootReview => {
                if !self.shot_taken(ctx, "review.png") {
                    return;
                }
                self.write_frame_times();
                Stage::OpenCourse
            }
            Stage::OpenCourse => {
                // Clinic rooms are bright: the course in the light theme (the user's own
                // settings are not saved by a scripted run).
                app.shared.settings.theme = super::settings::Theme::Light;
                ctx.set_theme(egui::Theme::Light);
                app.push(Command::Goto(Page::Patients));
                app.push(Command::Patients(patients::Action::Course(
                    patients::CourseAction::Show,
                )));
                Stage::WaitCourse
            }
            Stage::WaitCourse => {
                let id = app.shared.profile.as_ref().map(|p| p.id.clone());
                let course = &app.patients.course;
                if course.indexing() || id.is_none_or(|id| course.recordings(&id).is_empty()) {
                    return;
                }
                self.settle = 10;
                Stage::ShootCourse
            }
            Stage::ShootCourse => {
                if !self.shot_taken(ctx, "course.png") {
                    return;
                }
                Stage::Quit
            }
            Stage::Quit => {
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                return;
            }
        };
        self.stage = next;
    }

    fn write_frame_times(&self) {
        let mut ms = self.frame_ms.clone();
        ms.sort_by(f64::total_cmp);
        let n = ms.len().max(1) as f64;
        let mean = ms.iter().sum::<f64>() / n;
        let p99 = ms
            .get((ms.len() as f64 * 0.99) as usize)
            .copied()
            .unwrap_or(0.0);
        let max = ms.last().copied().unwrap_or(0.0);
        let text = format!(
            "frames {}\nmean_ms {mean:.3}\np99_ms {p99:.3}\nmax_ms {max:.3}\n",
            ms.len()
        );
        let _ = std::fs::write(self.dir.join("frames.txt"), text);
    }
}

fn save_png(path: &Path, image: &egui::ColorImage) -> Result<(), String> {
    let [w, h] = image.size;
    let bytes: Vec<u8> = image.pixels.iter().flat_map(|c| c.to_array()).collect();
    image::save_buffer(path, &bytes, w as u32, h as u32, image::ColorType::Rgba8)
        .map_err(|e| format!("{}: {e}", path.display()))
}
