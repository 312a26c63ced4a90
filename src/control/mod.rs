//! Controllers (observation + target -> output per channel, the [`Controller`] of
//! `closed_loop`): the PID baseline and the learning controller.
//!
//! [`Controller`]: crate::closed_loop::Controller
pub mod pid;
pub mod rl;
