//! StimLoop: learning FES control of the elbow, in simulation and on a RehaStim 1.
//!
//! `model` is the neuromuscular simulator, `task` the targets, episodes and metrics, `control` the
//! controllers, `limb` the seam between simulated and real patients.
pub mod bench;
pub mod closed_loop;
pub mod control;
pub mod hw;
pub mod input;
pub mod model;
pub mod profile;
pub mod report;
pub mod safety;
/// The app's work that is not drawing: background training, connection checks, profile files.
pub mod services;
pub mod session;
pub mod task;
pub mod ui;
pub mod units;
