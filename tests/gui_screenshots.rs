//! The real app binary in a real window under Xvfb (Mesa's software OpenGL), driven through a
//! simulated session and its review by `stimloop gui --screenshots DIR`. The screenshots go to
//! target/screenshots/ and docs/screenshots/ (the README shows them) and must show a drawn app:
//! many distinct colours, no blank or single-colour frame.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] functions

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Stops the X server when the test ends, however it ends: SIGTERM first, so that it removes
/// its lock file and socket (a SIGKILLed one leaves them behind, and after enough runs no
/// display number looks free), SIGKILL if it has not gone within 2 s.
struct Xvfb(Child);

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(2) {
            if matches!(self.0.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn xvfb_path() -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|p| p.join("Xvfb"))
            .find(|p| p.is_file())
    })
}

/// Whether an X server holds display `display`: its lock file names a running process. (A lock
/// left by a server that died is stale: Xvfb takes the display over.)
fn display_in_use(display: u32) -> bool {
    match std::fs::read_to_string(format!("/tmp/.X{display}-lock")) {
        Ok(pid) => Path::new(&format!("/proc/{}", pid.trim())).exists(),
        Err(_) => Path::new(&format!("/tmp/.X11-unix/X{display}")).exists(),
    }
}

/// Starts Xvfb on a free display number; returns it with its number.
fn start_xvfb(xvfb: &Path) -> (Xvfb, u32) {
    for display in 90..120 {
        if display_in_use(display) {
            continue;
        }
        // A dead server's socket would read as this one being up before it is.
        let socket = format!("/tmp/.X11-unix/X{display}");
        let _ = std::fs::remove_file(&socket);
        let child = Command::new(xvfb)
            .args([
                format!(":{display}").as_str(),
                "-screen",
                "0",
                "1280x860x24",
                "-nolisten",
                "tcp",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("Xvfb starts");
        let server = Xvfb(child);
        let start = Instant::now();
        while !Path::new(&socket).exists() {
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "Xvfb :{display} did not come up"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        return (server, display);
    }
    panic!("no free X display number in 90..120");
}

/// Mean brightness of the screenshot, 0 (black) .. 255 (white).
fn mean_brightness(path: &Path) -> f64 {
    let image = image::open(path).unwrap().to_luma8();
    let sum: u64 = image.pixels().map(|p| u64::from(p.0[0])).sum();
    sum as f64 / f64::from(image.width() * image.height())
}

fn distinct_colours(path: &Path) -> usize {
    let image = image::open(path).unwrap().to_rgba8();
    let (w, h) = image.dimensions();
    assert!(w >= 800 && h >= 500, "{}: {w}x{h}", path.display());
    image.pixels().map(|p| p.0).collect::<HashSet<_>>().len()
}

#[test]
fn run_and_review_screenshots_in_a_real_window() {
    let Some(xvfb) = xvfb_path() else {
        eprintln!("SKIPPED: Xvfb is not installed (CI installs it: see .ci/run)");
        return;
    };
    let (_server, display) = start_xvfb(&xvfb);
    let work = tempfile::tempdir().unwrap();
    let shots = work.path().join("shots");
    std::fs::create_dir_all(&shots).unwrap();
    // Earlier sessions of the demo patient, so the course shows a few (the script adds one).
    let recordings = work.path().join("recordings");
    std::fs::create_dir_all(&recordings).unwrap();
    for (task, episode_s) in [("ramps", "40"), ("periodic", "60"), ("mixed", "50")] {
        let done = Command::new(env!("CARGO_BIN_EXE_stimloop"))
            .args(["session", "--profile", "profiles/demo.toml", "--simulate"])
            .args(["--controller", "pid", "--episodes", "1", "--task", task])
            .args(["--episode-s", episode_s, "--record"])
            .arg(&recordings)
            .output()
            .expect("a session runs");
        assert!(
            done.status.success(),
            "{}",
            String::from_utf8_lossy(&done.stderr)
        );
    }
    let output = Command::new(env!("CARGO_BIN_EXE_stimloop"))
        .args(["gui", "--profiles", "profiles", "--screenshots"])
        .arg(&shots)
        .arg("--recordings")
        .arg(work.path().join("recordings"))
        .env("DISPLAY", format!(":{display}"))
        .env_remove("WAYLAND_DISPLAY")
        .env("LIBGL_ALWAYS_SOFTWARE", "1")
        .output()
        .expect("the app starts");
    let failed = std::fs::read_to_string(shots.join("failed.txt")).unwrap_or_default();
    assert!(
        output.status.success() && failed.is_empty(),
        "app: {}\n{failed}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    let frames = std::fs::read_to_string(shots.join("frames.txt")).unwrap();
    eprintln!("frame times in the real window (UI pass):\n{frames}");
    for dir in ["target/screenshots", "docs/screenshots"] {
        std::fs::create_dir_all(dir).unwrap();
    }
    for name in ["run.png", "review.png", "course.png"] {
        let shot = shots.join(name);
        let colours = distinct_colours(&shot);
        assert!(colours > 200, "{name}: only {colours} distinct colours");
        if name == "course.png" {
            let light = mean_brightness(&shot);
            assert!(
                light > 170.0,
                "the course is shot in the light theme: {light:.0}"
            );
        }
        for dir in ["target/screenshots", "docs/screenshots"] {
            std::fs::copy(&shot, Path::new(dir).join(name)).unwrap();
        }
    }
}
