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

use crate::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use crate::profile::Profile;
use crate::safety::{EmergencyStop, LimitCounts, SafetyGate, StopReason};
use crate::task::builtin::TaskName;
use crate::task::episode::{ElbowState, EpisodeLog};
use crate::task::metrics::Metrics;
use crate::task::trajectory::Trajectory;
use crate::units::{MuscleGroup, Plant};

use super::clock::{Pace, Ticker, Wake};
use super::controller::{SessionController, fine_tune};
use super::events::{
    EndReason, FinalStop, LearnerUpdate, SessionEvent, SessionInfo, StepExtras, StepSample, Timing,
};
use super::recorder::{Attachment, RecordError, RecordSummary, Recorder};
use super::timing::TimingStats;
use crate::closed_loop::Clock;
use crate::closed_loop::episode::{start_episode, target_of_step};
use crate::closed_loop::rig::{Rig, RigFault, StopOnDrop, await_fresh_sample};
use crate::closed_loop::simulated::SimulatedRig;
use crate::closed_loop::step::{StepEnd, StepInput, step};
use crate::units::CONTROL_PERIOD_S;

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
    pub controller: ControllerChoice,
    pub task: TaskChoice,
    pub episodes: usize,
    /// Length of each episode, s (the task's targets repeat if it is shorter).
    pub episode_s: f64,
    /// Rest between episodes, s (stimulation off; fine-tuning runs).
    pub rest_s: f64,
    /// Fine-tune the learning controller during rests.
    pub fine_tune: bool,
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
            controller,
            task,
            episodes: 1,
            episode_s: 180.0,
            rest_s: 60.0,
            fine_tune: true,
            pace: Pace::RealTime,
            record: None,
            seed: 0,
        }
    }
}

/// Which patient the session drives.
pub enum RigChoice {
    /// The built-in simulated patient, starting at rest.
    Simulated { patient: PatientParams },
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
                SimulatedPatient::new(plant, patient, rest_angle(plant), true),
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

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("profile {0}")]
    Profile(String),
    #[error(transparent)]
    Input(#[from] crate::input::InputError),
    #[error("controller: {0}")]
    Controller(String),
    #[error("recording: {0}")]
    Recording(String),
    #[error("rig: {0}")]
    Rig(String),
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
        let trajectory = match &config.task {
            TaskChoice::Builtin(_) => None,
            TaskChoice::Trajectory(path) => Some(Trajectory::load_csv(path)?),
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
                            return Err(SessionError::Rig(why));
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

struct Session {
    config: SessionConfig,
    trajectory: Option<Trajectory>,
    gate: SafetyGate,
    rig: StopOnDrop,
    commands: Receiver<SessionCommand>,
    out: Publisher,
    clock: Clock,
    clock_start: Instant,
}

/// How an episode or a rest ended, when not by running its course.
enum Interrupt {
    End(EndReason),
}

impl Session {
    /// Session time on the session's clock (wall or simulated), s.
    fn now_s(&self) -> f64 {
        self.clock
            .now()
            .saturating_duration_since(self.clock_start)
            .as_secs_f64()
    }

    fn run(mut self) -> Result<SessionOutcome, SessionError> {
        let plant = self.config.profile.plant;
        let channels = self.rig.0.channels().to_vec();
        let mut controller = match &self.config.controller {
            ControllerChoice::Pid => Ok(SessionController::pid(plant, channels.len())),
            ControllerChoice::Rl { policy } => {
                SessionController::rl(policy, &self.config.profile, self.config.seed)
                    .map_err(|e| SessionError::Controller(e.to_string()))
            }
        };
        let info = self.info(plant, &channels);
        let recorder = match self.start_recorder(&info) {
            Ok(recorder) => recorder,
            Err(why) => {
                // Nothing was stimulated: a session that cannot be recorded does not start.
                self.out.send(SessionEvent::Ended {
                    time_s: 0.0,
                    reason: EndReason::Fault(why.clone()),
                    timing: Timing::default(),
                    stop: FinalStop::Confirmed,
                });
                return Err(SessionError::Recording(why));
            }
        };
        self.out.send(SessionEvent::Started(Box::new(info)));
        let mut ticker = Ticker::new(self.clock.clone(), CONTROL_PERIOD_S);
        let mut timing = TimingStats::default();
        let mut episodes = Vec::new();
        let reason = match controller.as_mut() {
            Err(e) => EndReason::Fault(e.to_string()),
            Ok(controller) => self
                .run_episodes(controller, &mut ticker, &mut timing, &mut episodes)
                .unwrap_or_else(|Interrupt::End(reason)| reason),
        };
        // Stop before anything else, then tell everyone.
        if self.gate.stop_reason().is_none() {
            self.publish_stop(StopReason::SessionEnded);
        }
        let stopped = self.final_stop();
        let stop = match &stopped {
            Ok(()) => FinalStop::Confirmed,
            Err(e) => FinalStop::Unconfirmed(e.to_string()),
        };
        let reason = match (reason, stopped) {
            (EndReason::Completed | EndReason::StoppedByUser, Err(e)) => {
                EndReason::Fault(format!("sending Stop at the end: {e}"))
            }
            (reason, _) => reason,
        };
        let timing = timing.summary();
        self.out.send(SessionEvent::Ended {
            time_s: self.now_s(),
            reason: reason.clone(),
            timing,
            stop,
        });
        // Closing the recorder's channel ends its file.
        self.out.sinks.truncate(1);
        let recorded = recorder.map(|r| {
            r.join()
                .map_err(|_| "the recorder thread panicked".to_string())
                .and_then(|r| r.map_err(|e| e.to_string()))
        });
        controller?;
        Ok(SessionOutcome {
            reason,
            episodes,
            timing,
            recorded,
        })
    }

    /// Sends the session's last Stop, again every 100 ms for up to half a second while it is
    /// not acknowledged (a device that refuses for a moment); the last failure if it never is.
    fn final_stop(&mut self) -> Result<(), RigFault> {
        let mut result = self.rig.0.stop();
        for _ in 0..FINAL_STOP_RETRIES {
            if result.is_ok() {
                break;
            }
            if self.config.pace == Pace::RealTime {
                std::thread::sleep(std::time::Duration::from_secs_f64(CONTROL_PERIOD_S));
            }
            result = self.rig.0.stop();
        }
        result
    }

    fn info(&self, plant: Plant, channels: &[MuscleGroup]) -> SessionInfo {
        let c = &self.config;
        SessionInfo {
            profile: c.profile.clone(),
            plant,
            channels: channels.to_vec(),
            controller: match c.controller {
                ControllerChoice::Pid => "pid".into(),
                ControllerChoice::Rl { .. } => "rl".into(),
            },
            policy: match &c.controller {
                ControllerChoice::Pid => None,
                ControllerChoice::Rl { policy } => Some(policy.clone()),
            },
            simulated: self.rig.0.true_fatigue().is_some(),
            task: c.task.label(),
            episodes: c.episodes,
            episode_s: c.episode_s,
            rest_s: c.rest_s,
            software_version: env!("CARGO_PKG_VERSION").into(),
            started_unix_ns: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64),
        }
    }

    /// Starts recording to the configured file, with the policy's files as attachments.
    fn start_recorder(
        &mut self,
        info: &SessionInfo,
    ) -> Result<Option<JoinHandle<Result<RecordSummary, RecordError>>>, String> {
        let Some(path) = self.config.record.clone() else {
            return Ok(None);
        };
        let attachments = match &self.config.controller {
            ControllerChoice::Pid => Vec::new(),
            ControllerChoice::Rl { policy } => {
                Attachment::read_folder(policy).map_err(|e| e.to_string())?
            }
        };
        let recorder = Recorder::create(&path, info, &attachments).map_err(|e| e.to_string())?;
        let (tx, rx) = crossbeam_channel::unbounded();
        self.out.sinks.push(tx);
        Ok(Some(recorder.spawn(rx)))
    }

    fn publish_stop(&mut self, reason: StopReason) {
        let decision = self.gate.stop(reason);
        let time_s = self.now_s();
        for event in decision.events {
            self.out.send(SessionEvent::Safety { time_s, event });
        }
    }

    fn trajectory(&self, episode: usize) -> Trajectory {
        match (&self.trajectory, &self.config.task) {
            (Some(t), _) => t.clone(),
            (None, TaskChoice::Builtin(task)) => {
                let mut rng =
                    ChaCha8Rng::seed_from_u64(self.config.seed.wrapping_add(episode as u64));
                task.trajectory(self.config.profile.plant, &mut rng)
            }
            // Loaded in `spawn`.
            (None, TaskChoice::Trajectory(_)) => Trajectory::from_degrees(&[(0.0, 0.0)]),
        }
    }

    fn run_episodes(
        &mut self,
        controller: &mut SessionController,
        ticker: &mut Ticker,
        timing: &mut TimingStats,
        episodes: &mut Vec<Metrics>,
    ) -> Result<EndReason, Interrupt> {
        for episode in 0..self.config.episodes {
            self.await_sensor()?;
            ticker.restart();
            let (log, limits) = self.run_episode(episode, controller, ticker, timing)?;
            let metrics = log.metrics();
            episodes.push(metrics);
            self.out.send(SessionEvent::EpisodeEnded {
                time_s: self.now_s(),
                episode,
                metrics,
                limits,
            });
            if episode + 1 < self.config.episodes {
                self.stop_stimulation()?;
                self.rest(episode, &log, controller, ticker)?;
            }
        }
        Ok(EndReason::Completed)
    }

    /// Sends Stop (a pause, the end of an episode): the gate then ramps from 0 again.
    fn stop_stimulation(&mut self) -> Result<(), Interrupt> {
        self.gate.delivered_off();
        self.rig.0.stop().map_err(|e| self.fault(e))
    }

    /// Waits for a fresh elbow sample before stimulating, and refuses to start on one the gate
    /// would refuse (not calibrated, faulty, out of range): nothing is sent before that.
    fn await_sensor(&mut self) -> Result<(), Interrupt> {
        let fresh = std::time::Duration::from_millis(u64::from(
            self.config.profile.limits.sensor_timeout_ms,
        ));
        let sample = await_fresh_sample(self.rig.0.as_mut(), &self.clock, fresh, SENSOR_WAIT)
            .map_err(|e| self.fault(e))?;
        match self
            .gate
            .sensor_problem(Some(sample.reading(self.clock.now())))
        {
            None => Ok(()),
            Some(reason) => {
                self.publish_stop(reason.clone());
                Err(Interrupt::End(EndReason::Safety(reason.to_string())))
            }
        }
    }

    fn fault(&mut self, fault: RigFault) -> Interrupt {
        // The rig's watchdog writes Stop for a pressed emergency stop by itself, and the driver
        // may meet that Stop's ack first: the stop is the clinician's, not a fault.
        if self.gate.emergency_stop().is_pressed() {
            let reason = self.emergency_reason();
            self.publish_stop(reason.clone());
            return Interrupt::End(EndReason::Safety(reason.to_string()));
        }
        let why = fault.to_string();
        self.publish_stop(StopReason::Stimulator(why.clone()));
        Interrupt::End(EndReason::Fault(why))
    }

    /// Why the emergency stop is pressed: a signal asking the process to end, or the clinician.
    fn emergency_reason(&self) -> StopReason {
        match crate::hw::shutdown::termination_signal() {
            Some(sig) => StopReason::Signal(crate::hw::shutdown::signal_name(sig)),
            None => StopReason::EmergencyStop,
        }
    }

    /// Handles a wake that is not a tick; returns the end it causes, if any.
    fn command(&mut self, wake: Wake<SessionCommand>, paused: &mut bool) -> Option<EndReason> {
        match wake {
            Wake::Tick { .. } | Wake::Command(SessionCommand::Wake) => None,
            Wake::EmergencyStop => {
                let reason = self.emergency_reason();
                self.publish_stop(reason.clone());
                Some(EndReason::Safety(reason.to_string()))
            }
            Wake::Command(SessionCommand::Stop) => Some(EndReason::StoppedByUser),
            Wake::Command(SessionCommand::Pause) => {
                if !*paused {
                    *paused = true;
                    self.out.send(SessionEvent::Paused {
                        time_s: self.now_s(),
                    });
                }
                None
            }
            Wake::Command(SessionCommand::Resume) => {
                if *paused {
                    *paused = false;
                    self.out.send(SessionEvent::Resumed {
                        time_s: self.now_s(),
                    });
                }
                None
            }
        }
    }

    fn run_episode(
        &mut self,
        episode: usize,
        controller: &mut SessionController,
        ticker: &mut Ticker,
        timing: &mut TimingStats,
    ) -> Result<(EpisodeLog, LimitCounts), Interrupt> {
        let trajectory = self.trajectory(episode);
        let steps = (self.config.episode_s / CONTROL_PERIOD_S).round() as usize;
        let mut control = controller.episode();
        // A new episode ramps from 0, whatever the last one ended on.
        if let Err(e) = start_episode(self.rig.0.as_mut(), &mut control, &mut self.gate) {
            return Err(self.fault(e));
        }
        let mut log = EpisodeLog::new(self.rig.0.channels().to_vec());
        log.records.reserve(steps);
        let mut limits = LimitCounts::default();
        self.out.send(SessionEvent::EpisodeStarted {
            time_s: self.now_s(),
            episode,
        });
        let mut paused = false;
        // When the last pulses were sent (None after stimulation was off).
        let mut last_sent: Option<Instant> = None;
        let mut k = 0;
        while k < steps {
            let wake = ticker.wait(&self.commands, &self.gate.emergency_stop());
            let (jitter_us, missed) = match wake {
                Wake::Tick { jitter_us, missed } => (jitter_us, missed),
                other => {
                    let was_paused = paused;
                    if let Some(end) = self.command(other, &mut paused) {
                        return Err(Interrupt::End(end));
                    }
                    if paused && !was_paused {
                        self.stop_stimulation()?;
                        last_sent = None;
                    } else if was_paused && !paused {
                        self.rig.0.start().map_err(|e| self.fault(e))?;
                        ticker.restart();
                    }
                    continue;
                }
            };
            if paused {
                self.gate.delivered_off();
                self.rig.0.idle(CONTROL_PERIOD_S);
                continue;
            }
            timing.missed(missed);
            let taken = self.clock.now();
            // The gate's timers count the time since the last step was sent: longer after a
            // late step (the stimulator kept the last pulses meanwhile).
            let dt_s = last_sent.map_or(CONTROL_PERIOD_S, |at| {
                taken.saturating_duration_since(at).as_secs_f64()
            });
            let time_s = self.now_s();
            let input = StepInput {
                step: k,
                target_rad: target_of_step(&trajectory, k),
                dt_s,
                now: taken,
            };
            let done = match step(self.rig.0.as_mut(), &mut control, &mut self.gate, input) {
                Ok(done) => done,
                Err(StepEnd::Stopped { reason, events }) => {
                    for event in events {
                        self.out.send(SessionEvent::Safety { time_s, event });
                    }
                    return Err(Interrupt::End(EndReason::Safety(reason.to_string())));
                }
                Err(StepEnd::Fault(e)) => return Err(self.fault(e)),
            };
            last_sent = Some(self.clock.now());
            let latency_us = self
                .clock
                .now()
                .saturating_duration_since(taken)
                .as_micros() as u64;
            timing.add(latency_us, jitter_us, done.sensor_age_us);
            limits.add(done.limited);
            self.out.send(SessionEvent::Step(StepSample::new(
                time_s,
                episode,
                &done.record,
                StepExtras {
                    estimated_fatigue: control.estimated_fatigue(),
                    hidden: control.hidden(),
                    latency_us,
                    sensor_age_us: done.sensor_age_us,
                    jitter_us,
                },
            )));
            log.records.push(done.record);
            k += 1;
        }
        // The last step's pulses last a whole period: the episode ends at the next deadline,
        // where the elbow's end closes the learner's last transition.
        if let Some(end) = self.await_period_end(ticker) {
            return Err(Interrupt::End(end));
        }
        log.end = self.rig.0.sample().map(|s| ElbowState {
            angle_deg: s.angle_deg,
            velocity_deg_s: s.velocity_deg_s,
        });
        Ok((log, limits))
    }

    /// Waits for the end of the current period (the next tick): an episode or a rest lasts
    /// whole periods. Only the emergency stop and Stop end it early; a pause asked for in this
    /// last period has nothing left to pause.
    fn await_period_end(&mut self, ticker: &mut Ticker) -> Option<EndReason> {
        loop {
            match ticker.wait(&self.commands, &self.gate.emergency_stop()) {
                Wake::Tick { .. } => return None,
                wake @ (Wake::EmergencyStop | Wake::Command(SessionCommand::Stop)) => {
                    return self.command(wake, &mut false);
                }
                Wake::Command(_) => {}
            }
        }
    }

    /// A rest: stimulation off for `rest_s`, the learner fine-tuning meanwhile.
    fn rest(
        &mut self,
        episode: usize,
        log: &EpisodeLog,
        controller: &mut SessionController,
        ticker: &mut Ticker,
    ) -> Result<(), Interrupt> {
        self.out.send(SessionEvent::RestStarted {
            time_s: self.now_s(),
            seconds: self.config.rest_s,
        });
        ticker.restart();
        let steps = (self.config.rest_s / CONTROL_PERIOD_S).round() as usize;
        let learner = if self.config.fine_tune {
            controller.learner()
        } else {
            None
        };
        std::thread::scope(|scope| {
            let learning = learner.map(|trainer| {
                std::thread::Builder::new()
                    .name("learner".into())
                    .spawn_scoped(scope, move || {
                        crate::control::rl::trainer::use_one_torch_thread();
                        fine_tune(trainer, log)
                    })
            });
            let mut paused = false;
            let mut interrupted = None;
            let mut k = 0;
            while k < steps && interrupted.is_none() {
                match ticker.wait(&self.commands, &self.gate.emergency_stop()) {
                    Wake::Tick { missed, .. } => {
                        self.gate.delivered_off();
                        self.rig.0.idle(CONTROL_PERIOD_S);
                        k += 1 + missed as usize;
                    }
                    other => interrupted = self.command(other, &mut paused).map(Interrupt::End),
                }
            }
            if interrupted.is_none() && steps > 0 {
                interrupted = self.await_period_end(ticker).map(Interrupt::End);
            }
            // The learner finishes its round even when the session ends (it cannot be cut short).
            match learning {
                Some(Ok(handle)) => match handle.join() {
                    Ok(Ok(report)) => self.out.send(SessionEvent::Learner {
                        time_s: self.now_s(),
                        update: LearnerUpdate {
                            after_episode: episode,
                            model_loss: report.model_loss,
                            critic_loss: report.sac.critic_loss,
                            alpha: report.sac.alpha,
                            transitions: report.transitions,
                            learning_s: report.learning_s,
                        },
                    }),
                    Ok(Err(e)) => tracing::warn!("fine-tuning failed, weights kept: {e}"),
                    Err(_) => tracing::warn!("the learner panicked, weights kept"),
                },
                Some(Err(e)) => tracing::warn!("no learner thread: {e}"),
                None => {}
            }
            interrupted.map_or(Ok(()), Err)
        })
    }
}
