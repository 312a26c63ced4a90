//! The session thread's state and its course: episodes and rests in order, the last Stop, the
//! recording and what every way out publishes.

use super::*;

pub(super) struct Session {
    pub(super) config: SessionConfig,
    pub(super) trajectory: Option<Trajectory>,
    pub(super) gate: SafetyGate,
    pub(super) rig: StopOnDrop,
    pub(super) commands: Receiver<SessionCommand>,
    pub(super) out: Publisher,
    pub(super) clock: Clock,
    pub(super) clock_start: Instant,
}

/// How an episode or a rest ended, when not by running its course.
pub(super) enum Interrupt {
    End(EndReason),
}

impl Session {
    /// Session time on the session's clock (wall or simulated), s.
    pub(super) fn now_s(&self) -> f64 {
        self.clock
            .now()
            .saturating_duration_since(self.clock_start)
            .as_secs_f64()
    }

    pub(super) fn run(mut self) -> Result<SessionOutcome, SessionError> {
        let plant = self.config.profile.plant;
        let channels = self.rig.0.channels().to_vec();
        let mut controller = match &self.config.controller {
            ControllerChoice::Pid => Ok(SessionController::pid(&self.config.profile)),
            ControllerChoice::Rl { policy } => {
                SessionController::rl(policy, &self.config.profile, self.config.seed)
                    .map_err(|e| format!("controller: {e}"))
            }
        };
        if self.config.rested_at_start
            && let Ok(controller) = &mut controller
        {
            controller.patient_rested();
        }
        let mut info = self.info(plant, &channels);
        info.fatigue_estimate_after_s = controller
            .as_ref()
            .ok()
            .and_then(SessionController::fatigue_estimate_after_s);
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
                return Ok(SessionOutcome::not_started(why));
            }
        };
        self.out.send(SessionEvent::Started(Box::new(info)));
        let mut ticker = Ticker::new(self.clock.clone(), CONTROL_PERIOD_S);
        let mut timing = TimingStats::default();
        let mut episodes = Vec::new();
        let reason = match controller.as_mut() {
            Err(why) => EndReason::Fault(why.clone()),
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
        Ok(SessionOutcome {
            reason,
            episodes,
            timing,
            recorded,
        })
    }

    /// Sends the session's last Stop, again every 100 ms for up to half a second while it is
    /// not acknowledged (a device that refuses for a moment); the last failure if it never is.
    pub(super) fn final_stop(&mut self) -> Result<(), RigFault> {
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

    pub(super) fn info(&self, plant: Plant, channels: &[MuscleGroup]) -> SessionInfo {
        let c = &self.config;
        SessionInfo {
            profile: c.profile.clone(),
            plant,
            channels: channels.to_vec(),
            controller: match c.controller {
                ControllerChoice::Pid => ControllerKind::Pid,
                ControllerChoice::Rl { .. } => ControllerKind::Rl,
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
            fatigue_estimate_after_s: None,
            profile_version: c.profile_version,
        }
    }

    /// Starts recording to the configured file, with the policy's files as attachments.
    pub(super) fn start_recorder(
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

    pub(super) fn publish_stop(&mut self, reason: StopReason) {
        let decision = self.gate.stop(reason);
        let time_s = self.now_s();
        for event in decision.events {
            self.out.send(SessionEvent::Safety { time_s, event });
        }
    }

    pub(super) fn trajectory(&self, episode: usize) -> Trajectory {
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

    pub(super) fn run_episodes(
        &mut self,
        controller: &mut SessionController,
        ticker: &mut Ticker,
        timing: &mut TimingStats,
        episodes: &mut Vec<Metrics>,
    ) -> Result<EndReason, Interrupt> {
        for episode in 0..self.config.episodes {
            self.await_sensor()?;
            let started_s = self.now_s();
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
                self.rest(episode, (&log, started_s), controller, ticker)?;
                controller.rested_for(self.config.rest_s);
            }
        }
        Ok(EndReason::Completed)
    }

    /// Sends Stop (a pause, the end of an episode): the gate then ramps from 0 again.
    pub(super) fn stop_stimulation(&mut self) -> Result<(), Interrupt> {
        self.gate.delivered_off();
        self.rig.0.stop().map_err(|e| self.fault(e))
    }

    /// Waits for a fresh elbow sample before stimulating, and refuses to start on one the gate
    /// would refuse (not calibrated, faulty, out of range): nothing is sent before that.
    pub(super) fn await_sensor(&mut self) -> Result<(), Interrupt> {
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

    pub(super) fn fault(&mut self, fault: RigFault) -> Interrupt {
        // The rig's watchdog writes Stop for a pressed emergency stop by itself, and the driver
        // may meet that Stop's ack first: the stop is the clinician's, not a fault.
        if self.gate.emergency_stop().is_pressed() {
            let reason = self.emergency_reason();
            self.publish_stop(reason.clone());
            return Interrupt::End(EndReason::Safety(reason.to_string()));
        }
        self.publish_stop(fault.stop_reason());
        Interrupt::End(EndReason::Rig(fault))
    }

    /// Why the emergency stop is pressed: a signal asking the process to end, or the clinician.
    pub(super) fn emergency_reason(&self) -> StopReason {
        match crate::hw::shutdown::termination_signal() {
            Some(sig) => StopReason::Signal(crate::hw::shutdown::signal_name(sig)),
            None => StopReason::EmergencyStop,
        }
    }

    /// Handles a wake that is not a tick; returns the end it causes, if any.
    pub(super) fn command(
        &mut self,
        wake: Wake<SessionCommand>,
        paused: &mut bool,
    ) -> Option<EndReason> {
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
}
