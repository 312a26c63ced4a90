//! The app under egui_kittest, shared by the GUI test files.

#![allow(dead_code, clippy::unwrap_used)] // each test file uses part of it

use std::time::{Duration, Instant};

use egui_kittest::Harness;
use stimloop::ui::{AppPaths, StimLoopApp};

/// The app in a window of `size` points, once its start-up work is done: the serial ports are
/// listed on a thread of their own, whose repaint would otherwise land inside a test's `run` on
/// a loaded machine.
pub fn app_sized(paths: AppPaths, size: [f32; 2]) -> Harness<'static, StimLoopApp> {
    let mut h = Harness::builder()
        .with_size(size)
        .build_eframe(move |cc| StimLoopApp::new(cc, paths));
    wait_until(&mut h, "the serial ports to be listed", |a| {
        !a.connect.listing_ports()
    });
    h
}

/// Steps the app (its background threads run meanwhile) until `done` holds; a minute at most,
/// for a loaded CI machine.
pub fn wait_until(
    h: &mut Harness<'_, StimLoopApp>,
    what: &str,
    done: impl Fn(&StimLoopApp) -> bool,
) {
    let start = Instant::now();
    while !done(h.state()) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "timed out waiting: {what}"
        );
        h.step();
        std::thread::sleep(Duration::from_millis(10));
    }
    h.run_ok();
}
