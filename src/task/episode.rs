//! What a loop records: one [`StepRecord`] per control step, the same in training, evaluation,
//! calibration and sessions (the one step in `closed_loop` makes them), and an episode's
//! [`EpisodeLog`]. Its metrics and its CSV are defined here once.

use std::io::Write;
use std::path::Path;

use super::metrics::Metrics;
use crate::units::{CONTROL_PERIOD_S, Level, MuscleGroup, Stimulus, Tracking};

/// One control step: the sample the controller saw, the target it was asked for, its output and
/// what the safety gate let through to the rig.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    /// Index of the step in its episode (its start is `step * CONTROL_PERIOD_S`).
    pub step: usize,
    /// The target, deg (the crank's rate in deg/s where the plant tracks cadence).
    pub target_deg: f64,
    /// The sample the step started from (what the controller saw): the elbow, or the crank.
    pub angle_deg: f64,
    pub velocity_deg_s: f64,
    /// The controller's output per channel, 0..1, before the gate.
    pub action: Vec<f64>,
    /// What the gate sent per channel.
    pub stimulus: Vec<Stimulus>,
    /// True fatigue per channel (1 - force capacity) at the sample, where known (simulation).
    pub true_fatigue: Option<Vec<f64>>,
}

impl StepRecord {
    /// Start of the step in its episode, s.
    pub fn time_s(&self) -> f64 {
        self.step as f64 * CONTROL_PERIOD_S
    }

    /// Stimulation sent per channel as a fraction of the most there is (level / 20, or the
    /// continuous value): the stimulation every metric and plot means.
    pub fn delivered(&self) -> Vec<f64> {
        self.stimulus.iter().map(|s| s.fraction()).collect()
    }

    pub fn levels(&self) -> Vec<Level> {
        self.stimulus.iter().map(|s| s.level()).collect()
    }

    /// The tracked value seen at this step, as shown (the angle in deg, or the cadence in rpm).
    pub fn tracked(&self, tracking: Tracking) -> f64 {
        tracking.shown(self.angle_deg, self.velocity_deg_s)
    }

    /// This step's target, as shown (deg or rpm).
    pub fn target(&self, tracking: Tracking) -> f64 {
        tracking.shown_target(self.target_deg)
    }
}

/// The elbow at the end of an episode's last step (what the learner needs to close its last
/// transition).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElbowState {
    pub angle_deg: f64,
    pub velocity_deg_s: f64,
}

/// An episode's steps, in order from step 0.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeLog {
    pub channels: Vec<MuscleGroup>,
    pub records: Vec<StepRecord>,
    /// The elbow after the last step, where it was observed.
    pub end: Option<ElbowState>,
    /// Why the safety gate stopped the episode early, if it did.
    pub stopped: Option<String>,
}

impl EpisodeLog {
    pub fn new(channels: Vec<MuscleGroup>) -> Self {
        Self {
            channels,
            records: Vec::new(),
            end: None,
            stopped: None,
        }
    }

    pub fn metrics(&self) -> Metrics {
        Metrics::of_steps(&self.records, Tracking::of_channels(&self.channels))
    }

    /// Angles seen at each step, then the end (s_0..s_T), rad, with velocities, rad/s.
    pub fn states_rad(&self) -> Vec<(f64, f64)> {
        self.records
            .iter()
            .map(|r| (r.angle_deg, r.velocity_deg_s))
            .chain(self.end.map(|e| (e.angle_deg, e.velocity_deg_s)))
            .map(|(a, v)| (a.to_radians(), v.to_radians()))
            .collect()
    }
}

/// One row of the step CSV: a record and what a session adds to it.
pub struct CsvStep<'a> {
    /// Session time (rests included) where a session recorded it, else the episode time, s.
    pub time_s: f64,
    pub episode: usize,
    pub record: &'a StepRecord,
    pub estimated_fatigue: Option<&'a [f64]>,
    /// Latency and jitter, us, where a session measured them.
    pub timing: Option<(u64, u64)>,
}

/// The one step CSV (`stimloop review --csv`, `stimloop eval --out`, the app's Export CSV):
/// `time_s,episode,angle_deg,velocity_deg_s,target_deg,error_deg` (cycling:
/// `time_s,episode,crank_deg,cadence_rpm,target_rpm,error_rpm`), then per channel
/// `action_<g>` (controller output), `stimulation_<g>` (sent, 0..1), `level_<g>`,
/// `current_ma_<g>`, `pulse_width_us_<g>`, then `estimated_fatigue_<g>` and `true_fatigue_<g>`
/// where any step has them, then `latency_us,jitter_us` where a session measured them. The
/// error is the angle seen at this step against the target: the tracking error of a period is
/// the next row's angle against this row's target (what the metrics take).
pub fn write_steps_csv(
    path: &Path,
    channels: &[MuscleGroup],
    rows: &[CsvStep],
) -> std::io::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    let groups: Vec<&str> = channels.iter().map(|g| g.name()).collect();
    let estimated = rows.iter().any(|r| r.estimated_fatigue.is_some());
    let true_fatigue = rows.iter().any(|r| r.record.true_fatigue.is_some());
    let timing = rows.iter().any(|r| r.timing.is_some());
    let tracking = Tracking::of_channels(channels);
    let joint = match tracking {
        Tracking::ElbowAngle => [
            "time_s",
            "episode",
            "angle_deg",
            "velocity_deg_s",
            "target_deg",
            "error_deg",
        ],
        Tracking::Cadence => [
            "time_s",
            "episode",
            "crank_deg",
            "cadence_rpm",
            "target_rpm",
            "error_rpm",
        ],
    };
    let mut header: Vec<String> = joint.map(String::from).into();
    let mut per_channel = vec![
        "action",
        "stimulation",
        "level",
        "current_ma",
        "pulse_width_us",
    ];
    if estimated {
        per_channel.push("estimated_fatigue");
    }
    if true_fatigue {
        per_channel.push("true_fatigue");
    }
    for prefix in per_channel {
        header.extend(groups.iter().map(|g| format!("{prefix}_{g}")));
    }
    if timing {
        header.extend(["latency_us".into(), "jitter_us".into()]);
    }
    writeln!(out, "{}", header.join(","))?;
    let n = groups.len();
    let cell = |v: Option<String>| v.unwrap_or_default();
    for row in rows {
        let r = row.record;
        let mut cells = vec![
            row.time_s.to_string(),
            row.episode.to_string(),
            r.angle_deg.to_string(),
            match tracking {
                Tracking::ElbowAngle => r.velocity_deg_s,
                Tracking::Cadence => r.tracked(tracking),
            }
            .to_string(),
            r.target(tracking).to_string(),
            (r.tracked(tracking) - r.target(tracking)).to_string(),
        ];
        let stimulus = |c: usize| r.stimulus.get(c).copied();
        cells.extend((0..n).map(|c| cell(r.action.get(c).map(f64::to_string))));
        cells.extend((0..n).map(|c| cell(stimulus(c).map(|s| s.fraction().to_string()))));
        cells.extend((0..n).map(|c| {
            cell(stimulus(c).and_then(|s| match s {
                Stimulus::Continuous(_) => None,
                s => Some(s.level().to_string()),
            }))
        }));
        let pulse = |c: usize| stimulus(c).and_then(Stimulus::intensity);
        cells.extend((0..n).map(|c| cell(pulse(c).map(|i| i.current_ma.to_string()))));
        cells.extend((0..n).map(|c| cell(pulse(c).map(|i| i.pulse_width_us.to_string()))));
        for (present, values) in [
            (estimated, row.estimated_fatigue),
            (true_fatigue, r.true_fatigue.as_deref()),
        ] {
            if present {
                cells.extend(
                    (0..n).map(|c| cell(values.and_then(|v| v.get(c)).map(f64::to_string))),
                );
            }
        }
        if timing {
            let (latency, jitter) = row.timing.map_or((None, None), |(l, j)| (Some(l), Some(j)));
            cells.push(cell(latency.map(|v| v.to_string())));
            cells.push(cell(jitter.map(|v| v.to_string())));
        }
        writeln!(out, "{}", cells.join(","))?;
    }
    out.flush()
}

impl EpisodeLog {
    /// This episode as the step CSV (episode 0, episode time).
    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let rows: Vec<CsvStep> = self
            .records
            .iter()
            .map(|record| CsvStep {
                time_s: record.time_s(),
                episode: 0,
                record,
                estimated_fatigue: None,
                timing: None,
            })
            .collect();
        write_steps_csv(path, &self.channels, &rows)
    }
}
