//! The session report (`stimloop review FILE --report OUT.pdf`, Review's "Export report"): an A4
//! PDF with the patient's pseudonymous id (never the name), the date, the profile's limits, the
//! controller, the metrics per episode, the safety events and the notes, then the plots (angle
//! and target, levels, fatigue) on one time axis. Its facts are [`Digest`]'s, the ones `stimloop
//! review` prints; its series are [`SessionView`]'s, the ones the app plots.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::{Digest, Recording, ReviewError};
use crate::output::PendingFile;
use crate::pdf::chart::{Chart, ChartLine, Frame};
use crate::pdf::{BLACK, Document, Font, GREY, PAGE_HEIGHT, PAGE_WIDTH, Page, Rgb, wrap};
use crate::profile::Profile;
use crate::session::notes::{NotesError, SessionNotes};
use crate::session::view::{Series, SessionView};

const LEFT: f32 = 56.0;
const RIGHT: f32 = PAGE_WIDTH - 48.0;
const TOP: f32 = PAGE_HEIGHT - 56.0;
const BOTTOM: f32 = 64.0;
const BODY: f32 = 9.5;
const LINE: f32 = 13.0;
/// Where a field's value starts.
const VALUE_X: f32 = LEFT + 118.0;
/// Points per series on the plot page (min and max of each bucket, so peaks survive).
const PLOT_POINTS: usize = 1600;

const ANGLE: Rgb = [0.16, 0.43, 0.86];
const TARGET: Rgb = [0.45, 0.45, 0.45];
const STOP: Rgb = [0.9, 0.0, 0.0];

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportWritten {
    pub out: PathBuf,
    pub pages: usize,
}

/// Writes `recording`'s report to `out` (replacing a report there, never the recording itself):
/// to a temporary file first, renamed into place when complete.
pub fn write_report(
    recording: &Recording,
    notes: &Result<Option<SessionNotes>, NotesError>,
    out: &Path,
) -> Result<ReportWritten, ReviewError> {
    let same = match (recording.path.canonicalize(), out.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(ReviewError::OutputIsInput(out.to_owned()));
    }
    let (bytes, pages) = report_pdf(recording, notes);
    let io = |source| ReviewError::Io {
        path: out.to_owned(),
        source,
    };
    let mut file = PendingFile::beside(out).map_err(io)?;
    file.file().write_all(&bytes).map_err(io)?;
    file.replace().map_err(io)?;
    Ok(ReportWritten {
        out: out.to_owned(),
        pages,
    })
}

/// The report's bytes and page count.
pub fn report_pdf(
    recording: &Recording,
    notes: &Result<Option<SessionNotes>, NotesError>,
) -> (Vec<u8>, usize) {
    let digest = Digest::of(recording, notes);
    let view = SessionView::from_events(&recording.events);
    let mut flow = Flow::new(&format!("StimLoop session report, {}", digest.patient_id));
    session_section(&mut flow, &digest, recording);
    limits_section(&mut flow, &recording.info.profile);
    episodes_section(&mut flow, &digest);
    safety_section(&mut flow, &digest);
    notes_section(&mut flow, &digest);
    plots_page(&mut flow, &view, digest.duration_s);
    let footer = format!(
        "StimLoop {} session report · patient {} · {}",
        digest.software_version, digest.patient_id, digest.started_utc
    );
    let pages = flow.doc.pages.len();
    for (i, page) in flow.doc.pages.iter_mut().enumerate() {
        page.text(LEFT, 36.0, 7.5, Font::Regular, GREY, &footer);
        page.text_right(
            RIGHT,
            36.0,
            7.5,
            Font::Regular,
            &format!("page {} of {pages}", i + 1),
        );
    }
    (flow.doc.finish(), pages)
}

/// Text flowing down the pages.
struct Flow {
    doc: Document,
    y: f32,
}

impl Flow {
    fn new(title: &str) -> Self {
        let mut doc = Document::new(title);
        doc.add_page();
        Self { doc, y: TOP }
    }

    fn page(&mut self) -> &mut Page {
        self.doc.pages.last_mut().expect("a page from the start")
    }

    fn new_page(&mut self) {
        self.doc.add_page();
        self.y = TOP;
    }

    /// Room for `height` more points on this page, or a new one.
    fn need(&mut self, height: f32) {
        if self.y - height < BOTTOM {
            self.new_page();
        }
    }

    fn title(&mut self, text: &str) {
        let y = self.y - 16.0;
        self.page().text(LEFT, y, 18.0, Font::Bold, BLACK, text);
        self.y = y - 10.0;
    }

    fn heading(&mut self, text: &str) {
        self.need(3.0 * LINE);
        let y = self.y - 20.0;
        self.page().text(LEFT, y, 12.0, Font::Bold, BLACK, text);
        self.y = y - 6.0;
    }

    /// `label` and its value, the value wrapped within the page.
    fn field(&mut self, label: &str, value: &str) {
        for (i, line) in wrap(value, BODY, RIGHT - VALUE_X).iter().enumerate() {
            self.need(LINE);
            self.y -= LINE;
            let y = self.y;
            if i == 0 {
                self.page().text(LEFT, y, BODY, Font::Regular, GREY, label);
            }
            self.page()
                .text(VALUE_X, y, BODY, Font::Regular, BLACK, line);
        }
    }

    fn paragraph(&mut self, text: &str) {
        for line in wrap(text, BODY, RIGHT - LEFT) {
            self.need(LINE);
            self.y -= LINE;
            let y = self.y;
            self.page().text(LEFT, y, BODY, Font::Regular, BLACK, &line);
        }
    }

    /// A table: `columns` are (heading, right edge); the first column is left-aligned at LEFT.
    fn table(&mut self, columns: &[(&str, f32)], rows: &[Vec<String>]) {
        let row = |flow: &mut Flow, cells: Vec<&str>, font: Font| {
            flow.need(LINE);
            flow.y -= LINE;
            let y = flow.y;
            for (cell, (_, right)) in cells.iter().zip(columns) {
                if *right <= LEFT {
                    flow.page().text(LEFT, y, BODY, font, BLACK, cell);
                } else {
                    flow.page().text_right(*right, y, BODY, font, cell);
                }
            }
        };
        row(self, columns.iter().map(|(h, _)| *h).collect(), Font::Bold);
        for cells in rows {
            row(
                self,
                cells.iter().map(String::as_str).collect(),
                Font::Regular,
            );
        }
    }
}

fn session_section(flow: &mut Flow, d: &Digest, r: &Recording) {
    flow.title("Session report");
    flow.field("Patient", &format!("{} (pseudonymous id)", d.patient_id));
    flow.field("Started", &d.started_utc);
    flow.field(
        "Profile",
        &d.profile_version.map_or_else(
            || "version not recorded".to_owned(),
            |v| format!("version {v}"),
        ),
    );
    flow.field(
        "Setup",
        &format!(
            "{}, channels {}, {} Hz, {}",
            d.plant,
            d.channels.join(", "),
            r.info.profile.frequency_hz,
            if d.simulated {
                "simulated patient"
            } else {
                "stimulator"
            }
        ),
    );
    let policy = d
        .policy
        .as_ref()
        .map_or_else(String::new, |p| format!(" ({p})"));
    flow.field("Controller", &format!("{}{policy}", d.controller));
    flow.field("Task", d.task);
    flow.field(
        "Duration",
        &format!("{:.1} s, {} control steps", d.duration_s, d.steps),
    );
    flow.field("Ended", &d.end);
    flow.field("Final stop", &d.final_stop);
    flow.field("Limits applied", &format!("as designed: {}", d.limits));
}

fn limits_section(flow: &mut Flow, p: &Profile) {
    flow.heading("Profile limits");
    let l = &p.limits;
    flow.field("Highest level", &format!("{} of 20", l.max_level));
    flow.field(
        "Intensity caps",
        &format!("{} mA, {} us", l.max_current_ma, l.max_pulse_width_us),
    );
    flow.field(
        "Rise per step",
        &format!("at most {} levels", l.max_rise_per_step),
    );
    match l.elbow_range() {
        Some(range) => flow.field(
            "Elbow range",
            &format!("{:.0} to {:.0} deg", range.start(), range.end()),
        ),
        None => flow.field(
            "Crank",
            &format!(
                "at most {:.0} rpm; stalled while stimulated at most {:.1} s",
                l.max_cadence_rpm, l.max_stall_s
            ),
        ),
    }
    flow.field(
        "Stimulation",
        &format!(
            "at most {:.0} s without a pause; at the highest level at most {:.1} s",
            l.max_continuous_stimulation_s, l.max_saturated_s
        ),
    );
    flow.field("Sensor timeout", &format!("{} ms", l.sensor_timeout_ms));
    flow.field("Resolution", p.resolution.name());
    let rows: Vec<Vec<String>> = p
        .channels
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let top = usize::from(l.max_level).min(c.levels.len());
            let highest = c.levels.get(top.saturating_sub(1)).map_or_else(
                || "-".to_owned(),
                |i| format!("{} mA, {} us", i.current_ma, i.pulse_width_us),
            );
            vec![
                format!("ch{} {}", i + 1, c.group.name()),
                c.stimulator_channel.to_string(),
                c.levels.len().to_string(),
                highest,
            ]
        })
        .collect();
    flow.y -= 4.0;
    flow.table(
        &[
            ("Channel", LEFT),
            ("Stimulator output", LEFT + 220.0),
            ("Levels", LEFT + 290.0),
            ("Highest allowed level", RIGHT),
        ],
        &rows,
    );
}

fn episodes_section(flow: &mut Flow, d: &Digest) {
    flow.heading("Metrics per episode");
    if d.episodes.is_empty() {
        flow.paragraph("No episode was recorded.");
        return;
    }
    let rows: Vec<Vec<String>> = d
        .episodes
        .iter()
        .map(|e| {
            let m = &e.metrics;
            vec![
                format!(
                    "{}{}",
                    e.episode + 1,
                    if e.ended_s.is_none() {
                        " (not finished)"
                    } else {
                        ""
                    }
                ),
                e.steps.to_string(),
                format!("{:.2}", m.rmse_deg),
                format!("{:.2}", m.rmse_first_half_deg),
                format!("{:.2}", m.rmse_second_half_deg),
                m.overshoot_count.to_string(),
                format!("{:.2}", m.overshoot_mean_deg),
                format!("{:.2}", m.overshoot_max_deg),
            ]
        })
        .collect();
    let at = |k: f32| LEFT + 150.0 + k * 48.0;
    flow.table(
        &[
            ("Episode", LEFT),
            ("Steps", at(0.0)),
            ("RMSE", at(1.0)),
            ("1st half", at(2.0)),
            ("2nd half", at(3.0)),
            ("Overshoots", at(4.3)),
            ("mean", at(5.3)),
            ("max", at(6.3)),
        ],
        &rows,
    );
    flow.paragraph(&format!(
        "Errors in {}, of the {} reached at each control period's end.",
        d.tracking.unit(),
        d.tracked()
    ));
    if let Some(line) = d.policy_line() {
        flow.paragraph(&format!("Policy: {line}."));
    }
}

fn safety_section(flow: &mut Flow, d: &Digest) {
    flow.heading(&format!("Safety events ({})", d.safety_events.len()));
    if d.safety_events.is_empty() {
        flow.paragraph("None.");
    }
    for s in &d.safety_events {
        flow.field(&format!("{:.1} s, {}", s.time_s, s.kind), &s.reason);
    }
}

fn notes_section(flow: &mut Flow, d: &Digest) {
    flow.heading("Session notes");
    if let Some(why) = &d.notes_problem {
        flow.paragraph(&format!("The notes file does not read: {why}"));
        return;
    }
    let lines = d.notes.map(SessionNotes::lines).unwrap_or_default();
    if lines.is_empty() {
        flow.paragraph("None.");
    }
    for (label, value) in lines {
        let mut chars = label.chars();
        let label: String = chars.next().map_or_else(String::new, |first| {
            first.to_uppercase().chain(chars).collect()
        });
        flow.field(&label, &value);
    }
}

/// The three plots on a page of their own, one time axis.
fn plots_page(flow: &mut Flow, view: &SessionView, duration_s: f64) {
    flow.new_page();
    flow.heading("Plots");
    let x_range = (0.0, duration_s.max(1.0));
    let stops = view.stop_times();
    let chart = |y_label: &str, y_range, lines| Chart {
        x_range,
        y_range,
        x_label: "time, s".into(),
        y_label: y_label.into(),
        lines,
        markers: stops.clone(),
        marker_colour: STOP,
    };
    let channel = |c: usize| crate::units::channel_rgb(c).map(|v| f32::from(v) / 255.0);
    let names: Vec<&str> = view.channels().iter().map(|g| g.name()).collect();
    let name = |c: usize| names.get(c).copied().unwrap_or("");
    let tracking = view.tracking();
    let angle = chart(
        tracking.axis(),
        tracking.plot_range(),
        vec![
            line("target", TARGET, true, 0.8, &view.target),
            line(tracking.quantity(), ANGLE, false, 1.0, &view.tracked),
        ],
    );
    let levels = chart(
        "level",
        (0.0, 20.0),
        view.levels
            .iter()
            .enumerate()
            .map(|(c, s)| {
                line(
                    &format!("ch{} {}", c + 1, name(c)),
                    channel(c),
                    false,
                    0.8,
                    s,
                )
            })
            .collect(),
    );
    let fatigue_lines: Vec<ChartLine> = (view.estimated_fatigue.iter().enumerate())
        .filter(|(_, s)| !s.is_empty())
        .map(|(c, s)| line(&format!("estimated ch{}", c + 1), channel(c), false, 1.0, s))
        .chain(
            (view.true_fatigue.iter().enumerate())
                .filter(|(_, s)| !s.is_empty())
                .map(|(c, s)| {
                    let [r, g, b] = channel(c);
                    let pale = [
                        r + (1.0 - r) * 0.4,
                        g + (1.0 - g) * 0.4,
                        b + (1.0 - b) * 0.4,
                    ];
                    line(&format!("true ch{}", c + 1), pale, true, 1.0, s)
                }),
        )
        .collect();
    let no_fatigue = fatigue_lines.is_empty();
    let fatigue = chart("fatigue, 0..1", (0.0, 1.0), fatigue_lines);
    let height = 170.0;
    let frame = |top: f32| Frame {
        x: LEFT + 34.0,
        y: top - height,
        width: RIGHT - LEFT - 34.0,
        height,
    };
    let mut top = flow.y - 18.0;
    for c in [&angle, &levels, &fatigue] {
        let f = frame(top);
        c.draw(flow.page(), f);
        top = f.y - 52.0;
    }
    if no_fatigue {
        let f = frame(top + 52.0 + height);
        flow.page().text_centred(
            f.x + f.width / 2.0,
            f.y + f.height / 2.0,
            BODY,
            "no fatigue recorded (a stimulator session without the learning controller's estimate)",
        );
    }
    flow.y = top;
}

/// `series` as a chart line, split where the steps pause (rests), each part thinned to its share
/// of `PLOT_POINTS`.
fn line(name: &str, colour: Rgb, dash: bool, width: f32, series: &Series) -> ChartLine {
    // A step every 100 ms; a gap longer than a second is a rest or a pause.
    let t = &series.time_s;
    let mut starts: Vec<usize> = (1..t.len()).filter(|&i| t[i] - t[i - 1] > 1.0).collect();
    starts.insert(0, 0);
    starts.push(t.len());
    let segments = starts
        .windows(2)
        .filter(|w| w[1] > w[0])
        .map(|w| {
            let part = Series {
                time_s: t[w[0]..w[1]].to_vec(),
                value: series.value[w[0]..w[1]].to_vec(),
            };
            let budget = PLOT_POINTS * part.len() / t.len().max(1);
            part.window(f64::NEG_INFINITY, f64::INFINITY, budget)
                .into_iter()
                .map(|[t, v]| (t, v))
                .collect()
        })
        .collect();
    ChartLine {
        name: name.to_owned(),
        colour,
        dash,
        width,
        segments,
    }
}
