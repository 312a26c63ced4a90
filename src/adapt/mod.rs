//! Measuring adaptation: `bench` runs the same sessions frozen, fine-tuned and with the PID on
//! simulated patients of a population (`model::population`), `stats` pairs them; `headroom`
//! measures how much learning on each patient's own parameters could gain at most; `personalise`
//! pits pre-training around each patient's twin against population pre-training.

pub mod bench;
pub mod headroom;
pub mod personalise;
pub mod stats;
