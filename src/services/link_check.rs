//! The connection check, on its own thread: the stimulator is sent a Stop (the one command that
//! cannot stimulate) through the RehaStim driver and must acknowledge it; the sensor's samples
//! and flags are streamed until the check is closed, and calibration commands from the page go
//! out through the check's sensor port (the thread owns it). The simulated patient answers the
//! same way without hardware, its sensor always calibrated. No egui.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::{Duration, Instant};

use crate::hw::imu::{ImuFlags, SensorCommand};
use crate::hw::rehastim::{RehaStim, Timeouts};
use crate::hw::sensor_port::SensorPort;
use crate::model::patient::{PatientSpec, rest_angle};
use crate::units::CONTROL_PERIOD_S;
use crate::units::{Plant, Tracking};

/// What to check.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    Simulated { plant: Plant },
    Hardware { stimulator: String, sensor: String },
}

#[derive(Debug, Clone, PartialEq)]
pub enum CheckMsg {
    /// The stimulator acknowledged (text: what answered) or did not (why).
    Stimulator(Result<String, String>),
    /// A live sensor sample.
    Sensor {
        angle_deg: f64,
        velocity_deg_s: f64,
        flags: ImuFlags,
        /// How long the raw angle has been identical (a frozen sensor's grows).
        unchanged_for: Duration,
    },
    SensorFailed(String),
    /// A calibration command was written to the sensor, or why not.
    Command {
        command: SensorCommand,
        result: Result<(), String>,
    },
}

pub struct LinkCheck {
    pub rx: Receiver<CheckMsg>,
    cancel: Arc<AtomicBool>,
    commands: Sender<SensorCommand>,
}

impl LinkCheck {
    pub fn spawn(target: Target, wake: impl Fn() + Send + Clone + 'static) -> Self {
        let (tx, rx) = channel();
        let (commands, commands_rx) = channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let stop = cancel.clone();
        std::thread::Builder::new()
            .name("link-check".into())
            .spawn(move || run(target, &tx, &commands_rx, &stop, &wake))
            .ok();
        Self {
            rx,
            cancel,
            commands,
        }
    }

    /// Asks the check's thread to send a calibration command to the sensor; the outcome comes
    /// back as [`CheckMsg::Command`]. False when the check has ended.
    pub fn send(&self, command: SensorCommand) -> bool {
        self.commands.send(command).is_ok()
    }

    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::SeqCst);
    }
}

impl Drop for LinkCheck {
    fn drop(&mut self) {
        self.cancel();
    }
}

/// How long the sensor check streams at most, s (it is live only while the page shows it).
const SENSOR_STREAM_S: u64 = 600;

/// Why the simulated sensor takes no calibration command.
pub const SIMULATED_ALWAYS_CALIBRATED: &str = "the simulated sensor is always calibrated";

fn run(
    target: Target,
    tx: &Sender<CheckMsg>,
    commands: &Receiver<SensorCommand>,
    stop: &AtomicBool,
    wake: &dyn Fn(),
) {
    let send = |m: CheckMsg| {
        let ok = tx.send(m).is_ok();
        wake();
        ok
    };
    match target {
        Target::Simulated { plant } => {
            send(CheckMsg::Stimulator(Ok(
                "simulated stimulator ready (nothing sent)".into(),
            )));
            let simulated = PatientSpec::typical(plant).simulate(plant, rest_angle(plant), true);
            let mut patient = match simulated {
                Ok(patient) => patient,
                Err(e) => {
                    send(CheckMsg::SensorFailed(e));
                    return;
                }
            };
            // The simulated sensor is in the profile's mode, as a clinician leaves a real one.
            let flags = match plant.tracking() {
                Tracking::ElbowAngle => ImuFlags::CALIBRATED,
                Tracking::Cadence => ImuFlags::CALIBRATED | ImuFlags::CRANK,
            };
            let off = vec![0.0; patient.channels().len()];
            while !stop.load(Ordering::SeqCst) {
                for command in commands.try_iter() {
                    let result = Err(SIMULATED_ALWAYS_CALIBRATED.to_owned());
                    send(CheckMsg::Command { command, result });
                }
                let Ok(o) = patient.advance(&off, CONTROL_PERIOD_S) else {
                    break;
                };
                let sample = CheckMsg::Sensor {
                    angle_deg: o.angle_rad.to_degrees(),
                    velocity_deg_s: o.velocity_rad_s.to_degrees(),
                    flags: ImuFlags(flags),
                    unchanged_for: Duration::ZERO,
                };
                if !send(sample) {
                    return;
                }
                std::thread::sleep(Duration::from_secs_f64(CONTROL_PERIOD_S));
            }
        }
        Target::Hardware { stimulator, sensor } => {
            send(CheckMsg::Stimulator(check_stimulator(&stimulator)));
            if let Err(e) = stream_sensor(&sensor, commands, stop, &|m| send(m)) {
                send(CheckMsg::SensorFailed(e));
            }
        }
    }
}

/// Sends Stop through the RehaStim driver and waits for its acknowledgement.
fn check_stimulator(port: &str) -> Result<String, String> {
    let mut stim = RehaStim::open(port, Timeouts::default()).map_err(|e| e.to_string())?;
    stim.stop().map_err(|e| e.to_string())?;
    Ok(format!("{port}: Stop acknowledged"))
}

/// Streams the sensor's newest samples (10 per second) until stopped, and writes the page's
/// calibration commands to it.
fn stream_sensor(
    port: &str,
    commands: &Receiver<SensorCommand>,
    stop: &AtomicBool,
    send: &dyn Fn(CheckMsg) -> bool,
) -> Result<(), String> {
    let sensor = SensorPort::open(port).map_err(|e| e.to_string())?;
    let started = Instant::now();
    let mut last_seen: Option<Instant> = None;
    while !stop.load(Ordering::SeqCst) && started.elapsed().as_secs() < SENSOR_STREAM_S {
        if let Some(why) = sensor.ended() {
            return Err(format!("{port}: {why}"));
        }
        for command in commands.try_iter() {
            let result = sensor.send(command).map_err(|e| e.to_string());
            if !send(CheckMsg::Command { command, result }) {
                return Ok(());
            }
        }
        let snapshot = sensor.snapshot();
        match snapshot.newest {
            Some((s, at)) if last_seen != Some(at) => {
                last_seen = Some(at);
                let m = CheckMsg::Sensor {
                    angle_deg: s.angle_rad.to_degrees(),
                    velocity_deg_s: s.velocity_rad_s.to_degrees(),
                    flags: s.flags,
                    unchanged_for: snapshot.unchanged_for(Instant::now()).unwrap_or_default(),
                };
                if !send(m) {
                    return Ok(());
                }
            }
            _ => {}
        }
        let silent_since = last_seen.unwrap_or(started);
        if silent_since.elapsed() > Duration::from_secs(2) {
            return Err(format!("{port}: no sensor packet for 2 s"));
        }
        std::thread::sleep(Duration::from_secs_f64(CONTROL_PERIOD_S));
    }
    Ok(())
}
