//! The app's work that is not drawing: pre-training a controller, checking the connection, and
//! the profiles folder. Each runs without egui (threads report through channels and wake the UI
//! through a callback it passes); nothing here imports `crate::ui`.
pub mod learner;
pub mod link_check;
pub mod profile_store;
