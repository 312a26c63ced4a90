//! The numbers the networks see, scaled to order one: a plant's sample (the state the GRU
//! predicts), its tracked value and targets.
//!
//! The arm: the elbow angle and velocity; the target is an angle. The bike: the crank angle as
//! its sine and cosine (it wraps: 359 deg is next to 0) and the cadence; the target is a cadence.

use crate::units::{Observation, RAD_S_PER_RPM, Tracking};

/// Elbow angle offset and scale (rad): 0..130 deg maps to about -1..1.
pub const ANGLE_CENTER: f64 = 1.1;
pub const ANGLE_SCALE: f64 = 1.1;
/// Elbow velocity scale, rad/s.
const VELOCITY_SCALE: f64 = 5.0;
/// Cadence offset and scale (rad/s): 20..50 rpm maps to -1..1.
const CADENCE_CENTER: f64 = 35.0 * RAD_S_PER_RPM;
const CADENCE_SCALE: f64 = 15.0 * RAD_S_PER_RPM;

/// Rate scale of the target, rad/s (or rad/s^2 of a cadence): ramps and sinusoids (up to about
/// 0.7 rad/s) stay in the linear part, a step saturates near 1.
pub const TARGET_RATE_SCALE: f64 = 0.5;

/// How one plant's samples and targets become network inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Features(Tracking);

impl Features {
    pub fn of(tracking: Tracking) -> Self {
        Self(tracking)
    }

    /// Numbers per sample: 2 (angle, velocity) for the arm, 3 (sine, cosine, cadence) for the
    /// bike.
    pub fn state_size(self) -> usize {
        match self.0 {
            Tracking::ElbowAngle => 2,
            Tracking::Cadence => 3,
        }
    }

    /// A sample (angle rad, velocity rad/s) as the state model sees it.
    pub fn state(self, angle_rad: f64, velocity_rad_s: f64) -> Vec<f32> {
        match self.0 {
            Tracking::ElbowAngle => vec![
                ((angle_rad - ANGLE_CENTER) / ANGLE_SCALE) as f32,
                (velocity_rad_s / VELOCITY_SCALE) as f32,
            ],
            Tracking::Cadence => vec![
                angle_rad.sin() as f32,
                angle_rad.cos() as f32,
                self.tracked_feature(velocity_rad_s) as f32,
            ],
        }
    }

    pub fn observation(self, o: &Observation) -> Vec<f32> {
        self.state(o.angle_rad, o.velocity_rad_s)
    }

    /// The tracked value of a sample, SI: the angle (rad) or the cadence (rad/s).
    pub fn tracked(self, angle_rad: f64, velocity_rad_s: f64) -> f64 {
        match self.0 {
            Tracking::ElbowAngle => angle_rad,
            Tracking::Cadence => velocity_rad_s,
        }
    }

    /// Offset and scale of the tracked value (and of targets): feature = (x - offset) / scale.
    pub fn tracked_scale(self) -> (f64, f64) {
        match self.0 {
            Tracking::ElbowAngle => (ANGLE_CENTER, ANGLE_SCALE),
            Tracking::Cadence => (CADENCE_CENTER, CADENCE_SCALE),
        }
    }

    fn tracked_feature(self, x: f64) -> f64 {
        let (center, scale) = self.tracked_scale();
        (x - center) / scale
    }

    /// A target (SI) as network input.
    pub fn target(self, target: f64) -> f32 {
        self.tracked_feature(target) as f32
    }

    /// A target ahead as network input: its offset from the current target, on the target's
    /// scale.
    pub fn target_ahead(self, ahead: f64, now: f64) -> f32 {
        ((ahead - now) / self.tracked_scale().1) as f32
    }
}

/// Stimulation (0..1) as network input: centred.
pub fn action(stimulation: f64) -> f32 {
    (2.0 * stimulation - 1.0) as f32
}

/// The target's rate of change over the last step (per second) as network input, -1..1.
pub fn target_rate(rate: f64) -> f32 {
    (rate / TARGET_RATE_SCALE).tanh() as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_arms_features_are_as_before_and_the_bikes_wrap_the_crank() {
        let arm = Features::of(Tracking::ElbowAngle);
        assert_eq!(arm.state(1.1, 5.0), vec![0.0, 1.0]);
        assert_eq!(arm.target(2.2), 1.0);
        let bike = Features::of(Tracking::Cadence);
        let near_zero = bike.state(0.01, 35.0 * RAD_S_PER_RPM);
        let near_full_turn = bike.state(std::f64::consts::TAU - 0.01, 35.0 * RAD_S_PER_RPM);
        assert!((near_zero[1] - near_full_turn[1]).abs() < 1e-6);
        assert!((near_zero[0] + near_full_turn[0]).abs() < 1e-6);
        assert_eq!(near_zero[2], 0.0);
        assert!((bike.target(50.0 * RAD_S_PER_RPM) - 1.0).abs() < 1e-6);
        assert_eq!(bike.tracked(1.0, 2.0), 2.0);
        assert_eq!(arm.tracked(1.0, 2.0), 1.0);
    }
}
