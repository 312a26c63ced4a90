//! PNG reports of runs, like the paper's result figure: angle and target, stimulation and
//! %max force over time.

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::task::episode::EpisodeLog;
use crate::units::Tracking;

#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub struct PlotError {
    path: String,
    message: String,
}

impl PlotError {
    /// Turns a drawing's error message into the error of the figure at `path`.
    fn at(path: &Path) -> impl FnOnce(String) -> Self + '_ {
        move |message| Self {
            path: path.display().to_string(),
            message,
        }
    }
}

const FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The font is compiled in, so this cannot fail for a bad file at run time.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// The colour of channel `c`'s series ([`crate::units::CHANNEL_RGB`]).
fn channel_colour(c: usize) -> RGBColor {
    let [r, g, b] = crate::units::channel_rgb(c);
    RGBColor(r, g, b)
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// One time-series panel with its axes drawn.
fn panel<'a, 'b>(
    area: &'a Area<'b>,
    caption: &str,
    end_s: f64,
    y: std::ops::Range<f64>,
    y_desc: &str,
) -> Result<Chart<'a, 'b>, String> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 20))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..end_s, y)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .x_desc("time (s)")
        .y_desc(y_desc)
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

/// Adds a labelled line to a panel.
fn line(
    chart: &mut Chart<'_, '_>,
    points: impl IntoIterator<Item = (f64, f64)>,
    colour: RGBColor,
    width: u32,
    label: &str,
) -> Result<(), String> {
    chart
        .draw_series(LineSeries::new(points, colour.stroke_width(width)))
        .map_err(|e| e.to_string())?
        .label(label)
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour));
    Ok(())
}

fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())
}

/// Draws one or more runs, each as stacked panels on the same time axis (e.g. two controllers
/// on one task).
pub fn plot_runs(path: &Path, title: &str, runs: &[(&str, &EpisodeLog)]) -> Result<(), PlotError> {
    draw(path, title, runs).map_err(PlotError::at(path))
}

fn draw(path: &Path, title: &str, runs: &[(&str, &EpisodeLog)]) -> Result<(), String> {
    register_font();
    let with_force = runs.iter().any(|(_, log)| {
        log.records
            .first()
            .is_some_and(|r| r.true_fatigue.is_some())
    });
    let panels = if with_force { 3 } else { 2 };
    let height = 300 * panels * runs.len() + 60;
    let root = BitMapBackend::new(path, (1400, height as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let root = root
        .titled(title, ("sans-serif", 28))
        .map_err(|e| e.to_string())?;
    let rows = root.split_evenly((runs.len() * panels, 1));
    for (r, (name, log)) in runs.iter().enumerate() {
        let end = log.records.last().map_or(1.0, |x| x.time_s());
        let times = || log.records.iter().map(|x| x.time_s());

        let tracking = Tracking::of_channels(&log.channels);
        let (what, range) = match tracking {
            Tracking::ElbowAngle => ("elbow angle", -5.0..140.0),
            Tracking::Cadence => ("cadence", 0.0..70.0),
        };
        let mut angle = panel(
            &rows[r * panels],
            &format!("{name}: {what}"),
            end,
            range,
            tracking.unit(),
        )?;
        line(
            &mut angle,
            times().zip(log.records.iter().map(|x| x.target(tracking))),
            BLACK,
            2,
            "target",
        )?;
        let seen = log.records.iter().map(|x| x.tracked(tracking));
        line(&mut angle, times().zip(seen), BLUE, 2, what)?;
        legend(&mut angle)?;

        let mut stim = panel(
            &rows[r * panels + 1],
            &format!("{name}: stimulation sent"),
            end,
            0.0..1.05,
            "0..1",
        )?;
        for (c, group) in log.channels.iter().enumerate() {
            let points = log
                .records
                .iter()
                .map(|x| (x.time_s(), x.stimulus[c].fraction()));
            line(&mut stim, points, channel_colour(c), 1, group.name())?;
        }
        legend(&mut stim)?;

        if with_force {
            let mut force = panel(
                &rows[r * panels + 2],
                &format!("{name}: % max force (fatigue)"),
                end,
                0.0..105.0,
                "%",
            )?;
            for (c, group) in log.channels.iter().enumerate() {
                let points = log.records.iter().filter_map(|x| {
                    let fatigue = x.true_fatigue.as_ref()?;
                    Some((x.time_s(), 100.0 * (1.0 - fatigue[c])))
                });
                line(&mut force, points, channel_colour(c), 2, group.name())?;
            }
            legend(&mut force)?;
        }
    }
    root.present().map_err(|e| e.to_string())
}

/// Learning curves: mean abs error per episode, the mean of several training runs (seeds) with a
/// band of one standard deviation, like the paper's Fig. 3.
pub fn plot_learning_curves(
    path: &Path,
    title: &str,
    unit: &str,
    runs: &[Vec<f64>],
) -> Result<(), PlotError> {
    draw_curves(path, title, unit, runs).map_err(PlotError::at(path))
}

fn draw_curves(path: &Path, title: &str, unit: &str, runs: &[Vec<f64>]) -> Result<(), String> {
    register_font();
    let episodes = runs.iter().map(Vec::len).min().unwrap_or(0);
    if episodes == 0 {
        return Err("no episodes to draw".into());
    }
    let stats: Vec<(f64, f64, f64)> = (0..episodes)
        .map(|e| {
            let values: Vec<f64> = runs.iter().map(|r| r[e]).collect();
            let mean = values.iter().sum::<f64>() / values.len() as f64;
            let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64;
            ((e + 1) as f64, mean, var.sqrt())
        })
        .collect();
    let top = stats.iter().map(|(_, m, s)| m + s).fold(1.0, f64::max) * 1.05;
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(1.0..episodes.max(2) as f64, 0.0..top)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .x_desc("training episode")
        .y_desc(format!("mean abs tracking error ({unit})"))
        .draw()
        .map_err(|e| e.to_string())?;
    let band: Vec<(f64, f64)> = stats
        .iter()
        .map(|(e, m, s)| (*e, m + s))
        .chain(stats.iter().rev().map(|(e, m, s)| (*e, (m - s).max(0.0))))
        .collect();
    chart
        .draw_series(std::iter::once(Polygon::new(band, BLUE.mix(0.2).filled())))
        .map_err(|e| e.to_string())?;
    let label = format!("mean of {} runs (band: one standard deviation)", runs.len());
    line(
        &mut chart,
        stats.iter().map(|(e, m, _)| (*e, *m)),
        BLUE,
        2,
        &label,
    )?;
    legend(&mut chart)?;
    root.present().map_err(|e| e.to_string())
}

/// One value per episode for each named series (e.g. the mean RMSE of three controllers).
pub fn plot_episode_means(
    path: &Path,
    title: &str,
    y_desc: &str,
    series: &[(&str, Vec<f64>)],
) -> Result<(), PlotError> {
    draw_episode_means(path, title, y_desc, series).map_err(PlotError::at(path))
}

fn draw_episode_means(
    path: &Path,
    title: &str,
    y_desc: &str,
    series: &[(&str, Vec<f64>)],
) -> Result<(), String> {
    register_font();
    let episodes = series.iter().map(|(_, v)| v.len()).max().unwrap_or(0);
    if episodes == 0 {
        return Err("no episodes to draw".into());
    }
    let top = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite())
        .fold(1.0, f64::max)
        * 1.1;
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.8..episodes as f64 + 0.2, 0.0..top)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .x_labels(episodes)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .x_desc("episode of the session")
        .y_desc(y_desc)
        .draw()
        .map_err(|e| e.to_string())?;
    const COLOURS: [RGBColor; 3] = [BLUE, RGBColor(230, 120, 0), RGBColor(90, 90, 90)];
    for ((name, values), colour) in series.iter().zip(COLOURS.iter().cycle()) {
        let points: Vec<(f64, f64)> = values
            .iter()
            .enumerate()
            .map(|(e, v)| ((e + 1) as f64, *v))
            .collect();
        line(&mut chart, points.iter().copied(), *colour, 2, name)?;
        chart
            .draw_series(points.iter().map(|p| Circle::new(*p, 4, colour.filled())))
            .map_err(|e| e.to_string())?;
    }
    legend(&mut chart)?;
    root.present().map_err(|e| e.to_string())
}

/// One point of a fatigue calibration plot: the estimate, the truth, and whether a session
/// would have shown it (trusted) or withheld it.
#[derive(Debug, Clone, Copy)]
pub struct CalibrationPoint {
    pub truth: f64,
    pub estimate: f64,
    pub trusted: bool,
}

/// Calibration plot of a fatigue estimate: estimate against truth, the diagonal and its
/// +-`tolerance` band; withheld points grey, shown ones blue.
pub fn plot_fatigue_calibration(
    path: &Path,
    title: &str,
    points: &[CalibrationPoint],
    tolerance: f64,
) -> Result<(), PlotError> {
    draw_calibration(path, title, points, tolerance).map_err(PlotError::at(path))
}

fn draw_calibration(
    path: &Path,
    title: &str,
    points: &[CalibrationPoint],
    tolerance: f64,
) -> Result<(), String> {
    register_font();
    if points.is_empty() {
        return Err("no estimates to draw".into());
    }
    let top = points
        .iter()
        .map(|p| p.truth.max(p.estimate))
        .fold(0.1, f64::max)
        .min(1.0)
        * 1.05;
    let root = BitMapBackend::new(path, (800, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..top, 0.0..top)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .x_desc("true fatigue")
        .y_desc("estimated fatigue")
        .draw()
        .map_err(|e| e.to_string())?;
    let band = vec![
        (0.0, tolerance),
        (top, top + tolerance),
        (top, top - tolerance),
        (0.0, -tolerance),
    ];
    chart
        .draw_series(std::iter::once(Polygon::new(
            band,
            GREEN.mix(0.12).filled(),
        )))
        .map_err(|e| e.to_string())?
        .label(format!("within {tolerance} of the truth"))
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], GREEN.mix(0.3).filled()));
    line(
        &mut chart,
        [(0.0, 0.0), (top, top)],
        BLACK,
        1,
        "estimate = truth",
    )?;
    let grey = RGBColor(150, 150, 150);
    for (trusted, colour, label) in [
        (false, grey, "withheld (\"estimating...\")"),
        (true, BLUE, "shown"),
    ] {
        chart
            .draw_series(
                points
                    .iter()
                    .filter(|p| p.trusted == trusted)
                    .map(|p| Circle::new((p.truth, p.estimate), 1, colour.mix(0.4).filled())),
            )
            .map_err(|e| e.to_string())?
            .label(label)
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, colour.filled()));
    }
    legend(&mut chart)?;
    root.present().map_err(|e| e.to_string())
}
