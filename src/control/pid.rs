//! PID baseline with anti-windup and output clamping.
//!
//! u = kp e + ki ∫e dt - kd dθ/dt, with e = target - angle. The derivative acts on the measured
//! velocity, not on the error, so a target step gives no derivative kick. Anti-windup by
//! conditional integration: the integral does not grow while the output is saturated in the
//! direction the error pushes. One channel: u clamped to 0..1. Two channels (biceps, triceps):
//! u clamped to -1..1, positive drives the biceps channel, negative the triceps channel.

use serde::{Deserialize, Serialize};

use crate::closed_loop::Controller;
use crate::units::Plant;
use crate::units::{CONTROL_PERIOD_S, Observation};

/// Gains of the PID, for angles in rad and time in s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// Proportional gain, stimulation per rad.
    pub kp: f64,
    /// Integral gain, stimulation per rad s.
    pub ki: f64,
    /// Derivative gain, stimulation per rad/s.
    pub kd: f64,
}

impl PidGains {
    /// Gains tuned on the simulator with `stimloop tune-pid` (docs/PID.md has the search and the
    /// scores): the best mean RMSE over random-target episodes on sampled patients.
    pub fn tuned(plant: Plant) -> Self {
        match plant {
            Plant::VerticalArm => Self {
                kp: 0.8,
                ki: 2.4,
                kd: 0.1,
            },
            Plant::HorizontalArm => Self {
                kp: 0.6,
                ki: 1.2,
                kd: 0.1,
            },
        }
    }
}

#[derive(Debug, Clone)]
pub struct Pid {
    gains: PidGains,
    antagonist: bool,
    integral: f64,
}

impl Pid {
    /// A PID for one channel (`channels == 1`) or a biceps/triceps pair (`channels == 2`).
    pub fn new(gains: PidGains, channels: usize) -> Self {
        assert!(
            channels == 1 || channels == 2,
            "PID drives one or two channels"
        );
        Self {
            gains,
            antagonist: channels == 2,
            integral: 0.0,
        }
    }

    pub fn gains(&self) -> PidGains {
        self.gains
    }
}

impl Controller for Pid {
    fn name(&self) -> &str {
        "pid"
    }

    fn reset(&mut self) {
        self.integral = 0.0;
    }

    fn act(&mut self, observation: &Observation, target_rad: f64) -> Vec<f64> {
        let g = &self.gains;
        let (lo, hi) = if self.antagonist {
            (-1.0, 1.0)
        } else {
            (0.0, 1.0)
        };
        let error = target_rad - observation.angle_rad;
        let without_integral = g.kp * error - g.kd * observation.velocity_rad_s;
        let trial = without_integral + g.ki * (self.integral + error * CONTROL_PERIOD_S);
        let winding_up = (trial > hi && error > 0.0) || (trial < lo && error < 0.0);
        if !winding_up {
            self.integral += error * CONTROL_PERIOD_S;
        }
        let u = (without_integral + g.ki * self.integral).clamp(lo, hi);
        if self.antagonist {
            vec![u.max(0.0), (-u).max(0.0)]
        } else {
            vec![u]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(angle: f64, velocity: f64) -> Observation {
        Observation {
            time_s: 0.0,
            angle_rad: angle,
            velocity_rad_s: velocity,
        }
    }

    #[test]
    fn proportional_and_derivative_terms() {
        let mut pid = Pid::new(
            PidGains {
                kp: 1.0,
                ki: 0.0,
                kd: 0.1,
            },
            1,
        );
        assert_eq!(pid.act(&obs(0.0, 0.0), 0.3), vec![0.3]);
        let u = pid.act(&obs(0.0, 1.0), 0.3)[0];
        assert!((u - 0.2).abs() < 1e-12);
        assert_eq!(pid.act(&obs(1.0, 0.0), 0.3), vec![0.0], "clamped at 0");
    }

    #[test]
    fn integral_does_not_wind_up_while_saturated() {
        let mut pid = Pid::new(
            PidGains {
                kp: 2.0,
                ki: 1.0,
                kd: 0.0,
            },
            1,
        );
        for _ in 0..1000 {
            assert_eq!(pid.act(&obs(0.0, 0.0), 1.0), vec![1.0]);
        }
        // Once the angle passes the target the output drops at once instead of unwinding for ages.
        let u = pid.act(&obs(1.2, 0.0), 1.0)[0];
        assert!(u < 0.5, "{u}");
    }

    #[test]
    fn antagonist_pair_splits_the_sign() {
        let mut pid = Pid::new(
            PidGains {
                kp: 1.0,
                ki: 0.0,
                kd: 0.0,
            },
            2,
        );
        assert_eq!(pid.act(&obs(0.0, 0.0), 0.4), vec![0.4, 0.0]);
        assert_eq!(pid.act(&obs(0.9, 0.0), 0.4), vec![0.0, 0.5]);
        assert_eq!(pid.act(&obs(0.0, 0.0), 3.0), vec![1.0, 0.0]);
    }

    #[test]
    fn reset_clears_the_integral() {
        let mut pid = Pid::new(
            PidGains {
                kp: 0.0,
                ki: 1.0,
                kd: 0.0,
            },
            1,
        );
        pid.act(&obs(0.0, 0.0), 0.5);
        pid.reset();
        assert_eq!(pid.act(&obs(0.5, 0.0), 0.5), vec![0.0]);
    }
}
