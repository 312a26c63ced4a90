//! A patient's twin: the simulated patient fitted to their own recordings (`stimloop twin`), by
//! replaying the recorded pulses through the simulator (`replay`) and searching for the patient
//! whose angles come nearest the recorded ones (`fit`). The twin is a simulated-patient TOML file,
//! as `--patient` takes everywhere.

pub mod fit;
pub mod replay;

use serde::Serialize;

pub use fit::{FitData, FittedParameter, TwinFit, fit, population_mean};
pub use replay::{Replay, ReplayError};

use crate::session::review::Recording;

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
    #[error("no recording given")]
    NoRecordings,
    #[error(
        "{0}: holding back its last episode leaves nothing to fit (give another recording or more episodes, or leave out --hold-out)"
    )]
    NothingLeft(String),
}

/// Fits the twin of the patient of `recordings` (one plant) with at most `evaluations` replays;
/// with `hold_out`, the last episode of the last recording is kept from the fit and predicted.
pub fn fit_recordings(
    recordings: &[Recording],
    hold_out: bool,
    evaluations: usize,
) -> Result<TwinReport, TwinError> {
    let first = recordings.first().ok_or(TwinError::NoRecordings)?;
    let mut replays = Vec::new();
    for r in recordings {
        let replay = Replay::of(r)?;
        if replay.plant != first.info.plant {
            return Err(ReplayError::Plant {
                file: r.path.display().to_string(),
                found: replay.plant,
                expected: first.info.plant,
            }
            .into());
        }
        replays.push(replay);
    }
    let last = replays.len() - 1;
    let mut sessions: Vec<(&Replay, Vec<usize>)> = replays
        .iter()
        .map(|r| (r, (0..r.episodes.len()).collect()))
        .collect();
    let held = hold_out.then(|| sessions[last].1.pop()).flatten();
    sessions.retain(|(_, e)| !e.is_empty());
    if sessions.is_empty() {
        let file = recordings[last].path.display().to_string();
        return Err(TwinError::NothingLeft(file));
    }
    let fit = fit(&FitData { sessions }, evaluations);
    let held_out = held.map(|episode| {
        let replay = &replays[last];
        let population = population_mean();
        HeldOut {
            recording: recordings[last].path.display().to_string(),
            episode: replay.episodes[episode].episode,
            twin_rmse_deg: replay.rmse_deg(&fit.params, &[episode]),
            population_rmse_deg: replay.rmse_deg(&population, &[episode]),
        }
    });
    Ok(TwinReport { fit, held_out })
}
