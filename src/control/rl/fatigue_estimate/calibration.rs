//! How far to trust a fatigue estimate: its error on unseen patients per bin of episode time,
//! and the window of the episode it is shown in.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{BIN_S, CALIBRATION_FILE, InSessions, Sample};
use crate::control::rl::agent::PolicyError;

/// Mean absolute error over every channel of `samples` (NaN for none).
pub fn mean_abs_error(samples: &[&Sample]) -> f64 {
    let (sum, n) = samples
        .iter()
        .flat_map(|s| s.estimate.iter().zip(&s.truth))
        .fold((0.0, 0usize), |(sum, n), (e, t)| {
            (sum + (e - t).abs(), n + 1)
        });
    sum / n as f64
}

/// Coefficient of determination per channel.
pub fn r_squared(samples: &[Sample]) -> Vec<f64> {
    let channels = samples.first().map_or(0, |s| s.truth.len());
    (0..channels)
        .map(|c| {
            let mean = samples.iter().map(|s| s.truth[c]).sum::<f64>() / samples.len() as f64;
            let total: f64 = samples.iter().map(|s| (s.truth[c] - mean).powi(2)).sum();
            let residual: f64 = samples
                .iter()
                .map(|s| (s.estimate[c] - s.truth[c]).powi(2))
                .sum();
            // Undefined where the truth did not vary.
            if total > 0.0 {
                1.0 - residual / total
            } else {
                f64::NAN
            }
        })
        .collect()
}

/// The samples `keep` keeps, their estimate the known-start head's (the others, and where the
/// policy has no such head, are dropped): what [`Calibration::measure`] scores as that head's.
pub fn from_start(samples: &[Sample], keep: impl Fn(&Sample) -> bool) -> Vec<Sample> {
    samples
        .iter()
        .filter(|s| keep(s))
        .filter_map(|s| {
            Some(Sample {
                estimate: s.estimate_from_start.clone()?,
                // Measured once: a known-start group has no known-start calibration of its own.
                estimate_from_start: None,
                hidden: Vec::new(),
                dose: Vec::new(),
                ..s.clone()
            })
        })
        .collect()
}

/// The error in one bin of episode time, for fresh and for other patients apart.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bin {
    pub start_s: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mae_fresh: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mae_fatigued: f64,
}

impl Bin {
    /// The worse of the two groups (a group with no samples does not count).
    pub fn worst(&self) -> f64 {
        [self.mae_fresh, self.mae_fatigued]
            .into_iter()
            .filter(|e| e.is_finite())
            .fold(f64::NAN, f64::max)
    }
}

/// Error per [`BIN_S`] of episode time.
pub fn bins(samples: &[Sample]) -> Vec<Bin> {
    let count = samples
        .iter()
        .map(|s| (s.time_s / BIN_S) as usize + 1)
        .max()
        .unwrap_or(0);
    (0..count)
        .map(|b| {
            let in_bin = |fresh: bool| -> Vec<&Sample> {
                samples
                    .iter()
                    .filter(|s| (s.time_s / BIN_S) as usize == b && s.fresh == fresh)
                    .collect()
            };
            Bin {
                start_s: b as f64 * BIN_S,
                mae_fresh: mean_abs_error(&in_bin(true)),
                mae_fatigued: mean_abs_error(&in_bin(false)),
            }
        })
        .collect()
}

/// The shortest time an estimate is shown for once shown: one bin within tolerance alone
/// would show a number for 10 s between "estimating..." before and after.
pub const MIN_TRUSTED_S: f64 = 30.0;

/// The withholding rule: the longest run of consecutive bins whose error (the worse of fresh
/// and other patients) is within `tolerance` (the earliest of equal ones), at least
/// [`MIN_TRUSTED_S`] long, as (its start, its end); the end is None where the run reaches the
/// last bin (trusted from then on). None where no run is long enough.
pub fn trusted_window(bins: &[Bin], tolerance: f64) -> Option<(f64, Option<f64>)> {
    let within = |b: &Bin| b.worst() <= tolerance;
    let mut best: Option<(usize, usize)> = None;
    let mut i = 0;
    while i < bins.len() {
        if !within(&bins[i]) {
            i += 1;
            continue;
        }
        let end = (i..bins.len())
            .find(|&k| !within(&bins[k]))
            .unwrap_or(bins.len());
        if best.is_none_or(|(a, b)| end - i > b - a) {
            best = Some((i, end));
        }
        i = end;
    }
    let (first, end) = best?;
    let until = bins.get(end).map(|b| b.start_s);
    let run_s = until.unwrap_or(bins[end - 1].start_s + BIN_S) - bins[first].start_s;
    (run_s >= MIN_TRUSTED_S - 1e-9).then_some((bins[first].start_s, until))
}

/// JSON writes NaN (no samples) as null: read it back as NaN.
pub(super) fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn nans_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let values = Vec::<Option<f64>>::deserialize(d)?;
    Ok(values.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect())
}

/// How well a policy's fatigue estimate did on unseen simulated patients, and when to trust it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Episode time (s since the GRU's state was reset) from which on the estimate was within
    /// `tolerance` of the truth; None: never (the estimate is always withheld).
    pub trusted_after_s: Option<f64>,
    /// Episode time from which on it is withheld again (its error grew past `tolerance`);
    /// None: shown to the end (and in files written before the window had an end).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trusted_until_s: Option<f64>,
    /// Mean absolute error a trusted estimate kept to, per time bin, fresh and other patients.
    pub tolerance: f64,
    /// Longest episode time measured, s.
    pub measured_s: f64,
    /// Mean absolute error over every step of every test patient.
    #[serde(deserialize_with = "nan_if_null")]
    pub mae: f64,
    /// The same over the fresh patients.
    #[serde(deserialize_with = "nan_if_null")]
    pub mae_fresh: f64,
    /// The same over the steps it is shown at.
    #[serde(deserialize_with = "nan_if_null")]
    pub mae_trusted: f64,
    /// R^2 per channel (NaN where the truth did not vary).
    #[serde(deserialize_with = "nans_if_null")]
    pub r_squared: Vec<f64>,
    /// Test patients (every other one fresh) and their seed.
    pub patients: usize,
    pub seed: u64,
    /// How the test patients were stimulated (a profile's summary, None: continuously).
    pub delivery: Option<String>,
    pub bins: Vec<Bin>,
    /// The known-start head's calibration on the fresh test patients, their start (0) given:
    /// what an episode of a patient rested at its start is shown. None: no such head.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rested: Option<Box<Calibration>>,
    /// The same on the fresh test patients' later episodes, each started from the estimate
    /// the last one ended on, recovered over the rest: what a later episode of a session is
    /// shown. (Files written before 2026-12-24: on the other test patients' first episodes,
    /// their start given off by [`CARRIED_START_ERROR`].)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub carried: Option<Box<Calibration>>,
    /// What whole sessions showed (`fatigue-probe --sessions`): the windows above at work,
    /// starts carried from one episode to the next. None: not measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub in_sessions: Option<Box<InSessions>>,
}

impl Calibration {
    /// Scores `samples` (from [`collect`]): the general estimate on the first episodes, the
    /// known-start head on the fresh patients' first episodes (`rested`) and on their later
    /// ones (`carried`: each started from the last one's estimate, as in a session; the other
    /// patients' first episodes, their start given off by [`CARRIED_START_ERROR`], are for
    /// fitting only). None with none.
    pub fn measure(
        samples: &[Sample],
        tolerance: f64,
        patients: usize,
        seed: u64,
        delivery: Option<String>,
    ) -> Option<Self> {
        let first: Vec<Sample> = samples.iter().filter(|s| s.episode == 0).cloned().collect();
        let known_start = |keep: fn(&Sample) -> bool| {
            let group = from_start(samples, keep);
            Self::score(
                &group,
                tolerance,
                patients.div_ceil(2),
                seed,
                delivery.clone(),
            )
            .map(Box::new)
        };
        Some(Self {
            rested: known_start(|s| s.fresh),
            carried: known_start(|s| s.episode > 0),
            ..Self::score(&first, tolerance, patients, seed, delivery.clone())?
        })
    }

    /// Scores every sample alike, whatever its episode (no known-start groups); None with
    /// none.
    pub fn score(
        samples: &[Sample],
        tolerance: f64,
        patients: usize,
        seed: u64,
        delivery: Option<String>,
    ) -> Option<Self> {
        if samples.is_empty() {
            return None;
        }
        let bins = bins(samples);
        let window = trusted_window(&bins, tolerance);
        let (trusted_after_s, trusted_until_s) = (window.map(|w| w.0), window.and_then(|w| w.1));
        let shown = |t: f64| window.is_some_and(|(a, u)| t >= a && u.is_none_or(|u| t < u));
        let all: Vec<&Sample> = samples.iter().collect();
        let fresh: Vec<&Sample> = samples.iter().filter(|s| s.fresh).collect();
        let trusted: Vec<&Sample> = samples.iter().filter(|s| shown(s.time_s)).collect();
        Some(Self {
            trusted_after_s,
            trusted_until_s,
            tolerance,
            measured_s: samples.iter().map(|s| s.time_s).fold(0.0, f64::max),
            mae: mean_abs_error(&all),
            mae_fresh: mean_abs_error(&fresh),
            mae_trusted: mean_abs_error(&trusted),
            r_squared: r_squared(samples),
            patients,
            seed,
            delivery,
            bins,
            rested: None,
            carried: None,
            in_sessions: None,
        })
    }

    /// Whether the estimate may be shown `elapsed_s` into an episode.
    pub fn trusted(&self, elapsed_s: f64) -> bool {
        self.trusted_after_s.is_some_and(|t| elapsed_s >= t)
            && self.trusted_until_s.is_none_or(|u| elapsed_s < u)
    }

    /// The policy directory's calibration; None where it has none.
    pub fn load(dir: &Path) -> Result<Option<Self>, PolicyError> {
        let path = dir.join(CALIBRATION_FILE);
        match std::fs::read_to_string(&path) {
            Ok(text) => serde_json::from_str(&text)
                .map(Some)
                .map_err(|e| PolicyError::Manifest {
                    path,
                    message: e.to_string(),
                }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(source) => Err(PolicyError::Io { path, source }),
        }
    }

    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        let path = dir.join(CALIBRATION_FILE);
        let text = serde_json::to_string_pretty(self).expect("calibration serializes");
        std::fs::write(&path, text + "\n").map_err(|source| PolicyError::Io { path, source })
    }
}
