//! What a plant's controller makes follow its target, and its units.

use serde::{Deserialize, Serialize};

use super::MuscleGroup;

/// The quantity a plant's controller tracks. The loop's sample is the joint the sensor reads
/// (the elbow, or the crank: angle forward from top dead centre of the right pedal, and its
/// rate); its target is an angle for the arm and the crank's rate for cycling, in SI (rad or
/// rad/s) inside the loop and in degrees (deg or deg/s) in its step records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Tracking {
    /// The elbow angle, shown in deg.
    ElbowAngle,
    /// The crank's rate, shown in rpm.
    Cadence,
}

impl Tracking {
    /// Tracking of the plant these channels belong to (leg muscles pedal, arm muscles hold an
    /// angle; no plant mixes them).
    pub fn of_channels(channels: &[MuscleGroup]) -> Self {
        if channels.iter().any(|g| MuscleGroup::LEGS.contains(g)) {
            Tracking::Cadence
        } else {
            Tracking::ElbowAngle
        }
    }

    /// Unit of the tracked quantity as shown.
    pub fn unit(self) -> &'static str {
        match self {
            Tracking::ElbowAngle => "deg",
            Tracking::Cadence => "rpm",
        }
    }

    /// What is tracked, in words (plot legends, the Run page).
    pub fn quantity(self) -> &'static str {
        match self {
            Tracking::ElbowAngle => "elbow angle",
            Tracking::Cadence => "cadence",
        }
    }

    /// The tracked quantity's plot axis: "elbow, deg" or "cadence, rpm".
    pub fn axis(self) -> &'static str {
        match self {
            Tracking::ElbowAngle => "elbow, deg",
            Tracking::Cadence => "cadence, rpm",
        }
    }

    /// The range a plot of the tracked quantity always shows (the arm's joint range, the
    /// cadences a session allows by default), as shown.
    pub fn plot_range(self) -> (f64, f64) {
        match self {
            Tracking::ElbowAngle => (0.0, 120.0),
            Tracking::Cadence => (0.0, 60.0),
        }
    }

    /// The tracked quantity of a sample, as shown (deg or rpm), from its angle (deg) and rate
    /// (deg/s).
    pub fn shown(self, angle_deg: f64, velocity_deg_s: f64) -> f64 {
        match self {
            Tracking::ElbowAngle => angle_deg,
            Tracking::Cadence => velocity_deg_s / DEG_S_PER_RPM,
        }
    }

    /// A value as shown (deg or rpm) in SI, as the loop's targets are (rad or rad/s).
    pub fn to_si(self, shown: f64) -> f64 {
        match self {
            Tracking::ElbowAngle => shown.to_radians(),
            Tracking::Cadence => shown * RAD_S_PER_RPM,
        }
    }

    /// A loop value in SI (rad or rad/s) as shown (deg or rpm).
    pub fn from_si(self, si: f64) -> f64 {
        match self {
            Tracking::ElbowAngle => si.to_degrees(),
            Tracking::Cadence => si / RAD_S_PER_RPM,
        }
    }

    /// A target as recorded (deg, or deg/s of the crank) as shown (deg or rpm).
    pub fn shown_target(self, target_deg: f64) -> f64 {
        match self {
            Tracking::ElbowAngle => target_deg,
            Tracking::Cadence => target_deg / DEG_S_PER_RPM,
        }
    }
}

/// One revolution per minute of the crank, deg/s.
pub const DEG_S_PER_RPM: f64 = 6.0;

/// One revolution per minute of the crank, rad/s.
pub const RAD_S_PER_RPM: f64 = std::f64::consts::TAU / 60.0;
