//! Sessions: the one step of `closed_loop`, paced on the wall clock (or as fast as possible),
//! against a simulated or a real patient, with the clinician's commands.
//!
//! `runner` is the session thread (episodes and rests around the step), `clock` its ticker,
//! `events` what it publishes (to the recorder, the GUI and the learner), `controller` the PID or
//! the policy with its learner, `fine_tune` that learner (each candidate judged on the patient's
//! twin), `calibration` single test bursts and `calibration_record` the file that keeps them for
//! the twin. `recorder` writes the events to
//! an MCAP file (layout in `format`), `review` reads one back and recovers a file cut off by a
//! crash, or writes an anonymised copy for research. `naming` gives recordings names a person can
//! read; `notes` are the clinician's notes kept in a file beside a recording; `policy_version` which
//! version of the policy ran each episode. `view` folds the
//! events into plottable series (the app's Run and Review pages, the PDF report); `synthetic`
//! makes such events in one call, as fixtures. `fatigue_shown` runs whole simulated sessions to score
//! the fatigue estimate they show.
pub mod calibration;
pub mod calibration_record;
pub mod clock;
pub mod controller;
pub mod events;
pub mod fatigue_shown;
pub mod fine_tune;
pub mod format;
pub mod hardware;
pub mod naming;
pub mod notes;
pub mod policy_version;
pub mod recorder;
pub mod review;
pub mod runner;
pub mod synthetic;
pub mod timing;
pub mod view;
