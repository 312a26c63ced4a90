//! Targets, episodes, rewards and metrics.
pub mod builtin;
pub mod episode;
pub mod metrics;
pub mod open_loop;
pub mod trajectory;
