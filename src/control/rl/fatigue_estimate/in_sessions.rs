//! The estimate as whole sessions show it: episodes, rests and starts carried from one episode
//! to the next, as the Run page runs them, scored against the simulation's truth (`stimloop
//! fatigue-probe --sessions`; the sessions themselves run in `session::fatigue_shown`). The
//! calibration above scores single episodes with a start assumed off by
//! [`super::CARRIED_START_ERROR`]; this scores the chain.

use serde::{Deserialize, Serialize};

use super::calibration::nan_if_null;

/// What one group of sessions was shown in one of their episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Shown {
    /// Sessions that ran this episode.
    pub sessions: usize,
    /// Share of their steps the estimate was shown at.
    pub shown_share: f64,
    /// Mean |estimate - true| over the steps it was shown at, every channel (NaN: never shown).
    #[serde(deserialize_with = "nan_if_null")]
    pub mae: f64,
    /// Largest |estimate - true| shown (0: never shown).
    pub worst: f64,
}

/// One episode of every session, patients rested at the start and the others apart.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShownEpisode {
    /// 1-based, as sessions count them.
    pub episode: usize,
    /// Sessions whose patient started rested, and the clinician said so.
    pub rested: Shown,
    /// Sessions whose patient started fatigued, and the clinician did not say rested.
    pub fatigued: Shown,
}

/// The estimate over whole simulated sessions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InSessions {
    /// Sessions run (every other one's patient rested at the start) and their seed.
    pub sessions: usize,
    pub seed: u64,
    pub episodes_per_session: usize,
    pub episode_s: f64,
    pub rest_s: f64,
    /// Share of every session's steps the estimate was shown at.
    pub shown_share: f64,
    /// Mean |estimate - true| over every step it was shown at (NaN: never shown).
    #[serde(deserialize_with = "nan_if_null")]
    pub mae: f64,
    pub episodes: Vec<ShownEpisode>,
}

/// Counts of one group in one episode.
#[derive(Debug, Clone, Copy, Default)]
struct Cell {
    sessions: usize,
    steps: usize,
    shown: usize,
    error_sum: f64,
    errors: usize,
    worst: f64,
}

impl Cell {
    fn add(&mut self, other: &Cell) {
        self.sessions += other.sessions;
        self.steps += other.steps;
        self.shown += other.shown;
        self.error_sum += other.error_sum;
        self.errors += other.errors;
        self.worst = self.worst.max(other.worst);
    }

    fn shown(&self) -> Shown {
        Shown {
            sessions: self.sessions,
            shown_share: self.shown as f64 / self.steps.max(1) as f64,
            mae: self.error_sum / self.errors as f64,
            worst: self.worst,
        }
    }
}

/// Gathers what sessions showed, step by step.
#[derive(Debug, Default)]
pub struct ShownTally {
    /// Per episode (0-based): [rested, fatigued].
    cells: Vec<[Cell; 2]>,
}

impl ShownTally {
    fn cell(&mut self, episode: usize, rested: bool) -> &mut Cell {
        if self.cells.len() <= episode {
            self.cells.resize(episode + 1, Default::default());
        }
        &mut self.cells[episode][usize::from(!rested)]
    }

    /// A session of a patient who started it `rested` began its `episode` (0-based).
    pub fn episode_started(&mut self, episode: usize, rested: bool) {
        self.cell(episode, rested).sessions += 1;
    }

    /// One step: the estimate shown (None: withheld) and the truth.
    pub fn step(&mut self, episode: usize, rested: bool, shown: Option<&[f64]>, truth: &[f64]) {
        let cell = self.cell(episode, rested);
        cell.steps += 1;
        let Some(estimate) = shown else { return };
        cell.shown += 1;
        for (e, t) in estimate.iter().zip(truth) {
            let error = (e - t).abs();
            cell.error_sum += error;
            cell.errors += 1;
            cell.worst = cell.worst.max(error);
        }
    }

    /// The figures, with how the sessions ran.
    pub fn finish(
        self,
        sessions: usize,
        seed: u64,
        episode_s: f64,
        rest_s: f64,
        episodes_per_session: usize,
    ) -> InSessions {
        let mut all = Cell::default();
        for [rested, fatigued] in &self.cells {
            all.add(rested);
            all.add(fatigued);
        }
        let overall = all.shown();
        InSessions {
            sessions,
            seed,
            episodes_per_session,
            episode_s,
            rest_s,
            shown_share: overall.shown_share,
            mae: overall.mae,
            episodes: self
                .cells
                .iter()
                .enumerate()
                .map(|(e, [rested, fatigued])| ShownEpisode {
                    episode: e + 1,
                    rested: rested.shown(),
                    fatigued: fatigued.shown(),
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_shown_steps_are_scored_and_each_group_and_episode_apart() {
        let mut tally = ShownTally::default();
        tally.episode_started(0, true);
        tally.step(0, true, None, &[0.0]);
        tally.step(0, true, Some(&[0.1]), &[0.0]);
        tally.step(0, true, Some(&[0.3]), &[0.4]);
        tally.step(0, true, None, &[0.9]);
        tally.episode_started(1, false);
        tally.step(1, false, None, &[0.5]);
        let s = tally.finish(1, 9, 180.0, 60.0, 2);
        let rested = s.episodes[0].rested;
        assert_eq!((rested.sessions, rested.shown_share), (1, 0.5));
        assert!((rested.mae - 0.1).abs() < 1e-12 && (rested.worst - 0.1).abs() < 1e-12);
        assert_eq!(s.episodes[0].fatigued.sessions, 0);
        let fatigued = s.episodes[1].fatigued;
        assert_eq!((fatigued.sessions, fatigued.shown_share), (1, 0.0));
        assert!(fatigued.mae.is_nan() && fatigued.worst == 0.0);
        assert!((s.shown_share - 0.4).abs() < 1e-12 && (s.mae - 0.1).abs() < 1e-12);
        let text = serde_json::to_string(&s).unwrap();
        let back: InSessions = serde_json::from_str(&text).unwrap();
        assert!(back.episodes[1].fatigued.mae.is_nan());
        assert_eq!(back.episodes[0].rested, s.episodes[0].rested);
    }
}
