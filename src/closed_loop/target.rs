//! What a controller is asked to follow at a step: the target now and a short preview of the
//! coming steps. An episode's trajectory is known before it starts (a built-in task or a
//! trajectory file), so a controller can start moving before a step or a ramp arrives instead
//! of only reacting to the error it leaves.

use super::episode::target_of_step;
use crate::task::trajectory::Trajectory;
use crate::units::CONTROL_PERIOD_S;

/// How many steps ahead each preview point lies (0.3, 0.6, 1.0 and 1.5 s). A policy sees the
/// first [`SHORT_PREVIEW_POINTS`] or, with a long preview, all of them.
pub const PREVIEW_STEPS: [usize; 4] = [3, 6, 10, 15];

/// How many of [`PREVIEW_STEPS`] a policy sees without a long preview (0.3 and 0.6 s ahead).
pub const SHORT_PREVIEW_POINTS: usize = 2;

/// Control steps per second (10, exactly): times of steps are counted as steps / this, so that
/// 3 steps are 0.3 s, not 3 x 0.1 = 0.30000000000000004.
const STEPS_PER_S: f64 = 1.0 / CONTROL_PERIOD_S;

/// How far ahead the preview reaches, s (1.5): the longest lead a controller can track.
pub const PREVIEW_REACH_S: f64 = PREVIEW_STEPS[PREVIEW_STEPS.len() - 1] as f64 / STEPS_PER_S;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// The target of this step, rad.
    pub now_rad: f64,
    /// The target [`PREVIEW_STEPS`] steps ahead, rad; the episode's last target where it ends
    /// sooner (nothing is planned after an episode).
    pub ahead_rad: [f64; PREVIEW_STEPS.len()],
}

impl Target {
    /// A target that stays where it is.
    pub fn hold(rad: f64) -> Self {
        Self {
            now_rad: rad,
            ahead_rad: [rad; PREVIEW_STEPS.len()],
        }
    }

    /// Step `k` of an episode of `steps` steps along `trajectory` (see [`target_of_step`]).
    pub fn along(trajectory: &Trajectory, k: usize, steps: usize) -> Self {
        let last = steps.max(1) - 1;
        Self {
            now_rad: target_of_step(trajectory, k),
            ahead_rad: PREVIEW_STEPS.map(|p| target_of_step(trajectory, (k + p).min(last))),
        }
    }

    /// Step `k` of a series of known targets (rad per step), as [`Target::along`] gives them
    /// for an episode of that length.
    pub fn of_series(targets_rad: &[f64], k: usize) -> Self {
        let at = |i: usize| targets_rad[i.min(targets_rad.len() - 1)];
        Self {
            now_rad: at(k),
            ahead_rad: PREVIEW_STEPS.map(|p| at(k + p)),
        }
    }

    /// How far ahead each preview point lies, s.
    pub fn preview_s() -> [f64; PREVIEW_STEPS.len()] {
        PREVIEW_STEPS.map(|p| p as f64 / STEPS_PER_S)
    }

    /// The target `lead_s` from now, rad: linear between now (0 s) and the preview points,
    /// exactly a point's target at its time. A lead beyond [`PREVIEW_REACH_S`] is read as the
    /// reach (nothing further is known), a negative one as now.
    pub fn at_lead(&self, lead_s: f64) -> f64 {
        let lead = lead_s.clamp(0.0, PREVIEW_REACH_S);
        let (mut t0, mut at_t0) = (0.0, self.now_rad);
        for (t1, at_t1) in Self::preview_s().into_iter().zip(self.ahead_rad) {
            if lead <= t1 {
                let f = (lead - t0) / (t1 - t0);
                // Weighted, not at_t0 + f (at_t1 - at_t0): exact at both ends.
                return (1.0 - f) * at_t0 + f * at_t1;
            }
            (t0, at_t0) = (t1, at_t1);
        }
        at_t0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_preview_of_a_trajectory_is_its_own_targets_ahead_and_stops_at_the_episodes_end() {
        let trajectory =
            Trajectory::from_degrees(&[(0.0, 10.0), (1.0, 10.0), (1.1, 60.0), (3.0, 20.0)]);
        let steps = 40;
        let series: Vec<f64> = (0..steps).map(|k| target_of_step(&trajectory, k)).collect();
        for k in 0..steps {
            let target = Target::along(&trajectory, k, steps);
            assert_eq!(target, Target::of_series(&series, k));
            for (ahead, p) in target.ahead_rad.iter().zip(PREVIEW_STEPS) {
                assert_eq!(*ahead, series[(k + p).min(steps - 1)]);
            }
        }
        assert_eq!(Target::hold(0.4).ahead_rad, [0.4; 4]);
    }

    #[test]
    fn the_target_at_a_lead_is_read_off_the_preview_linearly() {
        let target = Target {
            now_rad: 0.2,
            ahead_rad: [0.5, 1.1, 1.3, 0.4],
        };
        assert_eq!(Target::preview_s(), [0.3, 0.6, 1.0, 1.5]);
        assert_eq!(PREVIEW_REACH_S, 1.5);
        assert!(
            *crate::profile::PID_LEAD_S.end() <= PREVIEW_REACH_S,
            "what a profile allows is known"
        );
        assert_eq!(target.at_lead(0.0), 0.2);
        assert_eq!(target.at_lead(0.3), 0.5);
        assert_eq!(target.at_lead(0.6), 1.1);
        // Halfway between the two preview points.
        assert!((target.at_lead(0.45) - 0.8).abs() < 1e-12);
        // A third of the way to the first.
        assert!((target.at_lead(0.1) - 0.3).abs() < 1e-12);
        // Between the later points, and nothing known beyond the last, nor before now.
        assert!((target.at_lead(0.8) - 1.2).abs() < 1e-12);
        assert!((target.at_lead(1.25) - 0.85).abs() < 1e-12);
        assert_eq!(target.at_lead(2.0), 0.4);
        assert_eq!(target.at_lead(-0.1), 0.2);
        assert!((Target::hold(0.4).at_lead(0.2) - 0.4).abs() < 1e-15);
    }
}
