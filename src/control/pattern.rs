//! The cycling baseline: one PID on the cadence error sets a stimulation intensity, and de
//! Sousa's hand-made pattern by crank angle ([`in_de_sousa_window`]) decides which muscles get
//! it. What the learning controller must find by itself, the pattern gives this one.
//!
//! u = kp e + ki ∫e dt - kd dω/dt, with e = target cadence (`lead_s` ahead, [`Target::at_lead`])
//! minus the crank's rate, rad/s; the derivative acts on the measured rate (its change over the
//! last period), not on the error, so a target step gives no kick. u is clamped to 0..1.
//!
//! The windows are looked up where the crank will be in the middle of the coming period (the
//! angle now plus the rate times half a period): at 45 rpm the crank turns 27 deg in a period,
//! a third of a window, so judging by the angle at the period's start would stimulate late.
//!
//! Anti-windup as the arm's PID: the integral stops growing while u is at its clamp, or while the
//! gate sent the active muscles less than asked (cap, rise limit) by more than the table's
//! rounding ([`Controller::delivered`]), and likewise downward.

use crate::closed_loop::{Controller, Target};
use crate::model::cycling::{STIMULATED_COUNT, in_de_sousa_window};
use crate::units::{CONTROL_PERIOD_S, LEVELS, Observation, PidGains};

/// How far what was sent may differ from what was asked before the PID counts it as held back:
/// half a level (the table's rounding), and a little more for floating point.
const ROUNDING: f64 = 0.5 / LEVELS as f64 + 1e-9;

#[derive(Debug, Clone)]
pub struct PatternPid {
    gains: PidGains,
    integral: f64,
    /// The crank's rate at the previous step, rad/s (None at the start).
    previous_rate: Option<f64>,
    /// What was asked per channel at the last step.
    asked: [f64; STIMULATED_COUNT],
    /// Whether the gate held the active channels back: +1 below what was asked, -1 above, 0 not.
    held_back: i8,
}

impl PatternPid {
    pub fn new(gains: PidGains) -> Self {
        Self {
            gains,
            integral: 0.0,
            previous_rate: None,
            asked: [0.0; STIMULATED_COUNT],
            held_back: 0,
        }
    }

    pub fn gains(&self) -> PidGains {
        self.gains
    }

    /// The intensity `u` on the muscles whose window the crank is in at `crank_rad` (his angle).
    pub fn pattern(crank_rad: f64, u: f64) -> [f64; STIMULATED_COUNT] {
        std::array::from_fn(|c| {
            if in_de_sousa_window(c, crank_rad) {
                u
            } else {
                0.0
            }
        })
    }
}

impl Controller for PatternPid {
    fn name(&self) -> &str {
        "pid"
    }

    fn reset(&mut self) {
        *self = Self::new(self.gains);
    }

    fn delivered(&mut self, stimulation: &[f64]) {
        let (mut below, mut above) = (false, false);
        for (sent, asked) in stimulation.iter().zip(&self.asked) {
            below |= *sent < asked - ROUNDING;
            above |= *sent > asked + ROUNDING;
        }
        self.held_back = if below {
            1
        } else if above {
            -1
        } else {
            0
        };
    }

    fn act(&mut self, observation: &Observation, target: &Target) -> Vec<f64> {
        let g = &self.gains;
        let rate = observation.velocity_rad_s;
        let acceleration = self
            .previous_rate
            .map_or(0.0, |v| (rate - v) / CONTROL_PERIOD_S);
        self.previous_rate = Some(rate);
        let error = target.at_lead(g.lead_s) - rate;
        let without_integral = g.kp * error - g.kd * acceleration;
        let trial = without_integral + g.ki * (self.integral + error * CONTROL_PERIOD_S);
        let winding_up = ((trial > 1.0 || self.held_back > 0) && error > 0.0)
            || ((trial < 0.0 || self.held_back < 0) && error < 0.0);
        if !winding_up {
            self.integral += error * CONTROL_PERIOD_S;
        }
        let u = (without_integral + g.ki * self.integral).clamp(0.0, 1.0);
        let mid_period = observation.angle_rad + rate * 0.5 * CONTROL_PERIOD_S;
        self.asked = Self::pattern(mid_period, u);
        self.asked.to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(crank_deg: f64, rpm: f64) -> Observation {
        Observation {
            time_s: 0.0,
            angle_rad: crank_deg.to_radians(),
            velocity_rad_s: rpm * crate::units::RAD_S_PER_RPM,
        }
    }

    const GAINS: PidGains = PidGains {
        kp: 0.2,
        ki: 0.0,
        kd: 0.0,
        lead_s: 0.0,
    };

    #[test]
    fn the_intensity_goes_to_the_muscles_whose_window_the_crank_is_in() {
        let mut pid = PatternPid::new(GAINS);
        let target = Target::hold(30.0 * crate::units::RAD_S_PER_RPM);
        // At rest at 50 deg only the right gluteus (30..100) works: not the right rectus
        // femoris (300..40) nor hamstrings (70..170), nor any left muscle (at 230 deg).
        let u = pid.act(&at(50.0, 0.0), &target);
        let expected = 0.2 * std::f64::consts::PI;
        assert_eq!(u.len(), 6);
        assert!((u[1] - expected).abs() < 1e-12, "{u:?}");
        assert!(
            u.iter().enumerate().all(|(c, v)| c == 1 || *v == 0.0),
            "{u:?}"
        );
        // At 0 deg the right rectus femoris works, and at 180 deg the left one does.
        let u = pid.act(&at(0.0, 0.0), &target);
        assert!(u[0] > 0.0 && u[3] == 0.0, "{u:?}");
        let u = pid.act(&at(180.0, 0.0), &target);
        assert!(u[3] > 0.0 && u[0] == 0.0, "{u:?}");
        // Faster than the target: nothing.
        let u = pid.act(&at(50.0, 40.0), &target);
        assert!(u.iter().all(|v| *v == 0.0), "{u:?}");
    }

    #[test]
    fn the_window_is_judged_where_the_crank_will_be_mid_period() {
        let mut pid = PatternPid::new(GAINS);
        let target = Target::hold(60.0 * crate::units::RAD_S_PER_RPM);
        // At 25 deg and 30 rpm (180 deg/s) the crank is at 34 deg mid-period: inside the
        // gluteus window that starts at 30.
        let u = pid.act(&at(25.0, 30.0), &target);
        assert!(u[1] > 0.0, "{u:?}");
        let u = pid.act(&at(25.0, 0.0), &target);
        assert_eq!(u[1], 0.0, "{u:?}");
    }

    #[test]
    fn the_integral_does_not_wind_up_while_the_gate_holds_the_output_back() {
        let gains = PidGains {
            kp: 0.0,
            ki: 1.0,
            ..GAINS
        };
        let target = Target::hold(5.0);
        let mut held = PatternPid::new(gains);
        let mut free = PatternPid::new(gains);
        for _ in 0..5 {
            held.act(&at(50.0, 0.0), &target);
            held.delivered(&[0.0; 6]);
            free.act(&at(50.0, 0.0), &target);
            free.delivered(&free.asked.clone());
        }
        assert!(
            held.integral < free.integral,
            "{} {}",
            held.integral,
            free.integral
        );
        held.reset();
        assert_eq!(held.integral, 0.0);
    }
}
