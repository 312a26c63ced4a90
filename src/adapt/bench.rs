//! The adaptation benchmark (`stimloop bench adapt`): each patient runs the same session three
//! ways from the same start (the same patient, sensor noise and targets): the policy frozen, the
//! policy fine-tuned between episodes, and the PID. The sessions are the app's own, on a
//! simulated clock: the same loop, gate, rests and learner thread.

use std::path::PathBuf;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::stats::{MeanInterval, bootstrap_mean, mean};
use crate::closed_loop::Clock;
use crate::closed_loop::simulated::SimulatedRig;
use crate::model::patient::{SimulatedPatient, rest_angle};
use crate::model::population::{Population, Subject};
use crate::profile::Profile;
use crate::session::clock::Pace;
use crate::session::events::{EndReason, SessionEvent};
use crate::session::runner::{
    ControllerChoice, RigChoice, SessionConfig, SessionError, SessionHandle, TaskChoice,
};
use crate::task::builtin::TaskName;

/// What to run.
#[derive(Debug, Clone)]
pub struct AdaptSetup {
    pub policy: PathBuf,
    pub profile: Profile,
    pub population: Population,
    pub patients: usize,
    pub episodes: usize,
    pub episode_s: f64,
    pub rest_s: f64,
    pub task: TaskName,
    pub seed: u64,
}

/// The three ways a patient's session runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Way {
    Frozen,
    FineTuned,
    Pid,
}

impl Way {
    pub const ALL: [Way; 3] = [Way::Frozen, Way::FineTuned, Way::Pid];

    pub fn name(self) -> &'static str {
        match self {
            Way::Frozen => "frozen",
            Way::FineTuned => "fine-tuned",
            Way::Pid => "pid",
        }
    }
}

/// How one session went.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SessionRun {
    /// Angle RMSE of each episode the session completed, deg (the gate's stop ends one
    /// without any).
    pub rmse_deg: Vec<f64>,
    pub end: String,
    pub stopped_by_gate: bool,
    /// Each fine-tuning round (its rests), in order.
    pub learner: Vec<LearnerRound>,
}

/// One fine-tuning round as the session published it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LearnerRound {
    pub seconds: f64,
    pub accepted: bool,
    pub trusted: bool,
    /// RMSE on the twin's rehearsal of the next episode, deg: the policy, the candidate.
    pub current_twin_rmse_deg: f64,
    pub candidate_twin_rmse_deg: f64,
}

/// One patient's three sessions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PatientRun {
    pub patient: usize,
    /// Who they were (`params` is the patient file `--patient` takes) and their sensor.
    pub subject: Subject,
    pub frozen: SessionRun,
    pub fine_tuned: SessionRun,
    pub pid: SessionRun,
}

impl PatientRun {
    pub fn way(&self, way: Way) -> &SessionRun {
        match way {
            Way::Frozen => &self.frozen,
            Way::FineTuned => &self.fine_tuned,
            Way::Pid => &self.pid,
        }
    }
}

/// One episode over all patients.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeSummary {
    /// 1-based, as the sessions count them.
    pub episode: usize,
    /// Patients whose frozen and fine-tuned sessions both ran this episode (the pairs).
    pub pairs: usize,
    pub frozen_rmse_deg: f64,
    pub fine_tuned_rmse_deg: f64,
    pub pid_rmse_deg: f64,
    /// Fine-tuned minus frozen RMSE, deg, paired per patient: mean and 95 % bootstrap interval.
    pub difference_deg: MeanInterval,
    /// The largest fine-tuned / frozen RMSE of one patient in this episode.
    pub worst_ratio: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorstPatient {
    pub patient: usize,
    /// Its fine-tuned / frozen mean RMSE over episodes 3 on (all episodes in shorter sessions).
    pub ratio: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GateStops {
    pub frozen: usize,
    pub fine_tuned: usize,
    pub pid: usize,
    /// Fine-tuned sessions the gate stopped where the frozen one of the same patient ran on.
    pub fine_tuned_only: usize,
    /// Fine-tuned sessions that ran on where the gate stopped the frozen one: their later
    /// episodes have no pair, so only this says how they went.
    pub fine_tuned_ran_on: Vec<RanOn>,
}

/// A fine-tuned session's episodes past the frozen session's stop.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RanOn {
    pub patient: usize,
    /// 1-based, with their RMSE, deg.
    pub episodes: Vec<(usize, f64)>,
    /// The frozen session's last completed episode's RMSE, deg (None: it completed none).
    pub frozen_last_rmse_deg: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AdaptReport {
    pub policy: String,
    pub profile: String,
    pub population: String,
    pub task: String,
    pub episodes_per_session: usize,
    pub episode_s: f64,
    pub rest_s: f64,
    pub seed: u64,
    pub episodes: Vec<EpisodeSummary>,
    /// Mean fine-tuned / mean frozen RMSE over episodes 3 on, all patients.
    pub later_ratio: f64,
    pub worst_patient: Option<WorstPatient>,
    pub gate_stops: GateStops,
    pub learner_mean_s: f64,
    pub learner_max_s: f64,
    /// Fine-tuning rounds whose candidate was kept, of all rounds.
    pub learner_accepted: usize,
    pub learner_rounds: usize,
    pub patients: Vec<PatientRun>,
}

/// Runs the benchmark; `progress` hears of every session as it ends.
pub fn run(
    setup: &AdaptSetup,
    mut progress: impl FnMut(usize, Way, &SessionRun),
) -> Result<AdaptReport, SessionError> {
    let mut rng = ChaCha8Rng::seed_from_u64(setup.seed);
    let mut patients = Vec::new();
    for patient in 0..setup.patients {
        let subject = setup.population.sample(&mut rng);
        let seed = setup.seed.wrapping_mul(1000).wrapping_add(patient as u64);
        let mut runs = Vec::new();
        for way in Way::ALL {
            let run = run_session(setup, &subject, way, seed)?;
            progress(patient, way, &run);
            runs.push(run);
        }
        let [frozen, fine_tuned, pid] = <[SessionRun; 3]>::try_from(runs).expect("three ways");
        patients.push(PatientRun {
            patient,
            subject,
            frozen,
            fine_tuned,
            pid,
        });
    }
    Ok(summarise(setup, patients))
}

/// One session of `subject`, the same start whatever the way: patient, sensor noise and
/// targets all follow `seed`.
fn run_session(
    setup: &AdaptSetup,
    subject: &Subject,
    way: Way,
    seed: u64,
) -> Result<SessionRun, SessionError> {
    let controller = match way {
        Way::Pid => ControllerChoice::Pid,
        Way::Frozen | Way::FineTuned => ControllerChoice::Rl {
            policy: setup.policy.clone(),
        },
    };
    let mut config = SessionConfig::new(
        setup.profile.clone(),
        controller,
        TaskChoice::Builtin(setup.task),
    );
    config.episodes = setup.episodes;
    config.episode_s = setup.episode_s;
    config.rest_s = setup.rest_s;
    config.fine_tune = way == Way::FineTuned;
    config.pace = Pace::AsFastAsPossible;
    config.seed = seed;
    let plant = setup.profile.plant;
    let patient = SimulatedPatient::new(plant, subject.params, rest_angle(plant), true);
    let rig = SimulatedRig::new(patient, Clock::simulated()).with_sensor(subject.sensor, seed);
    let handle = SessionHandle::spawn(config, RigChoice::Other(Box::new(rig)), || {})?;
    let events = handle.events().clone();
    let outcome = handle.join()?;
    let learner = events
        .try_iter()
        .filter_map(|event| match event {
            SessionEvent::Learner { update, .. } => Some(LearnerRound {
                seconds: update.learning_s,
                accepted: update.accepted,
                trusted: update.trusted,
                current_twin_rmse_deg: update.current_twin_rmse_deg,
                candidate_twin_rmse_deg: update.candidate_twin_rmse_deg,
            }),
            _ => None,
        })
        .collect();
    Ok(SessionRun {
        rmse_deg: outcome.episodes.iter().map(|m| m.rmse_deg).collect(),
        stopped_by_gate: matches!(outcome.reason, EndReason::Safety(_)),
        end: outcome.reason.to_string(),
        learner,
    })
}

/// Episodes from which adaptation is judged (1-based): the first two are the learner's data.
const JUDGED_FROM_EPISODE: usize = 3;

pub fn summarise(setup: &AdaptSetup, patients: Vec<PatientRun>) -> AdaptReport {
    let episodes = (0..setup.episodes)
        .map(|e| {
            let at = |way: Way| -> Vec<f64> {
                patients
                    .iter()
                    .filter_map(|p| p.way(way).rmse_deg.get(e).copied())
                    .collect()
            };
            let pairs: Vec<(f64, f64)> = patients
                .iter()
                .filter_map(|p| Some((*p.frozen.rmse_deg.get(e)?, *p.fine_tuned.rmse_deg.get(e)?)))
                .collect();
            let differences: Vec<f64> = pairs.iter().map(|(f, t)| t - f).collect();
            EpisodeSummary {
                episode: e + 1,
                pairs: pairs.len(),
                frozen_rmse_deg: mean(&at(Way::Frozen)),
                fine_tuned_rmse_deg: mean(&at(Way::FineTuned)),
                pid_rmse_deg: mean(&at(Way::Pid)),
                difference_deg: bootstrap_mean(&differences, setup.seed.wrapping_add(e as u64)),
                worst_ratio: pairs.iter().map(|(f, t)| t / f).fold(f64::NAN, f64::max),
            }
        })
        .collect();
    let from = if setup.episodes >= JUDGED_FROM_EPISODE {
        JUDGED_FROM_EPISODE - 1
    } else {
        0
    };
    // Paired later episodes of one patient: (frozen, fine-tuned) sums.
    let later = |p: &PatientRun| -> (f64, f64) {
        p.frozen
            .rmse_deg
            .iter()
            .zip(&p.fine_tuned.rmse_deg)
            .skip(from)
            .fold((0.0, 0.0), |(f, t), (a, b)| (f + a, t + b))
    };
    let (frozen_sum, tuned_sum) = patients
        .iter()
        .map(later)
        .fold((0.0, 0.0), |(f, t), (a, b)| (f + a, t + b));
    let worst_patient = patients
        .iter()
        .map(|p| {
            let (f, t) = later(p);
            WorstPatient {
                patient: p.patient,
                ratio: t / f,
            }
        })
        .filter(|w| w.ratio.is_finite())
        .max_by(|a, b| a.ratio.total_cmp(&b.ratio));
    let count = |way: Way| {
        patients
            .iter()
            .filter(|p| p.way(way).stopped_by_gate)
            .count()
    };
    let rounds: Vec<&LearnerRound> = patients
        .iter()
        .flat_map(|p| &p.fine_tuned.learner)
        .collect();
    let learner: Vec<f64> = rounds.iter().map(|r| r.seconds).collect();
    AdaptReport {
        policy: setup.policy.display().to_string(),
        profile: setup.profile.id.clone(),
        population: setup.population.to_string(),
        task: setup.task.name().to_string(),
        episodes_per_session: setup.episodes,
        episode_s: setup.episode_s,
        rest_s: setup.rest_s,
        seed: setup.seed,
        episodes,
        later_ratio: tuned_sum / frozen_sum,
        worst_patient,
        gate_stops: GateStops {
            frozen: count(Way::Frozen),
            fine_tuned: count(Way::FineTuned),
            pid: count(Way::Pid),
            fine_tuned_only: patients
                .iter()
                .filter(|p| p.fine_tuned.stopped_by_gate && !p.frozen.stopped_by_gate)
                .count(),
            fine_tuned_ran_on: patients.iter().filter_map(ran_on).collect(),
        },
        learner_mean_s: mean(&learner),
        learner_max_s: learner.iter().copied().fold(f64::NAN, f64::max),
        learner_accepted: rounds.iter().filter(|r| r.accepted).count(),
        learner_rounds: learner.len(),
        patients,
    }
}

fn ran_on(p: &PatientRun) -> Option<RanOn> {
    let (frozen, tuned) = (&p.frozen.rmse_deg, &p.fine_tuned.rmse_deg);
    (p.frozen.stopped_by_gate && tuned.len() > frozen.len()).then(|| RanOn {
        patient: p.patient,
        episodes: (frozen.len()..tuned.len())
            .map(|e| (e + 1, tuned[e]))
            .collect(),
        frozen_last_rmse_deg: frozen.last().copied(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn session(rmse_deg: &[f64], stopped_by_gate: bool) -> SessionRun {
        SessionRun {
            rmse_deg: rmse_deg.to_vec(),
            end: String::new(),
            stopped_by_gate,
            learner: Vec::new(),
        }
    }

    /// Episodes a fine-tuned session ran past the frozen one's stop have no pair: they are
    /// reported on their own, not dropped.
    #[test]
    fn a_fine_tuned_session_that_ran_on_past_the_frozen_stop_is_reported() {
        let setup = AdaptSetup {
            policy: PathBuf::from("policy"),
            profile: Profile::demo(),
            population: Population::Clinic,
            patients: 2,
            episodes: 3,
            episode_s: 180.0,
            rest_s: 60.0,
            task: TaskName::Periodic,
            seed: 1,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let patients = vec![
            PatientRun {
                patient: 0,
                subject: Population::Clinic.sample(&mut rng),
                frozen: session(&[4.0], true),
                fine_tuned: session(&[4.0, 14.0, 25.0], false),
                pid: session(&[5.0], true),
            },
            PatientRun {
                patient: 1,
                subject: Population::Clinic.sample(&mut rng),
                frozen: session(&[4.0, 4.0, 4.0], false),
                fine_tuned: session(&[4.0, 3.5, 3.0], false),
                pid: session(&[5.0, 5.0, 5.0], false),
            },
        ];
        let r = summarise(&setup, patients);
        assert_eq!(
            r.gate_stops.fine_tuned_ran_on,
            [RanOn {
                patient: 0,
                episodes: vec![(2, 14.0), (3, 25.0)],
                frozen_last_rmse_deg: Some(4.0),
            }]
        );
        assert_eq!(r.gate_stops.fine_tuned_only, 0);
        // The pairs alone: patient 1's third episode.
        assert_eq!(r.later_ratio, 0.75);
    }
}
