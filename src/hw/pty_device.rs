//! Test support: a pseudo-terminal pair and a minimal scripted RehaStim on its master side. It
//! records every byte the host wrote, decodes frames with the codec's `Decoder`, and answers
//! each frame as its script says. (The full emulator lives elsewhere; this stays small.)

use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};

use crate::hw::sciencemode::{Ack, Command, DecodeError, Decoder, resync};

/// How the device answers one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reply {
    /// The OK ack for the frame's command.
    Ack,
    /// The frame's ident with bit 0 clear.
    Nak,
    /// No answer.
    Silent,
    /// The OK ack after a delay.
    Late(Duration),
    /// This byte instead of an ack.
    Byte(u8),
    /// Closes the master: the host's port is gone.
    Hangup,
}

#[derive(Debug, Clone)]
pub struct Frame {
    pub bytes: Vec<u8>,
    pub command: Command,
    /// When its last byte was read.
    pub at: Instant,
}

#[derive(Debug, Default)]
pub struct Log {
    /// Every byte received, in order.
    pub bytes: Vec<u8>,
    pub frames: Vec<Frame>,
    /// Bytes the decoder could not frame.
    pub garbage: Vec<u8>,
}

/// A pty pair: the host side (slave) and its device-side master.
pub fn pty() -> (TTYPort, TTYPort) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    // Children spawned by tests must not inherit these.
    for fd in [master.as_raw_fd(), slave.as_raw_fd()] {
        // SAFETY: setting FD_CLOEXEC on an open descriptor.
        unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) };
    }
    (master, slave)
}

pub struct Device {
    log: Arc<Mutex<Log>>,
    done: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Device {
    /// Answers frames with `script` in order, then with `then`.
    pub fn spawn(mut master: TTYPort, script: Vec<Reply>, then: Reply) -> Self {
        let log = Arc::new(Mutex::new(Log::default()));
        let done = Arc::new(AtomicBool::new(false));
        let (log2, done2) = (log.clone(), done.clone());
        master.set_timeout(Duration::from_millis(5)).unwrap();
        let thread = std::thread::spawn(move || {
            let mut replies = script.into_iter();
            let mut decoder = Decoder::new();
            let mut pending = Vec::new();
            let mut buf = [0u8; 64];
            let mut master = Some(master);
            while let Some(port) = master.as_mut() {
                let n = match port.read(&mut buf) {
                    Ok(n) => n,
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                        if done2.load(Ordering::SeqCst) {
                            break;
                        }
                        continue;
                    }
                    Err(_) => break,
                };
                let at = Instant::now();
                log2.lock().unwrap().bytes.extend_from_slice(&buf[..n]);
                pending.extend_from_slice(&buf[..n]);
                loop {
                    match decoder.decode(&pending) {
                        Ok((command, used)) => {
                            let bytes: Vec<u8> = pending.drain(..used).collect();
                            let reply = replies.next().unwrap_or(then);
                            let ok = Ack::expected_for(&command);
                            log2.lock()
                                .unwrap()
                                .frames
                                .push(Frame { bytes, command, at });
                            match reply {
                                Reply::Ack => port.write_all(&[ok.to_byte()]).unwrap(),
                                Reply::Nak => {
                                    let nak = Ack { ok: false, ..ok };
                                    port.write_all(&[nak.to_byte()]).unwrap();
                                }
                                Reply::Silent => {}
                                Reply::Late(d) => {
                                    std::thread::sleep(d);
                                    port.write_all(&[ok.to_byte()]).unwrap();
                                }
                                Reply::Byte(b) => port.write_all(&[b]).unwrap(),
                                Reply::Hangup => {
                                    master = None;
                                    break;
                                }
                            }
                        }
                        Err(DecodeError::Truncated { .. }) => break,
                        Err(_) => {
                            let skip = resync(&pending);
                            let junk: Vec<u8> = pending.drain(..skip).collect();
                            log2.lock().unwrap().garbage.extend(junk);
                        }
                    }
                }
            }
        });
        Self {
            log,
            done,
            thread: Some(thread),
        }
    }

    /// Waits until `pred` holds for the log, or panics after `timeout`.
    pub fn wait_for(&self, timeout: Duration, what: &str, pred: impl Fn(&Log) -> bool) {
        let deadline = Instant::now() + timeout;
        while !pred(&self.log.lock().unwrap()) {
            assert!(
                Instant::now() < deadline,
                "device: timed out waiting for {what}; got {:02X?}",
                self.log.lock().unwrap().bytes
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Reads what arrived so far.
    pub fn with_log<T>(&self, f: impl FnOnce(&Log) -> T) -> T {
        f(&self.log.lock().unwrap())
    }

    /// Stops once the line has been quiet a moment and returns the log.
    pub fn finish(mut self) -> Log {
        std::thread::sleep(Duration::from_millis(20));
        self.done.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
        std::mem::take(&mut self.log.lock().unwrap())
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        self.done.store(true, Ordering::SeqCst);
    }
}
