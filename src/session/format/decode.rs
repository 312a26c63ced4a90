//! Messages to events: [`decode_event`] for the topics of one message per event, and
//! [`StepAssembler`], which joins a step's messages back into a [`StepSample`].

use serde::Deserialize;

use super::Topic;
use super::messages::{
    ControllerMsg, CrankMsg, CrankTargetMsg, ElbowMsg, EndKind, EpisodeMsg, FatigueMsg, LearnerMsg,
    SafetyMsg, SessionMsg, StimulationMsg, TargetMsg,
};
use crate::closed_loop::RigFault;
use crate::session::events::{EndReason, FinalStop, LearnerUpdate, SessionEvent, StepSample};
use crate::units::{DEG_S_PER_RPM, Intensity, Level};

/// Why a message could not be turned back into an event.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("{topic}: {error}")]
    Json { topic: &'static str, error: String },
    #[error("{0}")]
    Step(String),
}

fn parse<'a, T: Deserialize<'a>>(topic: Topic, data: &'a [u8]) -> Result<T, DecodeError> {
    serde_json::from_slice(data).map_err(|e| DecodeError::Json {
        topic: topic.name(),
        error: e.to_string(),
    })
}

/// The event of a message on a topic that is not a step topic.
pub fn decode_event(topic: Topic, data: &[u8]) -> Result<SessionEvent, DecodeError> {
    Ok(match topic {
        Topic::Session => match parse::<SessionMsg>(topic, data)? {
            SessionMsg::Started { info } => SessionEvent::Started(info),
            SessionMsg::Paused { time_s } => SessionEvent::Paused { time_s },
            SessionMsg::Resumed { time_s } => SessionEvent::Resumed { time_s },
            SessionMsg::Ended {
                time_s,
                reason,
                detail,
                timing,
                stop_unconfirmed,
            } => SessionEvent::Ended {
                time_s,
                timing,
                stop: stop_unconfirmed.map_or(FinalStop::Confirmed, FinalStop::Unconfirmed),
                reason: match reason {
                    EndKind::Completed => EndReason::Completed,
                    EndKind::StoppedByUser => EndReason::StoppedByUser,
                    EndKind::Safety => EndReason::Safety(detail.unwrap_or_default()),
                    EndKind::Fault => EndReason::Fault(detail.unwrap_or_default()),
                    EndKind::LinkFault => {
                        EndReason::Rig(RigFault::Link(detail.unwrap_or_default()))
                    }
                    EndKind::Refused => {
                        EndReason::Rig(RigFault::Refused(detail.unwrap_or_default()))
                    }
                    EndKind::SensorFault => {
                        EndReason::Rig(RigFault::Sensor(detail.unwrap_or_default()))
                    }
                },
            },
        },
        Topic::Episode => match parse::<EpisodeMsg>(topic, data)? {
            EpisodeMsg::Started { time_s, episode } => {
                SessionEvent::EpisodeStarted { time_s, episode }
            }
            EpisodeMsg::Ended {
                time_s,
                episode,
                metrics,
                limits,
            } => SessionEvent::EpisodeEnded {
                time_s,
                episode,
                metrics: metrics.into(),
                limits,
            },
            EpisodeMsg::Rest { time_s, seconds } => SessionEvent::RestStarted { time_s, seconds },
        },
        Topic::Learner => {
            let m: LearnerMsg = parse(topic, data)?;
            SessionEvent::Learner {
                time_s: m.time_s,
                update: LearnerUpdate {
                    after_episode: m.after_episode,
                    model_loss: m.model_loss,
                    critic_loss: m.critic_loss,
                    alpha: m.alpha,
                    transitions: m.transitions,
                    learning_s: m.learning_s,
                    accepted: m.accepted,
                    trusted: m.trusted,
                    current_twin_rmse_deg: m.current_twin_rmse_deg,
                    candidate_twin_rmse_deg: m.candidate_twin_rmse_deg,
                    twin: m.twin,
                },
            }
        }
        Topic::Safety => {
            let m: SafetyMsg = parse(topic, data)?;
            SessionEvent::Safety {
                time_s: m.time_s,
                event: m.event,
            }
        }
        step => {
            return Err(DecodeError::Step(format!(
                "{} is part of a step",
                step.name()
            )));
        }
    })
}

/// Joins the messages of one step back into a [`StepSample`].
#[derive(Debug, Default)]
pub struct StepAssembler {
    /// MCAP sequence number shared by the step's messages.
    pub sequence: u32,
    /// The joint (`/elbow`, or `/crank` with its cadence as deg/s) and its target (`/target`,
    /// or `/crank/target` as deg/s): a step has one or the other.
    elbow: Option<ElbowMsg>,
    target: Option<TargetMsg>,
    stimulation: Option<StimulationMsg>,
    estimated: Option<Vec<f64>>,
    true_fatigue: Option<Vec<f64>>,
    controller: Option<ControllerMsg>,
}

impl StepAssembler {
    pub fn new(sequence: u32) -> Self {
        Self {
            sequence,
            ..Self::default()
        }
    }

    /// Whether this step already has a message on `topic` (a second one starts the next step).
    pub fn has(&self, topic: Topic) -> bool {
        match topic {
            Topic::Elbow | Topic::Crank => self.elbow.is_some(),
            Topic::Target | Topic::CrankTarget => self.target.is_some(),
            Topic::Stimulation => self.stimulation.is_some(),
            Topic::FatigueEstimated => self.estimated.is_some(),
            Topic::FatigueTrue => self.true_fatigue.is_some(),
            Topic::Controller => self.controller.is_some(),
            _ => false,
        }
    }

    pub fn add(&mut self, topic: Topic, data: &[u8]) -> Result<(), DecodeError> {
        match topic {
            Topic::Elbow => self.elbow = Some(parse(topic, data)?),
            Topic::Target => self.target = Some(parse(topic, data)?),
            Topic::Crank => {
                let m: CrankMsg = parse(topic, data)?;
                self.elbow = Some(ElbowMsg {
                    time_s: m.time_s,
                    episode: m.episode,
                    angle_deg: m.crank_deg,
                    velocity_deg_s: m.cadence_rpm * DEG_S_PER_RPM,
                });
            }
            Topic::CrankTarget => {
                let m: CrankTargetMsg = parse(topic, data)?;
                self.target = Some(TargetMsg {
                    time_s: m.time_s,
                    episode: m.episode,
                    target_deg: m.target_rpm * DEG_S_PER_RPM,
                });
            }
            Topic::Stimulation => self.stimulation = Some(parse(topic, data)?),
            Topic::FatigueEstimated => {
                self.estimated = Some(parse::<FatigueMsg>(topic, data)?.fatigue)
            }
            Topic::FatigueTrue => {
                self.true_fatigue = Some(parse::<FatigueMsg>(topic, data)?.fatigue)
            }
            Topic::Controller => self.controller = Some(parse(topic, data)?),
            other => {
                return Err(DecodeError::Step(format!(
                    "{} is not part of a step",
                    other.name()
                )));
            }
        }
        Ok(())
    }

    /// The step, or which of its messages are missing.
    pub fn finish(self) -> Result<StepSample, DecodeError> {
        let missing: Vec<&str> = [
            (self.elbow.is_none(), "/elbow (or /crank)"),
            (self.target.is_none(), "/target (or /crank/target)"),
            (self.stimulation.is_none(), Topic::Stimulation.name()),
            (self.controller.is_none(), Topic::Controller.name()),
        ]
        .into_iter()
        .filter(|(m, _)| *m)
        .map(|(_, t)| t)
        .collect();
        let (Some(elbow), Some(target), Some(stimulation), Some(controller)) =
            (self.elbow, self.target, self.stimulation, self.controller)
        else {
            return Err(DecodeError::Step(format!(
                "step #{} lacks {}",
                self.sequence,
                missing.join(", ")
            )));
        };
        let intensities = stimulation
            .current_ma
            .iter()
            .zip(&stimulation.pulse_width_us)
            .map(|(c, p)| match (c, p) {
                (Some(current_ma), Some(pulse_width_us)) => Some(Intensity {
                    current_ma: *current_ma,
                    pulse_width_us: *pulse_width_us,
                }),
                _ => None,
            })
            .collect();
        let levels = stimulation
            .levels
            .iter()
            .map(|&l| Level::try_from(l))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|why| DecodeError::Step(format!("step #{}: {why}", self.sequence)))?;
        let sublevels = stimulation.sublevels;
        if !(sublevels.is_empty()
            || sublevels.len() == levels.len() && sublevels.iter().all(|s| (0.0..1.0).contains(s)))
        {
            return Err(DecodeError::Step(format!(
                "step #{}: sublevels {sublevels:?} are not one 0..1 per level",
                self.sequence
            )));
        }
        Ok(StepSample {
            time_s: elbow.time_s,
            episode: elbow.episode,
            angle_deg: elbow.angle_deg,
            velocity_deg_s: elbow.velocity_deg_s,
            target_deg: target.target_deg,
            action: controller.action,
            levels,
            intensities,
            sublevels,
            estimated_fatigue: self.estimated,
            true_fatigue: self.true_fatigue,
            hidden: controller.hidden,
            latency_us: controller.latency_us,
            sensor_age_us: controller.sensor_age_us,
            jitter_us: controller.jitter_us,
        })
    }
}
