//! Which version of the policy ran each episode of a session: the one it started with, or the
//! one a fine-tuning round kept after an earlier episode. Folded from the events, once, for the
//! Run and Review pages, `stimloop review` and the PDF report alike.

use std::collections::BTreeMap;
use std::fmt;

use serde::Serialize;

use super::events::SessionEvent;

/// A policy's version within one session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct PolicyVersion {
    /// 0: the policy the session started with; n: after the n-th kept fine-tuning round.
    pub number: usize,
    /// The episode (0-based) after which the round that made it learnt; None for version 0.
    pub learnt_after_episode: Option<usize>,
}

impl fmt::Display for PolicyVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.learnt_after_episode {
            None => write!(f, "as loaded"),
            Some(e) => write!(f, "fine-tuned #{} (after episode {})", self.number, e + 1),
        }
    }
}

/// The version that ran each episode, folded from a session's events in order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PolicyVersions {
    current: Option<PolicyVersion>,
    by_episode: BTreeMap<usize, PolicyVersion>,
}

impl PolicyVersions {
    pub fn of<'a>(events: impl IntoIterator<Item = &'a SessionEvent>) -> Self {
        let mut versions = Self::default();
        for event in events {
            versions.apply(event);
        }
        versions
    }

    /// Takes one more event: a session of a policy starts at version 0, every fine-tuning round
    /// that learnt and was kept makes the next version, and an episode runs the version current
    /// when it starts.
    pub fn apply(&mut self, event: &SessionEvent) {
        match event {
            SessionEvent::Started(info) => {
                self.by_episode.clear();
                self.current = info.policy.as_ref().map(|_| PolicyVersion {
                    number: 0,
                    learnt_after_episode: None,
                });
            }
            SessionEvent::Learner { update, .. } if update.accepted && update.learnt() => {
                if let Some(v) = &mut self.current {
                    *v = PolicyVersion {
                        number: v.number + 1,
                        learnt_after_episode: Some(update.after_episode),
                    };
                }
            }
            SessionEvent::EpisodeStarted { episode, .. } => {
                if let Some(v) = self.current {
                    self.by_episode.insert(*episode, v);
                }
            }
            _ => {}
        }
    }

    /// The version that ran `episode`; None in a session without a policy (the PID).
    pub fn of_episode(&self, episode: usize) -> Option<PolicyVersion> {
        self.by_episode.get(&episode).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::Profile;
    use crate::session::events::LearnerUpdate;

    fn round(after_episode: usize, accepted: bool, model_loss: f64) -> SessionEvent {
        SessionEvent::Learner {
            time_s: 0.0,
            update: LearnerUpdate {
                after_episode,
                model_loss,
                critic_loss: 0.1,
                alpha: 0.02,
                transitions: 100,
                learning_s: 1.0,
                accepted,
                trusted: true,
                current_twin_rmse_deg: 3.0,
                candidate_twin_rmse_deg: 2.0,
                twin: None,
            },
        }
    }

    #[test]
    fn each_episode_runs_the_version_the_kept_rounds_before_it_made() {
        let profile = Profile::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/profiles/demo.toml"
        )))
        .unwrap();
        let pid = crate::session::synthetic::pid_session(&profile, 50, 10);
        // A PID session has no policy, so no version.
        assert_eq!(PolicyVersions::of(&pid).of_episode(0), None);
        // The same session as a policy's, with a round after each episode: kept, rejected, kept
        // without learning anything (nothing changed), kept, and one after the last.
        let mut events = Vec::new();
        for event in pid {
            match &event {
                SessionEvent::Started(info) => {
                    let mut info = info.clone();
                    info.policy = Some("policies/p".into());
                    events.push(SessionEvent::Started(info));
                    continue;
                }
                SessionEvent::EpisodeStarted { episode: 1, .. } => events.push(round(0, true, 0.1)),
                SessionEvent::EpisodeStarted { episode: 2, .. } => {
                    events.push(round(1, false, 0.1))
                }
                SessionEvent::EpisodeStarted { episode: 3, .. } => {
                    events.push(round(2, true, f64::NAN))
                }
                SessionEvent::EpisodeStarted { episode: 4, .. } => events.push(round(3, true, 0.1)),
                _ => {}
            }
            events.push(event);
        }
        events.push(round(4, true, 0.1));
        let versions = PolicyVersions::of(&events);
        let shown: Vec<String> = (0..5)
            .map(|e| versions.of_episode(e).unwrap().to_string())
            .collect();
        assert_eq!(
            shown,
            [
                "as loaded",
                "fine-tuned #1 (after episode 1)",
                "fine-tuned #1 (after episode 1)",
                "fine-tuned #1 (after episode 1)",
                "fine-tuned #2 (after episode 4)",
            ]
        );
        assert_eq!(versions.of_episode(5), None, "no sixth episode");
    }
}
