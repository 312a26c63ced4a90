//! The hardware emulator: a simulated patient behind two real pseudo-terminals, one playing a
//! RehaStim 1 (ScienceMode in, acks out), one streaming the elbow sensor's packets. Any program
//! opens the two slave paths as if the hardware were plugged in.
//!
//! Two threads run behind a started [`EmulatorHandle`]:
//! - the stimulator thread reads the stimulator pty, decodes each frame ([`Stimulator`]), answers
//!   it, and logs it ([`ReceivedCommand`]) for tests in the same process;
//! - the physics thread advances the arm, or the cyclist's legs and crank, in 10 ms slices
//!   against absolute deadlines (no drift) with the stimulation in force, writes one sensor
//!   packet per slice (100 Hz), and applies the calibration and mode bytes (`z`/`f`/`c`,
//!   `k`/`e`) the host wrote on the sensor pty, as the firmware does. The sensor starts in the
//!   profile's mode (crank mode for a cycling profile), calibrated at offset 0, scale 1 (as if
//!   calibrated before the start). Each Channel List Mode Init finds a crank that stands still
//!   pushed off at [`PUSH_OFF_RPM`](crate::model::patient::PUSH_OFF_RPM), as a therapist
//!   pushes the pedals at the start of each ride.
//!
//! A pulse recruits through the patient's curve: the output's charge per pulse (mA x us) becomes
//! the channel's stimulation by [`SimulatedPatient::stimulation_for_charge`]; outputs map to
//! profile channels by `stimulator_channel`. Doublets and triplets recruit like single pulses
//! (the model has no pulse-rate term); a single pulse stimulates for one 10 ms slice.
//! Faults ([`Fault`]) are scheduled in seconds from the start.

mod faults;
mod pty;
mod sensor;
mod stimulator;
mod threads;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Instant;

pub use faults::{Fault, FaultKind, FaultParseError};
pub use pty::Pty;
pub use sensor::{
    ANGLE_NOISE_DEG, Calibration, MIN_NINETY_SPAN_DEG, SensorFaults, SensorStream, wrap_deg,
};
pub use stimulator::{Outcome, ReceivedCommand, Stimulator};

use crate::model::patient::{PatientSpec, rest_angle};
use crate::profile::Profile;
use crate::units::Tracking;

/// Physics slice and sensor period, s.
pub const SLICE_S: f64 = 0.01;

/// What to emulate.
#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    /// Which outputs drive which muscle group (`stimulator_channel`), and the plant.
    pub profile: Profile,
    /// An arm patient, or a cyclist for a cycling profile.
    pub patient: PatientSpec,
    /// Seed of the sensor noise and garbage.
    pub seed: u64,
    /// Elbow angle at the start, deg (default: the plant's rest angle; not used on the bike,
    /// which starts in its model's pose).
    pub initial_angle_deg: f64,
    /// Muscle fatigue on (default true).
    pub fatigue: bool,
    /// Noise on the reported angle, deg, uniform +- (default [`ANGLE_NOISE_DEG`]).
    pub angle_noise_deg: f64,
    pub faults: Vec<Fault>,
}

impl EmulatorConfig {
    /// Defaults: seed 0, the plant's rest angle, fatigue on, default noise, no faults.
    pub fn new(profile: Profile, patient: impl Into<PatientSpec>) -> Self {
        let initial_angle_deg = rest_angle(profile.plant).to_degrees();
        Self {
            profile,
            patient: patient.into(),
            seed: 0,
            initial_angle_deg,
            fatigue: true,
            angle_noise_deg: ANGLE_NOISE_DEG,
            faults: Vec::new(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error("cannot create a pseudo-terminal: {0}")]
    Pty(#[source] std::io::Error),
    #[error("cannot start the emulator's threads: {0}")]
    Thread(#[source] std::io::Error),
    #[error("profile: {0}")]
    Profile(String),
    #[error("patient: {0}")]
    Patient(String),
    #[error("initial angle {0} deg outside 0..130")]
    Angle(f64),
}

/// Counters since the start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Frames decoded as valid commands (applied or not).
    pub commands: u64,
    /// Frames or byte runs refused by the decoder.
    pub decode_errors: u64,
    pub acks_ok: u64,
    /// Error acks, for refused frames and under `nak`.
    pub acks_error: u64,
    /// Frames left unanswered (garbage without a start byte, `no-answer`).
    pub unanswered: u64,
    /// Sensor packets written (valid ones).
    pub sensor_packets: u64,
    /// Garbage bytes written by `sensor-garbage`.
    pub sensor_garbage_bytes: u64,
    /// Calibration commands (`z`, `f`, `c`) received on the sensor pty.
    pub sensor_commands: u64,
    /// Bytes the pty did not take because no client read them.
    pub dropped_bytes: u64,
    /// Physics slices that ran more than one slice late.
    pub late_slices: u64,
}

/// One output's pulses as the device applies them now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AppliedOutput {
    /// Stimulator output, 1..=8.
    pub output: u8,
    pub current_ma: u8,
    pub pulse_width_us: u16,
}

impl AppliedOutput {
    /// Charge per pulse, nC (mA x us).
    pub fn charge_nc(&self) -> u32 {
        u32::from(self.current_ma) * u32::from(self.pulse_width_us)
    }
}

impl std::fmt::Display for AppliedOutput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "channel {} at {} mA / {} us",
            self.output, self.current_ma, self.pulse_width_us
        )
    }
}

/// State the threads share with the handle.
#[derive(Debug, Default)]
struct Shared {
    stimulator: Stimulator,
    received: Vec<ReceivedCommand>,
    stats: EmulatorStats,
}

#[derive(Debug)]
struct Common {
    started: Instant,
    shutdown: AtomicBool,
    /// Elbow angle, deg, as f64 bits.
    elbow_deg: AtomicU64,
    shared: Mutex<Shared>,
    faults: Vec<Fault>,
}

impl Common {
    /// A panicking thread must not take the log with it: a poisoned lock is still read.
    fn lock(&self) -> MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }
    fn now_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }
    fn stopping(&self) -> bool {
        self.shutdown.load(Ordering::Relaxed)
    }
}

pub struct Emulator;

impl Emulator {
    /// Opens both pseudo-terminals and starts the threads; time 0 of the fault schedule is now.
    pub fn start(config: EmulatorConfig) -> Result<EmulatorHandle, EmulatorError> {
        if let Some(p) = config.profile.problem() {
            return Err(EmulatorError::Profile(p));
        }
        if let Some(p) = config.patient.problem() {
            return Err(EmulatorError::Patient(p));
        }
        if config.profile.plant.tracking() == Tracking::ElbowAngle
            && !(0.0..=130.0).contains(&config.initial_angle_deg)
        {
            return Err(EmulatorError::Angle(config.initial_angle_deg));
        }
        let stimulator_pty = Pty::open().map_err(EmulatorError::Pty)?;
        let sensor_pty = Pty::open().map_err(EmulatorError::Pty)?;
        let stimulator_path = stimulator_pty.path().to_owned();
        let sensor_path = sensor_pty.path().to_owned();
        let common = Arc::new(Common {
            started: Instant::now(),
            shutdown: AtomicBool::new(false),
            elbow_deg: AtomicU64::new(config.initial_angle_deg.to_bits()),
            shared: Mutex::new(Shared::default()),
            faults: config.faults.clone(),
        });
        let mut handle = EmulatorHandle {
            stimulator_path,
            sensor_path,
            common: common.clone(),
            threads: Vec::new(),
        };
        let spawn = |name: &str, f: Box<dyn FnOnce() + Send>| {
            std::thread::Builder::new()
                .name(name.into())
                .spawn(f)
                .map_err(EmulatorError::Thread)
        };
        let c = common.clone();
        handle.threads.push(spawn(
            "emulator-stimulator",
            Box::new(move || threads::stimulator(&c, &stimulator_pty)),
        )?);
        let c = common;
        handle.threads.push(spawn(
            "emulator-physics",
            Box::new(move || threads::physics(&c, &sensor_pty, &config)),
        )?);
        Ok(handle)
    }
}

/// A running emulator. Dropping it stops the threads and closes the pseudo-terminals.
pub struct EmulatorHandle {
    stimulator_path: PathBuf,
    sensor_path: PathBuf,
    common: Arc<Common>,
    threads: Vec<JoinHandle<()>>,
}

impl EmulatorHandle {
    /// The path a stimulator client opens (`/dev/pts/N`).
    pub fn stimulator_path(&self) -> &Path {
        &self.stimulator_path
    }
    /// The path a sensor client opens.
    pub fn sensor_path(&self) -> &Path {
        &self.sensor_path
    }
    /// When the emulator started: time 0 of `at_s` and of the fault schedule.
    pub fn started(&self) -> Instant {
        self.common.started
    }
    /// Every frame received so far, in order.
    pub fn received(&self) -> Vec<ReceivedCommand> {
        self.common.lock().received.clone()
    }
    /// The frames from index `start` on (for long runs that poll the log as it grows).
    pub fn received_since(&self, start: usize) -> Vec<ReceivedCommand> {
        let shared = self.common.lock();
        shared
            .received
            .get(start..)
            .map(<[_]>::to_vec)
            .unwrap_or_default()
    }
    pub fn stats(&self) -> EmulatorStats {
        self.common.lock().stats
    }
    /// The outputs delivering pulses now: channel list mode in force, nonzero current and pulse
    /// width, in output order (empty when nothing is applied).
    pub fn outputs(&self) -> Vec<AppliedOutput> {
        let shared = self.common.lock();
        let stim = &shared.stimulator;
        if stim.channel_list().is_none() {
            return Vec::new();
        }
        (1..=8u8)
            .filter_map(|n| crate::hw::sciencemode::Channel::new(n).ok())
            .filter_map(|ch| {
                let u = stim.output(ch)?;
                let applied = AppliedOutput {
                    output: ch.number(),
                    current_ma: u.current.milliamps(),
                    pulse_width_us: u.pulse_width.micros(),
                };
                (applied.charge_nc() > 0).then_some(applied)
            })
            .collect()
    }
    /// Whether the device is stimulating now (some output in [`EmulatorHandle::outputs`]).
    pub fn stimulating(&self) -> bool {
        !self.outputs().is_empty()
    }
    /// The simulated elbow's angle now, deg (without sensor noise).
    pub fn elbow_deg(&self) -> f64 {
        f64::from_bits(self.common.elbow_deg.load(Ordering::Relaxed))
    }
    /// Stops the threads and waits for them; the pseudo-terminals close.
    pub fn shutdown(mut self) {
        self.stop_threads();
    }
    fn stop_threads(&mut self) {
        self.common.shutdown.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            if t.join().is_err() {
                tracing::error!("an emulator thread panicked");
            }
        }
    }
}

impl Drop for EmulatorHandle {
    fn drop(&mut self) {
        self.stop_threads();
    }
}
