//! The app shell: the page tabs, the always-visible emergency stop while a session runs, and the
//! command queue (actions collected during the UI pass, applied after it).

use std::path::PathBuf;

use eframe::egui::{self, Key, Modifiers};

use super::connect::{self, ConnectPage};
use super::patients::{self, PatientsPage};
use super::prepare::{self, PreparePage};
use super::review::{self, ReviewPage};
use super::run::{self, RunPage};
use super::settings::{Settings, Theme};
use super::widgets;
use crate::profile::Profile;

/// Where the app finds and keeps its files.
#[derive(Debug, Clone)]
pub struct AppPaths {
    pub profiles: PathBuf,
    /// Session recordings (MCAP) are written here.
    pub recordings: PathBuf,
    /// Policies pre-trained in the app are saved here.
    pub policies: PathBuf,
    /// Policies shipped with the software (read-only).
    pub shipped_policies: PathBuf,
}

impl AppPaths {
    /// The layout of a source checkout or an unpacked release: everything beside `profiles`.
    pub fn beside(profiles: PathBuf) -> Self {
        let root = profiles
            .parent()
            .map_or_else(|| PathBuf::from("."), PathBuf::from);
        Self {
            recordings: root.join("recordings"),
            policies: root.join("policies"),
            shipped_policies: root.join("assets/pretrained"),
            profiles,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Page {
    Patients,
    Connect,
    Prepare,
    Run,
    Review,
}

impl Page {
    pub const ALL: [Page; 5] = [
        Page::Patients,
        Page::Connect,
        Page::Prepare,
        Page::Run,
        Page::Review,
    ];

    pub fn title(self) -> &'static str {
        match self {
            Page::Patients => "Patients",
            Page::Connect => "Connect",
            Page::Prepare => "Prepare",
            Page::Run => "Run",
            Page::Review => "Review",
        }
    }
}

/// What the pages share: the chosen patient, connection and controller.
pub struct Shared {
    pub paths: AppPaths,
    pub settings: Settings,
    /// The patient sessions run for (a saved, valid profile).
    pub profile: Option<Profile>,
    pub connection: Option<connect::Connection>,
    pub controller: prepare::ControllerPick,
    pub page: Page,
    /// A patient was chosen: the pages take its session defaults.
    pub defaults_changed: bool,
    /// Wakes the UI from other threads.
    pub ctx: egui::Context,
    /// The desktop's file dialogs can open here (else the path fields are the way in).
    pub native_dialogs: bool,
}

/// A user action, applied after the UI pass.
pub enum Command {
    Goto(Page),
    Patients(patients::Action),
    Connect(connect::Action),
    Prepare(prepare::Action),
    Run(run::Action),
    Review(review::Action),
}

pub struct StimLoopApp {
    pub shared: Shared,
    pub patients: PatientsPage,
    pub connect: ConnectPage,
    pub prepare: PreparePage,
    pub run: RunPage,
    pub review: ReviewPage,
    commands: Vec<Command>,
    /// A scripted run (screenshots), driving the app as a user would.
    pub script: Option<super::screenshots::Script>,
}

impl StimLoopApp {
    pub fn new(cc: &eframe::CreationContext<'_>, paths: AppPaths) -> Self {
        let settings: Settings = cc
            .storage
            .and_then(|s| eframe::get_value(s, eframe::APP_KEY))
            .unwrap_or_default();
        Self::with_settings(cc.egui_ctx.clone(), paths, settings)
    }

    pub fn with_settings(ctx: egui::Context, paths: AppPaths, settings: Settings) -> Self {
        add_fallback_font(&ctx);
        ctx.set_theme(settings.theme.preference());
        let mut shared = Shared {
            paths,
            settings,
            profile: None,
            native_dialogs: super::file_dialog::native_dialogs_available(),
            connection: None,
            controller: prepare::ControllerPick::Pid,
            page: Page::Patients,
            defaults_changed: false,
            ctx,
        };
        let patients = PatientsPage::new(&mut shared);
        let prepare = PreparePage::new(&shared);
        Self {
            connect: ConnectPage::new(&shared),
            review: ReviewPage::new(&shared),
            run: RunPage::default(),
            patients,
            prepare,
            shared,
            commands: Vec::new(),
            script: None,
        }
    }

    /// Queues an action as a click would (for scripted runs and tests).
    pub fn push(&mut self, command: Command) {
        self.commands.push(command);
    }

    pub fn apply(&mut self, command: Command) {
        match command {
            Command::Goto(page) => {
                if self.shared.page == Page::Patients && page != Page::Patients {
                    // Leaving the editor with unsaved edits asks first.
                    if self.patients.guard_leave(page) {
                        return;
                    }
                }
                self.shared.page = page;
            }
            Command::Patients(patients::Action::Burst { .. }) if self.run.session_live() => {
                // The session owns the stimulator until it ends.
                self.patients.message = Some("a session is running: stop it to calibrate".into());
            }
            Command::Patients(a) => self.patients.apply(a, &mut self.shared),
            Command::Connect(a) => self.connect.apply(a, &mut self.shared),
            Command::Prepare(a) => self.prepare.apply(a, &mut self.shared),
            Command::Run(a) => self.run.apply(a, &mut self.shared, &mut self.review),
            Command::Review(a) => self.review.apply(a, &mut self.shared),
        }
    }

    fn apply_all(&mut self) {
        for command in std::mem::take(&mut self.commands) {
            self.apply(command);
        }
    }

    /// Background results, before drawing.
    fn poll(&mut self) {
        self.patients.poll();
        self.connect.poll(&mut self.shared);
        self.prepare.poll(&mut self.shared);
        self.run.poll(&mut self.shared);
        self.review.poll(&mut self.shared);
        if let Some(page) = self.patients.take_pending_page() {
            self.shared.page = page;
        }
    }

    fn tabs(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            ui.heading("StimLoop");
            ui.separator();
            for page in Page::ALL {
                if ui
                    .selectable_label(self.shared.page == page, page.title())
                    .clicked()
                {
                    self.commands.push(Command::Goto(page));
                }
            }
            ui.separator();
            let who = self
                .shared
                .profile
                .as_ref()
                .map_or("no patient chosen".to_owned(), |p| {
                    format!("patient: {}", p.id)
                });
            ui.label(who);
            if let Some(c) = &self.shared.connection {
                ui.label(format!("· {c}"));
            }
            ui.label(format!("· {}", self.shared.controller));
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                // Right to left: the last choice first.
                for theme in Theme::ALL.into_iter().rev() {
                    let chosen = self.shared.settings.theme == theme;
                    if ui.selectable_label(chosen, theme.label()).clicked() && !chosen {
                        self.shared.settings.theme = theme;
                        ui.ctx().set_theme(theme.preference());
                    }
                }
                ui.label("Theme:");
            });
        });
    }

    /// A session or a calibration burst may be stimulating: the emergency stop is armed.
    pub fn stimulating(&self) -> bool {
        self.run.session_live() || self.patients.burst_running()
    }

    /// Presses every emergency stop there is, now rather than after the UI pass.
    pub fn emergency_stop(&mut self) {
        self.run.emergency_stop();
        self.patients.emergency_stop();
    }

    /// Draws one frame: the shell, then the current page.
    pub fn draw(&mut self, ui: &mut egui::Ui) {
        let started = std::time::Instant::now();
        if let Some(mut script) = self.script.take() {
            script.step(self, ui.ctx());
            self.script = Some(script);
        }
        self.poll();
        // The emergency stop comes first: space presses it from any page while anything
        // stimulates, before any widget can take the key.
        if self.stimulating() {
            let space = ui
                .ctx()
                .input_mut(|i| i.consume_key(Modifiers::NONE, Key::Space));
            if space {
                self.emergency_stop();
            }
        }
        egui::Panel::top("tabs").show(ui, |ui| {
            self.tabs(ui);
            if self.stimulating() {
                ui.vertical_centered(|ui| {
                    if widgets::emergency_stop_button(ui).clicked() {
                        self.emergency_stop();
                    }
                });
            }
        });
        egui::CentralPanel::default().show(ui, |ui| {
            let out = &mut self.commands;
            match self.shared.page {
                Page::Patients => self.patients.ui(ui, &self.shared, out),
                Page::Connect => self.connect.ui(ui, &self.shared, out),
                Page::Prepare => self.prepare.ui(ui, &self.shared, out),
                Page::Run => self.run.ui(ui, &self.shared, out),
                Page::Review => self.review.ui(ui, &self.shared, out),
            }
        });
        self.patients.modal(ui, &mut self.commands);
        self.hardware_limits_notice(ui.ctx());
        self.apply_all();
        if std::mem::take(&mut self.shared.defaults_changed)
            && let Some(p) = &self.shared.profile
        {
            self.run.take_defaults(&p.controller);
            self.shared.controller = match (&p.controller.kind, &p.controller.policy) {
                (crate::units::ControllerKind::Rl, Some(policy)) => {
                    prepare::ControllerPick::Policy(policy.clone())
                }
                _ => prepare::ControllerPick::Pid,
            };
        }
        // Close requests with unsaved edits wait for an answer.
        if ui.ctx().input(|i| i.viewport().close_requested()) && self.patients.dirty() {
            ui.ctx()
                .send_viewport_cmd(egui::ViewportCommand::CancelClose);
            self.shared.page = Page::Patients;
            self.patients.ask_before_close();
        }
        if let Some(script) = &mut self.script {
            script.frame_time(started.elapsed().as_secs_f64() * 1e3);
        }
    }
}

/// Said once, at the first hardware connection (README: what software cannot catch).
pub const HARDWARE_LIMITS_NOTICE: &str = "StimLoop stops the stimulator on every fault it can see, \
but not when the computer itself is gone: the program killed (SIGKILL, out of memory), a crash \
inside a library, power loss, a frozen computer. The RehaStim 1 then keeps stimulating with its \
last setting. Keep the stimulator's own stop button within reach for the whole session.";

impl StimLoopApp {
    /// A window (not modal: the emergency stop stays usable) until acknowledged, once.
    fn hardware_limits_notice(&mut self, ctx: &egui::Context) {
        let hardware = matches!(
            self.shared.connection,
            Some(connect::Connection::Hardware { .. })
        );
        if !hardware || self.shared.settings.hardware_limits_acknowledged {
            return;
        }
        egui::Window::new("Before stimulating a person")
            .anchor(egui::Align2::RIGHT_BOTTOM, [-12.0, -12.0])
            .collapsible(false)
            .resizable(false)
            .default_width(380.0)
            .show(ctx, |ui| {
                ui.label(HARDWARE_LIMITS_NOTICE);
                if ui.button("I understand").clicked() {
                    self.shared.settings.hardware_limits_acknowledged = true;
                }
            });
    }
}

/// DejaVu Sans (shipped for the PNG figures) after egui's fonts: it has the symbols the pages
/// use (▶ ⚠ ✔ ✘ ●), which egui's default fonts lack.
fn add_fallback_font(ctx: &egui::Context) {
    let mut fonts = egui::FontDefinitions::default();
    fonts.font_data.insert(
        "dejavu".into(),
        std::sync::Arc::new(egui::FontData::from_static(include_bytes!(
            "../../assets/fonts/DejaVuSans.ttf"
        ))),
    );
    for family in [egui::FontFamily::Proportional, egui::FontFamily::Monospace] {
        fonts
            .families
            .entry(family)
            .or_default()
            .push("dejavu".into());
    }
    ctx.set_fonts(fonts);
}

impl eframe::App for StimLoopApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.draw(ui);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        if self.script.is_some() {
            return; // a scripted run leaves the user's settings alone
        }
        eframe::set_value(storage, eframe::APP_KEY, &self.shared.settings);
    }

    fn on_exit(&mut self, _gl: Option<&eframe::glow::Context>) {
        self.run.shutdown();
    }
}
