//! What sessions show of fatigue (`stimloop fatigue-probe --sessions`): whole simulated
//! sessions of a policy, frozen, through a profile, with the profile's episodes and rests, as
//! the Run page runs them (the estimate shown only inside its calibrated windows, each later
//! episode starting from the estimate the last one ended on). Every other patient starts
//! rested and the clinician says so; the others start fatigued and the clinician does not.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::clock::Pace;
use super::events::SessionEvent;
use super::runner::{
    ControllerChoice, RigChoice, SessionConfig, SessionError, SessionHandle, TaskChoice,
};
use crate::control::rl::fatigue_estimate::{InSessions, ShownTally};
use crate::model::patient::PatientSpec;
use crate::profile::Profile;
use crate::task::builtin::TaskName;

/// Runs `sessions` sessions of the policy in `policy` (its calibration as saved there) on
/// simulated patients of the training population drawn from `seed`, random targets.
pub fn measure(
    policy: &Path,
    profile: &Profile,
    sessions: usize,
    seed: u64,
) -> Result<InSessions, SessionError> {
    let plant = profile.plant;
    let defaults = &profile.controller;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut tally = ShownTally::default();
    for i in 0..sessions {
        let rested = i % 2 == 0;
        let mut patient = PatientSpec::sample(plant, &mut rng);
        if rested {
            patient = patient.fresh();
        }
        let mut config = SessionConfig::new(
            profile.clone(),
            ControllerChoice::Rl {
                policy: policy.to_owned(),
            },
            TaskChoice::Builtin(TaskName::Random),
        );
        config.episodes = defaults.episodes;
        config.episode_s = defaults.episode_s;
        config.rest_s = defaults.rest_s;
        config.fine_tune = false;
        config.rested_at_start = rested;
        config.pace = Pace::AsFastAsPossible;
        config.seed = seed.wrapping_mul(1000).wrapping_add(i as u64);
        let handle = SessionHandle::spawn(config, RigChoice::Simulated { patient }, || {})?;
        let events = handle.events().clone();
        handle.join()?;
        for event in events.try_iter() {
            match event {
                SessionEvent::EpisodeStarted { episode, .. } => {
                    tally.episode_started(episode, rested)
                }
                SessionEvent::Step(s) => {
                    if let Some(truth) = &s.true_fatigue {
                        tally.step(s.episode, rested, s.estimated_fatigue.as_deref(), truth);
                    }
                }
                _ => {}
            }
        }
    }
    Ok(tally.finish(
        sessions,
        seed,
        defaults.episode_s,
        defaults.rest_s,
        defaults.episodes,
    ))
}
