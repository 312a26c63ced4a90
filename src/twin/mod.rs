//! A patient's twin: the simulated patient fitted to what was recorded of them, by replaying the
//! recorded pulses through the simulator (`replay`) and searching for the patient whose angles
//! come nearest the recorded ones (`fit`, with the optimisers of `search`). The twin is a
//! simulated-patient TOML file, as `--patient` takes everywhere. Recordings become replays in `session::review::twin` (`stimloop twin`), a
//! session's episodes in `session::fine_tune` (the learner judges its candidates on the twin).

pub mod fit;
pub mod replay;
mod search;

pub use fit::{FitData, FittedParameter, TwinFit, fit, population_mean};
pub use replay::{Replay, ReplayEpisode, ReplayError, ReplayStep};
