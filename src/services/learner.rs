//! Pre-training a controller in simulation on its own thread (tch tensors stay on it): one
//! message per episode, cancel between episodes, the policy saved at the end. Personalised, it
//! first fits the patient's twin to their recordings and trains around it. No egui.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};

use crate::control::rl::agent::Agent;
use crate::control::rl::config::RlConfig;
use crate::control::rl::fatigue_estimate::{self, Calibration, DEFAULT_TOLERANCE};
use crate::control::rl::state_model::HeadFit;
use crate::control::rl::trainer::{Trainer, use_one_torch_thread};
use crate::model::patient::PatientParams;
use crate::profile::Profile;
use crate::session::calibration_record::CalibrationRecord;
use crate::session::review::Recording;
use crate::session::review::index::RecordingsIndex;
use crate::session::review::twin::{TwinData, fit_recordings, replay_of};
use crate::units::Plant;

/// What to train.
#[derive(Debug, Clone)]
pub struct TrainJob {
    pub plant: Plant,
    pub config: RlConfig,
    pub episodes: usize,
    pub seed: u64,
    /// Where the policy is saved when training completes.
    pub out_dir: PathBuf,
    /// The patient's profile: training stimulates through its levels and limits, as the
    /// sessions will.
    pub profile: Profile,
    /// Random-target episodes (new simulated patients, every other one fresh) the fatigue
    /// estimate is calibrated on after training (when sessions may show it, as `stimloop
    /// fatigue-probe` measures it); 0: no calibration, hence no estimate shown.
    pub probe_episodes: usize,
    /// Simulated patients the fatigue head is refitted on after training, before it is
    /// calibrated ([`fatigue_estimate::refit_head`], as `stimloop train` does); 0: none.
    pub head_refit_episodes: usize,
    /// Personalised pre-training; None: patients drawn from the training population.
    pub personalise: Option<Personalise>,
}

/// Personalised pre-training: a twin is fitted to the patient's recordings (as `stimloop twin`
/// does) and every training patient is drawn around it (as `stimloop train --twin`). The twin
/// is saved in the policy folder as [`TWIN_FILE`], which the manifest names.
#[derive(Debug, Clone)]
pub struct Personalise {
    /// The recordings folder, indexed when training starts (so the latest session counts): the
    /// newest [`TWIN_RECORDINGS`] of the patient's recordings of the training's plant that hold
    /// stimulation are fitted.
    pub recordings: PathBuf,
    pub patient_id: String,
    /// Replays the fit may use (`stimloop twin --evaluations`).
    pub evaluations: usize,
    /// A saved policy to go on training around the twin (its own settings; the job's `config`
    /// is then unused) instead of new networks: as accurate as new networks trained around the
    /// twin, and it keeps what the policy learnt of the population (new networks were stopped
    /// by the gate where the population policy ran through; docs/RL.md, "Personalised
    /// pre-training").
    pub continue_from: Option<PathBuf>,
}

/// The patient's recordings in `index` that stimulated, newest first: what a twin can be
/// fitted to (of any plant: the fit passes over another plant's).
pub fn twin_candidates(index: &RecordingsIndex, patient_id: &str) -> Vec<PathBuf> {
    index
        .of_patient(patient_id)
        .into_iter()
        .filter(|e| e.session().is_some_and(|s| s.stimulated_s > 0.0))
        .map(|e| e.path.clone())
        .collect()
}

/// At most this many recordings are fitted: the patient as they are now, in a few seconds.
pub const TWIN_RECORDINGS: usize = 3;
/// The twin's file in a personalised policy's folder.
pub const TWIN_FILE: &str = "twin.toml";

/// What a personalised pre-training fitted its twin to, and how well.
#[derive(Debug, Clone, PartialEq)]
pub struct TwinFitted {
    /// Oldest first.
    pub recordings: Vec<PathBuf>,
    /// The patient's newest calibration, fitted with them.
    pub calibration: Option<PathBuf>,
    /// Angle RMSE on the fitted episodes, deg: the twin's and the population-mean patient's.
    pub fit_rmse_deg: f64,
    pub population_fit_rmse_deg: f64,
    pub seconds: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub enum TrainMsg {
    /// Personalised: the twin is fitted (before the first episode).
    Twin(TwinFitted),
    Episode {
        episode: usize,
        mean_abs_error_deg: f64,
        learning_s: f64,
    },
    Saved(PathBuf),
    Cancelled,
    Failed(String),
}

pub struct Training {
    pub rx: Receiver<TrainMsg>,
    cancel: Arc<AtomicBool>,
    pub job: TrainJob,
}

impl Training {
    pub fn spawn(job: TrainJob, wake: impl Fn() + Send + 'static) -> Self {
        let (tx, rx) = channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let stop = cancel.clone();
        let work = job.clone();
        std::thread::Builder::new()
            .name("learner".into())
            .spawn(move || {
                let end = match train(&work, &tx, &stop, &wake) {
                    Ok(Some(dir)) => TrainMsg::Saved(dir),
                    Ok(None) => TrainMsg::Cancelled,
                    Err(e) => TrainMsg::Failed(e),
                };
                let _ = tx.send(end);
                wake();
            })
            .ok();
        Self { rx, cancel, job }
    }

    /// Stops after the episode under way (an episode is not cut short).
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::SeqCst);
    }
}

impl Drop for Training {
    fn drop(&mut self) {
        self.cancel();
    }
}

fn train(
    job: &TrainJob,
    tx: &Sender<TrainMsg>,
    stop: &AtomicBool,
    wake: &dyn Fn(),
) -> Result<Option<PathBuf>, String> {
    use_one_torch_thread();
    let continued = job
        .personalise
        .as_ref()
        .and_then(|p| p.continue_from.as_ref());
    let mut trainer = match continued {
        Some(dir) => Agent::load(dir, Some(job.plant))
            .map_err(|e| e.to_string())
            .and_then(|agent| Trainer::from_agent(agent, job.seed).map_err(|e| e.to_string()))?,
        None => Trainer::new(job.plant, job.config.clone(), job.seed).map_err(|e| e.to_string())?,
    };
    trainer
        .deliver_through(job.profile.clone())
        .map_err(|e| e.to_string())?;
    let twin = match &job.personalise {
        Some(p) => {
            let (twin, fitted) = match fit_twin(p, job.plant, stop) {
                Ok(fit) => fit,
                // Cancelled while indexing: nothing was found because nothing more was read.
                Err(_) if stop.load(Ordering::SeqCst) => return Ok(None),
                Err(e) => return Err(e),
            };
            let name = job.out_dir.join(TWIN_FILE).display().to_string();
            trainer.personalise(twin, name);
            if tx.send(TrainMsg::Twin(fitted)).is_err() {
                return Ok(None);
            }
            wake();
            Some(twin)
        }
        None => None,
    };
    for _ in 0..job.episodes {
        if stop.load(Ordering::SeqCst) {
            return Ok(None);
        }
        let report = trainer.run_episode().map_err(|e| e.to_string())?;
        let msg = TrainMsg::Episode {
            episode: report.episode,
            mean_abs_error_deg: report.mean_abs_error_deg,
            learning_s: report.learn.learning_s,
        };
        if tx.send(msg).is_err() {
            return Ok(None);
        }
        wake();
    }
    if stop.load(Ordering::SeqCst) {
        return Ok(None);
    }
    if job.head_refit_episodes > 0 && trainer.agent().has_fatigue_head() {
        fatigue_estimate::refit_head(
            trainer.agent_mut(),
            job.head_refit_episodes,
            fatigue_estimate::REFIT_SEED,
            Some(&job.profile),
            &HeadFit::default(),
        )
        .map_err(|e| e.to_string())?;
        if stop.load(Ordering::SeqCst) {
            return Ok(None);
        }
    }
    let agent = trainer.into_agent();
    agent.save(&job.out_dir).map_err(|e| e.to_string())?;
    if let Some(twin) = &twin {
        let path = job.out_dir.join(TWIN_FILE);
        crate::output::replace(&path, twin.to_toml().as_bytes())
            .map_err(|e| format!("writing {}: {e}", path.display()))?;
    }
    if job.probe_episodes > 0 {
        // When the live fatigue estimate may be shown: measured where the true fatigue is known.
        let seed = job.seed.wrapping_add(1);
        let samples =
            fatigue_estimate::collect(&agent, job.probe_episodes, seed, Some(&job.profile))
                .map_err(|e| e.to_string())?;
        let delivery = Some(job.profile.delivery_summary());
        if let Some(calibration) = Calibration::measure(
            &samples,
            DEFAULT_TOLERANCE,
            job.probe_episodes,
            seed,
            delivery,
        ) {
            calibration.save(&job.out_dir).map_err(|e| e.to_string())?;
        }
    }
    Ok(Some(job.out_dir.clone()))
}

/// The twin of the patient's newest recordings of `plant` that hold stimulation, and of their
/// newest calibration.
fn fit_twin(
    p: &Personalise,
    plant: Plant,
    stop: &AtomicBool,
) -> Result<(PatientParams, TwinFitted), String> {
    let index = RecordingsIndex::build(&p.recordings, &mut |_| {}, stop);
    let mut fitted = Vec::new();
    for path in twin_candidates(&index, &p.patient_id) {
        if fitted.len() == TWIN_RECORDINGS {
            break;
        }
        // Another plant's, cut off or never stimulated: not this twin's data.
        if let Ok(r) = Recording::open(&path)
            && r.info.plant == plant
            && replay_of(&r).is_ok()
        {
            fitted.push(r);
        }
    }
    let calibration = CalibrationRecord::newest_of(&p.recordings, &p.patient_id, plant);
    if fitted.is_empty() && calibration.is_none() {
        return Err(format!(
            "cannot personalise: {} holds no {plant} session or calibration of {} with \
             stimulation to fit a twin to",
            p.recordings.display(),
            p.patient_id
        ));
    }
    fitted.reverse();
    let data = TwinData {
        calibrations: calibration
            .iter()
            .map(|(path, r)| (r, path.display().to_string()))
            .collect(),
        recordings: &fitted,
    };
    let report = fit_recordings(&data, false, p.evaluations).map_err(|e| e.to_string())?;
    let fit = report.fit;
    Ok((
        fit.params,
        TwinFitted {
            recordings: fitted.iter().map(|r| r.path.clone()).collect(),
            calibration: calibration.map(|(path, _)| path),
            fit_rmse_deg: fit.fit_rmse_deg,
            population_fit_rmse_deg: fit.population_fit_rmse_deg,
            seconds: fit.seconds,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// Prepare's pre-training for a cyclist: through the cycling profile's levels, with the
    /// bike's recipe, a six-channel policy that loads for the bike and says how it was trained.
    #[test]
    fn a_cyclist_is_pretrained_through_the_cycling_profile() {
        let dir = tempfile::tempdir().unwrap();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/demo-cycling.toml");
        let profile = Profile::load(&path).unwrap();
        let mut config = RlConfig::default().recipe_for(profile.plant);
        (config.gradient_steps, config.model_steps) = (20, 2);
        let out_dir = dir.path().join("policy");
        let job = TrainJob {
            plant: profile.plant,
            config,
            episodes: 1,
            seed: 5,
            out_dir: out_dir.clone(),
            profile,
            probe_episodes: 1,
            head_refit_episodes: 1,
            personalise: None,
        };
        let training = Training::spawn(job, || {});
        let messages: Vec<TrainMsg> = training.rx.iter().collect();
        assert!(
            matches!(messages.first(), Some(TrainMsg::Episode { mean_abs_error_deg, .. }) if mean_abs_error_deg.is_finite()),
            "{messages:?}"
        );
        assert_eq!(messages.last(), Some(&TrainMsg::Saved(out_dir.clone())));
        let agent = Agent::load(&out_dir, Some(Plant::Cycling)).unwrap();
        assert_eq!(agent.channels().len(), 6);
        assert_eq!(agent.config.effort_penalty, 0.5);
        assert_eq!(
            agent.training.delivery.as_deref(),
            Some(
                "profile demo-cycling: levels up to 18 of 20, rise 3 per step, pulse-width resolution"
            )
        );
    }

    /// One personalised episode of the arm through the demo profile, saved to `out_dir`, with
    /// no fatigue refit or calibration.
    fn personalised_job(out_dir: &Path, personalise: Personalise) -> TrainJob {
        TrainJob {
            plant: Plant::VerticalArm,
            config: RlConfig::default(),
            episodes: 1,
            seed: 5,
            out_dir: out_dir.to_owned(),
            profile: Profile::demo(),
            probe_episodes: 0,
            head_refit_episodes: 0,
            personalise: Some(personalise),
        }
    }

    /// Personalising from files that hold no stimulated recording of the arm fails before any
    /// training, in words, and writes nothing.
    #[test]
    fn personalising_without_a_usable_recording_says_so_and_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let recordings = dir.path().join("recordings");
        std::fs::create_dir(&recordings).unwrap();
        std::fs::write(recordings.join("notes.mcap"), b"not an MCAP file").unwrap();
        let out_dir = dir.path().join("policy");
        let job = personalised_job(
            &out_dir,
            Personalise {
                recordings: recordings.clone(),
                patient_id: "demo".into(),
                evaluations: 10,
                continue_from: None,
            },
        );
        let messages: Vec<TrainMsg> = Training::spawn(job, || {}).rx.iter().collect();
        assert_eq!(
            messages,
            [TrainMsg::Failed(format!(
                "cannot personalise: {} holds no vertical-arm session or calibration of demo \
                 with stimulation to fit a twin to",
                recordings.display()
            ))]
        );
        assert!(!out_dir.exists());
    }

    /// The demo patient's calibration (levels 1..8) saved in `dir` as demo's, returned with
    /// its record.
    fn demo_calibration(dir: &Path) -> (PathBuf, CalibrationRecord) {
        use crate::closed_loop::{Clock, SimulatedRig};
        use crate::model::patient::{PatientParams, SimulatedPatient, rest_angle};
        use crate::safety::SafetyGate;
        use crate::session::calibration::burst;
        let mut profile = Profile::demo();
        profile.limits.max_level = 8;
        let clock = Clock::simulated();
        let plant = Plant::VerticalArm;
        let patient =
            SimulatedPatient::new(plant, PatientParams::typical(), rest_angle(plant), true);
        let mut rig = SimulatedRig::new(patient, clock.clone());
        let mut record = CalibrationRecord::new("demo", plant);
        let mut first = None;
        for level in 1..=8 {
            let b = burst(
                &mut rig,
                &mut SafetyGate::new(profile.clone()),
                0,
                level,
                &clock,
            )
            .unwrap();
            record.push(&b, first);
            first.get_or_insert(b.at);
        }
        let mine = dir.join("calibration demo 2026-12-18 10-00.json");
        record.save(&mine).unwrap();
        (mine, record)
    }

    /// Calibration bursts are a twin's data: with no session recorded yet, the patient's
    /// newest calibration is fitted alone; another patient's calibration is passed over.
    #[test]
    fn a_twin_is_fitted_to_the_patients_calibration_before_any_session() {
        let dir = tempfile::tempdir().unwrap();
        let plant = Plant::VerticalArm;
        let (mine, record) = demo_calibration(dir.path());
        let mut other = record.clone();
        other.patient_id = "someone else".into();
        other
            .save(
                &dir.path()
                    .join("calibration someone else 2026-12-18 11-00.json"),
            )
            .unwrap();
        let p = Personalise {
            recordings: dir.path().into(),
            patient_id: "demo".into(),
            evaluations: 40,
            continue_from: None,
        };
        let (_, fitted) = fit_twin(&p, plant, &AtomicBool::new(false)).unwrap();
        assert_eq!(fitted.calibration, Some(mine));
        assert!(fitted.recordings.is_empty());
        assert!(
            fitted.fit_rmse_deg < fitted.population_fit_rmse_deg,
            "{fitted:?}"
        );
    }

    /// Personalising can go on training a saved policy around the twin: the policy's own
    /// settings and episodes carry on, and the manifest names the twin.
    #[test]
    fn personalising_continues_the_chosen_policy_around_the_twin() {
        let dir = tempfile::tempdir().unwrap();
        demo_calibration(dir.path());
        let mut config = RlConfig::default().residual_on_arms(
            Plant::VerticalArm,
            crate::session::controller::pid_gains(&Profile::demo()),
        );
        (config.gradient_steps, config.model_steps) = (20, 2);
        let mut saved = Agent::new(Plant::VerticalArm, config).unwrap();
        saved.training.episodes = 7;
        let policy = dir.path().join("population");
        saved.save(&policy).unwrap();
        let out_dir = dir.path().join("personalised");
        let job = personalised_job(
            &out_dir,
            Personalise {
                recordings: dir.path().into(),
                patient_id: "demo".into(),
                evaluations: 40,
                continue_from: Some(policy),
            },
        );
        let messages: Vec<TrainMsg> = Training::spawn(job, || {}).rx.iter().collect();
        assert_eq!(messages.last(), Some(&TrainMsg::Saved(out_dir.clone())));
        let agent = Agent::load(&out_dir, Some(Plant::VerticalArm)).unwrap();
        assert_eq!(agent.training.episodes, 8, "the saved policy's 7, then 1");
        assert_eq!(
            agent.config.gradient_steps, 20,
            "the saved policy's settings"
        );
        assert!(agent.config.residual_on.is_some());
        assert_eq!(
            agent.training.around_twin,
            Some(out_dir.join(TWIN_FILE).display().to_string())
        );
    }
}
