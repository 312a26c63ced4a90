//! The app's work that is not drawing: pre-training a controller, checking the connection, the
//! profiles folder and the recordings index. Each runs without egui (threads report through
//! channels and wake the UI through a callback it passes); nothing here imports `crate::ui`.
pub mod learner;
pub mod link_check;
pub mod profile_store;
pub mod recordings_index;
