//! The connection check, on its own thread: the stimulator is sent a Stop (the one command that
//! cannot stimulate) and must acknowledge it; the sensor's packets are parsed and streamed until
//! the check is closed. The simulated patient answers the same way without hardware. No egui.

use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::{Duration, Instant};

use crate::hw::imu::ImuParser;
use crate::hw::sciencemode::{Ack, Command};
use crate::limb::{CONTROL_PERIOD_S, Limb};
use crate::model::arm::Plant;
use crate::model::patient::{PatientParams, SimulatedPatient, rest_angle};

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
    },
    SensorFailed(String),
}

pub struct LinkCheck {
    pub rx: Receiver<CheckMsg>,
    cancel: Arc<AtomicBool>,
}

impl LinkCheck {
    pub fn spawn(target: Target, wake: impl Fn() + Send + Clone + 'static) -> Self {
        let (tx, rx) = channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let stop = cancel.clone();
        std::thread::Builder::new()
            .name("link-check".into())
            .spawn(move || run(target, &tx, &stop, &wake))
            .ok();
        Self { rx, cancel }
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

fn run(target: Target, tx: &Sender<CheckMsg>, stop: &AtomicBool, wake: &dyn Fn()) {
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
            let mut patient =
                SimulatedPatient::new(plant, PatientParams::typical(), rest_angle(plant), true);
            let off = vec![0.0; patient.channels().len()];
            while !stop.load(Ordering::SeqCst) {
                let Ok(o) = patient.step(&off) else { break };
                let sample = CheckMsg::Sensor {
                    angle_deg: o.angle_rad.to_degrees(),
                    velocity_deg_s: o.velocity_rad_s.to_degrees(),
                };
                if !send(sample) {
                    return;
                }
                std::thread::sleep(Duration::from_secs_f64(CONTROL_PERIOD_S));
            }
        }
        Target::Hardware { stimulator, sensor } => {
            send(CheckMsg::Stimulator(check_stimulator(&stimulator)));
            if let Err(e) = stream_sensor(&sensor, stop, &|m| send(m)) {
                send(CheckMsg::SensorFailed(e));
            }
        }
    }
}

/// Sends Stop and waits for its acknowledgement (ScienceMode: 115200 8N2, RTS/CTS).
fn check_stimulator(port: &str) -> Result<String, String> {
    let mut link = serialport::new(port, 115_200)
        .stop_bits(serialport::StopBits::Two)
        .flow_control(serialport::FlowControl::Hardware)
        .timeout(Duration::from_millis(500))
        .open()
        .map_err(|e| format!("{port}: {e}"))?;
    let stop = Command::Stop;
    link.write_all(&stop.encode())
        .map_err(|e| format!("{port}: write: {e}"))?;
    let mut byte = [0u8; 1];
    link.read_exact(&mut byte)
        .map_err(|e| format!("{port}: no acknowledgement: {e}"))?;
    let ack = Ack::parse(byte[0]);
    if ack == Ack::expected_for(&stop) {
        Ok(format!("{port}: Stop acknowledged (0x{:02X})", byte[0]))
    } else {
        Err(format!(
            "{port}: unexpected answer 0x{:02X} ({ack:?})",
            byte[0]
        ))
    }
}

/// Streams parsed sensor samples (115200 8N1) until stopped.
fn stream_sensor(
    port: &str,
    stop: &AtomicBool,
    send: &dyn Fn(CheckMsg) -> bool,
) -> Result<(), String> {
    let mut link = serialport::new(port, 115_200)
        .timeout(Duration::from_millis(200))
        .open()
        .map_err(|e| format!("{port}: {e}"))?;
    let mut parser = ImuParser::new();
    let mut buf = [0u8; 256];
    let started = Instant::now();
    let mut last = Instant::now();
    while !stop.load(Ordering::SeqCst) && started.elapsed().as_secs() < SENSOR_STREAM_S {
        match link.read(&mut buf) {
            Ok(n) => {
                for s in parser.push(&buf[..n]) {
                    last = Instant::now();
                    let m = CheckMsg::Sensor {
                        angle_deg: s.angle_rad.to_degrees(),
                        velocity_deg_s: s.velocity_rad_s.to_degrees(),
                    };
                    if !send(m) {
                        return Ok(());
                    }
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => return Err(format!("{port}: {e}")),
        }
        if last.elapsed() > Duration::from_secs(2) {
            return Err(format!("{port}: no sensor packet for 2 s"));
        }
    }
    Ok(())
}
