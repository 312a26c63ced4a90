//! Controllers (observation + target -> output per channel, the [`Controller`] of
//! `closed_loop`): the PID baselines (the arm's, and cycling's with a pattern by crank angle)
//! and the learning controller.
//!
//! [`Controller`]: crate::closed_loop::Controller
pub mod oracle;
pub mod pattern;
pub mod pid;
pub mod rl;

use crate::closed_loop::Controller;
use crate::units::{PidGains, Plant};

/// The plant's PID baseline with `gains`: the arm's PID on its channels, or cycling's PID with
/// de Sousa's pattern by crank angle.
pub fn baseline(plant: Plant, gains: PidGains) -> Box<dyn Controller + Send> {
    match plant {
        Plant::Cycling => Box::new(pattern::PatternPid::new(gains)),
        arm => Box::new(pid::Pid::new(gains, arm.channels().len())),
    }
}
