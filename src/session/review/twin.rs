//! `stimloop twin`: a patient's twin fitted to their recordings, with the error on an episode held
//! back from the fit.

use serde::Serialize;

use super::Recording;
use crate::session::calibration_record::CalibrationRecord;
use crate::twin::{
    FitData, Replay, ReplayEpisode, ReplayError, ReplayStep, TwinFit, fit, population_mean,
};

/// The episodes of `recording` with at least one step, as the twin replays them.
pub fn replay_of(recording: &Recording) -> Result<Replay, ReplayError> {
    let file = recording.path.display().to_string();
    let mut episodes: Vec<ReplayEpisode> = Vec::new();
    let mut pulses = 0;
    for s in recording.steps() {
        let charge_nc: Vec<f64> = s
            .intensities
            .iter()
            .map(|i| i.map_or(0.0, |i| f64::from(i.charge_nc())))
            .collect();
        pulses += charge_nc.iter().filter(|q| **q > 0.0).count();
        let step = ReplayStep {
            time_s: s.time_s,
            angle_deg: s.angle_deg,
            charge_nc,
        };
        match episodes.last_mut() {
            Some(e) if e.episode == s.episode => e.steps.push(step),
            _ => episodes.push(ReplayEpisode {
                episode: s.episode,
                steps: vec![step],
            }),
        }
    }
    if pulses == 0 {
        return Err(ReplayError::NoPulses { file });
    }
    Ok(Replay {
        plant: recording.info.plant,
        episodes,
    })
}

/// A calibration's bursts as the twin replays them: each burst an episode, the pauses between
/// them rests. `file` names it in errors.
pub fn replay_of_calibration(
    record: &CalibrationRecord,
    file: &str,
) -> Result<Replay, ReplayError> {
    if record.pulses() == 0 {
        return Err(ReplayError::NoPulses { file: file.into() });
    }
    let episodes = record
        .bursts
        .iter()
        .enumerate()
        .map(|(episode, b)| ReplayEpisode {
            episode,
            steps: b
                .steps
                .iter()
                .map(|s| ReplayStep {
                    time_s: b.started_s + s.time_s,
                    angle_deg: s.angle_deg,
                    charge_nc: s.charge_nc.clone(),
                })
                .collect(),
        })
        .filter(|e| !e.steps.is_empty())
        .collect();
    Ok(Replay {
        plant: record.plant,
        episodes,
    })
}

/// What a twin is fitted to: a patient's calibrations (fitted first: they come before the
/// sessions) and recordings, oldest first, with each one's file name for errors.
#[derive(Default)]
pub struct TwinData<'a> {
    pub calibrations: Vec<(&'a CalibrationRecord, String)>,
    pub recordings: &'a [Recording],
}

/// A fit and how well it predicts an episode it did not see.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TwinReport {
    #[serde(flatten)]
    pub fit: TwinFit,
    /// The last episode of the last recording, held back: angle RMSE of the twin and of the
    /// population-mean patient on it, deg.
    pub held_out: Option<HeldOut>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HeldOut {
    pub recording: String,
    pub episode: usize,
    pub twin_rmse_deg: f64,
    pub population_rmse_deg: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum TwinError {
    #[error(transparent)]
    Replay(#[from] ReplayError),
    #[error("no recording or calibration given")]
    NoRecordings,
    #[error(
        "{0}: holding back its last episode leaves nothing to fit (give another recording or more episodes, or leave out --hold-out)"
    )]
    NothingLeft(String),
}

/// Fits the twin of the patient of `data` (one plant) with at most `evaluations` replays;
/// with `hold_out`, the last episode of the last recording (or calibration, without one) is
/// kept from the fit and predicted. The twin's initial fatigue is the last one's.
pub fn fit_recordings(
    data: &TwinData<'_>,
    hold_out: bool,
    evaluations: usize,
) -> Result<TwinReport, TwinError> {
    let mut replays = Vec::new();
    let mut files = Vec::new();
    for (record, file) in &data.calibrations {
        replays.push(replay_of_calibration(record, file)?);
        files.push(file.clone());
    }
    for r in data.recordings {
        replays.push(replay_of(r)?);
        files.push(r.path.display().to_string());
    }
    let first = replays.first().ok_or(TwinError::NoRecordings)?.plant;
    if let Some((replay, file)) = replays.iter().zip(&files).find(|(r, _)| r.plant != first) {
        return Err(ReplayError::Plant {
            file: file.clone(),
            found: replay.plant,
            expected: first,
        }
        .into());
    }
    let last = replays.len() - 1;
    let mut sessions: Vec<(&Replay, Vec<usize>)> = replays
        .iter()
        .map(|r| (r, (0..r.episodes.len()).collect()))
        .collect();
    let held = hold_out.then(|| sessions[last].1.pop()).flatten();
    sessions.retain(|(_, e)| !e.is_empty());
    if sessions.is_empty() {
        return Err(TwinError::NothingLeft(files[last].clone()));
    }
    let fit = fit(&FitData { sessions }, evaluations);
    let held_out = held.map(|episode| {
        let replay = &replays[last];
        let population = population_mean();
        HeldOut {
            recording: files[last].clone(),
            episode: replay.episodes[episode].episode,
            twin_rmse_deg: replay.rmse_deg(&fit.params, &[episode]),
            population_rmse_deg: replay.rmse_deg(&population, &[episode]),
        }
    });
    Ok(TwinReport { fit, held_out })
}
