//! What a controller is asked to follow at a step: the target now and a short preview of the
//! coming steps. An episode's trajectory is known before it starts (a built-in task or a
//! trajectory file), so a controller can start moving before a step or a ramp arrives instead
//! of only reacting to the error it leaves.

use super::episode::target_of_step;
use crate::task::trajectory::Trajectory;
use crate::units::CONTROL_PERIOD_S;

/// How many steps ahead each preview point lies (0.3 s and 0.6 s).
pub const PREVIEW_STEPS: [usize; 2] = [3, 6];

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
        PREVIEW_STEPS.map(|p| p as f64 * CONTROL_PERIOD_S)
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
        assert_eq!(Target::hold(0.4).ahead_rad, [0.4; 2]);
    }
}
