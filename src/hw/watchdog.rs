//! The stimulation watchdog: a thread per open stimulator port, apart from the thread that
//! drives the stimulator, that puts Stop (0xC0) on the wire itself when
//! - no control step completed within [`STEP_DEADLINE`] while the outputs are on (the driving
//!   thread is stuck in the controller, the learner, logging or I/O: the RehaStim 1 has no
//!   watchdog of its own and keeps stimulating with the last Update), or
//! - the emergency stop it watches is pressed (the GUI's button, the space bar, a signal), so
//!   the press reaches the wire within [`POLL`] plus one write even when that thread is stuck.
//!
//! The driver feeds it after every acknowledged Update and tells it when an acknowledged Stop
//! turned the outputs off. After it has tripped, the driver sends nothing but Stop: the session
//! that owns it is over. The write is the same as the last-resort Stop of
//! [`crate::hw::shutdown`]: unsent output is discarded first (under RTS/CTS flow control stale
//! Updates may be queued), then the one byte, without blocking for more than 20 ms.

use std::os::fd::RawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::safety::EmergencyStop;

/// Longest time between two completed steps while stimulating (2.5 control periods).
pub const STEP_DEADLINE: Duration = Duration::from_millis(250);

/// How often the watchdog looks.
pub const POLL: Duration = Duration::from_millis(5);

/// Why the watchdog wrote Stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trip {
    /// No step completed for this long while stimulating, ms.
    Overdue {
        ms: u64,
    },
    EmergencyStop,
}

impl std::fmt::Display for Trip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Trip::Overdue { ms } => write!(
                f,
                "no control step for {ms} ms while stimulating: the watchdog wrote Stop"
            ),
            Trip::EmergencyStop => write!(f, "emergency stop: the watchdog wrote Stop"),
        }
    }
}

#[derive(Debug)]
struct Shared {
    fd: RawFd,
    deadline: Duration,
    epoch: Instant,
    /// When the last step completed, ns since `epoch`.
    last_step_ns: AtomicU64,
    stimulating: AtomicBool,
    estop: Mutex<Option<EmergencyStop>>,
    tripped: Mutex<Option<Trip>>,
    shutdown: AtomicBool,
}

impl Shared {
    fn now_ns(&self) -> u64 {
        self.epoch.elapsed().as_nanos() as u64
    }

    fn trip(&self, trip: Trip) {
        // Marked before the write: the driver must not send an Update after this Stop.
        *self.tripped.lock().unwrap_or_else(PoisonError::into_inner) = Some(trip);
        self.stimulating.store(false, Ordering::SeqCst);
        crate::hw::shutdown::write_stop(self.fd);
    }
}

/// The watchdog of one port; dropping it stops its thread (before the port is closed: the
/// driver declares it before the port).
#[derive(Debug)]
pub struct Watchdog {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl Watchdog {
    /// Watches the open port `fd` with the given step deadline. Nothing is watched until the
    /// first step that stimulates ([`Watchdog::step_completed`]).
    pub fn spawn(fd: RawFd, deadline: Duration) -> std::io::Result<Self> {
        let epoch = Instant::now();
        let shared = Arc::new(Shared {
            fd,
            deadline,
            epoch,
            last_step_ns: AtomicU64::new(0),
            stimulating: AtomicBool::new(false),
            estop: Mutex::new(None),
            tripped: Mutex::new(None),
            shutdown: AtomicBool::new(false),
        });
        let thread = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("stimloop-watchdog".into())
                .spawn(move || watch(&shared))?
        };
        Ok(Self {
            shared,
            thread: Some(thread),
        })
    }

    /// A step completed (its Update acknowledged); `stimulating`: whether any output is on now.
    pub fn step_completed(&self, stimulating: bool) {
        self.shared
            .last_step_ns
            .store(self.shared.now_ns(), Ordering::SeqCst);
        self.shared.stimulating.store(stimulating, Ordering::SeqCst);
    }

    /// An acknowledged Stop turned every output off: nothing to watch until the next step.
    pub fn outputs_off(&self) {
        self.shared.stimulating.store(false, Ordering::SeqCst);
    }

    /// The emergency stop to watch from now on (the session's or the calibration burst's).
    pub fn watch(&self, estop: &EmergencyStop) {
        *self
            .shared
            .estop
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = Some(estop.clone());
    }

    /// Why the watchdog wrote Stop, if it did.
    pub fn tripped(&self) -> Option<Trip> {
        *self
            .shared
            .tripped
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.shared.shutdown.store(true, Ordering::SeqCst);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

fn watch(shared: &Shared) {
    while !shared.shutdown.load(Ordering::SeqCst) {
        std::thread::sleep(POLL);
        let pressed = shared
            .estop
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .as_ref()
            .is_some_and(EmergencyStop::is_pressed);
        if pressed {
            // Once, whether or not the outputs are on: the driving thread may be stuck between
            // commands. After this the driver sends only Stop.
            shared.trip(Trip::EmergencyStop);
            return;
        }
        if !shared.stimulating.load(Ordering::SeqCst) {
            continue;
        }
        let since_ns = shared
            .now_ns()
            .saturating_sub(shared.last_step_ns.load(Ordering::SeqCst));
        if since_ns > shared.deadline.as_nanos() as u64 {
            shared.trip(Trip::Overdue {
                ms: since_ns / 1_000_000,
            });
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::pty_device::pty;
    use serialport::{SerialPort, TTYPort};
    use std::io::Read;
    use std::os::fd::AsRawFd;

    /// Reads what the watchdog wrote on the master side within `wait`.
    fn read_within(master: &mut TTYPort, wait: Duration) -> Vec<u8> {
        let deadline = Instant::now() + wait;
        master.set_timeout(Duration::from_millis(1)).unwrap();
        let mut got = Vec::new();
        let mut buf = [0u8; 16];
        while Instant::now() < deadline && got.is_empty() {
            if let Ok(n) = master.read(&mut buf) {
                got.extend_from_slice(&buf[..n]);
            }
        }
        got
    }

    #[test]
    fn a_step_overdue_while_stimulating_puts_stop_on_the_wire() {
        let (mut master, slave) = pty();
        let dog = Watchdog::spawn(slave.as_raw_fd(), STEP_DEADLINE).unwrap();
        // Off: silence however long nothing happens.
        std::thread::sleep(Duration::from_millis(300));
        assert_eq!(dog.tripped(), None);
        let fed = Instant::now();
        dog.step_completed(true);
        for _ in 0..3 {
            std::thread::sleep(Duration::from_millis(100));
            dog.step_completed(true);
        }
        assert_eq!(dog.tripped(), None, "steps every 100 ms keep it quiet");
        let last = Instant::now();
        let got = read_within(&mut master, Duration::from_secs(1));
        let after = last.elapsed();
        assert_eq!(got, [0xC0]);
        // Typically 255 ms; the margin is for a loaded 2-core CI machine.
        println!("watchdog Stop {after:?} after the last step");
        assert!(
            after >= STEP_DEADLINE && after < STEP_DEADLINE + Duration::from_millis(150),
            "Stop {after:?} after the last step"
        );
        assert!(matches!(dog.tripped(), Some(Trip::Overdue { ms }) if ms >= 250));
        assert!(fed.elapsed() > Duration::from_millis(550));
    }

    #[test]
    fn the_emergency_stop_reaches_the_wire_without_the_driving_thread() {
        let (mut master, slave) = pty();
        let dog = Watchdog::spawn(slave.as_raw_fd(), STEP_DEADLINE).unwrap();
        let estop = EmergencyStop::new();
        dog.watch(&estop);
        std::thread::sleep(Duration::from_millis(30));
        let pressed = Instant::now();
        estop.press();
        let got = read_within(&mut master, Duration::from_secs(1));
        assert_eq!(got, [0xC0]);
        // Required: 50 ms; typically 5 ms (one poll). The margin is for a loaded CI machine.
        let took = pressed.elapsed();
        println!("emergency stop on the wire {took:?} after the press");
        assert!(took < Duration::from_millis(100), "{took:?}");
        assert_eq!(dog.tripped(), Some(Trip::EmergencyStop));
    }
}
