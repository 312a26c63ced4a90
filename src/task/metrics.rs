//! Tracking metrics of a run (of the elbow angle in deg, or of the cadence in rpm: the `_deg`
//! fields then hold rpm, and the band is 2 rpm): one definition, used by the session summary, the app's Run and
//! Review pages, `stimloop review`, `stimloop eval` and the PNG report ([`Metrics::of_steps`]).
//!
//! Errors are taken once per control period: the angle reached at the end of a period (the sample
//! the next step starts from) against the target requested for it (the same error the reward
//! uses); n steps give n - 1 errors. Stimulation is what was sent (the level's fraction of the
//! table, level / 20, or the continuous value), not the controller's output.
//!
//! Overshoot: with a tolerance band of ±2 deg around the target, the error is "significant" on the
//! side it lies outside the band. An overshoot is an excursion to the side opposite to the last
//! significant error, with no target jump (a change of more than 2 deg between two steps) in
//! between: the angle approached the target from one side and went past it by more than 2 deg.
//! Each excursion counts once; its magnitude is its peak distance beyond the target. After a jump
//! the first significant error only sets the side of approach.

use serde::{Deserialize, Serialize};

use super::episode::StepRecord;
use crate::units::Tracking;

/// Half-width of the band around the target inside which nothing counts as an overshoot, deg.
pub const OVERSHOOT_BAND_DEG: f64 = 2.0;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Control steps (errors are one fewer per episode).
    pub steps: usize,
    pub rmse_deg: f64,
    pub mae_deg: f64,
    pub rmse_first_half_deg: f64,
    pub rmse_second_half_deg: f64,
    pub overshoot_count: usize,
    /// Mean peak overshoot, deg (0 when there is none).
    pub overshoot_mean_deg: f64,
    pub overshoot_max_deg: f64,
    /// Mean stimulation sent over channels and steps, 0..1 of the table (effort: fatigue and
    /// discomfort).
    pub mean_stimulation: f64,
    /// Mean absolute change of the stimulation sent from one step to the next, 0..1 (chatter).
    pub mean_stimulation_change: f64,
}

fn rmse(errors: &[f64]) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt()
}

/// Peak magnitudes of the overshoots in a run (deg), from targets and angles in deg.
pub fn overshoots(targets_deg: &[f64], angles_deg: &[f64]) -> Vec<f64> {
    let mut found = Vec::new();
    let mut last_side: Option<bool> = None; // true: angle above target
    let mut excursion: Option<(bool, f64)> = None;
    let mut previous_target: Option<f64> = None;
    for (&target, &angle) in targets_deg.iter().zip(angles_deg) {
        if previous_target.is_some_and(|p| (target - p).abs() > OVERSHOOT_BAND_DEG) {
            if let Some((_, peak)) = excursion.take() {
                found.push(peak);
            }
            last_side = None;
        }
        previous_target = Some(target);
        let error = angle - target;
        if error.abs() <= OVERSHOOT_BAND_DEG {
            if let Some((_, peak)) = excursion.take() {
                found.push(peak);
            }
            continue;
        }
        let side = error > 0.0;
        match excursion {
            Some((s, peak)) if s == side => excursion = Some((s, peak.max(error.abs()))),
            Some((_, peak)) => {
                // Straight through to the other side: that is a new overshoot.
                found.push(peak);
                excursion = Some((side, error.abs()));
            }
            None if last_side.is_some_and(|s| s != side) => {
                excursion = Some((side, error.abs()));
            }
            None => {}
        }
        last_side = Some(side);
    }
    if let Some((_, peak)) = excursion {
        found.push(peak);
    }
    found
}

impl Metrics {
    /// Metrics of consecutive steps of one episode: the error of step k is the tracked value
    /// (angle or cadence) seen at step k + 1 against the target of step k; stimulation is what
    /// was sent.
    pub fn of_steps(steps: &[StepRecord], tracking: Tracking) -> Self {
        let n = steps.len().saturating_sub(1);
        let targets: Vec<f64> = steps[..n].iter().map(|s| s.target(tracking)).collect();
        let angles: Vec<f64> = steps.iter().skip(1).map(|s| s.tracked(tracking)).collect();
        let stimulation: Vec<Vec<f64>> = steps.iter().map(StepRecord::delivered).collect();
        Self {
            steps: steps.len(),
            ..Self::compute(&targets, &angles, &stimulation)
        }
    }

    /// Metrics over several episodes' steps together: each episode's errors as in
    /// [`Metrics::of_steps`] (no error spans two episodes), stimulation over all steps.
    pub fn of_episodes(episodes: &[&[StepRecord]], tracking: Tracking) -> Self {
        let (mut targets, mut angles, mut stimulation) = (Vec::new(), Vec::new(), Vec::new());
        for steps in episodes {
            let n = steps.len().saturating_sub(1);
            targets.extend(steps[..n].iter().map(|s| s.target(tracking)));
            angles.extend(steps.iter().skip(1).map(|s| s.tracked(tracking)));
            stimulation.extend(steps.iter().map(StepRecord::delivered));
        }
        Self {
            steps: stimulation.len(),
            ..Self::compute(&targets, &angles, &stimulation)
        }
    }

    /// Metrics of a run from its targets and angles (deg), one pair per control period, and the
    /// stimulation applied in each period (one value per channel).
    pub fn compute(targets_deg: &[f64], angles_deg: &[f64], stimulation: &[Vec<f64>]) -> Self {
        assert_eq!(targets_deg.len(), angles_deg.len());
        let errors: Vec<f64> = angles_deg
            .iter()
            .zip(targets_deg)
            .map(|(a, t)| a - t)
            .collect();
        let n = errors.len();
        let half = n / 2;
        let peaks = overshoots(targets_deg, angles_deg);
        Self {
            steps: n,
            rmse_deg: rmse(&errors),
            mae_deg: if n == 0 {
                0.0
            } else {
                errors.iter().map(|e| e.abs()).sum::<f64>() / n as f64
            },
            rmse_first_half_deg: rmse(&errors[..half]),
            rmse_second_half_deg: rmse(&errors[half..]),
            overshoot_count: peaks.len(),
            overshoot_mean_deg: if peaks.is_empty() {
                0.0
            } else {
                peaks.iter().sum::<f64>() / peaks.len() as f64
            },
            overshoot_max_deg: peaks.iter().copied().fold(0.0, f64::max),
            mean_stimulation: mean(stimulation.iter().flatten().copied()),
            mean_stimulation_change: mean(
                stimulation
                    .windows(2)
                    .flat_map(|w| w[0].iter().zip(&w[1]).map(|(a, b)| (b - a).abs())),
            ),
        }
    }
}

impl Metrics {
    /// As JSON, the fields named in the tracked unit (`rmse_deg`, or `rmse_rpm` for cadence).
    pub fn to_json(&self, tracking: Tracking) -> serde_json::Value {
        let value = serde_json::to_value(self).expect("metrics serialize");
        match (tracking, value) {
            (Tracking::Cadence, serde_json::Value::Object(fields)) => serde_json::Value::Object(
                fields
                    .into_iter()
                    .map(|(k, v)| match k.strip_suffix("_deg") {
                        Some(stem) => (format!("{stem}_rpm"), v),
                        None => (k, v),
                    })
                    .collect(),
            ),
            (_, value) => value,
        }
    }
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_by_hand() {
        let m = Metrics::compute(
            &[10.0, 10.0, 10.0, 10.0],
            &[7.0, 11.0, 10.0, 14.0],
            &[vec![0.2], vec![0.4], vec![0.4], vec![0.0]],
        );
        assert!((m.mean_stimulation - 0.25).abs() < 1e-12);
        assert!((m.mean_stimulation_change - 0.2).abs() < 1e-12);
        assert!((m.rmse_deg - (26.0f64 / 4.0).sqrt()).abs() < 1e-12);
        assert!((m.mae_deg - 2.0).abs() < 1e-12);
        assert!((m.rmse_first_half_deg - 5.0f64.sqrt()).abs() < 1e-12);
        assert!((m.rmse_second_half_deg - 8.0f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn step_response_overshoot_counts_once() {
        // Approach from below, go 6 deg past, settle.
        let targets = [50.0; 8];
        let angles = [20.0, 40.0, 52.0, 56.0, 54.0, 51.0, 50.0, 50.0];
        assert_eq!(overshoots(&targets, &angles), vec![6.0]);
    }

    #[test]
    fn oscillation_counts_each_crossing() {
        let targets = [50.0; 7];
        let angles = [30.0, 55.0, 45.0, 54.0, 50.0, 50.0, 50.0];
        assert_eq!(overshoots(&targets, &angles), vec![5.0, 5.0, 4.0]);
    }

    #[test]
    fn target_jump_is_not_an_overshoot() {
        // Tracking 70 from above, then the target drops to 20: the angle is now above it, no overshoot.
        let targets = [70.0, 70.0, 20.0, 20.0, 20.0];
        let angles = [74.0, 73.0, 70.0, 40.0, 21.0];
        assert!(overshoots(&targets, &angles).is_empty());
        let m = Metrics::compute(&targets, &angles, &[]);
        assert_eq!(m.overshoot_count, 0);
        assert_eq!(m.overshoot_mean_deg, 0.0);
    }

    #[test]
    fn small_wiggles_inside_the_band_do_not_count() {
        let targets = [50.0; 6];
        let angles = [40.0, 49.0, 51.5, 48.5, 51.9, 50.0];
        assert!(overshoots(&targets, &angles).is_empty());
    }
}
