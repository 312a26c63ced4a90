//! RehaStim 1 driver: moves ScienceMode frames over a serial port and checks every ack.
//!
//! The codec (`crate::hw::sciencemode`) builds the bytes; this module only writes them and reads
//! the device's one-byte answer within a timeout. It never decides what to stimulate: only the
//! safety gate's decisions reach it, through the hardware rig.
//!
//! **Every failure ends in a Stop.** When a command fails (write error, no ack in time, port
//! gone, NAK, an ack for another command, or a host-side misuse such as an Update that does not
//! match the Init in force) the driver writes Stop (0xC0) once, waits one ack timeout for its
//! ack (skipping a late ack of the failed command), and returns the error with the outcome of
//! that Stop. A failed Stop is retried once. Dropping the driver sends Stop too (best effort,
//! never panics) unless the last command was an acknowledged Stop. A port opened with
//! [`RehaStim::open`] is also registered with [`crate::hw::shutdown`], whose panic hook and
//! signal watcher write a last-resort Stop to it, and gets a stimulation watchdog
//! ([`crate::hw::watchdog`]): a thread of its own that writes Stop when no Update has been
//! acknowledged for 250 ms while an output is on, or when the emergency stop it watches is
//! pressed. Once the watchdog has written Stop the driver refuses every command but Stop.
//!
//! Before each command the driver discards unread input, so a late ack of an earlier command
//! cannot be taken for the answer to this one. Before the Stop after a failure it also discards
//! output not sent yet: under RTS/CTS flow control stale Updates may be queued, and the Stop
//! must not wait behind them (nor may they follow it).

use std::io::{self, Read, Write};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

use serialport::{ClearBuffer, DataBits, FlowControl, Parity, SerialPort, StopBits, TTYPort};
use thiserror::Error;

use crate::hw::sciencemode::{
    Ack, Channel, ChannelListInit, Command, Current, Ident, PulseWidth, Update,
};
use crate::hw::shutdown;
use crate::hw::watchdog::{STEP_DEADLINE, Trip, Watchdog};
use crate::safety::EmergencyStop;

/// The device's line: 115200 baud, 8 data bits, no parity, 2 stop bits, RTS/CTS.
pub const BAUD: u32 = 115_200;

/// How long the driver waits. Nothing documents the device's response time (about 2 ms command
/// latency is quoted; a 13-byte Update takes about 1.2 ms on the wire at 95 us per byte).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timeouts {
    /// From the end of a write to the ack. Default 50 ms, half of a 100 ms control step.
    pub ack: Duration,
    /// Longest a write may block (flow control held off by the device). Default 100 ms.
    pub write: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Self {
            ack: Duration::from_millis(50),
            write: Duration::from_millis(100),
        }
    }
}

/// What the driver needs from a byte port beyond reading and writing.
pub trait StimPort: Read + Write + Send {
    /// Longest one read or write may block.
    fn set_timeout(&mut self, timeout: Duration) -> io::Result<()>;
    /// Drops bytes received but not read yet.
    fn discard_input(&mut self) -> io::Result<()>;
    /// Drops bytes written but not sent yet (held back by flow control).
    fn discard_output(&mut self) -> io::Result<()>;
}

impl StimPort for Box<dyn SerialPort> {
    fn set_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        SerialPort::set_timeout(self.as_mut(), timeout).map_err(io::Error::from)
    }
    fn discard_input(&mut self) -> io::Result<()> {
        self.clear(ClearBuffer::Input).map_err(io::Error::from)
    }
    fn discard_output(&mut self) -> io::Result<()> {
        self.clear(ClearBuffer::Output).map_err(io::Error::from)
    }
}

impl StimPort for TTYPort {
    fn set_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        SerialPort::set_timeout(self, timeout).map_err(io::Error::from)
    }
    fn discard_input(&mut self) -> io::Result<()> {
        self.clear(ClearBuffer::Input).map_err(io::Error::from)
    }
    fn discard_output(&mut self) -> io::Result<()> {
        self.clear(ClearBuffer::Output).map_err(io::Error::from)
    }
}

/// The link failed: nothing can be said about what the device did.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum LinkError {
    #[error("write failed: {0}")]
    Write(String),
    #[error("write blocked for more than {0} ms (flow control held off?)")]
    WriteTimeout(u64),
    #[error("no ack within {waited_ms} ms")]
    Timeout { waited_ms: u64 },
    #[error("port gone: {0}")]
    Gone(String),
    #[error("read failed: {0}")]
    Read(String),
}

/// The device answered, but not with the OK the command needed.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum Refusal {
    #[error("NAK (ack byte {0:#04x}, bit 0 clear)")]
    Nak(u8),
    #[error("ack byte {byte:#04x} is for a {acked:?} command")]
    WrongAck { byte: u8, acked: Ident },
}

/// What became of the Stop the driver sent after a failure.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopOutcome {
    Acknowledged,
    /// Written (or tried) but not acknowledged: the reason.
    Unconfirmed(String),
}

impl std::fmt::Display for StopOutcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Acknowledged => write!(f, "Stop sent and acknowledged"),
            Self::Unconfirmed(why) => write!(f, "Stop sent but not confirmed ({why})"),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum StimulatorError {
    #[error("cannot open stimulator port {path}: {reason}")]
    Open { path: String, reason: String },
    /// The link failed (write, timeout, port gone); a Stop was attempted.
    #[error("stimulator link failed on {command:?}: {cause}; {stop}")]
    Link {
        command: Ident,
        cause: LinkError,
        stop: StopOutcome,
    },
    /// The device refused the command; a Stop was attempted.
    #[error("stimulator refused {command:?}: {refusal}; {stop}")]
    Refused {
        command: Ident,
        refusal: Refusal,
        stop: StopOutcome,
    },
    /// The host asked for something the device would misread; nothing was sent but the Stop.
    #[error("{command:?} not sent: {why}; {stop}")]
    NotSent {
        command: Ident,
        why: String,
        stop: StopOutcome,
    },
}

impl StimulatorError {
    /// The link failed, as opposed to the device refusing.
    pub fn is_link(&self) -> bool {
        matches!(self, Self::Link { .. } | Self::Open { .. })
    }
}

enum Failure {
    Link(LinkError),
    Refused(Refusal),
}

/// A RehaStim 1 in ScienceMode behind `port`.
pub struct RehaStim<P: StimPort> {
    // Declared before `port`: unregistered and stopped before the port's descriptor is closed.
    _last_resort: Option<shutdown::PortRegistration>,
    watchdog: Option<Watchdog>,
    port: P,
    timeouts: Timeouts,
    /// The Init in force (acknowledged, no Stop or failure since).
    active: Option<ChannelListInit>,
    /// The last command was an acknowledged Stop: Drop need not send another.
    stopped: bool,
}

impl RehaStim<Box<dyn SerialPort>> {
    /// Opens the device's serial port at 115200 baud 8N2 with RTS/CTS and registers it for the
    /// last-resort Stop of [`crate::hw::shutdown`], installing that module's panic hook and
    /// signal watcher with [`shutdown::DEFAULT_GRACE`] unless they are already installed (call
    /// [`shutdown::install`] first to choose another grace).
    pub fn open(path: &str, timeouts: Timeouts) -> Result<Self, StimulatorError> {
        let open_error = |reason: String| StimulatorError::Open {
            path: path.to_owned(),
            reason,
        };
        shutdown::install(shutdown::DEFAULT_GRACE).map_err(|e| open_error(e.to_string()))?;
        let tty = super::open_serial(|| {
            serialport::new(path, BAUD)
                .data_bits(DataBits::Eight)
                .parity(Parity::None)
                .stop_bits(StopBits::Two)
                .flow_control(FlowControl::Hardware)
                .timeout(timeouts.ack)
                .open_native()
        })
        .map_err(|e| open_error(e.to_string()))?;
        let registration = shutdown::register_port(tty.as_raw_fd());
        let watchdog = Watchdog::spawn(tty.as_raw_fd(), STEP_DEADLINE)
            .map_err(|e| open_error(e.to_string()))?;
        let port: Box<dyn SerialPort> = Box::new(tty);
        let mut stim = Self::new(port, timeouts);
        stim._last_resort = Some(registration);
        stim.watchdog = Some(watchdog);
        Ok(stim)
    }
}

impl<P: StimPort> RehaStim<P> {
    /// A driver over any byte port (tests use a pseudo-terminal). Sends nothing yet.
    pub fn new(port: P, timeouts: Timeouts) -> Self {
        Self {
            _last_resort: None,
            watchdog: None,
            port,
            timeouts,
            active: None,
            stopped: false,
        }
    }

    pub fn timeouts(&self) -> Timeouts {
        self.timeouts
    }

    /// The Channel List Mode Init in force, if any.
    pub fn active(&self) -> Option<&ChannelListInit> {
        self.active.as_ref()
    }

    /// Why the stimulation watchdog wrote Stop, if it did (then only Stop is sent).
    pub fn watchdog_tripped(&self) -> Option<Trip> {
        self.watchdog.as_ref().and_then(Watchdog::tripped)
    }

    /// The emergency stop the watchdog writes Stop for, even while this driver's thread is
    /// stuck. A driver without a watchdog (over a port that `open` did not open) ignores it.
    pub fn watch_emergency_stop(&self, estop: &EmergencyStop) {
        if let Some(w) = &self.watchdog {
            w.watch(estop);
        }
    }

    /// Starts channel list mode. Nothing is stimulated until the first Update.
    pub fn init(&mut self, init: &ChannelListInit) -> Result<(), StimulatorError> {
        self.active = None;
        self.refuse_after_watchdog(Ident::Init)?;
        self.send(&Command::Init(*init))?;
        self.active = Some(*init);
        Ok(())
    }

    /// New pulse parameters from the next stimulation period on. Refused (and Stop sent) unless
    /// it matches the Init in force and that Init's timing allows its pulse groups.
    pub fn update(&mut self, update: &Update) -> Result<(), StimulatorError> {
        self.refuse_after_watchdog(Ident::Update)?;
        let problem = match &self.active {
            None => Some("no Channel List Mode Init in force".to_owned()),
            Some(init) if init.channels() != update.channels() => Some(format!(
                "update channels {:#010b} differ from the Init's {:#010b}",
                update.channels().bits(),
                init.channels().bits()
            )),
            Some(init) => init
                .check_timing(update.largest_group())
                .err()
                .map(|e| e.to_string()),
        };
        if let Some(why) = problem {
            let stop = self.attempt_stop();
            let command = Ident::Update;
            return Err(StimulatorError::NotSent { command, why, stop });
        }
        self.send(&Command::Update(update.clone()))?;
        if let Some(w) = &self.watchdog {
            w.step_completed(update.stimulates());
        }
        Ok(())
    }

    /// After the watchdog's Stop nothing but Stop may follow: the session that drives this
    /// driver was too late, and is over.
    fn refuse_after_watchdog(&mut self, command: Ident) -> Result<(), StimulatorError> {
        match self.watchdog_tripped() {
            None => Ok(()),
            Some(trip) => {
                let stop = self.attempt_stop();
                Err(StimulatorError::NotSent {
                    command,
                    why: trip.to_string(),
                    stop,
                })
            }
        }
    }

    /// Ends channel list mode: all outputs off. A failed Stop is retried once.
    pub fn stop(&mut self) -> Result<(), StimulatorError> {
        self.send(&Command::Stop)
    }

    /// One pulse on one channel (outside channel list mode).
    pub fn single_pulse(
        &mut self,
        channel: Channel,
        pulse_width: PulseWidth,
        current: Current,
    ) -> Result<(), StimulatorError> {
        self.send(&Command::SinglePulse {
            channel,
            pulse_width,
            current,
        })
    }

    /// Writes `cmd` and waits for its ack; on any failure sends Stop and reports both.
    fn send(&mut self, cmd: &Command) -> Result<(), StimulatorError> {
        let command = cmd.ident();
        self.stopped = false;
        match self.exchange(cmd, false) {
            Ok(()) => {
                if command == Ident::Stop {
                    self.stopped_ok();
                }
                Ok(())
            }
            Err(failure) => {
                let stop = self.attempt_stop();
                Err(match failure {
                    Failure::Link(cause) => StimulatorError::Link {
                        command,
                        cause,
                        stop,
                    },
                    Failure::Refused(refusal) => StimulatorError::Refused {
                        command,
                        refusal,
                        stop,
                    },
                })
            }
        }
    }

    /// An acknowledged Stop: every output is off.
    fn stopped_ok(&mut self) {
        self.active = None;
        self.stopped = true;
        if let Some(w) = &self.watchdog {
            w.outputs_off();
        }
    }

    /// The Stop after a failure: once, tolerating a late ack of the failed command, and ahead
    /// of whatever output is still queued.
    fn attempt_stop(&mut self) -> StopOutcome {
        self.active = None;
        let _ = self.port.discard_output();
        match self.exchange(&Command::Stop, true) {
            Ok(()) => {
                self.stopped_ok();
                StopOutcome::Acknowledged
            }
            Err(Failure::Link(e)) => StopOutcome::Unconfirmed(e.to_string()),
            Err(Failure::Refused(r)) => StopOutcome::Unconfirmed(r.to_string()),
        }
    }

    fn exchange(&mut self, cmd: &Command, skip_strays: bool) -> Result<(), Failure> {
        // Stale input first: a late ack must not answer this command. A port that cannot even
        // be flushed is gone; the write below will say how.
        let _ = self.port.discard_input();
        self.write(&cmd.encode()).map_err(Failure::Link)?;
        let sent = Instant::now();
        self.await_ack(cmd.ident(), sent, skip_strays)
    }

    fn write(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        let _ = self.port.set_timeout(self.timeouts.write);
        // No flush: on a real FTDI port tcdrain waits without a timeout while CTS is held off.
        self.port.write_all(bytes).map_err(|e| match e.kind() {
            io::ErrorKind::TimedOut => {
                LinkError::WriteTimeout(self.timeouts.write.as_millis() as u64)
            }
            _ if is_gone(&e) => LinkError::Gone(e.to_string()),
            _ => LinkError::Write(e.to_string()),
        })
    }

    fn await_ack(&mut self, ident: Ident, sent: Instant, skip_strays: bool) -> Result<(), Failure> {
        let deadline = sent + self.timeouts.ack;
        let mut byte = [0u8; 1];
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                let waited_ms = sent.elapsed().as_millis() as u64;
                return Err(Failure::Link(LinkError::Timeout { waited_ms }));
            }
            let _ = self.port.set_timeout(left);
            match self.port.read(&mut byte) {
                Ok(0) => return Err(Failure::Link(LinkError::Gone("end of file".into()))),
                Ok(_) => {
                    let ack = Ack::parse(byte[0]);
                    match (ack.ident == ident, ack.ok) {
                        (true, true) => return Ok(()),
                        (true, false) => return Err(Failure::Refused(Refusal::Nak(byte[0]))),
                        (false, _) if skip_strays => continue,
                        (false, _) => {
                            let refusal = Refusal::WrongAck {
                                byte: byte[0],
                                acked: ack.ident,
                            };
                            return Err(Failure::Refused(refusal));
                        }
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut
                            | io::ErrorKind::WouldBlock
                            | io::ErrorKind::Interrupted
                    ) =>
                {
                    continue;
                }
                Err(e) if is_gone(&e) => return Err(Failure::Link(LinkError::Gone(e.to_string()))),
                Err(e) => return Err(Failure::Link(LinkError::Read(e.to_string()))),
            }
        }
    }
}

/// The port's device went away (USB unplugged, pseudo-terminal's other side closed).
fn is_gone(e: &io::Error) -> bool {
    e.kind() == io::ErrorKind::BrokenPipe
        || matches!(
            e.raw_os_error(),
            Some(libc::EIO | libc::ENXIO | libc::ENODEV | libc::EBADF)
        )
}

impl<P: StimPort> Drop for RehaStim<P> {
    fn drop(&mut self) {
        if !self.stopped {
            // Best effort: attempt_stop never panics and its outcome has no one to go to.
            let _ = self.attempt_stop();
        }
    }
}

#[cfg(test)]
mod tests;
