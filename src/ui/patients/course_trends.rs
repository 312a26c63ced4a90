//! The course's trends across sessions (RMSE, highest level per channel, fatigue at the end,
//! time stimulated), session 1 the oldest, and two recordings' figures side by side.

use eframe::egui::{self, Color32, Ui};
use egui_plot::{GridMark, Legend, Line, MarkerShape, Plot, PlotPoints, Points};

use super::course::row_texts;
use crate::session::review::index::IndexEntry;
use crate::session::review::summary::{FatigueSource, SessionSummary};
use crate::units::Tracking;

const COLOURS: [Color32; 2] = [
    Color32::from_rgb(220, 60, 60),
    Color32::from_rgb(40, 160, 80),
];
const PLOT_HEIGHT: f32 = 140.0;
/// The x axis of every trend: sessions, counted from the oldest.
const SESSION_AXIS: &str = "session (1 = first)";

/// Whole session numbers only on the x axis.
fn session_ticks(mark: GridMark, _: &std::ops::RangeInclusive<f64>) -> String {
    if mark.value >= 1.0 && mark.value.fract() == 0.0 {
        format!("{:.0}", mark.value)
    } else {
        String::new()
    }
}

fn trend_plot(id: &str, y_label: &str) -> Plot<'static> {
    Plot::new(("course-trend", id.to_owned()))
        .height(PLOT_HEIGHT)
        .legend(Legend::default())
        .x_axis_label(SESSION_AXIS)
        .y_axis_label(y_label.to_owned())
        .x_axis_formatter(session_ticks)
        // One width for every plot's axis, so their session axes line up.
        .y_axis_min_width(36.0)
        .link_axis(egui::Id::unique("course-trends"), [true, false])
        .include_x(0.5)
        .include_y(0.0)
}

/// Points of sessions 1..n (oldest first) where `value` has a figure.
fn series(
    sessions: &[&SessionSummary],
    value: impl Fn(&SessionSummary) -> Option<f64>,
) -> Vec<[f64; 2]> {
    sessions
        .iter()
        .enumerate()
        .filter_map(|(k, s)| Some([(k + 1) as f64, value(s)?]))
        .collect()
}

/// The unit of a session's errors: deg, or rpm on the bike.
fn unit_of(session: Option<&SessionSummary>) -> &'static str {
    session.map_or("deg", |s| Tracking::of_channels(&s.channels).unit())
}

/// What the trends plot: [session, value] points, session 1 the oldest.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trends {
    /// Whole-session RMSE, deg (rpm on the bike: [`Trends::unit`]).
    pub rmse: Vec<[f64; 2]>,
    /// The RMSE's unit: a patient's sessions are all of one plant.
    pub unit: &'static str,
    /// Per channel.
    pub highest_level: Vec<Vec<[f64; 2]>>,
    /// Per channel and source (estimated and true fatigue are different facts): (channel,
    /// source, points), only where there are points.
    pub fatigue: Vec<(usize, FatigueSource, Vec<[f64; 2]>)>,
    /// Time stimulated, s.
    pub stimulated: Vec<[f64; 2]>,
    pub sessions: usize,
}

impl Trends {
    /// Of the sessions, oldest first.
    pub fn of(sessions: &[&SessionSummary]) -> Self {
        let channels = sessions
            .iter()
            .map(|s| s.highest_level.len())
            .max()
            .unwrap_or(0);
        let fatigue = [FatigueSource::Estimated, FatigueSource::True]
            .into_iter()
            .flat_map(|source| (0..channels).map(move |c| (c, source)))
            .map(|(c, source)| {
                let points = series(sessions, |s| {
                    let f = s.fatigue_at_end.as_ref().filter(|f| f.source == source)?;
                    f.per_channel.get(c).copied().flatten()
                });
                (c, source, points)
            })
            .filter(|(_, _, points)| !points.is_empty())
            .collect();
        Trends {
            rmse: series(sessions, |s| s.rmse_deg),
            unit: unit_of(sessions.first().copied()),
            highest_level: (0..channels)
                .map(|c| series(sessions, |s| s.highest_level.get(c).map(|&l| f64::from(l))))
                .collect(),
            fatigue,
            stimulated: series(sessions, |s| Some(s.stimulated_s)),
            sessions: sessions.len(),
        }
    }
}

fn line_and_points(
    p: &mut egui_plot::PlotUi<'_>,
    name: &str,
    points: &[[f64; 2]],
    colour: Color32,
    shape: MarkerShape,
) {
    p.line(Line::new(name.to_owned(), PlotPoints::new(points.to_vec())).color(colour));
    p.points(
        Points::new(name.to_owned(), PlotPoints::new(points.to_vec()))
            .color(colour)
            .shape(shape)
            .radius(3.0),
    );
}

fn colour(channel: usize) -> Color32 {
    COLOURS[channel % COLOURS.len()]
}

/// The four trends.
pub(super) fn trends_ui(ui: &mut Ui, trends: &Trends) {
    ui.strong("Trends across sessions");
    if trends.sessions == 0 {
        ui.label("No session to plot.");
        return;
    }
    let include_x = trends.sessions as f64 + 0.5;
    let circle = MarkerShape::Circle;
    trend_plot("rmse", &format!("RMSE, {}", trends.unit))
        .include_x(include_x)
        .show(ui, |p| {
            line_and_points(p, "RMSE (whole session)", &trends.rmse, COLOURS[0], circle);
        });
    trend_plot("levels", "highest level")
        .include_x(include_x)
        .include_y(20.0)
        .show(ui, |p| {
            for (c, points) in trends.highest_level.iter().enumerate() {
                line_and_points(p, &format!("ch{}", c + 1), points, colour(c), circle);
            }
        });
    trend_plot("fatigue", "fatigue at end, 0..1")
        .include_x(include_x)
        .include_y(1.0)
        .show(ui, |p| {
            for (c, source, points) in &trends.fatigue {
                let (colour, shape) = match source {
                    FatigueSource::Estimated => (colour(*c), circle),
                    FatigueSource::True => (colour(*c).gamma_multiply(0.6), MarkerShape::Diamond),
                };
                let name = format!("ch{} {}", c + 1, source.name());
                line_and_points(p, &name, points, colour, shape);
            }
        });
    trend_plot("stimulated", "stimulated, s")
        .include_x(include_x)
        .show(ui, |p| {
            line_and_points(p, "time stimulated", &trends.stimulated, COLOURS[1], circle);
        });
}

/// Two recordings' figures in two columns (the older first), with the change for the numbers.
pub(super) fn comparison_ui(
    ui: &mut Ui,
    (a_entry, a): (&IndexEntry, &SessionSummary),
    (b_entry, b): (&IndexEntry, &SessionSummary),
) {
    const NAMES: [&str; 10] = [
        "date",
        "duration",
        "controller",
        "task",
        "ended",
        "RMSE",
        "RMSE per episode",
        "highest level",
        "fatigue at end",
        "stimulated",
    ];
    let change = |x: Option<f64>, y: Option<f64>, unit: &str| match (x, y) {
        (Some(x), Some(y)) => format!("{:+.2}{unit}", y - x),
        _ => String::new(),
    };
    let changes: [String; 10] = [
        String::new(),
        change(Some(a.duration_s), Some(b.duration_s), " s"),
        String::new(),
        String::new(),
        String::new(),
        change(a.rmse_deg, b.rmse_deg, &format!(" {}", unit_of(Some(a)))),
        String::new(),
        String::new(),
        String::new(),
        change(Some(a.stimulated_s), Some(b.stimulated_s), " s"),
    ];
    egui::Grid::new("course-compare")
        .striped(true)
        .show(ui, |ui| {
            ui.label("");
            ui.strong(a_entry.file_name());
            ui.strong(b_entry.file_name());
            ui.strong("change");
            ui.end_row();
            for (((name, x), y), d) in NAMES
                .iter()
                .zip(row_texts(a))
                .zip(row_texts(b))
                .zip(changes)
            {
                ui.label(*name);
                ui.label(x);
                ui.label(y);
                ui.label(d);
                ui.end_row();
            }
        });
}
