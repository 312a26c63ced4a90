//! Sessions: the one loop of the design, run against a simulated or a real patient.
//!
//! `rig` is what the loop drives (a limb behind the safety gate's pulses), `events` what it
//! publishes (to the recorder, the GUI and the learner), `runner` the loop and its clock.
//! `recorder` writes the events to an MCAP file (layout in `format`), `review` reads one back
//! and recovers a file cut off by a crash.
pub mod calibration;
pub mod clock;
pub mod controller;
pub mod events;
pub mod format;
pub mod hardware;
pub mod recorder;
pub mod review;
pub mod runner;
pub mod timing;
