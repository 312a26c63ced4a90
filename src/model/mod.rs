//! The neuromuscular simulator: pure, deterministic, no I/O.
pub mod arm;
pub mod condition;
pub mod curves;
pub mod cycling;
pub mod fatigue;
pub mod geometry;
pub mod muscle;
pub mod patient;
pub mod patient_spec;
pub mod population;
pub mod recruitment;
pub mod spline;
