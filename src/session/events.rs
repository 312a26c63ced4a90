//! What a session publishes, step by step: the one stream the recorder, the GUI and the learner
//! consume. Every type here is plain data that serialises to JSON (the MCAP channels' messages).

use serde::{Deserialize, Serialize};

use crate::closed_loop::RigFault;
use crate::model::patient::PatientParams;
use crate::profile::Profile;
use crate::safety::{LimitCounts, SafetyEvent};
use crate::task::episode::{CsvStep, StepRecord};
use crate::task::metrics::Metrics;
use crate::units::{ControllerKind, Intensity, Level, MuscleGroup, Plant, Stimulus};

/// How a session was started: written once, at its start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SessionInfo {
    pub profile: Profile,
    pub plant: Plant,
    pub channels: Vec<MuscleGroup>,
    /// Which controller ran (written "pid" or "rl").
    pub controller: ControllerKind,
    /// Folder of the policy used, for "rl".
    pub policy: Option<std::path::PathBuf>,
    /// True against the built-in simulated patient, false on a stimulator (real or emulated).
    pub simulated: bool,
    /// Task name or trajectory file.
    pub task: String,
    pub episodes: usize,
    pub episode_s: f64,
    pub rest_s: f64,
    pub software_version: String,
    /// Wall-clock start, Unix time in ns.
    pub started_unix_ns: u64,
    /// Episode time from which the learning controller's fatigue estimate is shown (measured by
    /// the policy's calibration, `fatigue_estimate.json`); None: the session gives no estimate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fatigue_estimate_after_s: Option<f64>,
    /// The version of `profile` in its history (`profiles/ID.history.jsonl`) that the session
    /// ran with; None for a profile never recorded as it is (no history yet, or edited outside
    /// StimLoop since) and in recordings made before versions were kept. `profile` holds the
    /// profile itself either way.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile_version: Option<u32>,
}

/// One control step: what was seen, asked and sent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepSample {
    /// Session time, s (from the session's start, rests included).
    pub time_s: f64,
    pub episode: usize,
    pub angle_deg: f64,
    pub velocity_deg_s: f64,
    pub target_deg: f64,
    /// Controller output per channel, 0..1 (before the safety gate).
    pub action: Vec<f64>,
    /// Level sent per channel (0 = off), after the safety gate.
    pub levels: Vec<Level>,
    /// Intensity sent per channel (None = off).
    pub intensities: Vec<Option<Intensity>>,
    /// Sub-level sent per channel (`Stimulus::Pulse::sublevel`: where the pulse's charge lies
    /// between its level's and the next level's, 0..1); empty when every channel got a level's
    /// own pulse or nothing (always, with `resolution = "levels"` and in older files).
    pub sublevels: Vec<f64>,
    /// Estimated fatigue per channel, 0 (fresh) .. 1 (exhausted): the policy's fatigue head, once
    /// trusted (see [`SessionInfo::fatigue_estimate_after_s`]); None before and without one.
    pub estimated_fatigue: Option<Vec<f64>>,
    /// True fatigue per channel (1 - force capacity), when the patient is simulated.
    pub true_fatigue: Option<Vec<f64>>,
    /// The GRU's hidden state, for the learning controller.
    pub hidden: Option<Vec<f32>>,
    /// From taking the newest sensor sample to the stimulator's acknowledgement of this step's
    /// command, us.
    pub latency_us: u64,
    /// Age of that sensor sample when it was taken, us (0..10 ms with a 100 Hz sensor).
    pub sensor_age_us: u64,
    /// Deviation of this step's start from its scheduled time, us (0 in simulated time).
    pub jitter_us: u64,
}

/// What a session adds to a step's record: the learning controller's state and the timing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepExtras {
    pub estimated_fatigue: Option<Vec<f64>>,
    pub hidden: Option<Vec<f32>>,
    pub latency_us: u64,
    pub sensor_age_us: u64,
    pub jitter_us: u64,
}

/// The sub-levels of a step's stimuli, as [`StepSample::sublevels`] holds them (empty when all
/// are 0).
pub fn sublevels(stimulus: &[Stimulus]) -> Vec<f64> {
    let sublevels: Vec<f64> = stimulus
        .iter()
        .map(|s| match *s {
            Stimulus::Pulse { sublevel, .. } => sublevel,
            _ => 0.0,
        })
        .collect();
    if sublevels.iter().all(|&s| s == 0.0) {
        Vec::new()
    } else {
        sublevels
    }
}

impl StepSample {
    /// The published form of a step's record, at session time `time_s`.
    pub fn new(time_s: f64, episode: usize, record: &StepRecord, extras: StepExtras) -> Self {
        Self {
            time_s,
            episode,
            angle_deg: record.angle_deg,
            velocity_deg_s: record.velocity_deg_s,
            target_deg: record.target_deg,
            action: record.action.clone(),
            levels: record.levels(),
            intensities: record.stimulus.iter().map(|s| s.intensity()).collect(),
            sublevels: sublevels(&record.stimulus),
            estimated_fatigue: extras.estimated_fatigue,
            true_fatigue: record.true_fatigue.clone(),
            hidden: extras.hidden,
            latency_us: extras.latency_us,
            sensor_age_us: extras.sensor_age_us,
            jitter_us: extras.jitter_us,
        }
    }

    /// The record this sample publishes, as step `step` of its episode (a session sends only
    /// a profile's pulses: a level with its pulse or a sub-level's, or off).
    pub fn record(&self, step: usize) -> StepRecord {
        let stimulus = self
            .levels
            .iter()
            .zip(self.intensities.iter().chain(std::iter::repeat(&None)))
            .enumerate()
            .map(|(c, (&level, intensity))| match intensity {
                Some(intensity) if !level.is_off() => Stimulus::Pulse {
                    level,
                    intensity: *intensity,
                    sublevel: self.sublevels.get(c).copied().unwrap_or(0.0),
                },
                _ => Stimulus::Off,
            })
            .collect();
        StepRecord {
            step,
            target_deg: self.target_deg,
            angle_deg: self.angle_deg,
            velocity_deg_s: self.velocity_deg_s,
            action: self.action.clone(),
            stimulus,
            true_fatigue: self.true_fatigue.clone(),
        }
    }

    /// A row of the step CSV.
    pub fn csv_row<'a>(&'a self, record: &'a StepRecord) -> CsvStep<'a> {
        CsvStep {
            time_s: self.time_s,
            episode: self.episode,
            record,
            estimated_fatigue: self.estimated_fatigue.as_deref(),
            timing: Some((self.latency_us, self.jitter_us)),
        }
    }
}

/// The records of consecutive samples of one episode, numbered from step 0.
pub fn records_of(samples: &[&StepSample]) -> Vec<StepRecord> {
    samples
        .iter()
        .enumerate()
        .map(|(k, s)| s.record(k))
        .collect()
}

/// Why a session ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum EndReason {
    /// Every episode ran.
    Completed,
    /// The clinician stopped it.
    StoppedByUser,
    /// The safety gate stopped stimulation; the reason as text.
    Safety(String),
    /// The rig failed: its link, a refusal, or the sensor (the driver's distinction).
    Rig(RigFault),
    /// Something else failed (opening the rig, the recording, the controller), or the rig in a
    /// recording from before the kinds were kept.
    Fault(String),
}

impl std::fmt::Display for EndReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EndReason::Completed => write!(f, "completed"),
            EndReason::StoppedByUser => write!(f, "stopped by the clinician"),
            EndReason::Safety(why) => write!(f, "stopped by the safety gate: {why}"),
            EndReason::Rig(fault) => write!(f, "fault: {fault}"),
            EndReason::Fault(why) => write!(f, "fault: {why}"),
        }
    }
}

/// Whether the stimulator confirmed the Stop that ended the session.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum FinalStop {
    /// Acknowledged by the stimulator (or nothing to stop: the simulated patient, or a session
    /// that ended before it stimulated).
    Confirmed,
    /// Sent but never acknowledged: the stimulator may still be stimulating. The clinician must
    /// press the stimulator's own stop button.
    Unconfirmed(String),
}

impl FinalStop {
    pub fn confirmed(&self) -> bool {
        *self == FinalStop::Confirmed
    }
}

/// What the clinician must do when the final Stop was not confirmed: one wording everywhere.
pub const UNCONFIRMED_STOP_ADVICE: &str = "The stimulator did not confirm Stop: it may still be \
     stimulating. Press the stimulator's own stop button now.";

/// Step latency and jitter over a session, us (p50 and p99 over its control steps).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Timing {
    pub steps: usize,
    pub latency_p50_us: u64,
    pub latency_p99_us: u64,
    pub jitter_p50_us: u64,
    pub jitter_p99_us: u64,
    pub sensor_age_p50_us: u64,
    pub sensor_age_p99_us: u64,
    /// Control deadlines skipped because a step was late (never caught up).
    #[serde(default)]
    pub missed_ticks: u64,
}

/// A learner round between two episodes (online fine-tuning).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnerUpdate {
    pub after_episode: usize,
    pub model_loss: f64,
    pub critic_loss: f64,
    pub alpha: f64,
    pub transitions: i64,
    pub learning_s: f64,
    /// Whether the round's fine-tuned policy replaced the one that ran before it (a candidate
    /// that did worse on the patient's twin is rejected and the policy kept).
    pub accepted: bool,
    /// Whether the twin reproduced the episode just recorded well enough to judge by (a round
    /// whose twin did not changes nothing).
    pub trusted: bool,
    /// Angle RMSE on the twin of the policy before the round and of its candidate, deg (NaN
    /// where the round was not judged on a twin).
    pub current_twin_rmse_deg: f64,
    pub candidate_twin_rmse_deg: f64,
    /// The patient's twin the round refitted and judged on (None: none was fitted, and in
    /// recordings from before rounds kept it).
    pub twin: Option<PatientParams>,
}

impl LearnerUpdate {
    /// Whether the round trained at all (a round the twin could not judge trains nothing and
    /// has no losses).
    pub fn learnt(&self) -> bool {
        self.model_loss.is_finite()
    }

    /// The learner's status in one line (the Run page and `stimloop session` print it).
    pub fn describe(&self) -> String {
        let verdict = if self.current_twin_rmse_deg.is_nan() {
            "policy updated".to_string()
        } else if !self.trusted {
            "the twin does not reproduce the last episode well enough to judge by: policy unchanged"
                .to_string()
        } else if self.accepted {
            format!(
                "new policy kept: {:.2} deg on the twin, was {:.2}",
                self.candidate_twin_rmse_deg, self.current_twin_rmse_deg
            )
        } else if self.current_twin_rmse_deg.is_finite() {
            format!(
                "candidate rejected ({:.2} deg on the twin, the policy {:.2}): policy unchanged",
                self.candidate_twin_rmse_deg, self.current_twin_rmse_deg
            )
        } else {
            "no twin to judge by yet: policy unchanged".to_string()
        };
        format!(
            "Fine-tuning after episode {}: {verdict} ({:.1} s)",
            self.after_episode + 1,
            self.learning_s
        )
    }
}

/// Everything a session publishes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum SessionEvent {
    Started(Box<SessionInfo>),
    EpisodeStarted {
        time_s: f64,
        episode: usize,
    },
    Step(StepSample),
    Safety {
        time_s: f64,
        event: SafetyEvent,
    },
    EpisodeEnded {
        time_s: f64,
        episode: usize,
        metrics: Metrics,
        /// How often limits applied as designed lowered a level in this episode.
        limits: LimitCounts,
    },
    RestStarted {
        time_s: f64,
        seconds: f64,
    },
    Learner {
        time_s: f64,
        update: LearnerUpdate,
    },
    /// Pause and resume by the clinician (stimulation is off while paused).
    Paused {
        time_s: f64,
    },
    Resumed {
        time_s: f64,
    },
    Ended {
        time_s: f64,
        reason: EndReason,
        timing: Timing,
        /// What became of the final Stop; only an acknowledged one means stimulation is off.
        stop: FinalStop,
    },
}

impl SessionEvent {
    /// The step this event is, if it is one.
    pub fn step(&self) -> Option<&StepSample> {
        match self {
            SessionEvent::Step(s) => Some(s),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::rl::trainer::LearnReport;

    #[test]
    fn a_round_that_learnt_nothing_has_no_losses_to_show() {
        let none = LearnReport::nothing_learnt();
        let update = LearnerUpdate {
            after_episode: 1,
            model_loss: none.model_loss,
            critic_loss: none.sac.critic_loss,
            alpha: none.sac.alpha,
            transitions: none.transitions,
            learning_s: 2.0,
            accepted: false,
            trusted: false,
            current_twin_rmse_deg: 4.0,
            candidate_twin_rmse_deg: 4.0,
            twin: None,
        };
        assert!(!update.learnt());
        assert!(update.alpha.is_nan(), "not a temperature of 0");
        assert!(update.describe().contains("policy unchanged"));
        let learnt = LearnerUpdate {
            model_loss: 0.02,
            ..update
        };
        assert!(learnt.learnt());
    }
}
