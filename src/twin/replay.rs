//! What a recording tells the twin: each episode's steps, with the charge of every pulse that was
//! sent and the angle that followed, and the time between episodes (rests, when the muscles
//! recover). Replaying it through a simulated patient predicts the angles that patient would have
//! shown under exactly those pulses.

use crate::model::patient::{PatientParams, SimulatedPatient};
use crate::task::episode::EpisodeLog;
use crate::units::{CONTROL_PERIOD_S, Plant, Stimulus};

/// One control step as recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayStep {
    /// Session time, s.
    pub time_s: f64,
    /// The elbow angle measured at the step's start, deg.
    pub angle_deg: f64,
    /// The charge sent per channel for the period, nC (0: off).
    pub charge_nc: Vec<f64>,
}

/// One recorded episode.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayEpisode {
    /// The episode's number in its recording (0 = first).
    pub episode: usize,
    pub steps: Vec<ReplayStep>,
}

impl ReplayEpisode {
    /// Episode number `episode` of a session as the twin replays it, from its log: session times
    /// (the episode started at `started_s`), measured angles, charges sent.
    pub fn of_log(log: &EpisodeLog, episode: usize, started_s: f64) -> Self {
        let steps = log
            .records
            .iter()
            .map(|r| ReplayStep {
                time_s: started_s + r.step as f64 * CONTROL_PERIOD_S,
                angle_deg: r.angle_deg,
                charge_nc: r
                    .stimulus
                    .iter()
                    .map(|s| match s {
                        Stimulus::Pulse { intensity, .. } => f64::from(intensity.charge_nc()),
                        Stimulus::Off | Stimulus::Continuous(_) => 0.0,
                    })
                    .collect(),
            })
            .collect();
        Self { episode, steps }
    }
}

/// A recording's episodes, in order, for one plant.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    pub plant: Plant,
    pub episodes: Vec<ReplayEpisode>,
}

/// Why a recording cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    #[error(
        "{file}: a recording of the {found} ({expected} expected: all recordings must be of one plant)"
    )]
    Plant {
        file: String,
        found: Plant,
        expected: Plant,
    },
    #[error(
        "{file}: no pulse was recorded (a session with continuous stimulation or no stimulation at all cannot be fitted)"
    )]
    NoPulses { file: String },
}

impl Replay {
    /// The angles `params` predicts for every step of `episodes` (indices into `self.episodes`),
    /// deg, in order: the patient starts at rest at the first step's measured angle and lives
    /// through the rests between the episodes. Steps of earlier episodes left out are still
    /// replayed (their pulses tire the muscle), only not returned; the replay ends with the last
    /// episode asked for.
    pub fn predict(&self, params: &PatientParams, episodes: &[usize]) -> Vec<f64> {
        let mut predicted = Vec::new();
        self.live_through(params, episodes, &mut predicted);
        predicted
    }

    /// The patient `params` describes as it would be after the whole replay (the end of its
    /// last episode): where the session goes on from. None for an empty replay.
    pub fn patient_after(&self, params: &PatientParams) -> Option<SimulatedPatient> {
        let all: Vec<usize> = (0..self.episodes.len()).collect();
        self.live_through(params, &all, &mut Vec::new())
    }

    /// Replays `episodes` (and every earlier one) through `params`, pushing the predicted
    /// angles of `episodes` to `predicted`; returns the patient at the end.
    fn live_through(
        &self,
        params: &PatientParams,
        episodes: &[usize],
        predicted: &mut Vec<f64>,
    ) -> Option<SimulatedPatient> {
        let first = self.episodes.first().and_then(|e| e.steps.first())?;
        let mut patient =
            SimulatedPatient::new(self.plant, *params, first.angle_deg.to_radians(), true);
        let channels = self.plant.channels().len();
        let off = vec![0.0; channels];
        let mut last_t = first.time_s;
        let last_wanted = episodes.iter().copied().max().unwrap_or(0);
        for (i, e) in self.episodes.iter().enumerate().take(last_wanted + 1) {
            let keep = episodes.contains(&i);
            for s in &e.steps {
                // A rest (or a pause) before this step: the muscles recover, the arm settles.
                let mut gap = s.time_s - last_t - CONTROL_PERIOD_S;
                while gap > 1e-6 {
                    let dt = gap.min(1.0);
                    let _ = patient.advance(&off, dt);
                    gap -= dt;
                }
                if keep {
                    predicted.push(patient.observe().angle_rad.to_degrees());
                }
                let stimulation: Vec<f64> = (0..channels)
                    .map(|c| {
                        let q = s.charge_nc.get(c).copied().unwrap_or(0.0);
                        if q > 0.0 {
                            patient.stimulation_for_charge(c, q)
                        } else {
                            0.0
                        }
                    })
                    .collect();
                // The channel count is the plant's by construction.
                let _ = patient.advance(&stimulation, CONTROL_PERIOD_S);
                last_t = s.time_s;
            }
        }
        Some(patient)
    }

    /// The recorded angles of `episodes`, deg, in the order of [`Replay::predict`].
    pub fn measured(&self, episodes: &[usize]) -> Vec<f64> {
        self.episodes
            .iter()
            .enumerate()
            .filter(|(i, _)| episodes.contains(i))
            .flat_map(|(_, e)| e.steps.iter().map(|s| s.angle_deg))
            .collect()
    }

    /// Angle RMSE of `params` on `episodes`, deg.
    pub fn rmse_deg(&self, params: &PatientParams, episodes: &[usize]) -> f64 {
        rmse(&self.predict(params, episodes), &self.measured(episodes))
    }
}

pub fn rmse(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len()).max(1) as f64;
    let sse: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    let r = (sse / n).sqrt();
    if r.is_finite() { r } else { f64::INFINITY }
}
