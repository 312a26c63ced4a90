//! Stop on every way out of the process: panic, SIGINT/SIGTERM/SIGHUP/SIGQUIT, a closed pipe,
//! `std::process::exit`.
//!
//! The RehaStim 1 has no watchdog: in channel list mode it keeps stimulating with the last
//! Update until told to stop. The normal ways out (session end, error, e-stop, window closed)
//! end in the driver's own Stop, and dropping the driver sends one. This module covers the
//! rest with two process-wide registries: the open stimulator ports (raw descriptors, added by
//! [`crate::hw::rehastim::RehaStim::open`]) and the safety gates' emergency stops.
//!
//! - **Signals.** [`install`] starts a thread that waits for SIGINT, SIGTERM, SIGHUP (the
//!   terminal closed, a remote login dropped, a logout) and SIGQUIT through
//!   `signal-hook`'s self-pipe: the handler itself only writes to that pipe, so nothing here runs
//!   in signal context. On the first signal the thread presses every registered emergency stop;
//!   the session loop sees it within one step and sends Stop through the driver, which is
//!   acknowledged and recorded, and the program ends its session and exits. If it is still
//!   running after the grace period (a stuck loop, or a program that does not exit), the thread
//!   writes the 1-byte Stop 0xC0 to every port still open and exits with 128 + signal. A second
//!   signal does that at once. The program itself exits with 128 + signal too
//!   ([`exit_code`]).
//! - **SIGPIPE** is ignored once installed: a closed pipe on stdout (`stimloop session | head`)
//!   must not kill a process that is stimulating; writes fail instead, and the program keeps
//!   running and ends its session normally.
//! - **Panics.** The panic hook (chained before the previous one) presses every emergency stop
//!   and writes 0xC0 to every open port, whichever thread panicked. A panic in the thread that
//!   owns the driver also unwinds into the driver's Drop, which sends an acknowledged Stop.
//! - **`exit`.** An `atexit` handler writes 0xC0 to every port still open, since `exit` runs no
//!   destructors.
//!
//! The raw write first discards output the port has not sent yet (under RTS/CTS flow control
//! stale Updates may be queued ahead of it), then waits at most 20 ms for the port to accept
//! the byte, and never panics. The stimulation watchdog ([`crate::hw::watchdog`]) writes its
//! Stop the same way. A tty's `write` holds the kernel's per-tty write lock, so a 0xC0
//! written concurrently with the driver's frame lands before or after that frame, not inside
//! it; and 0xC0 is a start byte, so the device resynchronises on it in any case. A port stays
//! registered until just before its descriptor is closed, so the descriptor cannot be reused
//! while registered.

use std::os::fd::RawFd;
use std::sync::atomic::{AtomicI32, AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard, OnceLock, PoisonError, TryLockError};
use std::time::Duration;

use signal_hook::consts::{SIGHUP, SIGINT, SIGQUIT, SIGTERM};
use signal_hook::iterator::Signals;

use crate::safety::EmergencyStop;

/// The ScienceMode Stop command, one byte.
pub const STOP_BYTE: u8 = 0xC0;

/// Default time the session loop has to stop by itself after SIGINT/SIGTERM.
pub const DEFAULT_GRACE: Duration = Duration::from_secs(1);

static PORTS: Mutex<Vec<(u64, RawFd)>> = Mutex::new(Vec::new());
static ESTOPS: Mutex<Vec<(u64, EmergencyStop)>> = Mutex::new(Vec::new());
static NEXT_ID: AtomicU64 = AtomicU64::new(1);
static SIGNALLED: AtomicI32 = AtomicI32::new(0);
static INSTALL: OnceLock<Result<(), ShutdownError>> = OnceLock::new();

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShutdownError {
    #[error("cannot watch SIGINT/SIGTERM/SIGHUP/SIGQUIT: {0}")]
    Signals(String),
    #[error("cannot register the exit handler")]
    Exit,
}

/// Keeps a stimulator port in the last-resort registry; dropping it takes the port out.
#[derive(Debug)]
pub struct PortRegistration(u64);

impl Drop for PortRegistration {
    fn drop(&mut self) {
        lock(&PORTS).retain(|&(id, _)| id != self.0);
    }
}

/// Keeps an emergency stop registered; dropping it takes it out.
#[derive(Debug)]
pub struct EstopRegistration(u64);

impl Drop for EstopRegistration {
    fn drop(&mut self) {
        lock(&ESTOPS).retain(|(id, _)| *id != self.0);
    }
}

/// Registers an open stimulator port's descriptor. Keep the registration until just before
/// the descriptor is closed.
pub fn register_port(fd: RawFd) -> PortRegistration {
    let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
    lock(&PORTS).push((id, fd));
    PortRegistration(id)
}

/// Registers a safety gate's emergency stop, pressed on a signal or a panic.
pub fn register_emergency_stop(stop: EmergencyStop) -> EstopRegistration {
    let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
    lock(&ESTOPS).push((id, stop));
    EstopRegistration(id)
}

/// Stimulator ports open now.
pub fn open_ports() -> usize {
    lock(&PORTS).len()
}

/// The signal (SIGHUP 1, SIGINT 2, SIGQUIT 3, SIGTERM 15) that asked the process to end, if one
/// did.
pub fn termination_signal() -> Option<i32> {
    match SIGNALLED.load(Ordering::SeqCst) {
        0 => None,
        sig => Some(sig),
    }
}

/// The signal's name, for messages and recordings.
pub fn signal_name(sig: i32) -> String {
    match sig {
        SIGHUP => "SIGHUP".into(),
        SIGINT => "SIGINT".into(),
        SIGQUIT => "SIGQUIT".into(),
        SIGTERM => "SIGTERM".into(),
        other => format!("signal {other}"),
    }
}

/// The exit code of a process ended by a signal: 128 + its number, as shells report it.
pub fn exit_code(sig: i32) -> u8 {
    u8::try_from(128 + sig).unwrap_or(u8::MAX)
}

/// Installs the panic hook, the `atexit` handler and the signal thread, once per process (later
/// calls do nothing and return Ok; `RehaStim::open` calls it). `grace`: how long the program has
/// to stop by itself after the first signal (see [`DEFAULT_GRACE`]). Only programs that open a
/// stimulator need it: the others keep the default Ctrl-C behaviour.
pub fn install(grace: Duration) -> Result<(), ShutdownError> {
    // A failed install is remembered and reported to every caller.
    INSTALL.get_or_init(|| install_once(grace)).clone()
}

fn install_once(grace: Duration) -> Result<(), ShutdownError> {
    let mut signals = Signals::new([SIGINT, SIGTERM, SIGHUP, SIGQUIT])
        .map_err(|e| ShutdownError::Signals(e.to_string()))?;
    // SAFETY: setting a signal's disposition to ignore; no handler runs.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_IGN);
    }
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        press_emergency_stops();
        write_stop_to_open_ports();
        previous(info);
    }));
    // SAFETY: `on_exit` is an `extern "C" fn()` that does not unwind (it only locks, polls and
    // writes, none of which panics).
    if unsafe { libc::atexit(on_exit) } != 0 {
        return Err(ShutdownError::Exit);
    }
    std::thread::Builder::new()
        .name("stimloop-signals".into())
        .spawn(move || {
            for sig in signals.forever() {
                if SIGNALLED.swap(sig, Ordering::SeqCst) != 0 {
                    // Second signal: no more waiting.
                    force_exit(sig);
                }
                press_emergency_stops();
                std::thread::spawn(move || {
                    std::thread::sleep(grace);
                    force_exit(sig);
                });
            }
        })
        .map_err(|e| ShutdownError::Signals(e.to_string()))?;
    Ok(())
}

/// Exits with 128 + `sig`; the `atexit` handler writes the Stop.
fn force_exit(sig: i32) -> ! {
    std::process::exit(i32::from(exit_code(sig)))
}

extern "C" fn on_exit() {
    write_stop_to_open_ports();
}

/// Presses every registered emergency stop.
pub fn press_emergency_stops() {
    if let Some(estops) = try_lock_briefly(&ESTOPS) {
        estops.iter().for_each(|(_, e)| e.press());
    }
}

/// Writes Stop (0xC0) to every registered port, best effort; returns how many took it.
pub fn write_stop_to_open_ports() -> usize {
    let Some(ports) = try_lock_briefly(&PORTS) else {
        return 0;
    };
    ports.iter().filter(|&&(_, fd)| write_stop(fd)).count()
}

/// Discards the port's unsent output, then writes Stop (one byte) if the port accepts it within
/// 20 ms. `fd` must be open.
pub(crate) fn write_stop(fd: RawFd) -> bool {
    // SAFETY: tcflush on an open descriptor; on a non-tty it fails harmlessly.
    unsafe { libc::tcflush(fd, libc::TCOFLUSH) };
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLOUT,
        revents: 0,
    };
    // SAFETY: `pfd` is one valid pollfd; `fd` is registered, hence open (see the module doc).
    let ready = unsafe { libc::poll(&mut pfd, 1, 20) };
    if ready != 1 || pfd.revents & libc::POLLOUT == 0 {
        return false;
    }
    let byte = [STOP_BYTE];
    // SAFETY: writes one byte from a live buffer to an open descriptor.
    unsafe { libc::write(fd, byte.as_ptr().cast(), 1) == 1 }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The registries are locked only briefly, but a panic hook or `atexit` must not wait forever
/// on a thread that will never run again: give up after about 50 ms.
fn try_lock_briefly<T>(m: &Mutex<T>) -> Option<MutexGuard<'_, T>> {
    for _ in 0..50 {
        match m.try_lock() {
            Ok(guard) => return Some(guard),
            Err(TryLockError::Poisoned(p)) => return Some(p.into_inner()),
            Err(TryLockError::WouldBlock) => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    None
}

#[cfg(test)]
mod tests;
