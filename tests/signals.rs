//! `stimloop session` as a separate process against the emulated RehaStim 1, ended by the
//! signals a terminal, a dropped remote login or a logout sends (SIGHUP), by SIGQUIT and
//! SIGTERM, and by a closed stdout (SIGPIPE): every one must end with Stop as the last frame the
//! device applied and its outputs off, and a signal with the exit code 128 + signal.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] functions

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use stimloop::hw::emulator::{Emulator, EmulatorConfig, EmulatorHandle};
use stimloop::hw::sciencemode::Command as Frame;
use stimloop::model::patient::PatientParams;
use stimloop::profile::Profile;

const DEMO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/demo.toml");

fn emulator() -> EmulatorHandle {
    let mut config = EmulatorConfig::new(Profile::demo(), PatientParams::typical());
    config.initial_angle_deg = 20.0;
    Emulator::start(config).unwrap()
}

/// A PID session of `episode_s` on the emulator's ports, stdout and stderr piped.
fn session(emulator: &EmulatorHandle, episode_s: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_stimloop"))
        .args(["session", "--profile", DEMO, "--stimulator"])
        .arg(emulator.stimulator_path())
        .arg("--sensor")
        .arg(emulator.sensor_path())
        .args([
            "--controller",
            "pid",
            "--task",
            "periodic",
            "--episodes",
            "1",
            "--episode-s",
            episode_s,
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn applied(emulator: &EmulatorHandle) -> Vec<Frame> {
    emulator
        .received()
        .into_iter()
        .filter(|r| r.applied)
        .filter_map(|r| r.decoded.ok())
        .collect()
}

/// Waits until the device has applied `n` Updates with current on.
fn await_stimulation(emulator: &EmulatorHandle, n: usize) {
    let start = Instant::now();
    while applied(emulator)
        .iter()
        .filter(|c| matches!(c, Frame::Update(u) if u.stimulates()))
        .count()
        < n
    {
        assert!(start.elapsed() < Duration::from_secs(10), "no stimulation");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn wait_exit(child: &mut Child, within: Duration) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if start.elapsed() > within {
            let _ = child.kill();
            panic!("the session did not exit within {within:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Stop is the last frame the device applied, and it stimulates nothing.
fn assert_stopped(emulator: &EmulatorHandle, what: &str) {
    // Let a last frame reach the emulator's log.
    std::thread::sleep(Duration::from_millis(100));
    let frames = applied(emulator);
    assert!(
        matches!(frames.last(), Some(Frame::Stop)),
        "{what}: last applied frame {:?}",
        frames.last()
    );
    assert!(!emulator.stimulating(), "{what}: the outputs are still on");
}

fn signal_ends_the_session_with_stop(signal: libc::c_int, name: &str) {
    let emulator = emulator();
    let mut child = session(&emulator, "30");
    await_stimulation(&emulator, 10);
    // SAFETY: sending a signal to our own child process.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, signal) }, 0);
    let status = wait_exit(&mut child, Duration::from_secs(3));
    let output = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert_eq!(status.code(), Some(128 + signal), "{name}: {stdout}");
    assert_stopped(&emulator, name);
    // The session said why it ended, and that the Stop was acknowledged.
    assert!(stdout.contains(&format!("received {name}")), "{stdout}");
    assert!(stdout.contains("Stop acknowledged"), "{stdout}");
}

#[test]
fn sighup_ends_the_session_with_stop_on_the_wire() {
    signal_ends_the_session_with_stop(libc::SIGHUP, "SIGHUP");
}

#[test]
fn sigquit_ends_the_session_with_stop_on_the_wire() {
    signal_ends_the_session_with_stop(libc::SIGQUIT, "SIGQUIT");
}

#[test]
fn sigterm_ends_the_session_with_stop_on_the_wire() {
    signal_ends_the_session_with_stop(libc::SIGTERM, "SIGTERM");
}

#[test]
fn a_closed_stdout_does_not_stop_the_session_midway() {
    let emulator = emulator();
    let mut child = session(&emulator, "3");
    await_stimulation(&emulator, 3);
    // Whoever read the output went away (`stimloop session | head -1` after its line).
    drop(child.stdout.take());
    let status = wait_exit(&mut child, Duration::from_secs(6));
    assert_eq!(status.code(), Some(0), "the session ran its course");
    let updates = applied(&emulator)
        .iter()
        .filter(|c| matches!(c, Frame::Update(_)))
        .count();
    assert_eq!(updates, 30, "every step of the 3 s episode");
    assert_stopped(&emulator, "SIGPIPE");
}
