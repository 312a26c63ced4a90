//! How much learning on the patient could gain (`stimloop bench headroom`): the ceiling
//! fine-tuning works under. Each patient (the same ones `bench adapt` draws with the seed) runs
//! one episode of the task with the policy as it is, and with the profile's PID. The policy then
//! learns episode after episode at pre-training's rates and steps, on patients drawn around the
//! patient's own parameters (a perfect twin, and no rest to fit in), and reruns the episode after
//! each. Fine-tuning between a session's episodes sees less of the patient, through a fitted twin,
//! in 10 s per rest: it cannot beat this. The best rerun of each patient, picked in hindsight, is
//! a ceiling no acceptance rule reaches. Learning around a twin fitted to the first episode
//! instead (as fine-tuning's first round fits it) says what the twin costs.

use std::path::PathBuf;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::closed_loop::Controller;
use crate::closed_loop::episode::simulated_episode;
use crate::control::pid::Pid;
use crate::control::rl::agent::Agent;
use crate::control::rl::trainer::{PatientSource, TrainError, Trainer};
use crate::model::patient::{SimulatedPatient, rest_angle};
use crate::model::population::{Population, Subject};
use crate::profile::Profile;
use crate::session::controller::pid_gains;
use crate::session::fine_tune::TWIN_EVALUATIONS;
use crate::task::builtin::TaskName;
use crate::task::episode::EpisodeLog;
use crate::task::trajectory::Trajectory;
use crate::twin::{FitData, Replay, ReplayEpisode, TwinFit, fit};
use crate::units::Plant;

/// What to run.
#[derive(Debug, Clone)]
pub struct HeadroomSetup {
    pub policy: PathBuf,
    pub profile: Profile,
    pub population: Population,
    pub patients: usize,
    /// Learning episodes per patient.
    pub episodes: usize,
    pub task: TaskName,
    pub seed: u64,
    pub around: LearnAround,
}

/// Whose parameters the learning patients are drawn around.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum LearnAround {
    /// The patient's own (a perfect twin).
    Truth,
    /// A twin fitted to the patient's first episode with the policy, as fine-tuning fits it.
    Twin,
}

impl LearnAround {
    pub fn described(self) -> &'static str {
        match self {
            LearnAround::Truth => "the patient's own parameters",
            LearnAround::Twin => "a twin fitted to the first episode",
        }
    }
}

/// One episode of the task.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Episode {
    /// Angle RMSE, deg (up to the gate's stop where it stopped one).
    pub rmse_deg: f64,
    pub stopped_by_gate: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PatientHeadroom {
    pub patient: usize,
    pub subject: Subject,
    /// The policy as it is, and the profile's PID.
    pub policy: Episode,
    pub pid: Episode,
    /// The twin's angle RMSE on the episode it was fitted to, deg (learning around the truth:
    /// None).
    pub twin_fit_rmse_deg: Option<f64>,
    /// The policy after each learning episode.
    pub learnt: Vec<Episode>,
}

impl Episode {
    pub(crate) fn of(log: &EpisodeLog) -> Self {
        Self {
            rmse_deg: log.metrics().rmse_deg,
            stopped_by_gate: log.stopped.is_some(),
        }
    }
}

impl PatientHeadroom {
    /// The best rerun that ran through, RMSE deg (None: none did).
    fn hindsight_best_deg(&self) -> Option<f64> {
        self.learnt
            .iter()
            .filter(|e| !e.stopped_by_gate)
            .map(|e| e.rmse_deg)
            .min_by(f64::total_cmp)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HeadroomReport {
    pub policy: String,
    pub profile: String,
    pub population: String,
    pub task: String,
    pub seed: u64,
    pub around: LearnAround,
    /// Patients whose episode with the policy as it is ran through (the others' ratios would
    /// compare episodes of different lengths).
    pub compared: usize,
    /// After each learning episode: summed RMSE over the compared patients whose rerun ran
    /// through, over the same patients' summed RMSE before learning.
    pub ratio_after: Vec<f64>,
    /// Each compared patient's best rerun, summed, over their RMSE before learning.
    pub hindsight_ratio: f64,
    /// The profile's PID over the policy as it is, the same patients.
    pub pid_ratio: f64,
    pub patients: Vec<PatientHeadroom>,
}

/// Runs the measurement; `progress` hears of every patient as it is done.
pub fn run(
    setup: &HeadroomSetup,
    mut progress: impl FnMut(&PatientHeadroom),
) -> Result<HeadroomReport, TrainError> {
    let plant = setup.profile.plant;
    let mut rng = ChaCha8Rng::seed_from_u64(setup.seed);
    let mut patients = Vec::new();
    for patient in 0..setup.patients {
        let subject = setup.population.sample(&mut rng);
        let seed = setup.seed.wrapping_mul(1000).wrapping_add(patient as u64);
        let trajectory = setup
            .task
            .trajectory(plant, &mut ChaCha8Rng::seed_from_u64(seed));
        let run = |controller: &mut dyn Controller| {
            patient_episode(&subject, &setup.profile, controller, &trajectory)
        };
        let agent = Agent::load(&setup.policy, Some(plant))?;
        let first = run(&mut agent.controller(false))?;
        let pid = run(&mut Pid::new(
            pid_gains(&setup.profile),
            plant.channels().len(),
        ))?;
        let (around, twin_fit_rmse_deg) = match setup.around {
            LearnAround::Truth => (subject.params, None),
            LearnAround::Twin => {
                let twin = twin_of_episode(&first, plant, TWIN_EVALUATIONS);
                (twin.params, Some(twin.fit_rmse_deg))
            }
        };
        let mut trainer = Trainer::from_agent(agent, seed)?;
        trainer.deliver_through(setup.profile.clone())?;
        trainer.sample_patients_from(PatientSource::Around(around));
        let mut learnt = Vec::with_capacity(setup.episodes);
        for _ in 0..setup.episodes {
            trainer.run_episode()?;
            learnt.push(Episode::of(&run(&mut trainer.agent().controller(false))?));
        }
        let done = PatientHeadroom {
            patient,
            subject,
            policy: Episode::of(&first),
            pid: Episode::of(&pid),
            twin_fit_rmse_deg,
            learnt,
        };
        progress(&done);
        patients.push(done);
    }
    Ok(summarise(setup, patients))
}

/// One episode of `trajectory` on the subject through the profile (all of it, perfect sensor):
/// the episode `stimloop eval --patient` runs for them.
pub(crate) fn patient_episode(
    subject: &Subject,
    profile: &Profile,
    controller: &mut dyn Controller,
    trajectory: &Trajectory,
) -> Result<EpisodeLog, TrainError> {
    let plant = profile.plant;
    let body = SimulatedPatient::new(plant, subject.params, rest_angle(plant), true);
    Ok(simulated_episode(
        body,
        Some(profile),
        controller,
        trajectory,
    )?)
}

/// A twin fitted to one episode, with `evaluations` replays.
pub(crate) fn twin_of_episode(log: &EpisodeLog, plant: Plant, evaluations: usize) -> TwinFit {
    let replay = Replay {
        plant,
        episodes: vec![ReplayEpisode::of_log(log, 0, 0.0)],
    };
    fit(
        &FitData {
            sessions: vec![(&replay, vec![0])],
        },
        evaluations,
    )
}

fn summarise(setup: &HeadroomSetup, patients: Vec<PatientHeadroom>) -> HeadroomReport {
    let compared: Vec<&PatientHeadroom> = patients
        .iter()
        .filter(|p| !p.policy.stopped_by_gate)
        .collect();
    let ratio = |after: &dyn Fn(&PatientHeadroom) -> Option<f64>| {
        let (before, now) = compared
            .iter()
            .filter_map(|p| Some((p.policy.rmse_deg, after(p)?)))
            .fold((0.0, 0.0), |(b, n), (x, y)| (b + x, n + y));
        now / before
    };
    let ran_through = |e: &Episode| (!e.stopped_by_gate).then_some(e.rmse_deg);
    HeadroomReport {
        policy: setup.policy.display().to_string(),
        profile: setup.profile.id.clone(),
        population: setup.population.to_string(),
        task: setup.task.name().to_string(),
        seed: setup.seed,
        around: setup.around,
        compared: compared.len(),
        ratio_after: (0..setup.episodes)
            .map(|k| ratio(&|p| p.learnt.get(k).and_then(ran_through)))
            .collect(),
        hindsight_ratio: ratio(&|p| p.hindsight_best_deg()),
        pid_ratio: ratio(&|p| ran_through(&p.pid)),
        patients,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn patient(policy: f64, stopped: bool, learnt: &[(f64, bool)]) -> PatientHeadroom {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        PatientHeadroom {
            patient: 0,
            subject: Population::Clinic.sample(&mut rng),
            policy: Episode {
                rmse_deg: policy,
                stopped_by_gate: stopped,
            },
            pid: Episode {
                rmse_deg: policy * 2.0,
                stopped_by_gate: false,
            },
            twin_fit_rmse_deg: None,
            learnt: learnt
                .iter()
                .map(|&(rmse_deg, stopped_by_gate)| Episode {
                    rmse_deg,
                    stopped_by_gate,
                })
                .collect(),
        }
    }

    #[test]
    fn ratios_pair_each_patient_with_itself_and_leave_out_stopped_episodes() {
        let setup = HeadroomSetup {
            policy: PathBuf::from("p"),
            profile: crate::profile::Profile::demo(),
            population: Population::Clinic,
            patients: 3,
            episodes: 2,
            task: TaskName::Periodic,
            seed: 0,
            around: LearnAround::Truth,
        };
        let report = summarise(
            &setup,
            vec![
                patient(4.0, false, &[(2.0, false), (3.0, false)]),
                patient(8.0, false, &[(9.0, true), (6.0, false)]),
                // Its first episode was stopped: not compared at all.
                patient(1.0, true, &[(0.5, false), (0.5, false)]),
            ],
        );
        assert_eq!(report.compared, 2);
        // After one episode only the first patient ran through: 2 / 4.
        assert!((report.ratio_after[0] - 0.5).abs() < 1e-12);
        assert!((report.ratio_after[1] - 9.0 / 12.0).abs() < 1e-12);
        // Best in hindsight: 2 and 6 against 4 and 8.
        assert!((report.hindsight_ratio - 8.0 / 12.0).abs() < 1e-12);
        assert!((report.pid_ratio - 2.0).abs() < 1e-12);
    }
}
