//! StimLoop: learning FES control of the elbow, in simulation and on a RehaStim 1.
//!
//! `units` is the vocabulary, `model` the neuromuscular simulator, `profile` the patients'
//! profiles, `safety` the gate, `task` the targets, step records and metrics, `closed_loop` the
//! one loop (the rig seam between simulated and real patients, and the one step), `control` the
//! controllers, `hw` the stimulator and sensor, `session` sessions, their recordings and review.
pub mod adapt;
pub mod bench;
pub mod closed_loop;
pub mod control;
pub mod hw;
pub mod input;
pub mod model;
/// Writing files a user keeps atomically (the counterpart of `input`).
pub mod output;
pub mod pdf;
pub mod profile;
pub mod report;
pub mod safety;
/// The app's work that is not drawing: background training, connection checks, profile files.
pub mod services;
pub mod session;
pub mod task;
pub mod twin;
pub mod ui;
pub mod units;
