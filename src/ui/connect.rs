//! Connect: the simulated patient, or the stimulator and sensor ports (listed by serialport on a
//! background thread); a connection check shows the stimulator's acknowledgement and live sensor
//! values and flags before anything is stimulated, puts the sensor in the profile's mode (elbow,
//! or crank for a cycling profile) and calibrates it (Set zero, Set 90 deg or Set forward,
//! Clear). Only a passed check (stimulator acknowledged, sensor streaming in the profile's mode,
//! calibrated and without a fault) makes the connection usable.

use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

use eframe::egui::{self, RichText, Ui};

use super::app::{Command, Page, Shared};
use super::widgets::{labelled, warn_text};
use crate::hw::imu::{ImuFlags, SensorCommand};
use crate::services::link_check::{CheckMsg, LinkCheck, SIMULATED_ALWAYS_CALIBRATED, Target};
use crate::units::{DEG_S_PER_RPM, Tracking};

/// The rig a session will drive.
#[derive(Debug, Clone, PartialEq)]
pub enum Connection {
    Simulated,
    Hardware { stimulator: String, sensor: String },
}

impl std::fmt::Display for Connection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Connection::Simulated => write!(f, "simulated patient"),
            Connection::Hardware { stimulator, sensor } => {
                write!(f, "stimulator {stimulator}, sensor {sensor}")
            }
        }
    }
}

pub enum Action {
    ChooseSimulated(bool),
    RefreshPorts,
    Check,
    /// Accept the checked connection and go on.
    Accept,
    /// Send a calibration command to the checked sensor.
    Calibrate(SensorCommand),
}

/// The calibration buttons, by label: the elbow's, then the crank's.
pub const SET_ZERO: &str = "Set zero (arm straight)";
pub const SET_NINETY: &str = "Set 90 deg (forearm horizontal)";
pub const SET_CRANK_ZERO: &str = "Set zero (right crank arm up)";
pub const SET_CRANK_FORWARD: &str = "Set forward (right crank arm forward)";
pub const CLEAR_CALIBRATION: &str = "Clear calibration";
/// The button that puts the sensor in the profile's mode, by the mode it chooses.
pub const CRANK_MODE: &str = "Switch the sensor to crank mode";
pub const ELBOW_MODE: &str = "Switch the sensor to elbow mode";

/// An angle identical for longer than this is shown as a possibly frozen sensor.
const FROZEN_WARNING: Duration = Duration::from_secs(2);

/// A running check and what it has seen.
pub struct Check {
    pub link: LinkCheck,
    pub target: Connection,
    /// What the profile needs the sensor to measure.
    pub tracking: Tracking,
    pub stimulator: Option<Result<String, String>>,
    pub sensor_error: Option<String>,
    pub samples: usize,
    pub last_angle_deg: Option<f64>,
    pub last_velocity_deg_s: Option<f64>,
    /// The newest sample's flags.
    pub last_flags: Option<ImuFlags>,
    pub unchanged_for: Duration,
    /// The last calibration command sent, and its outcome (None while on its way).
    pub command: Option<(SensorCommand, Option<Result<(), String>>)>,
}

impl Check {
    /// Stimulator acknowledged, sensor streaming in the profile's mode, calibrated and without a
    /// fault.
    pub fn passed(&self) -> bool {
        matches!(self.stimulator, Some(Ok(_)))
            && self.samples > 0
            && self.sensor_error.is_none()
            && self.sensor_ready()
    }

    /// The newest sample is of the profile's mode, says CALIBRATED and no SENSOR_FAULT.
    pub fn sensor_ready(&self) -> bool {
        self.last_flags
            .is_some_and(|f| self.mode_fits(f) && f.calibrated() && !f.fault())
    }

    /// Whether a sample with `flags` measures the profile's joint.
    fn mode_fits(&self, flags: ImuFlags) -> bool {
        flags.crank() == (self.tracking == Tracking::Cadence)
    }
}

pub struct ConnectPage {
    pub simulated: bool,
    pub ports: Vec<String>,
    ports_rx: Option<Receiver<Result<Vec<String>, String>>>,
    pub ports_error: Option<String>,
    pub stimulator_port: String,
    pub sensor_port: String,
    pub check: Option<Check>,
}

impl ConnectPage {
    pub fn new(shared: &Shared) -> Self {
        let mut page = Self {
            simulated: true,
            ports: Vec::new(),
            ports_rx: None,
            ports_error: None,
            stimulator_port: shared.settings.stimulator_port.clone(),
            sensor_port: shared.settings.sensor_port.clone(),
            check: None,
        };
        page.list_ports(shared);
        page
    }

    fn list_ports(&mut self, shared: &Shared) {
        let (tx, rx) = channel();
        let ctx = shared.ctx.clone();
        std::thread::spawn(move || {
            let ports = serialport::available_ports()
                .map(|ps| ps.into_iter().map(|p| p.port_name).collect())
                .map_err(|e| e.to_string());
            let _ = tx.send(ports);
            ctx.request_repaint();
        });
        self.ports_rx = Some(rx);
    }

    /// The serial ports are still being listed (on their thread).
    pub fn listing_ports(&self) -> bool {
        self.ports_rx.is_some()
    }

    fn chosen(&self) -> Connection {
        if self.simulated {
            Connection::Simulated
        } else {
            Connection::Hardware {
                stimulator: self.stimulator_port.clone(),
                sensor: self.sensor_port.clone(),
            }
        }
    }

    pub fn poll(&mut self, _shared: &mut Shared) {
        if let Some(rx) = &self.ports_rx
            && let Ok(result) = rx.try_recv()
        {
            match result {
                Ok(ports) => self.ports = ports,
                Err(e) => self.ports_error = Some(e),
            }
            self.ports_rx = None;
        }
        if let Some(check) = &mut self.check {
            for m in check.link.rx.try_iter() {
                match m {
                    CheckMsg::Stimulator(r) => check.stimulator = Some(r),
                    CheckMsg::Sensor {
                        angle_deg,
                        velocity_deg_s,
                        flags,
                        unchanged_for,
                    } => {
                        check.samples += 1;
                        check.last_angle_deg = Some(angle_deg);
                        check.last_velocity_deg_s = Some(velocity_deg_s);
                        check.last_flags = Some(flags);
                        check.unchanged_for = unchanged_for;
                    }
                    CheckMsg::SensorFailed(e) => check.sensor_error = Some(e),
                    CheckMsg::Command { command, result } => {
                        check.command = Some((command, Some(result)));
                    }
                }
            }
        }
    }

    pub fn apply(&mut self, action: Action, shared: &mut Shared) {
        match action {
            Action::ChooseSimulated(on) => {
                self.simulated = on;
                self.check = None;
            }
            Action::RefreshPorts => self.list_ports(shared),
            Action::Check => {
                let Some(profile) = &shared.profile else {
                    return;
                };
                let target = match self.chosen() {
                    Connection::Simulated => Target::Simulated {
                        plant: profile.plant,
                    },
                    Connection::Hardware { stimulator, sensor } => {
                        shared.settings.stimulator_port = stimulator.clone();
                        shared.settings.sensor_port = sensor.clone();
                        Target::Hardware { stimulator, sensor }
                    }
                };
                let ctx = shared.ctx.clone();
                let tracking = profile.plant.tracking();
                self.check = Some(Check {
                    link: LinkCheck::spawn(target, move || ctx.request_repaint()),
                    target: self.chosen(),
                    tracking,
                    stimulator: None,
                    sensor_error: None,
                    samples: 0,
                    last_angle_deg: None,
                    last_velocity_deg_s: None,
                    last_flags: None,
                    unchanged_for: Duration::ZERO,
                    command: None,
                });
            }
            Action::Accept => {
                if let Some(check) = self.check.take_if(|c| c.passed()) {
                    // The check's thread releases the ports for the session.
                    check.link.cancel();
                    shared.connection = Some(check.target);
                    shared.page = Page::Prepare;
                }
            }
            Action::Calibrate(command) => {
                if let Some(check) = &mut self.check {
                    let result = (!check.link.send(command))
                        .then(|| Err("the connection check has ended".to_owned()));
                    check.command = Some((command, result));
                }
            }
        }
    }

    pub fn ui(&mut self, ui: &mut Ui, shared: &Shared, out: &mut Vec<Command>) {
        let act = |out: &mut Vec<Command>, a| out.push(Command::Connect(a));
        ui.heading("Connect");
        if shared.profile.is_none() {
            warn_text(ui, "Choose a patient first (Patients page).");
            return;
        }
        if ui
            .radio(self.simulated, "Simulated patient (no hardware)")
            .clicked()
        {
            act(out, Action::ChooseSimulated(true));
        }
        if ui
            .radio(!self.simulated, "RehaStim 1 stimulator and elbow sensor")
            .clicked()
        {
            act(out, Action::ChooseSimulated(false));
        }
        if !self.simulated {
            ui.indent("ports", |ui| {
                port_combo(
                    ui,
                    "Stimulator port",
                    &mut self.stimulator_port,
                    &self.ports,
                );
                port_combo(ui, "Sensor port", &mut self.sensor_port, &self.ports);
                ui.horizontal(|ui| {
                    if ui.button("Refresh ports").clicked() {
                        act(out, Action::RefreshPorts);
                    }
                    match (&self.ports_error, self.ports.len()) {
                        (Some(e), _) => warn_text(ui, format!("cannot list ports: {e}")),
                        (None, 0) => warn_text(ui, "no serial ports found"),
                        (None, n) => {
                            ui.label(format!("{n} ports"));
                        }
                    }
                });
            });
        }
        let ready =
            self.simulated || (!self.stimulator_port.is_empty() && !self.sensor_port.is_empty());
        if ui
            .add_enabled(ready, egui::Button::new("Check connection"))
            .clicked()
        {
            act(out, Action::Check);
        }
        let Some(check) = &self.check else {
            return;
        };
        ui.separator();
        ui.label(RichText::new(format!("Checking {}", check.target)).strong());
        match &check.stimulator {
            None => ui.label("Stimulator: waiting for its answer…"),
            Some(Ok(text)) => ui.label(format!("Stimulator: ✔ {text}")),
            Some(Err(e)) => {
                ui.colored_label(ui.visuals().error_fg_color, format!("Stimulator: ✘ {e}"))
            }
        };
        match (check.last_angle_deg, check.last_velocity_deg_s) {
            (Some(a), Some(v)) => {
                let mark = if check.sensor_ready() { "✔" } else { "✘" };
                let reading = match check.last_flags.is_some_and(ImuFlags::crank) {
                    false => format!("elbow {a:.1} deg, {v:.1} deg/s"),
                    true => format!("crank {a:.0} deg, {:.1} rpm", v / DEG_S_PER_RPM),
                };
                ui.label(format!(
                    "Sensor: {mark} {reading} ({} samples)",
                    check.samples
                ))
            }
            _ => ui.label("Sensor: waiting for samples…"),
        };
        if let Some(e) = &check.sensor_error {
            ui.colored_label(ui.visuals().error_fg_color, format!("Sensor: ✘ {e}"));
        }
        sensor_calibration(ui, check, out);
        if ui
            .add_enabled(check.passed(), egui::Button::new("Use this connection ▶"))
            .clicked()
        {
            act(out, Action::Accept);
        }
    }
}

/// The sensor's flags and, for hardware, the calibration buttons.
fn sensor_calibration(ui: &mut Ui, check: &Check, out: &mut Vec<Command>) {
    let error = ui.visuals().error_fg_color;
    if check.target == Connection::Simulated {
        ui.label(format!("Calibration: ✔ {SIMULATED_ALWAYS_CALIBRATED}"));
        return;
    }
    let Some(flags) = check.last_flags else {
        return;
    };
    let crank = check.tracking == Tracking::Cadence;
    if !check.mode_fits(flags) {
        let (sends, needs, button) = if crank {
            ("elbow angles", "the crank", CRANK_MODE)
        } else {
            ("crank angles", "the elbow", ELBOW_MODE)
        };
        let command = SensorCommand::mode_for(check.tracking);
        ui.colored_label(
            error,
            format!("Sensor mode: ✘ the sensor sends {sends}, this profile needs {needs}"),
        );
        if ui.button(button).clicked() {
            out.push(Command::Connect(Action::Calibrate(command)));
        }
    } else if flags.calibrated() {
        ui.label("Calibration: ✔ calibrated");
    } else if crank {
        ui.colored_label(
            error,
            "Calibration: ✘ not calibrated: turn the right crank arm straight up and press Set zero",
        );
    } else {
        ui.colored_label(
            error,
            "Calibration: ✘ not calibrated: straighten the arm and press Set zero",
        );
    }
    if flags.fault() {
        ui.colored_label(
            error,
            "Sensor fault: the IMU cannot be read (check the board and its cable)",
        );
    }
    if flags.degraded() {
        warn_text(
            ui,
            "Fusion degraded (gyro saturated or accelerometer disturbed): hold the arm still",
        );
    }
    if check.unchanged_for > FROZEN_WARNING {
        warn_text(
            ui,
            format!(
                "Angle unchanged for {:.1} s: move the {}; a frozen angle stops stimulation",
                check.unchanged_for.as_secs_f64(),
                if crank { "crank" } else { "arm" }
            ),
        );
    }
    let (zero, ninety) = if crank {
        (SET_CRANK_ZERO, SET_CRANK_FORWARD)
    } else {
        (SET_ZERO, SET_NINETY)
    };
    ui.horizontal(|ui| {
        for (label, command) in [
            (zero, SensorCommand::SetZero),
            (ninety, SensorCommand::SetNinety),
            (CLEAR_CALIBRATION, SensorCommand::Clear),
        ] {
            if ui.button(label).clicked() {
                out.push(Command::Connect(Action::Calibrate(command)));
            }
        }
    });
    match &check.command {
        None => {}
        Some((c, None)) => {
            ui.label(format!("Sending {c}…"));
        }
        Some((c, Some(Ok(())))) => {
            ui.label(format!(
                "Sent {c}: watch the angle and the calibration above"
            ));
        }
        Some((c, Some(Err(e)))) => {
            ui.colored_label(error, format!("Cannot send {c}: {e}"));
        }
    }
}

fn port_combo(ui: &mut Ui, label: &str, value: &mut String, ports: &[String]) {
    labelled(ui, label, |ui| {
        egui::ComboBox::from_id_salt(label)
            .selected_text(if value.is_empty() {
                "choose…"
            } else {
                value.as_str()
            })
            .show_ui(ui, |ui| {
                for p in ports {
                    ui.selectable_value(value, p.clone(), p);
                }
            })
            .response
    });
    labelled(ui, &format!("{label} path"), |ui| {
        ui.text_edit_singleline(value)
    });
}
