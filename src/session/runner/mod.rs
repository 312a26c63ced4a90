//! The session loop: one implementation for the simulated patient and the real rig.
//!
//! Each 100 ms step: take the newest elbow sample, ask the controller, pass its output through
//! the safety gate, apply the gate's pulses to the rig, publish what happened. Episodes alternate
//! with rests; during a rest stimulation is off and the learner fine-tunes the controller on the
//! episode just recorded, on its own thread, while the loop keeps watching the clock and the
//! clinician's commands. Every way out of the loop (end, stop, e-stop, fault, panic) stops the
//! rig: the rig sits in a guard whose drop sends Stop.
//!
//! The gate's state follows what was delivered: every Stop the loop sends (pause, end of an
//! episode) and every period with stimulation off (rests, pauses) tells the gate, so the first
//! pulse after it ramps from 0 and the continuous-stimulation timer restarts. A late step is
//! skipped, not caught up (see [`Ticker`]); the gate is told the real time since the last step.
//! A rig on a wire watches the session's emergency stop with its own watchdog thread, so the
//! button reaches the stimulator even while this thread is stuck, and a session handle dropped
//! (the window closed) waits at most [`HANDLE_DROP_WAIT`] for this thread.

use std::path::PathBuf;
use std::thread::JoinHandle;
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::model::patient::{PatientSpec, rest_angle};
use crate::profile::Profile;
use crate::safety::{EmergencyStop, LimitCounts, SafetyGate, StopReason};
use crate::task::builtin::TaskName;
use crate::task::episode::{ElbowState, EpisodeLog};
use crate::task::metrics::Metrics;
use crate::task::trajectory::Trajectory;
use crate::units::{ControllerKind, MuscleGroup, Plant};

use super::clock::{Pace, Ticker, Wake};
use super::controller::SessionController;
use super::events::{
    EndReason, FinalStop, LearnerUpdate, SessionEvent, SessionInfo, StepExtras, StepSample, Timing,
};
use super::recorder::{Attachment, RecordError, RecordSummary, Recorder};
use super::timing::TimingStats;

mod episode;
mod session;

use crate::closed_loop::Clock;
use crate::closed_loop::Target;
use crate::closed_loop::episode::start_episode;
use crate::closed_loop::rig::{Rig, RigFault, StopOnDrop, await_fresh_sample};
use crate::closed_loop::simulated::SimulatedRig;
use crate::closed_loop::step::{StepEnd, StepInput, step};
use crate::units::CONTROL_PERIOD_S;
use session::{Interrupt, Session};

/// Why a cycling session cannot fine-tune: the learner's twin, which judges every candidate, is
/// fitted to an arm's recordings only.
pub const NO_FINE_TUNING_ON_THE_BIKE: &str = "fine-tuning between episodes is not available on \
     the bike yet (the twin that judges each candidate is an arm's): run with fine-tuning off";

/// How long a session waits for the sensor's first sample before it gives up.
const SENSOR_WAIT: std::time::Duration = std::time::Duration::from_secs(2);

/// How often the session's last Stop is sent again while the stimulator does not acknowledge it.
const FINAL_STOP_RETRIES: usize = 5;

/// Longest a dropped [`SessionHandle`] waits for its session to end (the window closes within
/// 2 s whatever the session thread does; the watchdog has put Stop on the wire meanwhile).
pub const HANDLE_DROP_WAIT: std::time::Duration = std::time::Duration::from_millis(1500);

#[derive(Debug, Clone, PartialEq)]
pub enum ControllerChoice {
    Pid,
    Rl { policy: PathBuf },
}

#[derive(Debug, Clone, PartialEq)]
pub enum TaskChoice {
    Builtin(TaskName),
    Trajectory(PathBuf),
}

impl TaskChoice {
    fn label(&self) -> String {
        match self {
            TaskChoice::Builtin(t) => t.name().to_string(),
            TaskChoice::Trajectory(p) => p.display().to_string(),
        }
    }
}

/// Everything a session needs to know before it starts.
#[derive(Debug, Clone)]
pub struct SessionConfig {
    pub profile: Profile,
    /// `profile`'s version in its history (`profile::history::version_of`), recorded with the
    /// session.
    pub profile_version: Option<u32>,
    pub controller: ControllerChoice,
    pub task: TaskChoice,
    pub episodes: usize,
    /// Length of each episode, s (the task's targets repeat if it is shorter).
    pub episode_s: f64,
    /// Rest between episodes, s (stimulation off; fine-tuning runs).
    pub rest_s: f64,
    /// Fine-tune the learning controller during rests.
    pub fine_tune: bool,
    /// The clinician says the patient starts rested (no stimulation or exercise of these
    /// muscles shortly before): the first episode's fatigue estimate starts from none.
    pub rested_at_start: bool,
    pub pace: Pace,
    pub record: Option<PathBuf>,
    /// Seeds the random task's targets and the learner.
    pub seed: u64,
}

impl SessionConfig {
    /// A simulated or real session of `episodes` 3-minute episodes with 1-minute rests.
    pub fn new(profile: Profile, controller: ControllerChoice, task: TaskChoice) -> Self {
        Self {
            profile,
            profile_version: None,
            controller,
            task,
            episodes: 1,
            episode_s: 180.0,
            rest_s: 60.0,
            fine_tune: true,
            rested_at_start: true,
            pace: Pace::RealTime,
            record: None,
            seed: 0,
        }
    }
}

/// Which patient the session drives.
#[allow(clippy::large_enum_variant)] // one per session, moved once: boxing buys nothing
pub enum RigChoice {
    /// The built-in simulated patient: an arm at rest, or a cyclist whose crank is pushed off
    /// at each episode's start.
    Simulated { patient: PatientSpec },
    /// The RehaStim 1 and the elbow sensor on these ports (real or emulated), opened on the
    /// session thread: whoever starts the session (the GUI) never waits on a port.
    Hardware {
        stimulator: PathBuf,
        sensor: PathBuf,
    },
    /// Any other rig, already open.
    Other(Box<dyn Rig>),
}

impl RigChoice {
    /// Opens the rig, checks that it drives the profile's plant, and hands it the emergency
    /// stop of whoever drives it (a rig on a wire watches it with its watchdog).
    /// A simulated patient's samples are stamped with `clock`.
    pub fn open(
        self,
        profile: &Profile,
        estop: &EmergencyStop,
        clock: &Clock,
    ) -> Result<Box<dyn Rig>, String> {
        let plant = profile.plant;
        let mut rig: Box<dyn Rig> = match self {
            RigChoice::Simulated { patient } => Box::new(SimulatedRig::new(
                patient.simulate(plant, rest_angle(plant), true)?,
                clock.clone(),
            )),
            RigChoice::Hardware { stimulator, sensor } => {
                super::hardware::open_rig(profile, &stimulator, &sensor)
                    .map_err(|e| e.to_string())?
            }
            RigChoice::Other(rig) => rig,
        };
        let needed = plant.channels();
        if rig.channels() != needed {
            return Err(format!(
                "channels: the rig drives {:?}, the profile's plant needs {needed:?}",
                rig.channels()
            ));
        }
        rig.watch_emergency_stop(estop);
        rig.use_clock(clock);
        Ok(rig)
    }
}

/// What the clinician can ask of a running session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SessionCommand {
    Pause,
    Resume,
    Stop,
    /// Wakes the loop at once after the emergency stop was pressed.
    Wake,
}

/// Why a session could not be started or joined. Everything that goes wrong once it runs (the
/// rig, the recording, the controller) is its outcome's [`EndReason`], published once as its
/// Ended event.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("profile {0}")]
    Profile(String),
    #[error(transparent)]
    Input(#[from] crate::input::InputError),
    #[error("the session thread failed: {0}")]
    Thread(String),
}

/// How a session went.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionOutcome {
    pub reason: EndReason,
    pub episodes: Vec<Metrics>,
    pub timing: Timing,
    /// The recording's summary, or why it failed; None when not recording.
    pub recorded: Option<Result<RecordSummary, String>>,
}

impl SessionOutcome {
    /// A session that ended before it stimulated (a port that would not open, a recording that
    /// could not start): the same fault its Ended event published.
    fn not_started(why: String) -> Self {
        Self {
            reason: EndReason::Fault(why),
            episodes: Vec::new(),
            timing: Timing::default(),
            recorded: None,
        }
    }
}

/// A session running on its own thread.
pub struct SessionHandle {
    events: Receiver<SessionEvent>,
    commands: Sender<SessionCommand>,
    estop: EmergencyStop,
    thread: Option<JoinHandle<Result<SessionOutcome, SessionError>>>,
    /// Ctrl-C, SIGTERM and panics press this session's emergency stop while it runs.
    _signals: crate::hw::shutdown::EstopRegistration,
}

impl SessionHandle {
    /// Checks the configuration and starts the session thread; `wake` is called after every
    /// event (the GUI's `request_repaint`).
    pub fn spawn(
        config: SessionConfig,
        rig: RigChoice,
        wake: impl Fn() + Send + 'static,
    ) -> Result<Self, SessionError> {
        if let Some(problem) = config.profile.problem() {
            return Err(SessionError::Profile(problem));
        }
        let learns = config.fine_tune && matches!(config.controller, ControllerChoice::Rl { .. });
        if learns && config.profile.plant == Plant::Cycling {
            return Err(SessionError::Profile(NO_FINE_TUNING_ON_THE_BIKE.into()));
        }
        let trajectory = match &config.task {
            TaskChoice::Builtin(_) => None,
            TaskChoice::Trajectory(path) => {
                Some(Trajectory::load_csv(path, config.profile.plant.tracking())?)
            }
        };
        let gate = SafetyGate::new(config.profile.clone());
        let estop = gate.emergency_stop();
        let clock = config.pace.clock();
        // Rigs already at hand are checked here; ports are opened on the session thread.
        let rig = match rig {
            RigChoice::Hardware { .. } => Err(rig),
            other => Ok(other
                .open(&config.profile, &estop, &clock)
                .map_err(SessionError::Profile)?),
        };
        let thread_estop = estop.clone();
        let (event_tx, events) = crossbeam_channel::unbounded();
        let (commands, command_rx) = crossbeam_channel::unbounded();
        let publisher = Publisher::new(event_tx, Box::new(wake));
        let thread = std::thread::Builder::new()
            .name("session".into())
            .spawn(move || {
                let rig =
                    match rig.or_else(|ports| ports.open(&config.profile, &thread_estop, &clock)) {
                        Ok(rig) => rig,
                        Err(why) => {
                            // Nothing was stimulated: the session ends before it starts.
                            publisher.send(SessionEvent::Ended {
                                time_s: 0.0,
                                reason: EndReason::Fault(why.clone()),
                                timing: Timing::default(),
                                stop: FinalStop::Confirmed,
                            });
                            return Ok(SessionOutcome::not_started(why));
                        }
                    };
                let session = Session {
                    config,
                    trajectory,
                    gate,
                    rig: StopOnDrop(rig),
                    commands: command_rx,
                    out: publisher,
                    clock_start: clock.now(),
                    clock,
                };
                session.run()
            })
            .map_err(|e| SessionError::Thread(e.to_string()))?;
        Ok(Self {
            events,
            commands,
            _signals: crate::hw::shutdown::register_emergency_stop(estop.clone()),
            estop,
            thread: Some(thread),
        })
    }

    pub fn events(&self) -> &Receiver<SessionEvent> {
        &self.events
    }

    /// The emergency stop, to press from any thread.
    pub fn emergency_stop(&self) -> EmergencyStop {
        self.estop.clone()
    }

    /// Presses the emergency stop and wakes the loop at once.
    pub fn press_emergency_stop(&self) {
        self.estop.press();
        let _ = self.commands.send(SessionCommand::Wake);
    }

    pub fn pause(&self) {
        let _ = self.commands.send(SessionCommand::Pause);
    }

    pub fn resume(&self) {
        let _ = self.commands.send(SessionCommand::Resume);
    }

    pub fn stop(&self) {
        let _ = self.commands.send(SessionCommand::Stop);
    }

    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Waits for the end of the session.
    pub fn join(mut self) -> Result<SessionOutcome, SessionError> {
        self.wait()
    }

    fn wait(&mut self) -> Result<SessionOutcome, SessionError> {
        let thread = self
            .thread
            .take()
            .ok_or_else(|| SessionError::Thread("already joined".into()))?;
        thread.join().map_err(|_| {
            SessionError::Thread("the session thread panicked (the rig was stopped)".into())
        })?
    }
}

impl Drop for SessionHandle {
    /// A handle dropped (window closed, caller gone) stops its session, waiting at most
    /// [`HANDLE_DROP_WAIT`]. A session thread stuck longer gets the emergency stop, which the
    /// rig's watchdog puts on the wire without it, and is left behind (the process's exit
    /// writes Stop to every open port once more).
    fn drop(&mut self) {
        let Some(thread) = self.thread.take() else {
            return;
        };
        self.stop();
        let deadline = Instant::now() + HANDLE_DROP_WAIT;
        while !thread.is_finished() && Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        if thread.is_finished() {
            let _ = thread.join();
        } else {
            tracing::error!("the session thread did not end in time: emergency stop pressed");
            self.press_emergency_stop();
        }
    }
}

/// Sends events to every subscriber and wakes the GUI.
struct Publisher {
    sinks: Vec<Sender<SessionEvent>>,
    wake: Box<dyn Fn() + Send>,
}

impl Publisher {
    fn new(sink: Sender<SessionEvent>, wake: Box<dyn Fn() + Send>) -> Self {
        Self {
            sinks: vec![sink],
            wake,
        }
    }

    fn send(&self, event: SessionEvent) {
        for sink in &self.sinks {
            // A subscriber that went away (GUI closed) must not stop the session.
            let _ = sink.send(event.clone());
        }
        (self.wake)();
    }
}
