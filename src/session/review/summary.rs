//! A recording in one line of the therapy course: who, when, how long, which controller and
//! task, how it ended, the tracking error, the strongest level used, fatigue at the end and time
//! stimulated. Every figure comes from [`Recording`]'s own definitions (Review's and `stimloop
//! review`'s), so one fact has one number wherever it is shown.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::Recording;
use crate::safety::SafetyEvent;
use crate::session::events::EndReason;
use crate::units::{CONTROL_PERIOD_S, ControllerKind, MuscleGroup};

/// The facts of one recording that the course lists and plots. Non-finite figures (an episode
/// too short to have an error) are None.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionSummary {
    /// The profile's id as recorded in the session info: the patient.
    pub patient_id: String,
    /// Wall-clock start, Unix ns.
    pub started_unix_ns: u64,
    /// Session time of the last event, s ([`Recording::duration_s`]).
    pub duration_s: f64,
    pub controller: ControllerKind,
    pub policy: Option<PathBuf>,
    pub task: String,
    pub simulated: bool,
    pub channels: Vec<MuscleGroup>,
    /// How the session ended; None when the recording holds no end (a recovered file).
    pub ended: Option<EndReason>,
    /// Per episode, in order ([`Recording::episodes`], recomputed from the steps).
    pub episodes: Vec<EpisodeFigures>,
    /// RMSE over every episode's steps together, deg ([`Recording::session_metrics`]).
    pub rmse_deg: Option<f64>,
    /// The highest level sent per channel over the session (0: never stimulated).
    pub highest_level: Vec<u8>,
    pub fatigue_at_end: Option<FatigueAtEnd>,
    /// Control steps in which some channel was stimulated, times the control period, s.
    pub stimulated_s: f64,
    /// Safety stops the gate made.
    pub safety_stops: usize,
    /// The file was written by `stimloop review --recover`.
    pub recovered: bool,
    /// Messages that could not be read back ([`Recording::problems`]).
    pub problems: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeFigures {
    /// From 0, as recorded.
    pub episode: usize,
    pub steps: usize,
    pub rmse_deg: Option<f64>,
    /// False when the recording holds no end of the episode.
    pub finished: bool,
}

/// Fatigue per channel (0 fresh .. 1 exhausted) at the last step that had it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FatigueAtEnd {
    pub source: FatigueSource,
    pub per_channel: Vec<Option<f64>>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FatigueSource {
    /// The learning controller's estimate (what a real patient's session can know).
    Estimated,
    /// The simulated patient's true fatigue (only simulated sessions have it).
    True,
}

impl FatigueSource {
    pub fn name(self) -> &'static str {
        match self {
            FatigueSource::Estimated => "estimated",
            FatigueSource::True => "true (simulated)",
        }
    }
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl SessionSummary {
    pub fn of(r: &Recording) -> Self {
        let info = &r.info;
        let mut highest_level = vec![0u8; info.channels.len()];
        let mut stimulated_steps = 0usize;
        let (mut estimated, mut true_fatigue) = (None, None);
        for s in r.steps() {
            for (c, level) in s.levels.iter().enumerate() {
                if let Some(h) = highest_level.get_mut(c) {
                    *h = (*h).max(level.get());
                }
            }
            if s.levels.iter().any(|l| !l.is_off()) {
                stimulated_steps += 1;
            }
            if let Some(f) = &s.estimated_fatigue {
                estimated = Some(f);
            }
            if let Some(f) = &s.true_fatigue {
                true_fatigue = Some(f);
            }
        }
        // The estimate where the session gave one (as a real patient's session would), the
        // simulated patient's truth otherwise.
        let fatigue_at_end = estimated
            .map(|f| (FatigueSource::Estimated, f))
            .or(true_fatigue.map(|f| (FatigueSource::True, f)))
            .map(|(source, f)| FatigueAtEnd {
                source,
                per_channel: f.iter().copied().map(finite).collect(),
            });
        SessionSummary {
            patient_id: info.profile.id.clone(),
            started_unix_ns: info.started_unix_ns,
            duration_s: r.duration_s(),
            controller: info.controller,
            policy: info.policy.clone(),
            task: info.task.clone(),
            simulated: info.simulated,
            channels: info.channels.clone(),
            ended: r.end().map(|(_, reason)| reason.clone()),
            episodes: r
                .episodes()
                .into_iter()
                .map(|e| EpisodeFigures {
                    episode: e.episode,
                    steps: e.steps,
                    rmse_deg: finite(e.metrics.rmse_deg),
                    finished: e.ended_s.is_some(),
                })
                .collect(),
            rmse_deg: finite(r.session_metrics().rmse_deg),
            highest_level,
            fatigue_at_end,
            stimulated_s: stimulated_steps as f64 * CONTROL_PERIOD_S,
            safety_stops: r
                .safety_events()
                .iter()
                .filter(|(_, e)| matches!(e, SafetyEvent::Stopped(_)))
                .count(),
            recovered: r.recovered.is_some(),
            problems: r.problems.len(),
        }
    }

    /// How it ended, in the words of `stimloop review`.
    pub fn ended_text(&self) -> String {
        match &self.ended {
            Some(reason) => reason.to_string(),
            None if self.recovered => "cut off (recovered copy)".into(),
            None => "no end recorded".into(),
        }
    }
}
