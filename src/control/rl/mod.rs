//! The learning controller: a GRU learns a hidden muscle state by predicting the next elbow
//! angle and velocity; a Soft Actor-Critic agent acts on that hidden state, the observation and
//! the target; hindsight copies of every series speed learning.
pub mod agent;
pub mod config;
pub mod fatigue_estimate;
pub mod features;
pub mod replay;
pub mod residual;
pub mod sac;
pub mod state_model;
pub mod trainer;
