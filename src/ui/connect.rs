//! Connect: the simulated patient, or the stimulator and sensor ports (listed by serialport on a
//! background thread); a connection check shows the stimulator's acknowledgement and live sensor
//! values before anything is stimulated. Only a passed check makes the connection usable.

use std::sync::mpsc::{Receiver, channel};

use eframe::egui::{self, RichText, Ui};

use super::app::{Command, Page, Shared};
use super::link_check::{CheckMsg, LinkCheck, Target};
use super::widgets::{labelled, warn_text};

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
}

/// A running check and what it has seen.
pub struct Check {
    pub link: LinkCheck,
    pub target: Connection,
    pub stimulator: Option<Result<String, String>>,
    pub sensor_error: Option<String>,
    pub samples: usize,
    pub last_angle_deg: Option<f64>,
    pub last_velocity_deg_s: Option<f64>,
}

impl Check {
    pub fn passed(&self) -> bool {
        matches!(self.stimulator, Some(Ok(_))) && self.samples > 0 && self.sensor_error.is_none()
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
                    } => {
                        check.samples += 1;
                        check.last_angle_deg = Some(angle_deg);
                        check.last_velocity_deg_s = Some(velocity_deg_s);
                    }
                    CheckMsg::SensorFailed(e) => check.sensor_error = Some(e),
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
                self.check = Some(Check {
                    link: LinkCheck::spawn(target, move || ctx.request_repaint()),
                    target: self.chosen(),
                    stimulator: None,
                    sensor_error: None,
                    samples: 0,
                    last_angle_deg: None,
                    last_velocity_deg_s: None,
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
            (Some(a), Some(v)) => ui.label(format!(
                "Sensor: ✔ elbow {a:.1} deg, {v:.1} deg/s ({} samples)",
                check.samples
            )),
            _ => ui.label("Sensor: waiting for samples…"),
        };
        if let Some(e) = &check.sensor_error {
            ui.colored_label(ui.visuals().error_fg_color, format!("Sensor: ✘ {e}"));
        }
        if ui
            .add_enabled(check.passed(), egui::Button::new("Use this connection ▶"))
            .clicked()
        {
            act(out, Action::Accept);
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
