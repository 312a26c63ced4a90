//! The one view model of a session, for the Run and Review pages alike: it folds the
//! `SessionEvent` stream (live from the session's channel or replayed from a recording) into
//! plottable series, the phase (episode, rest, paused, ended), safety events and metrics.
//! Plain data, no egui: plots ask it for a decimated window of a series.

use crate::safety::{LimitCounts, SafetyEvent};
use crate::session::events::{
    EndReason, FinalStop, LearnerUpdate, SessionEvent, SessionInfo, StepSample, Timing,
};
use crate::session::policy_version::PolicyVersions;
use crate::task::episode::StepRecord;
use crate::task::metrics::Metrics;
use crate::units::{MuscleGroup, Tracking};

/// Where the session is.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Phase {
    /// Nothing received yet.
    #[default]
    Waiting,
    Episode {
        episode: usize,
        started_s: f64,
    },
    Rest {
        until_s: f64,
    },
    Paused,
    Ended(EndReason),
}

/// One episode as it ended.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSummary {
    pub episode: usize,
    pub ended_s: f64,
    pub metrics: Metrics,
    /// Limits applied as designed in the episode (counted, not listed as safety events).
    pub limits: LimitCounts,
}

/// One safety stop (or, in older recordings, a limited level), with its reason in words.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyNote {
    pub time_s: f64,
    pub text: String,
    /// A stop (stimulation off until re-armed), as opposed to a level limited.
    pub stop: bool,
}

/// A time series sampled at the session's steps (time ascending).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    pub time_s: Vec<f64>,
    pub value: Vec<f64>,
}

impl Series {
    fn push(&mut self, time_s: f64, value: f64) {
        self.time_s.push(time_s);
        self.value.push(value);
    }

    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }

    pub fn last(&self) -> Option<f64> {
        self.value.last().copied()
    }

    /// The points within `from_s..=to_s`, at most about `max_points` of them: when there are more,
    /// each bucket of consecutive samples keeps its minimum and maximum (in time order), so peaks
    /// survive decimation. One point either side of the window is kept so lines reach the edges.
    pub fn window(&self, from_s: f64, to_s: f64, max_points: usize) -> Vec<[f64; 2]> {
        let start = self
            .time_s
            .partition_point(|&t| t < from_s)
            .saturating_sub(1);
        let end = (self.time_s.partition_point(|&t| t <= to_s) + 1).min(self.len());
        if start >= end {
            return Vec::new();
        }
        let (times, values) = (&self.time_s[start..end], &self.value[start..end]);
        let max_points = max_points.max(4);
        if times.len() <= max_points {
            return times.iter().zip(values).map(|(&t, &v)| [t, v]).collect();
        }
        let bucket = times.len().div_ceil(max_points / 2);
        let mut out = Vec::with_capacity(max_points + 2);
        for (ts, vs) in times.chunks(bucket).zip(values.chunks(bucket)) {
            let (mut lo, mut hi) = (0, 0);
            for (i, v) in vs.iter().enumerate() {
                if *v < vs[lo] {
                    lo = i;
                }
                if *v > vs[hi] {
                    hi = i;
                }
            }
            let (a, b) = (lo.min(hi), lo.max(hi));
            out.push([ts[a], vs[a]]);
            if b != a {
                out.push([ts[b], vs[b]]);
            }
        }
        // The line still reaches both ends of the range.
        let (first, last) = (
            [times[0], values[0]],
            [times[times.len() - 1], values[values.len() - 1]],
        );
        if out.first() != Some(&first) {
            out.insert(0, first);
        }
        if out.last() != Some(&last) {
            out.push(last);
        }
        out
    }
}

/// Everything the pages show about one session.
#[derive(Debug, Clone, Default)]
pub struct SessionView {
    pub info: Option<SessionInfo>,
    pub phase: Phase,
    /// Session time of the newest event, s.
    pub now_s: f64,
    /// The joint's angle, deg: the elbow, or the crank (0..360).
    pub angle_deg: Series,
    /// What the controller tracks, as shown: the elbow angle (deg) or the cadence (rpm).
    pub tracked: Series,
    /// Its target, as shown (deg or rpm).
    pub target: Series,
    /// Level sent per channel (0..20).
    pub levels: Vec<Series>,
    pub estimated_fatigue: Vec<Series>,
    pub true_fatigue: Vec<Series>,
    pub episodes: Vec<EpisodeSummary>,
    pub safety: Vec<SafetyNote>,
    pub learner: Vec<(f64, LearnerUpdate)>,
    /// Which version of the policy ran each episode.
    pub policy_versions: PolicyVersions,
    /// Every step's record, by episode in order: what the metrics are computed from (the same
    /// definition as `stimloop review` and the session's summary).
    pub records: Vec<(usize, Vec<StepRecord>)>,
    /// Every step as published (for the step CSV).
    pub samples: Vec<StepSample>,
    pub steps: usize,
    /// Step latency and jitter, once the session ended.
    pub timing: Option<Timing>,
    /// What became of the final Stop, once the session ended.
    pub final_stop: Option<FinalStop>,
    before_pause: Option<Phase>,
}

impl SessionView {
    pub fn from_events<'a>(events: impl IntoIterator<Item = &'a SessionEvent>) -> Self {
        let mut view = Self::default();
        events.into_iter().for_each(|e| view.apply(e));
        view
    }

    /// Session times of the safety stops, s (the plots mark them).
    pub fn stop_times(&self) -> Vec<f64> {
        self.safety
            .iter()
            .filter(|s| s.stop)
            .map(|s| s.time_s)
            .collect()
    }

    pub fn channels(&self) -> &[MuscleGroup] {
        self.info.as_ref().map_or(&[], |i| i.channels.as_slice())
    }

    /// What the session tracks: the elbow angle, or the cadence on the bike.
    pub fn tracking(&self) -> Tracking {
        Tracking::of_channels(self.channels())
    }

    /// The Run page's line for the learning controller's fatigue estimate: "estimating..." while
    /// the session withholds it (before the episode time its calibration trusts it from), then
    /// the newest estimate per channel; None where the session gives no estimate.
    pub fn fatigue_estimate_text(&self) -> Option<String> {
        self.info.as_ref()?.fatigue_estimate_after_s?;
        let values = self
            .samples
            .last()
            .and_then(|s| s.estimated_fatigue.as_ref());
        Some(match values {
            None => "estimated fatigue: estimating...".to_owned(),
            Some(values) => {
                let each: Vec<String> = self
                    .channels()
                    .iter()
                    .zip(values)
                    .map(|(g, f)| format!("{g:?} {f:.2}"))
                    .collect();
                format!("estimated fatigue: {}", each.join(", "))
            }
        })
    }

    /// The session ended but the stimulator never acknowledged its Stop: it may be stimulating.
    pub fn stop_unconfirmed(&self) -> Option<&str> {
        match &self.final_stop {
            Some(FinalStop::Unconfirmed(why)) => Some(why),
            _ => None,
        }
    }

    /// Limits applied as designed over the episodes that ended.
    pub fn limits(&self) -> LimitCounts {
        let mut total = LimitCounts::default();
        self.episodes.iter().for_each(|e| total.add(e.limits));
        total
    }

    /// True while the last step sent a pulse on some channel.
    pub fn stimulating(&self) -> bool {
        !matches!(self.phase, Phase::Ended(_) | Phase::Paused)
            && self
                .levels
                .iter()
                .any(|s| s.last().is_some_and(|l| l > 0.0))
    }

    pub fn ended(&self) -> Option<&EndReason> {
        match &self.phase {
            Phase::Ended(reason) => Some(reason),
            _ => None,
        }
    }

    /// Seconds left in the current episode or rest, if known.
    pub fn countdown_s(&self) -> Option<f64> {
        match self.phase {
            Phase::Episode { started_s, .. } => {
                let length = self.info.as_ref()?.episode_s;
                Some((started_s + length - self.now_s).max(0.0))
            }
            Phase::Rest { until_s } => Some((until_s - self.now_s).max(0.0)),
            _ => None,
        }
    }

    /// Tracking metrics over every episode's steps so far (RMSE, overshoots, halves).
    pub fn metrics(&self) -> Metrics {
        let episodes: Vec<&[StepRecord]> = self.records.iter().map(|(_, r)| r.as_slice()).collect();
        Metrics::of_episodes(&episodes, self.tracking())
    }

    /// Metrics of each episode with steps, from its steps ([`Metrics::of_steps`]).
    pub fn episode_metrics(&self) -> Vec<(usize, Metrics)> {
        self.records
            .iter()
            .map(|(episode, records)| (*episode, Metrics::of_steps(records, self.tracking())))
            .collect()
    }

    pub fn apply(&mut self, event: &SessionEvent) {
        self.policy_versions.apply(event);
        match event {
            SessionEvent::Started(info) => {
                let n = info.channels.len();
                self.levels = vec![Series::default(); n];
                self.estimated_fatigue = vec![Series::default(); n];
                self.true_fatigue = vec![Series::default(); n];
                self.info = Some((**info).clone());
            }
            SessionEvent::EpisodeStarted { time_s, episode } => {
                self.now_s = *time_s;
                self.phase = Phase::Episode {
                    episode: *episode,
                    started_s: *time_s,
                };
            }
            SessionEvent::Step(s) => {
                let t = s.time_s;
                self.now_s = t;
                self.steps += 1;
                let tracking = self.tracking();
                self.angle_deg.push(t, s.angle_deg);
                self.tracked
                    .push(t, tracking.shown(s.angle_deg, s.velocity_deg_s));
                self.target.push(t, tracking.shown_target(s.target_deg));
                match self.records.last_mut() {
                    Some((episode, records)) if *episode == s.episode => {
                        records.push(s.record(records.len()))
                    }
                    _ => self.records.push((s.episode, vec![s.record(0)])),
                }
                self.samples.push(s.clone());
                // The delivered level, fractional with pulse-width resolution.
                push_each(
                    &mut self.levels,
                    t,
                    s.levels
                        .iter()
                        .enumerate()
                        .map(|(c, l)| f64::from(l.get()) + s.sublevels.get(c).unwrap_or(&0.0)),
                );
                if let Some(f) = &s.estimated_fatigue {
                    push_each(&mut self.estimated_fatigue, t, f.iter().copied());
                }
                if let Some(f) = &s.true_fatigue {
                    push_each(&mut self.true_fatigue, t, f.iter().copied());
                }
            }
            SessionEvent::Safety { time_s, event } => {
                let stop = matches!(event, SafetyEvent::Stopped(_));
                let text = event.to_string();
                self.safety.push(SafetyNote {
                    time_s: *time_s,
                    text,
                    stop,
                });
            }
            SessionEvent::EpisodeEnded {
                time_s,
                episode,
                metrics,
                limits,
            } => {
                self.now_s = *time_s;
                self.episodes.push(EpisodeSummary {
                    episode: *episode,
                    ended_s: *time_s,
                    metrics: *metrics,
                    limits: *limits,
                });
            }
            SessionEvent::RestStarted { time_s, seconds } => {
                self.now_s = *time_s;
                self.phase = Phase::Rest {
                    until_s: time_s + seconds,
                };
            }
            SessionEvent::Learner { time_s, update } => {
                self.learner.push((*time_s, update.clone()))
            }
            SessionEvent::Paused { time_s } => {
                self.now_s = *time_s;
                let before = std::mem::replace(&mut self.phase, Phase::Paused);
                if before != Phase::Paused {
                    self.before_pause = Some(before);
                }
            }
            SessionEvent::Resumed { time_s } => {
                self.now_s = *time_s;
                if let Some(before) = self.before_pause.take() {
                    self.phase = before;
                }
            }
            SessionEvent::Ended {
                time_s,
                reason,
                timing,
                stop,
            } => {
                self.now_s = *time_s;
                self.timing = Some(*timing);
                self.final_stop = Some(stop.clone());
                self.phase = Phase::Ended(reason.clone());
            }
        }
    }
}

fn push_each(series: &mut [Series], time_s: f64, values: impl Iterator<Item = f64>) {
    for (s, v) in series.iter_mut().zip(values) {
        s.push(time_s, v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safety::{SafetyEvent, StopReason};

    fn demo() -> crate::profile::Profile {
        crate::profile::Profile::load(std::path::Path::new("profiles/demo.toml")).unwrap()
    }

    #[test]
    fn window_keeps_peaks_edges_and_bounds_the_point_count() {
        let mut s = Series::default();
        for i in 0..18_000 {
            let v = if i == 12_345 { 100.0 } else { (i % 7) as f64 };
            s.push(i as f64 * 0.1, v);
        }
        let all = s.window(f64::NEG_INFINITY, f64::INFINITY, 2_000);
        assert!(all.len() <= 2_004 && all.len() >= 1_000, "{}", all.len());
        assert!(
            all.iter().any(|p| p == &[1234.5, 100.0]),
            "the spike survives"
        );
        assert!(all.windows(2).all(|w| w[0][0] <= w[1][0]), "time order");
        assert_eq!(all.first().unwrap()[0], 0.0);
        assert_eq!(all.last().unwrap()[0], 1799.9);
        // A short window is returned whole, with one point beyond each edge.
        let part = s.window(10.0, 12.0, 2_000);
        assert_eq!(part.len(), 21 + 2);
        assert!(part[0][0] < 10.0 && part.last().unwrap()[0] > 12.0);
        assert!(s.window(5_000.0, 6_000.0, 100).len() <= 1);
    }

    #[test]
    fn the_run_page_says_estimating_until_the_estimate_is_trusted() {
        let events = crate::session::synthetic::pid_session(&demo(), 20, 300);
        let mut view = SessionView::from_events(&events);
        assert_eq!(view.fatigue_estimate_text(), None, "PID: no estimate");
        view.info.as_mut().unwrap().fatigue_estimate_after_s = Some(30.0);
        assert_eq!(
            view.fatigue_estimate_text().as_deref(),
            Some("estimated fatigue: estimating...")
        );
        view.samples.last_mut().unwrap().estimated_fatigue = Some(vec![0.123]);
        assert_eq!(
            view.fatigue_estimate_text().as_deref(),
            Some("estimated fatigue: Biceps 0.12")
        );
    }

    #[test]
    fn folds_a_simulated_pid_session() {
        let events = crate::session::synthetic::pid_session(&demo(), 600, 300);
        let view = SessionView::from_events(&events);
        assert_eq!(view.steps, 600);
        assert_eq!(view.angle_deg.len(), 600);
        assert_eq!(view.levels.len(), 1);
        assert_eq!(view.episodes.len(), 2);
        assert_eq!(view.ended(), Some(&EndReason::Completed));
        assert!((view.now_s - 60.0).abs() < 1e-9);
        // The PID lifts the forearm towards the targets: the angle moves and the level is used.
        let (lo, hi) = view
            .angle_deg
            .value
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        assert!(hi - lo > 30.0, "angle range {lo}..{hi}: {:?}", view.safety);
        assert!(view.levels[0].value.iter().any(|&l| l > 0.0));
        assert!(!view.true_fatigue[0].is_empty());
        let mean_rmse = view
            .episodes
            .iter()
            .map(|e| e.metrics.rmse_deg)
            .sum::<f64>()
            / 2.0;
        let whole = view.metrics().rmse_deg;
        assert!(
            whole > 0.0 && (whole - mean_rmse).abs() < mean_rmse,
            "{whole} vs {mean_rmse}"
        );
    }

    #[test]
    fn pause_resume_restores_the_phase_and_stops_are_noted() {
        let mut events = crate::session::synthetic::pid_session(&demo(), 50, 300);
        events.pop(); // not ended yet
        let mut view = SessionView::from_events(&events);
        let before = view.phase.clone();
        assert!(matches!(before, Phase::Episode { episode: 0, .. }));
        assert_eq!(view.countdown_s().map(|s| s.round()), Some(25.0));
        view.apply(&SessionEvent::Paused { time_s: 5.0 });
        assert_eq!(view.phase, Phase::Paused);
        assert!(!view.stimulating());
        view.apply(&SessionEvent::Paused { time_s: 5.1 });
        view.apply(&SessionEvent::Resumed { time_s: 6.0 });
        assert_eq!(view.phase, before);
        view.apply(&SessionEvent::Safety {
            time_s: 6.0,
            event: SafetyEvent::Stopped(StopReason::EmergencyStop),
        });
        assert_eq!(
            view.safety.last().unwrap().text,
            "stimulation stopped: emergency stop"
        );
        assert!(view.safety.last().unwrap().stop);
    }
}
