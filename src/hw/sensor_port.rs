//! The elbow sensor's serial port on the host: a reader thread feeds [`ImuParser`] and keeps the
//! newest sample with the instant it arrived, since when its angle has not changed, the parser's
//! statistics, and why the thread ended (port closed or failed), in one shared slot the session
//! thread reads without blocking on I/O. Calibration commands go the other way, through a clone
//! of the port's descriptor that only writes.

use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::hw::imu::{ImuParser, ImuSample, ParserStats, SensorCommand};

/// The sensor firmware's line (assets/firmware/stimloop_imu): 115200 baud, 8N1, no flow control.
pub const BAUD: u32 = 115_200;

/// How often a reader with a timeout checks whether it should stop.
const POLL: Duration = Duration::from_millis(50);

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SensorError {
    #[error("cannot open sensor port {path}: {reason}")]
    Open { path: String, reason: String },
    #[error("cannot start the sensor reader thread: {0}")]
    Thread(String),
    #[error("this sensor cannot be written (a reader without a port)")]
    ReadOnly,
    #[error("cannot send `{command}` to the sensor: {reason}")]
    Write {
        command: SensorCommand,
        reason: String,
    },
}

/// Everything the reader thread has published.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorSnapshot {
    /// The newest valid sample and when its last byte was read.
    pub newest: Option<(ImuSample, Instant)>,
    /// Arrival of the first sample of the current run of samples whose raw angle (the i16 on
    /// the wire) equals the newest one's; a new angle value resets it to its own arrival. A
    /// live sensor's noise changes the angle every few samples; a frozen one never does.
    pub unchanged_since: Option<Instant>,
    pub stats: ParserStats,
}

impl SensorSnapshot {
    /// How long the angle has been identical, judged at `now` (None before any sample).
    pub fn unchanged_for(&self, now: Instant) -> Option<Duration> {
        self.unchanged_since
            .map(|since| now.saturating_duration_since(since))
    }
}

/// How the sensor looks from the host at one instant.
#[derive(Debug, Clone, PartialEq)]
pub enum SensorStatus {
    /// The newest sample is at most the timeout old.
    Fresh { age: Duration },
    /// A sample arrived once, but longer ago than the timeout.
    Stale { age: Duration },
    /// No valid sample ever arrived.
    Silent,
    /// The reader thread ended: the port closed or failed. No sample will come.
    Ended(String),
}

#[derive(Debug, Default)]
struct Shared {
    snapshot: SensorSnapshot,
    ended: Option<String>,
}

/// A running reader over the sensor's port. Dropping it asks the thread to stop (a reader with
/// a timeout notices within [`POLL`]; a reader that blocks forever stops when its port closes).
pub struct SensorPort {
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    /// Where commands go; None for a reader without a port.
    writer: Option<Mutex<Box<dyn Write + Send>>>,
}

impl SensorPort {
    /// Opens the sensor's serial port read+write (115200 8N1) and starts reading it; a clone
    /// of the descriptor carries [`SensorPort::send`]'s commands.
    pub fn open(path: &str) -> Result<Self, SensorError> {
        let open_error = |e: serialport::Error| SensorError::Open {
            path: path.to_owned(),
            reason: e.to_string(),
        };
        let port = super::open_serial(|| serialport::new(path, BAUD).timeout(POLL).open())
            .map_err(open_error)?;
        let writer = port.try_clone().map_err(open_error)?;
        Self::start(port, Some(Box::new(writer)))
    }

    /// Starts reading any byte source. A read timeout (`TimedOut`/`WouldBlock`) is not an
    /// error: the sensor may just be quiet. End of file or any other error ends the thread.
    /// [`SensorPort::send`] on it fails with [`SensorError::ReadOnly`].
    pub fn spawn<R: Read + Send + 'static>(reader: R) -> Result<Self, SensorError> {
        Self::start(reader, None)
    }

    /// Like [`SensorPort::spawn`], with commands written to `writer`.
    pub fn spawn_with_writer<R, W>(reader: R, writer: W) -> Result<Self, SensorError>
    where
        R: Read + Send + 'static,
        W: Write + Send + 'static,
    {
        Self::start(reader, Some(Box::new(writer)))
    }

    fn start<R: Read + Send + 'static>(
        reader: R,
        writer: Option<Box<dyn Write + Send>>,
    ) -> Result<Self, SensorError> {
        let shared = Arc::new(Mutex::new(Shared::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (shared, stop) = (shared.clone(), stop.clone());
            std::thread::Builder::new()
                .name("stimloop-sensor".into())
                .spawn(move || read_loop(reader, &shared, &stop))
                .map_err(|e| SensorError::Thread(e.to_string()))?
        };
        Ok(Self {
            shared,
            stop,
            thread: Some(thread),
            writer: writer.map(Mutex::new),
        })
    }

    /// Sends one calibration command. The sensor answers only through its flags and angle:
    /// watch the snapshot to see it applied.
    pub fn send(&self, command: SensorCommand) -> Result<(), SensorError> {
        let writer = self.writer.as_ref().ok_or(SensorError::ReadOnly)?;
        let mut w = writer.lock().unwrap_or_else(PoisonError::into_inner);
        w.write_all(&[command.byte()])
            .and_then(|()| w.flush())
            .map_err(|e| SensorError::Write {
                command,
                reason: e.to_string(),
            })
    }

    pub fn snapshot(&self) -> SensorSnapshot {
        lock(&self.shared).snapshot
    }

    /// Why the reader ended, if it did.
    pub fn ended(&self) -> Option<String> {
        lock(&self.shared).ended.clone()
    }

    /// Fresh, stale (older than `timeout`), silent or ended, judged at `now`.
    pub fn status(&self, now: Instant, timeout: Duration) -> SensorStatus {
        let shared = lock(&self.shared);
        if let Some(why) = &shared.ended {
            return SensorStatus::Ended(why.clone());
        }
        match shared.snapshot.newest {
            None => SensorStatus::Silent,
            Some((_, at)) => {
                let age = now.saturating_duration_since(at);
                if age > timeout {
                    SensorStatus::Stale { age }
                } else {
                    SensorStatus::Fresh { age }
                }
            }
        }
    }
}

impl Drop for SensorPort {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        // Join only a thread that has finished: a blocking reader must not hang the caller.
        if let Some(thread) = self.thread.take()
            && thread.is_finished()
        {
            let _ = thread.join();
        }
    }
}

fn read_loop<R: Read>(mut reader: R, shared: &Mutex<Shared>, stop: &AtomicBool) {
    let mut parser = ImuParser::new();
    let mut buf = [0u8; 256];
    let ended = loop {
        if stop.load(Ordering::SeqCst) {
            break "reader stopped".to_owned();
        }
        match reader.read(&mut buf) {
            Ok(0) => break "sensor port closed (end of file)".to_owned(),
            Ok(n) => {
                let samples = parser.push(&buf[..n]);
                let now = Instant::now();
                let mut s = lock(shared);
                for &sample in &samples {
                    // Bit patterns: decoded from the same i16, equal angles have equal bits.
                    let same = s.snapshot.newest.is_some_and(|(prev, _)| {
                        prev.angle_rad.to_bits() == sample.angle_rad.to_bits()
                    });
                    if !same || s.snapshot.unchanged_since.is_none() {
                        s.snapshot.unchanged_since = Some(now);
                    }
                    s.snapshot.newest = Some((sample, now));
                }
                s.snapshot.stats = parser.stats();
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::Interrupted
                ) => {}
            // A non-blocking source: do not spin.
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => std::thread::sleep(POLL / 10),
            Err(e) => break format!("sensor port failed: {e}"),
        }
    };
    lock(shared).ended = Some(ended);
}

fn lock(m: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

#[cfg(test)]
mod tests;
