//! One episode (the one step, paced, with the clinician's commands) and one rest (the learner
//! fine-tuning meanwhile).

use super::*;

impl Session {
    pub(super) fn run_episode(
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
        // The deadlines start once the stimulator is ready (Init acknowledged): its round trip
        // is not the first step's lateness.
        ticker.restart();
        let mut paused = false;
        // When the last pulses were sent (None after stimulation was off).
        let mut last_sent: Option<Instant> = None;
        // The fatigue estimate shown last: where the next episode starts from.
        let mut shown = None;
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
                target: Target::along(&trajectory, k, steps),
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
            shown = control.estimated_fatigue();
            self.out.send(SessionEvent::Step(StepSample::new(
                time_s,
                episode,
                &done.record,
                StepExtras {
                    estimated_fatigue: shown.clone(),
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
        controller.episode_ended(shown);
        Ok((log, limits))
    }

    /// Waits for the end of the current period (the next tick): an episode or a rest lasts
    /// whole periods. Only the emergency stop and Stop end it early; a pause asked for in this
    /// last period has nothing left to pause.
    pub(super) fn await_period_end(&mut self, ticker: &mut Ticker) -> Option<EndReason> {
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

    /// A rest: stimulation off for `rest_s`, the learner fine-tuning meanwhile on the episode
    /// just recorded (its log and start time).
    pub(super) fn rest(
        &mut self,
        episode: usize,
        (log, started_s): (&EpisodeLog, f64),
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
            let learning = learner.map(|learner| {
                std::thread::Builder::new()
                    .name("learner".into())
                    .spawn_scoped(scope, move || {
                        crate::control::rl::trainer::use_one_torch_thread();
                        learner.round(log, started_s)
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
                    Ok(Ok(round)) => self.out.send(SessionEvent::Learner {
                        time_s: self.now_s(),
                        update: LearnerUpdate {
                            after_episode: episode,
                            model_loss: round.learn.model_loss,
                            critic_loss: round.learn.sac.critic_loss,
                            alpha: round.learn.sac.alpha,
                            transitions: round.learn.transitions,
                            learning_s: round.seconds,
                            accepted: round.accepted,
                            trusted: round.trusted,
                            current_twin_rmse_deg: round.current_twin_rmse_deg,
                            candidate_twin_rmse_deg: round.candidate_twin_rmse_deg,
                            twin: round.twin,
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
