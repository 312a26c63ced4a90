//! PID baseline with anti-windup and output clamping.
//!
//! u = kp e + ki ∫e dt - kd dθ/dt, with e = target(t + lead) - angle: the target `lead_s` ahead,
//! read off the preview every controller is given ([`Target::at_lead`]; lead 0, the default, is
//! the target now), so the PID starts moving before a step or a ramp arrives. The integral
//! integrates that same error. On a held target it is the error now, so the integral still puts
//! the arm on the target; on a ramp the integral sets the lag, and integrating the error now
//! would settle the arm as far behind the target as with no lead at all. It is also what the PID
//! tracking the target shifted ahead (measured by hand, docs/RL.md) did. The derivative acts on
//! the measured velocity, not on the error, so a target step gives no derivative kick.
//!
//! Anti-windup by conditional integration: the integral does not grow while the output is
//! saturated in the direction the error pushes, either at the PID's own clamp or at the gate:
//! when the gate sent less than asked (the profile's cap, the rise limit) by more than the
//! table's rounding, the PID is told ([`Controller::delivered`]) and stops integrating upward,
//! and likewise downward. One channel: u clamped to 0..1. Two channels (biceps, triceps): u
//! clamped to -1..1, positive drives the biceps channel, negative the triceps channel.

use crate::closed_loop::{Controller, Target};
use crate::units::{CONTROL_PERIOD_S, LEVELS, Observation, PidGains};

/// How far what was sent may differ from what was asked before the PID counts it as held back:
/// half a level (the table's rounding), and a little more for floating point.
const ROUNDING: f64 = 0.5 / LEVELS as f64 + 1e-9;

#[derive(Debug, Clone)]
pub struct Pid {
    gains: PidGains,
    antagonist: bool,
    integral: f64,
    /// The last output asked for (signed: biceps positive).
    asked: f64,
    /// Whether the gate held the last output back: +1 below what was asked, -1 above, 0 not.
    held_back: i8,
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
            asked: 0.0,
            held_back: 0,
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
        self.asked = 0.0;
        self.held_back = 0;
    }

    fn delivered(&mut self, stimulation: &[f64]) {
        let sent = match stimulation {
            [biceps, triceps] if self.antagonist => biceps - triceps,
            [u, ..] => *u,
            [] => return,
        };
        self.held_back = if sent < self.asked - ROUNDING {
            1
        } else if sent > self.asked + ROUNDING {
            -1
        } else {
            0
        };
    }

    fn act(&mut self, observation: &Observation, target: &Target) -> Vec<f64> {
        let g = &self.gains;
        let (lo, hi) = if self.antagonist {
            (-1.0, 1.0)
        } else {
            (0.0, 1.0)
        };
        let error = target.at_lead(g.lead_s) - observation.angle_rad;
        let without_integral = g.kp * error - g.kd * observation.velocity_rad_s;
        let trial = without_integral + g.ki * (self.integral + error * CONTROL_PERIOD_S);
        let winding_up = ((trial > hi || self.held_back > 0) && error > 0.0)
            || ((trial < lo || self.held_back < 0) && error < 0.0);
        if !winding_up {
            self.integral += error * CONTROL_PERIOD_S;
        }
        let u = (without_integral + g.ki * self.integral).clamp(lo, hi);
        self.asked = u;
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
                lead_s: 0.0,
            },
            1,
        );
        assert_eq!(pid.act(&obs(0.0, 0.0), &Target::hold(0.3)), vec![0.3]);
        let u = pid.act(&obs(0.0, 1.0), &Target::hold(0.3))[0];
        assert!((u - 0.2).abs() < 1e-12);
        assert_eq!(
            pid.act(&obs(1.0, 0.0), &Target::hold(0.3)),
            vec![0.0],
            "clamped at 0"
        );
    }

    #[test]
    fn integral_does_not_wind_up_while_saturated() {
        let mut pid = Pid::new(
            PidGains {
                kp: 2.0,
                ki: 1.0,
                kd: 0.0,
                lead_s: 0.0,
            },
            1,
        );
        for _ in 0..1000 {
            assert_eq!(pid.act(&obs(0.0, 0.0), &Target::hold(1.0)), vec![1.0]);
        }
        // Once the angle passes the target the output drops at once instead of unwinding for ages.
        let u = pid.act(&obs(1.2, 0.0), &Target::hold(1.0))[0];
        assert!(u < 0.5, "{u}");
    }

    #[test]
    fn integral_does_not_wind_up_while_the_gate_holds_the_output_back() {
        let gains = PidGains {
            kp: 0.5,
            ki: 1.0,
            kd: 0.0,
            lead_s: 0.0,
        };
        let (mut told, mut blind) = (Pid::new(gains, 1), Pid::new(gains, 1));
        for _ in 0..300 {
            // The profile caps at 0.5 while the PID asks for more: 30 s below the target.
            let asked = told.act(&obs(0.0, 0.0), &Target::hold(0.6))[0];
            told.delivered(&[asked.min(0.5)]);
            blind.act(&obs(0.0, 0.0), &Target::hold(0.6));
        }
        // Past the target the told PID lets go at once; the blind one, wound up against its own
        // clamp, still asks for more than the cap and keeps pushing the arm past the target.
        let (t, b) = (
            told.act(&obs(0.7, 0.0), &Target::hold(0.6))[0],
            blind.act(&obs(0.7, 0.0), &Target::hold(0.6))[0],
        );
        assert!(t < 0.25 && b > 0.5, "told {t}, blind {b}");
        // The table's rounding alone does not count as held back.
        let mut rounded = Pid::new(gains, 1);
        let asked = rounded.act(&obs(0.0, 0.0), &Target::hold(0.1))[0];
        rounded.delivered(&[asked - 0.02]);
        assert_eq!(rounded.held_back, 0);
    }

    #[test]
    fn antagonist_pair_splits_the_sign() {
        let mut pid = Pid::new(
            PidGains {
                kp: 1.0,
                ki: 0.0,
                kd: 0.0,
                lead_s: 0.0,
            },
            2,
        );
        assert_eq!(pid.act(&obs(0.0, 0.0), &Target::hold(0.4)), vec![0.4, 0.0]);
        assert_eq!(pid.act(&obs(0.9, 0.0), &Target::hold(0.4)), vec![0.0, 0.5]);
        assert_eq!(pid.act(&obs(0.0, 0.0), &Target::hold(3.0)), vec![1.0, 0.0]);
    }

    #[test]
    fn with_a_lead_the_pid_pushes_before_a_step_arrives() {
        let gains = PidGains {
            kp: 1.0,
            ki: 0.0,
            kd: 0.0,
            lead_s: 0.0,
        };
        // At rest on the target now; the step to 0.8 rad is 0.3 s away (the first preview
        // point has it).
        let coming = Target::of_series(&[0.2, 0.2, 0.2, 0.8, 0.8, 0.8, 0.8], 0);
        assert_eq!(coming.now_rad, 0.2);
        assert_eq!(coming.ahead_rad, [0.8; 4]);
        let mut blind = Pid::new(gains, 1);
        assert_eq!(
            blind.act(&obs(0.2, 0.0), &coming),
            vec![0.0],
            "no lead: waits"
        );
        let mut leading = Pid::new(
            PidGains {
                lead_s: 0.2,
                ..gains
            },
            1,
        );
        // Two thirds of the way to the first preview point: two thirds of the step, 0.4 rad.
        let u = leading.act(&obs(0.2, 0.0), &coming)[0];
        assert!((u - 0.4).abs() < 1e-12, "{u}");
        // With the step further off than the lead reaches, no push yet: 0.5 s away, a lead of
        // 0.2 s reads two thirds of the way to 0.3 s ahead, still before the step.
        let further = Target::of_series(&[0.2, 0.2, 0.2, 0.2, 0.2, 0.8, 0.8], 0);
        assert_eq!(leading.act(&obs(0.2, 0.0), &further), vec![0.0]);
    }

    #[test]
    fn reset_clears_the_integral() {
        let mut pid = Pid::new(
            PidGains {
                kp: 0.0,
                ki: 1.0,
                kd: 0.0,
                lead_s: 0.0,
            },
            1,
        );
        pid.act(&obs(0.0, 0.0), &Target::hold(0.5));
        pid.reset();
        assert_eq!(pid.act(&obs(0.5, 0.0), &Target::hold(0.5)), vec![0.0]);
    }
}
