//! Personalised against population pre-training on the same patients (`stimloop bench
//! personalise`). Each patient (drawn as `bench adapt` draws them with the seed) has a first
//! session: one episode of the population policy on a trajectory of random steps, ramps and
//! sinusoids that no evaluation uses. A twin is fitted to it (as Prepare's personalising fits
//! the patient's recordings), and a policy is pre-trained around the twin with the population
//! policy's own recipe (its manifest's settings, the profile's delivery): from scratch, as
//! Prepare does, or continuing the population policy's training ([`Start`]). Both
//! policies and the profile's PID then run the paper's ramps and periodic tasks and a mixed
//! trajectory of the patient, from the same start.

use std::path::PathBuf;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::headroom::{Episode, patient_episode, twin_of_episode};
use crate::closed_loop::Controller;
use crate::control::pid::Pid;
use crate::control::rl::agent::Agent;
use crate::control::rl::trainer::{TrainError, Trainer};
use crate::model::population::{Population, Subject};
use crate::profile::Profile;
use crate::session::controller::pid_gains;
use crate::task::builtin::TaskName;
use crate::task::episode::EpisodeLog;
use crate::task::metrics::Metrics;
use crate::task::trajectory::Trajectory;
use crate::units::{CONTROL_PERIOD_S, Tracking};

/// The tasks both policies are scored on.
pub const TASKS: [TaskName; 3] = [TaskName::Ramps, TaskName::Periodic, TaskName::Mixed];

/// What to run.
#[derive(Debug, Clone)]
pub struct PersonaliseSetup {
    /// The population-pretrained policy: the baseline, the first session's controller and the
    /// recipe the personalised policy is trained with.
    pub policy: PathBuf,
    pub profile: Profile,
    pub population: Population,
    pub patients: usize,
    /// Pre-training episodes around each twin.
    pub episodes: usize,
    /// Seeds the patients and their trajectories.
    pub seed: u64,
    /// Seeds the personalised pre-training (its patients around the twin, its networks).
    pub training_seed: u64,
    /// Replays the twin's fit may use.
    pub twin_evaluations: usize,
    pub start: Start,
}

/// Where the personalised pre-training starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Start {
    /// New networks.
    Scratch,
    /// The population policy, trained on around the twin at pre-training's rates.
    Population,
}

/// One task of one patient, three ways from the same start.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TaskScores {
    pub task: String,
    pub population: Episode,
    pub personalised: Episode,
    pub pid: Episode,
    /// The population policy against the personalised one, and against the PID, over the
    /// steps both ran.
    pub personalised_paired: Paired,
    pub pid_paired: Paired,
}

/// Two episodes of one trajectory scored over the steps both ran (up to the earlier gate stop),
/// so a patient whose episodes the gate stopped still compares like with like.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Paired {
    pub seconds: f64,
    /// The first episode's RMSE and the second's, deg.
    pub rmse_deg: [f64; 2],
}

impl Paired {
    fn of(a: &EpisodeLog, b: &EpisodeLog) -> Self {
        let n = a.records.len().min(b.records.len());
        let tracking = Tracking::of_channels(&a.channels);
        let rmse = |log: &EpisodeLog| Metrics::of_steps(&log.records[..n], tracking).rmse_deg;
        Self {
            seconds: n as f64 * CONTROL_PERIOD_S,
            rmse_deg: [rmse(a), rmse(b)],
        }
    }

    /// The second's RMSE over the first's.
    fn ratio(&self) -> f64 {
        self.rmse_deg[1] / self.rmse_deg[0]
    }
}

/// Pairs shorter than this are left out of the comparison (too few steps to score).
pub const MIN_PAIRED_S: f64 = 30.0;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PatientPersonalised {
    pub patient: usize,
    pub subject: Subject,
    /// The first session's episode (the population policy), RMSE deg: what the twin saw.
    pub first_session: Episode,
    /// The twin's angle RMSE on that episode, deg, and the population-mean patient's.
    pub twin_fit_rmse_deg: f64,
    pub population_mean_fit_rmse_deg: f64,
    pub twin_seconds: f64,
    /// Wall seconds of the personalised pre-training.
    pub training_s: f64,
    pub tasks: Vec<TaskScores>,
}

/// One task over the patients, each pair over the steps both of its episodes ran
/// ([`Paired`], at least [`MIN_PAIRED_S`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TaskSummary {
    pub task: String,
    /// Patients compared, personalised against population.
    pub compared: usize,
    /// Summed RMSE personalised over summed RMSE of the population policy.
    pub ratio: f64,
    /// Patients the personalised policy tracked better.
    pub better: usize,
    /// The largest personalised / population ratio of one patient.
    pub worst_ratio: f64,
    /// The profile's PID over the population policy, summed the same way.
    pub pid_ratio: f64,
    /// Episodes the gate stopped: population policy, personalised, PID.
    pub gate_stops: [usize; 3],
    /// Personalised episodes the gate stopped where the population policy's ran through.
    pub stopped_where_population_ran: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PersonaliseReport {
    pub policy: String,
    pub profile: String,
    pub population: String,
    pub seed: u64,
    pub training_seed: u64,
    pub episodes: usize,
    pub start: Start,
    pub tasks: Vec<TaskSummary>,
    pub patients: Vec<PatientPersonalised>,
}

/// Runs the measurement; `progress` hears of every patient as it is done.
pub fn run(
    setup: &PersonaliseSetup,
    mut progress: impl FnMut(&PatientPersonalised),
) -> Result<PersonaliseReport, TrainError> {
    let plant = setup.profile.plant;
    let population_policy = Agent::load(&setup.policy, Some(plant))?;
    let mut rng = ChaCha8Rng::seed_from_u64(setup.seed);
    let mut patients = Vec::new();
    for patient in 0..setup.patients {
        let subject = setup.population.sample(&mut rng);
        let seed = setup.seed.wrapping_mul(1000).wrapping_add(patient as u64);
        let trajectory = |task: TaskName, seed: u64| {
            task.trajectory(plant, &mut ChaCha8Rng::seed_from_u64(seed))
        };
        let run = |controller: &mut dyn Controller, trajectory: &Trajectory| {
            patient_episode(&subject, &setup.profile, controller, trajectory)
        };
        // The first session's trajectory is drawn apart from the evaluation's.
        let first = run(
            &mut population_policy.controller(false),
            &trajectory(TaskName::Mixed, seed.wrapping_add(500)),
        )?;
        let twin = twin_of_episode(&first, plant, setup.twin_evaluations);
        let started = Instant::now();
        let mut trainer = match setup.start {
            Start::Scratch => {
                Trainer::new(plant, population_policy.config.clone(), setup.training_seed)?
            }
            Start::Population => Trainer::from_agent(
                Agent::load(&setup.policy, Some(plant))?,
                setup.training_seed,
            )?,
        };
        trainer.deliver_through(setup.profile.clone())?;
        trainer.personalise(twin.params, format!("the twin of patient {patient}"));
        for _ in 0..setup.episodes {
            trainer.run_episode()?;
        }
        let training_s = started.elapsed().as_secs_f64();
        let personalised = trainer.into_agent();
        let mut tasks = Vec::with_capacity(TASKS.len());
        for task in TASKS {
            let trajectory = trajectory(task, seed);
            let mut pid = Pid::new(pid_gains(&setup.profile), plant.channels().len());
            let baseline = run(&mut population_policy.controller(false), &trajectory)?;
            let mine = run(&mut personalised.controller(false), &trajectory)?;
            let pid = run(&mut pid, &trajectory)?;
            tasks.push(TaskScores {
                task: task.name().to_string(),
                population: Episode::of(&baseline),
                personalised: Episode::of(&mine),
                pid: Episode::of(&pid),
                personalised_paired: Paired::of(&baseline, &mine),
                pid_paired: Paired::of(&baseline, &pid),
            });
        }
        let done = PatientPersonalised {
            patient,
            subject,
            first_session: Episode::of(&first),
            twin_fit_rmse_deg: twin.fit_rmse_deg,
            population_mean_fit_rmse_deg: twin.population_fit_rmse_deg,
            twin_seconds: twin.seconds,
            training_s,
            tasks,
        };
        progress(&done);
        patients.push(done);
    }
    Ok(PersonaliseReport {
        policy: setup.policy.display().to_string(),
        profile: setup.profile.id.clone(),
        population: setup.population.to_string(),
        seed: setup.seed,
        training_seed: setup.training_seed,
        episodes: setup.episodes,
        start: setup.start,
        tasks: TASKS
            .iter()
            .enumerate()
            .map(|(k, task)| summarise(task.name(), &patients, k))
            .collect(),
        patients,
    })
}

/// Task `k` over the patients.
fn summarise(task: &str, patients: &[PatientPersonalised], k: usize) -> TaskSummary {
    let scores: Vec<&TaskScores> = patients.iter().map(|p| &p.tasks[k]).collect();
    let long_enough = |pairs: Vec<Paired>| -> Vec<Paired> {
        pairs
            .into_iter()
            .filter(|p| p.seconds >= MIN_PAIRED_S)
            .collect()
    };
    let summed_ratio = |pairs: &[Paired]| {
        pairs.iter().map(|p| p.rmse_deg[1]).sum::<f64>()
            / pairs.iter().map(|p| p.rmse_deg[0]).sum::<f64>()
    };
    let mine = long_enough(scores.iter().map(|s| s.personalised_paired).collect());
    let pid = long_enough(scores.iter().map(|s| s.pid_paired).collect());
    let stops = |f: &dyn Fn(&TaskScores) -> &Episode| {
        scores.iter().filter(|s| f(s).stopped_by_gate).count()
    };
    TaskSummary {
        task: task.to_string(),
        compared: mine.len(),
        ratio: summed_ratio(&mine),
        better: mine.iter().filter(|p| p.ratio() < 1.0).count(),
        worst_ratio: mine.iter().map(Paired::ratio).fold(f64::NAN, f64::max),
        pid_ratio: summed_ratio(&pid),
        gate_stops: [
            stops(&|s| &s.population),
            stops(&|s| &s.personalised),
            stops(&|s| &s.pid),
        ],
        stopped_where_population_ran: scores
            .iter()
            .filter(|s| s.personalised.stopped_by_gate && !s.population.stopped_by_gate)
            .count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Scores from (RMSE deg, stopped) of each way; a stopped episode ran 60 s.
    fn scores(population: (f64, bool), personalised: (f64, bool), pid: f64) -> TaskScores {
        let e = |(rmse_deg, stopped_by_gate)| Episode {
            rmse_deg,
            stopped_by_gate,
        };
        let length = |(_, stopped): (f64, bool)| -> f64 { if stopped { 60.0 } else { 180.0 } };
        let pair = |a: (f64, bool), b: (f64, bool)| Paired {
            seconds: length(a).min(length(b)),
            rmse_deg: [a.0, b.0],
        };
        TaskScores {
            task: "ramps".into(),
            population: e(population),
            personalised: e(personalised),
            pid: e((pid, false)),
            personalised_paired: pair(population, personalised),
            pid_paired: pair(population, (pid, false)),
        }
    }

    fn patient(tasks: Vec<TaskScores>) -> PatientPersonalised {
        PatientPersonalised {
            patient: 0,
            subject: Population::Clinic.sample(&mut ChaCha8Rng::seed_from_u64(1)),
            first_session: Episode {
                rmse_deg: 5.0,
                stopped_by_gate: false,
            },
            twin_fit_rmse_deg: 1.0,
            population_mean_fit_rmse_deg: 9.0,
            twin_seconds: 2.0,
            training_s: 60.0,
            tasks,
        }
    }

    #[test]
    fn a_task_pairs_every_patient_over_what_both_ran_and_counts_every_stop() {
        let patients = vec![
            patient(vec![scores((4.0, false), (2.0, false), 6.0)]),
            patient(vec![scores((2.0, false), (3.0, false), 2.0)]),
            // The personalised policy was stopped where the population policy ran on.
            patient(vec![scores((5.0, false), (1.0, true), 5.0)]),
        ];
        let s = summarise("ramps", &patients, 0);
        assert_eq!(s.compared, 3);
        assert!((s.ratio - 6.0 / 11.0).abs() < 1e-12);
        assert_eq!(s.better, 2);
        assert!((s.worst_ratio - 1.5).abs() < 1e-12);
        assert!((s.pid_ratio - 13.0 / 11.0).abs() < 1e-12);
        assert_eq!(s.gate_stops, [0, 1, 0]);
        assert_eq!(s.stopped_where_population_ran, 1);
        // A pair under MIN_PAIRED_S is not compared.
        let mut short = patients.clone();
        short[2].tasks[0].personalised_paired.seconds = MIN_PAIRED_S - 1.0;
        assert_eq!(summarise("ramps", &short, 0).compared, 2);
    }
}
