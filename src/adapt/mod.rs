//! Measuring adaptation: `bench` runs the same sessions frozen, fine-tuned and with the PID on
//! simulated patients of a population (`model::population`), `stats` pairs them.

pub mod bench;
pub mod stats;
