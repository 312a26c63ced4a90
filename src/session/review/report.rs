//! What a recording reports: its steps, episodes with metrics recomputed from the steps, the safety
//! gate's events, how the session ended, and summary figures.

use std::collections::HashMap;

use serde::Serialize;

use super::Recording;
use crate::safety::{LimitCounts, SafetyEvent};
use crate::session::events::{EndReason, FinalStop, SessionEvent, StepSample, records_of};
use crate::session::format;
use crate::session::policy_version::{PolicyVersion, PolicyVersions};
use crate::task::metrics::Metrics;
use crate::units::Tracking;

/// An episode as the recording shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeReview {
    pub episode: usize,
    pub started_s: Option<f64>,
    pub ended_s: Option<f64>,
    /// Control steps recorded in it.
    pub steps: usize,
    /// Recomputed from the steps ([`metrics_of_steps`]).
    pub metrics: Metrics,
    /// As the session computed them at the episode's end, if it got there.
    pub recorded: Option<Metrics>,
    /// Which version of the policy ran it (None: no policy, the PID).
    pub policy: Option<PolicyVersion>,
}

/// Metrics of consecutive steps of one episode: [`Metrics::of_steps`] of their records, the one
/// definition the session summary, the app and `stimloop eval` use too.
pub fn metrics_of_steps(steps: &[&StepSample], tracking: Tracking) -> Metrics {
    Metrics::of_steps(&records_of(steps), tracking)
}

impl Recording {
    pub fn steps(&self) -> impl Iterator<Item = &StepSample> {
        self.events.iter().filter_map(SessionEvent::step)
    }

    /// The safety gate's events with their session time, s.
    pub fn safety_events(&self) -> Vec<(f64, &SafetyEvent)> {
        self.events
            .iter()
            .filter_map(|e| match e {
                SessionEvent::Safety { time_s, event } => Some((*time_s, event)),
                _ => None,
            })
            .collect()
    }

    /// How the session ended, if the recording got there.
    pub fn end(&self) -> Option<(f64, &EndReason)> {
        self.events.iter().rev().find_map(|e| match e {
            SessionEvent::Ended { time_s, reason, .. } => Some((*time_s, reason)),
            _ => None,
        })
    }

    /// What became of the final Stop, if the recording got to the end.
    pub fn final_stop(&self) -> Option<&FinalStop> {
        self.events.iter().rev().find_map(|e| match e {
            SessionEvent::Ended { stop, .. } => Some(stop),
            _ => None,
        })
    }

    /// Limits applied as designed over every episode that ended.
    pub fn limits(&self) -> LimitCounts {
        let mut total = LimitCounts::default();
        for e in &self.events {
            if let SessionEvent::EpisodeEnded { limits, .. } = e {
                total.add(*limits);
            }
        }
        total
    }

    /// Session time of the last event, s.
    pub fn duration_s(&self) -> f64 {
        self.events
            .iter()
            .filter_map(format::event_time_s)
            .filter(|t| t.is_finite())
            .fold(0.0, f64::max)
    }

    /// Episodes in order of their first event, with metrics recomputed from their steps.
    pub fn episodes(&self) -> Vec<EpisodeReview> {
        #[derive(Default)]
        struct Acc<'a> {
            started_s: Option<f64>,
            ended_s: Option<f64>,
            steps: Vec<&'a StepSample>,
            recorded: Option<Metrics>,
        }
        let mut order: Vec<usize> = Vec::new();
        let mut by_episode: HashMap<usize, Acc> = HashMap::new();
        for event in &self.events {
            let episode = match event {
                SessionEvent::EpisodeStarted { episode, .. }
                | SessionEvent::EpisodeEnded { episode, .. } => *episode,
                SessionEvent::Step(s) => s.episode,
                _ => continue,
            };
            let acc = by_episode.entry(episode).or_insert_with(|| {
                order.push(episode);
                Acc::default()
            });
            match event {
                SessionEvent::EpisodeStarted { time_s, .. } => acc.started_s = Some(*time_s),
                SessionEvent::Step(s) => acc.steps.push(s),
                SessionEvent::EpisodeEnded {
                    time_s, metrics, ..
                } => {
                    acc.ended_s = Some(*time_s);
                    acc.recorded = Some(*metrics);
                }
                _ => {}
            }
        }
        let versions = PolicyVersions::of(&self.events);
        order
            .into_iter()
            .map(|episode| {
                let acc = &by_episode[&episode];
                EpisodeReview {
                    episode,
                    started_s: acc.started_s,
                    ended_s: acc.ended_s,
                    steps: acc.steps.len(),
                    metrics: metrics_of_steps(&acc.steps, self.info.plant.tracking()),
                    recorded: acc.recorded,
                    policy: versions.of_episode(episode),
                }
            })
            .collect()
    }
}

impl Recording {
    /// Metrics over every episode's steps together ([`Metrics::of_episodes`]): Review's "whole
    /// session" row, and the course's RMSE of a session.
    pub fn session_metrics(&self) -> Metrics {
        let mut episodes: Vec<(usize, Vec<&StepSample>)> = Vec::new();
        for s in self.steps() {
            match episodes.last_mut() {
                Some((episode, steps)) if *episode == s.episode => steps.push(s),
                _ => episodes.push((s.episode, vec![s])),
            }
        }
        let records: Vec<_> = episodes.iter().map(|(_, s)| records_of(s)).collect();
        let slices: Vec<&[_]> = records.iter().map(Vec::as_slice).collect();
        Metrics::of_episodes(&slices, self.info.plant.tracking())
    }
}
