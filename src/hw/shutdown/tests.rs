//! Stop on the ways out that need a process of their own: SIGTERM, a stuck loop and panics. Each test runs
//! this test binary again as a child (`child`, selected by an environment variable) that opens
//! the slave side of a pseudo-terminal with `RehaStim::open`, exactly as a session would, while
//! this process plays the stimulator on the master side and checks the bytes.

use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command as Process, Stdio};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use serialport::SerialPort;

use super::*;
use crate::closed_loop::rig::Rig;
use crate::hw::imu::{ImuFlags, ImuSample, PACKET_LEN};
use crate::hw::pty_device::{Device, Reply, pty};
use crate::hw::rehastim::{RehaStim, Timeouts};
use crate::hw::rig::HardwareRig;
use crate::hw::sciencemode::Command;
use crate::hw::sensor_port::SensorPort;
use crate::profile::Profile;
use crate::safety::SafetyGate;
use crate::units::{Level, Stimulus};

/// The profile's first level on channel 1.
fn first_level(profile: &Profile) -> Stimulus {
    let level = Level::new(1).unwrap();
    Stimulus::Pulse {
        level,
        intensity: profile.intensity(0, level).unwrap(),
        sublevel: 0.0,
    }
}

const MODE: &str = "STIMLOOP_SHUTDOWN_CHILD";
const PORT: &str = "STIMLOOP_SHUTDOWN_PORT";

fn demo() -> Profile {
    Profile::from_toml(
        std::path::Path::new("demo.toml"),
        include_str!("../../../profiles/demo.toml"),
    )
    .unwrap()
}

/// A sensor that sends one packet near 60 deg every 10 ms, forever (its angle jitters by a few
/// hundredths of a degree, as a real IMU's does: a frozen angle would stop stimulation).
struct PacedSensor {
    sequence: u8,
    pending: Vec<u8>,
}

impl Read for PacedSensor {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.pending.is_empty() {
            std::thread::sleep(Duration::from_millis(10));
            self.sequence = self.sequence.wrapping_add(1);
            let sample = ImuSample {
                sequence: self.sequence,
                angle_rad: (60.0 + f64::from(self.sequence % 4) * 0.01).to_radians(),
                velocity_rad_s: 0.0,
                device_ms: 0,
                flags: ImuFlags(ImuFlags::CALIBRATED),
            };
            self.pending = sample.encode().to_vec();
        }
        let n = buf.len().min(self.pending.len()).min(PACKET_LEN);
        buf[..n].copy_from_slice(&self.pending[..n]);
        self.pending.drain(..n);
        Ok(n)
    }
}

/// The child's side. Ignored in normal runs: the tests below start it with `--ignored --exact`
/// and say what to do through the environment.
#[test]
#[ignore = "child process of the shutdown tests, started by them"]
fn child() {
    let (Ok(mode), Ok(path)) = (std::env::var(MODE), std::env::var(PORT)) else {
        return;
    };
    let profile = demo();
    let gate = SafetyGate::new(profile.clone());
    let grace = if mode == "sigterm-loop" { 2000 } else { 300 };
    install(Duration::from_millis(grace)).unwrap();
    let _estop = register_emergency_stop(gate.emergency_stop());
    let stim = RehaStim::open(&path, Timeouts::default()).unwrap();
    let sensor = SensorPort::spawn(PacedSensor {
        sequence: 0,
        pending: Vec::new(),
    })
    .unwrap();
    let mut rig = HardwareRig::new(&profile, stim, sensor).unwrap();
    rig.start().unwrap();
    match mode.as_str() {
        // A session-like loop: gate, then rig, every 20 ms, until the gate stops.
        "sigterm-loop" => run_loop(gate, rig),
        // A loop that hangs after one update and never looks at the emergency stop.
        "sigterm-stuck" => {
            rig.apply(&[first_level(&profile)], 0.1).unwrap();
            println!("CHILD:stimulating");
            loop {
                std::thread::sleep(Duration::from_secs(1));
            }
        }
        // Another thread panics while this one holds the rig, then the process exits.
        "panic" => {
            rig.apply(&[first_level(&profile)], 0.1).unwrap();
            let estop = gate.emergency_stop();
            let crash = std::thread::spawn(|| panic!("a bug elsewhere (expected by the test)"));
            assert!(crash.join().is_err());
            println!("CHILD:estop pressed {}", estop.is_pressed());
            std::process::exit(0);
        }
        other => panic!("unknown child mode {other}"),
    }
}

fn run_loop(mut gate: SafetyGate, mut rig: HardwareRig<Box<dyn SerialPort>>) {
    // The gate refuses to stimulate before the sensor has spoken.
    let deadline = Instant::now() + Duration::from_secs(5);
    while rig.sample().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut announced = false;
    loop {
        let reading = rig.sample().map(|s| s.reading(Instant::now()));
        let decision = gate.step(&[0.5], reading, 0.02);
        if decision.stopped {
            let reason = gate.stop_reason().map(ToString::to_string);
            rig.stop().unwrap();
            println!("CHILD:stopped {}", reason.unwrap_or_default());
            return;
        }
        rig.apply(&decision.stimulus, 0.02).unwrap();
        if !announced && !decision.stimulus[0].is_off() {
            println!("CHILD:stimulating");
            announced = true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

struct Run {
    child: Child,
    lines: mpsc::Receiver<String>,
    stderr: Arc<Mutex<String>>,
}

fn spawn_child(mode: &str, port: &str) -> Run {
    let mut child = Process::new(std::env::current_exe().unwrap())
        .args(["--ignored", "--exact", "hw::shutdown::tests::child"])
        .args(["--nocapture", "--test-threads", "1"])
        .env(MODE, mode)
        .env(PORT, port)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, lines) = mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let stderr = Arc::new(Mutex::new(String::new()));
    let (mut pipe, sink) = (child.stderr.take().unwrap(), stderr.clone());
    std::thread::spawn(move || {
        let mut text = String::new();
        let _ = pipe.read_to_string(&mut text);
        sink.lock().unwrap().push_str(&text);
    });
    Run {
        child,
        lines,
        stderr,
    }
}

impl Run {
    fn expect_line(&self, prefix: &str) -> String {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                // libtest may print "test ... " on the same line first.
                Ok(line) if line.contains(prefix) => {
                    return line[line.find(prefix).unwrap_or(0)..].to_owned();
                }
                Ok(_) => {}
                Err(e) => {
                    let _ = self.child_kill();
                    std::thread::sleep(Duration::from_millis(100));
                    panic!(
                        "child never printed {prefix:?}: {e}; its stderr:\n{}",
                        self.stderr.lock().unwrap()
                    )
                }
            }
        }
    }

    fn wait(mut self) -> std::process::ExitStatus {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("child did not exit");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn child_kill(&self) -> i32 {
        // SAFETY: signalling our own child, which has not been waited for yet.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGKILL) }
    }

    fn sigterm(&self) {
        // SAFETY: signalling our own child, which has not been waited for yet.
        let rc = unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        assert_eq!(rc, 0);
    }
}

fn kinds(device: &Device) -> Vec<&'static str> {
    device.with_log(|log| {
        log.frames
            .iter()
            .map(|f| match f.command {
                Command::Init(_) => "init",
                Command::Update(_) => "update",
                Command::Stop => "stop",
                Command::SinglePulse { .. } => "pulse",
            })
            .collect()
    })
}

fn stops(device: &Device) -> usize {
    kinds(device).iter().filter(|&&k| k == "stop").count()
}

fn first_stop_at(device: &Device) -> Option<Instant> {
    device.with_log(|log| {
        log.frames
            .iter()
            .find(|f| matches!(f.command, Command::Stop))
            .map(|f| f.at)
    })
}

#[test]
fn sigterm_presses_the_emergency_stop_and_the_loop_sends_stop() {
    let (master, slave) = pty();
    let device = Device::spawn(master, vec![], Reply::Ack);
    let run = spawn_child("sigterm-loop", &slave.name().unwrap());
    run.expect_line("CHILD:stimulating");
    let signalled = Instant::now();
    run.sigterm();
    let line = run.expect_line("CHILD:stopped");
    assert_eq!(line, "CHILD:stopped emergency stop");
    let status = run.wait();
    // The loop ended the session itself, well within the 2 s grace: a normal exit.
    assert_eq!(status.code(), Some(0), "{status:?}");
    let stop_at = first_stop_at(&device).expect("a Stop on the wire");
    assert!(stop_at - signalled < Duration::from_millis(1000));
    let kinds = kinds(&device);
    assert_eq!(kinds.first(), Some(&"init"));
    assert_eq!(kinds.last(), Some(&"stop"));
    assert!(
        kinds[1..kinds.len() - 1].iter().all(|&k| k == "update"),
        "{kinds:?}"
    );
    assert_eq!(stops(&device), 1, "the acknowledged Stop, nothing after it");
    drop(slave);
}

#[test]
fn a_stuck_loop_gets_stop_from_the_watchdog_and_sigterm_still_ends_the_process() {
    let (master, slave) = pty();
    let device = Device::spawn(master, vec![], Reply::Ack);
    let run = spawn_child("sigterm-stuck", &slave.name().unwrap());
    run.expect_line("CHILD:stimulating");
    // The loop never sends another update: the driver's watchdog writes Stop 250 ms after the
    // last one, without that thread, long before anyone signals.
    device.wait_for(Duration::from_secs(2), "the watchdog's Stop", |log| {
        log.bytes.last() == Some(&STOP_BYTE)
    });
    let update_at = device
        .with_log(|log| {
            log.frames
                .iter()
                .find(|f| matches!(f.command, Command::Update(_)))
                .map(|f| f.at)
        })
        .unwrap();
    let waited = first_stop_at(&device).unwrap() - update_at;
    assert!(
        waited >= Duration::from_millis(250) && waited < Duration::from_millis(600),
        "Stop {waited:?} after the last update; the watchdog's deadline is 250 ms"
    );
    // SIGTERM still ends the stuck process after its grace, with one more Stop on the way out.
    let signalled = Instant::now();
    run.sigterm();
    let status = run.wait();
    assert_eq!(status.code(), Some(128 + libc::SIGTERM), "{status:?}");
    assert!(
        signalled.elapsed() >= Duration::from_millis(300),
        "the grace"
    );
    device.wait_for(Duration::from_secs(2), "the exit's Stop", |log| {
        log.bytes.iter().filter(|&&b| b == STOP_BYTE).count() == 2
    });
    assert_eq!(kinds(&device), ["init", "update", "stop", "stop"]);
    drop(slave);
}

#[test]
fn a_panic_in_another_thread_writes_stop_and_exit_writes_another() {
    let (master, slave) = pty();
    let device = Device::spawn(master, vec![], Reply::Ack);
    let run = spawn_child("panic", &slave.name().unwrap());
    let line = run.expect_line("CHILD:estop");
    assert_eq!(line, "CHILD:estop pressed true");
    let status = run.wait();
    assert_eq!(status.code(), Some(0));
    device.wait_for(Duration::from_secs(2), "two Stops", |log| {
        log.bytes.iter().filter(|&&b| b == STOP_BYTE).count() >= 2
    });
    // The panic hook's Stop, then the atexit handler's (exit runs no destructors), and the
    // watchdog's when printing the panic took longer than its 250 ms deadline.
    let kinds = kinds(&device);
    assert_eq!(kinds[..3], ["init", "update", "stop"], "{kinds:?}");
    assert!(
        kinds[3..].iter().all(|&k| k == "stop") && (4..=5).contains(&kinds.len()),
        "{kinds:?}"
    );
    drop(slave);
}
