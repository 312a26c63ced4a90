//! The session plots, shared by Run (a sliding time window that follows the session) and Review
//! (zoom and pan, x axes and cursors linked across the plots). Each series is decimated to the
//! plot's width, so a 30-minute session draws as fast as a 30-second one. Every plot labels its
//! time axis, and the value axes take one fixed width, so the stacked time axes line up to the
//! pixel.

use eframe::egui::{self, Color32, Id, Ui};
use egui_plot::{Legend, Line, LineStyle, Plot, PlotPoints, VLine};

use crate::session::view::{Series, SessionView};
use crate::units::Tracking;

/// Which part of the session the plots show.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeWindow {
    /// The last `seconds` of the session, following it.
    Live { seconds: f64 },
    /// All of it, zoomable; plots with the same `link` share x axis and cursor.
    Review,
}

const ANGLE: Color32 = Color32::from_rgb(40, 110, 220);
const TARGET: Color32 = Color32::from_rgb(150, 150, 150);

/// Points kept per series and frame, about two per horizontal pixel.
fn max_points(ui: &Ui) -> usize {
    (ui.available_width() * 2.0) as usize
}

fn colour(channel: usize) -> Color32 {
    let [r, g, b] = crate::units::channel_rgb(channel);
    Color32::from_rgb(r, g, b)
}

/// The label of every time axis.
pub const TIME_AXIS: &str = "time, s";

/// Width of the value axis (tick labels and axis label) of every stacked plot, px: wide enough for
/// "120" or "0.25" beside the axis label (49 px), so no plot's axis grows past the others'.
const VALUE_AXIS_WIDTH: f32 = 60.0;

/// Angle with target, stimulation levels and fatigue, stacked; `id` keeps each view's zoom apart.
/// Returns the plots' frames (their data areas), top to bottom.
pub fn session_plots(
    ui: &mut Ui,
    view: &SessionView,
    id: &str,
    window: TimeWindow,
    height: f32,
) -> Vec<egui::Rect> {
    // Review plots share one group across recordings, so compared sessions zoom together.
    let link = match window {
        TimeWindow::Live { .. } => Id::unique(("plots", id)),
        TimeWindow::Review => Id::unique("review-plots"),
    };
    let channels: Vec<String> = view.channels().iter().map(|g| format!("{g:?}")).collect();
    let n = max_points(ui);
    let stops = view.stop_times();
    let plot = |name: &str, y_label: &str| {
        let mut p = Plot::new((id, name))
            .height(height)
            .legend(Legend::default())
            .x_axis_label(TIME_AXIS)
            .y_axis_label(y_label.to_owned())
            // One width for every plot's axis, so their time axes line up.
            .y_axis_min_width(VALUE_AXIS_WIDTH)
            .link_cursor(link, [true, false]);
        match window {
            TimeWindow::Live { .. } => {
                p = p
                    .allow_drag(false)
                    .allow_zoom(false)
                    .allow_scroll(false)
                    .allow_boxed_zoom(false)
                    .auto_bounds([false, true]);
            }
            TimeWindow::Review => p = p.link_axis(link, [true, false]),
        }
        p
    };
    let range = |plot: &egui_plot::PlotUi<'_>| match window {
        TimeWindow::Live { seconds } => {
            let to = view.now_s.max(seconds);
            (to - seconds, to)
        }
        TimeWindow::Review if plot.auto_bounds().x => (f64::NEG_INFINITY, f64::INFINITY),
        TimeWindow::Review => {
            let b = plot.plot_bounds();
            (b.min()[0], b.max()[0])
        }
    };
    let live_x = |plot: &mut egui_plot::PlotUi<'_>| {
        if let TimeWindow::Live { seconds } = window {
            let to = view.now_s.max(seconds);
            plot.set_plot_bounds_x(to - seconds..=to);
        }
    };
    let line = |s: &Series, (from, to): (f64, f64), name: &str| {
        Line::new(name.to_owned(), PlotPoints::new(s.window(from, to, n)))
    };

    let mut frames = Vec::new();
    let tracking = view.tracking();
    let (low, high) = tracking.plot_range();
    let tracked = plot("angle", tracking.axis())
        .include_y(low)
        .include_y(high)
        .show(ui, |p| {
            live_x(p);
            let r = range(p);
            p.line(
                line(&view.target, r, "target")
                    .color(TARGET)
                    .style(LineStyle::dashed_loose()),
            );
            p.line(
                line(&view.tracked, r, tracking.quantity())
                    .color(ANGLE)
                    .width(2.0),
            );
            for &t in &stops {
                p.vline(VLine::new("safety stop", t).color(Color32::RED));
            }
        });
    frames.push(*tracked.transform.frame());
    if tracking == Tracking::Cadence {
        // Where the crank is decides which muscles may push: the pattern behind the levels.
        let crank = plot("crank", "crank, deg")
            .include_y(0.0)
            .include_y(360.0)
            .show(ui, |p| {
                live_x(p);
                let r = range(p);
                p.line(line(&view.angle_deg, r, "crank angle").color(ANGLE));
            });
        frames.push(*crank.transform.frame());
    }
    let levels = plot("levels", "level")
        .include_y(0.0)
        .include_y(20.0)
        .show(ui, |p| {
            live_x(p);
            let r = range(p);
            for (c, s) in view.levels.iter().enumerate() {
                let name = format!(
                    "level ch{} {}",
                    c + 1,
                    channels.get(c).map_or("", String::as_str)
                );
                p.line(line(s, r, &name).color(colour(c)));
            }
        });
    frames.push(*levels.transform.frame());
    let any_fatigue = view
        .estimated_fatigue
        .iter()
        .chain(&view.true_fatigue)
        .any(|s| !s.is_empty());
    let estimate = view.fatigue_estimate_text();
    if let Some(text) = &estimate {
        ui.label(text);
    }
    if any_fatigue || estimate.is_some() {
        let fatigue = plot("fatigue", "fatigue, 0..1")
            .include_y(0.0)
            .include_y(1.0)
            .show(ui, |p| {
                live_x(p);
                let r = range(p);
                for (c, s) in view.estimated_fatigue.iter().enumerate() {
                    p.line(line(s, r, &format!("estimated ch{}", c + 1)).color(colour(c)));
                }
                for (c, s) in view.true_fatigue.iter().enumerate() {
                    p.line(
                        line(s, r, &format!("true ch{}", c + 1))
                            .color(colour(c).gamma_multiply(0.6))
                            .style(LineStyle::dashed_dense()),
                    );
                }
            });
        frames.push(*fatigue.transform.frame());
    }
    frames
}

/// The window lengths the Run page offers, s.
pub const LIVE_WINDOWS_S: [f64; 4] = [30.0, 60.0, 180.0, 600.0];

/// A small combo for the live window length.
pub fn window_picker(ui: &mut Ui, seconds: &mut f64) {
    super::widgets::labelled(ui, "Time window", |ui| {
        egui::ComboBox::from_id_salt("live-window")
            .selected_text(format!("{seconds:.0} s"))
            .show_ui(ui, |ui| {
                for w in LIVE_WINDOWS_S {
                    ui.selectable_value(seconds, w, format!("{w:.0} s"));
                }
            })
            .response
    });
}
