//! The numbers the networks see, scaled to order one.

use crate::units::Observation;

/// Elbow angle offset and scale (rad): 0..130 deg maps to about -1..1.
pub const ANGLE_CENTER: f64 = 1.1;
pub const ANGLE_SCALE: f64 = 1.1;
/// Elbow velocity scale, rad/s.
const VELOCITY_SCALE: f64 = 5.0;

pub fn angle(rad: f64) -> f32 {
    ((rad - ANGLE_CENTER) / ANGLE_SCALE) as f32
}

pub fn angle_from(feature: f64) -> f64 {
    feature * ANGLE_SCALE + ANGLE_CENTER
}

pub fn velocity(rad_s: f64) -> f32 {
    (rad_s / VELOCITY_SCALE) as f32
}

/// Observable state as the state model sees it.
pub fn observation(o: &Observation) -> [f32; 2] {
    [angle(o.angle_rad), velocity(o.velocity_rad_s)]
}

/// Stimulation (0..1) as network input: centred.
pub fn action(stimulation: f64) -> f32 {
    (2.0 * stimulation - 1.0) as f32
}

/// Rate scale of the target, rad/s: ramps and sinusoids (up to about 0.7 rad/s) stay in the
/// linear part, a step saturates near 1.
pub const TARGET_RATE_SCALE: f64 = 0.5;

/// The target's rate of change over the last step (rad/s) as network input, -1..1.
pub fn target_rate(rad_s: f64) -> f32 {
    (rad_s / TARGET_RATE_SCALE).tanh() as f32
}

/// A target ahead as network input: its offset from the current target, on the angle's scale.
pub fn target_ahead(ahead_rad: f64, now_rad: f64) -> f32 {
    ((ahead_rad - now_rad) / ANGLE_SCALE) as f32
}
