//! Events to messages: the (topic, JSON) messages of each [`SessionEvent`], in the order they are
//! written.

use super::Topic;
use super::messages::{
    ControllerMsg, CrankMsg, CrankTargetMsg, ElbowMsg, EndKind, EpisodeMsg, FatigueMsg, LearnerMsg,
    SafetyKind, SafetyMsg, SessionMsg, StimulationMsg, TargetMsg,
};
use crate::closed_loop::RigFault;
use crate::safety::SafetyEvent;
use crate::session::events::{EndReason, FinalStop, SessionEvent, StepSample};
use crate::units::Tracking;

/// Session time of an event, s (None for Started, which is at 0).
pub fn event_time_s(event: &SessionEvent) -> Option<f64> {
    match event {
        SessionEvent::Started(_) => None,
        SessionEvent::Step(s) => Some(s.time_s),
        SessionEvent::EpisodeStarted { time_s, .. }
        | SessionEvent::Safety { time_s, .. }
        | SessionEvent::EpisodeEnded { time_s, .. }
        | SessionEvent::RestStarted { time_s, .. }
        | SessionEvent::Learner { time_s, .. }
        | SessionEvent::Paused { time_s }
        | SessionEvent::Resumed { time_s }
        | SessionEvent::Ended { time_s, .. } => Some(*time_s),
    }
}

/// The messages of one event of a session tracking `tracking`, as (topic, JSON), in the order
/// they are written.
pub fn encode(
    event: &SessionEvent,
    tracking: Tracking,
) -> serde_json::Result<Vec<(Topic, Vec<u8>)>> {
    let one = |topic, json: serde_json::Result<Vec<u8>>| json.map(|j| vec![(topic, j)]);
    match event {
        SessionEvent::Started(info) => one(
            Topic::Session,
            serde_json::to_vec(&SessionMsg::Started { info: info.clone() }),
        ),
        SessionEvent::Paused { time_s } => one(
            Topic::Session,
            serde_json::to_vec(&SessionMsg::Paused { time_s: *time_s }),
        ),
        SessionEvent::Resumed { time_s } => one(
            Topic::Session,
            serde_json::to_vec(&SessionMsg::Resumed { time_s: *time_s }),
        ),
        SessionEvent::Ended {
            time_s,
            reason,
            timing,
            stop,
        } => {
            let (reason, detail) = match reason {
                EndReason::Completed => (EndKind::Completed, None),
                EndReason::StoppedByUser => (EndKind::StoppedByUser, None),
                EndReason::Safety(why) => (EndKind::Safety, Some(why.clone())),
                EndReason::Fault(why) => (EndKind::Fault, Some(why.clone())),
                EndReason::Rig(RigFault::Link(why)) => (EndKind::LinkFault, Some(why.clone())),
                EndReason::Rig(RigFault::Refused(why)) => (EndKind::Refused, Some(why.clone())),
                EndReason::Rig(RigFault::Sensor(why)) => (EndKind::SensorFault, Some(why.clone())),
                EndReason::Rig(fault @ RigFault::ChannelCount { .. }) => {
                    (EndKind::Refused, Some(fault.to_string()))
                }
            };
            one(
                Topic::Session,
                serde_json::to_vec(&SessionMsg::Ended {
                    time_s: *time_s,
                    reason,
                    detail,
                    timing: *timing,
                    stop_unconfirmed: match stop {
                        FinalStop::Confirmed => None,
                        FinalStop::Unconfirmed(why) => Some(why.clone()),
                    },
                }),
            )
        }
        SessionEvent::EpisodeStarted { time_s, episode } => one(
            Topic::Episode,
            serde_json::to_vec(&EpisodeMsg::Started {
                time_s: *time_s,
                episode: *episode,
            }),
        ),
        SessionEvent::EpisodeEnded {
            time_s,
            episode,
            metrics,
            limits,
        } => one(
            Topic::Episode,
            serde_json::to_vec(&EpisodeMsg::Ended {
                time_s: *time_s,
                episode: *episode,
                metrics: (*metrics).into(),
                limits: *limits,
            }),
        ),
        SessionEvent::RestStarted { time_s, seconds } => one(
            Topic::Episode,
            serde_json::to_vec(&EpisodeMsg::Rest {
                time_s: *time_s,
                seconds: *seconds,
            }),
        ),
        SessionEvent::Learner { time_s, update } => one(
            Topic::Learner,
            serde_json::to_vec(&LearnerMsg {
                time_s: *time_s,
                after_episode: update.after_episode,
                model_loss: update.model_loss,
                critic_loss: update.critic_loss,
                alpha: update.alpha,
                transitions: update.transitions,
                learning_s: update.learning_s,
                accepted: update.accepted,
                trusted: update.trusted,
                current_twin_rmse_deg: update.current_twin_rmse_deg,
                candidate_twin_rmse_deg: update.candidate_twin_rmse_deg,
                twin: update.twin,
            }),
        ),
        SessionEvent::Safety { time_s, event } => {
            let kind = match event {
                SafetyEvent::Limited { .. } => SafetyKind::Limited,
                SafetyEvent::Stopped(_) => SafetyKind::Stopped,
            };
            let text = event.to_string();
            one(
                Topic::Safety,
                serde_json::to_vec(&SafetyMsg {
                    time_s: *time_s,
                    kind,
                    text,
                    event: event.clone(),
                }),
            )
        }
        SessionEvent::Step(s) => encode_step(s, tracking),
    }
}

/// The joint's two messages: the elbow and its target angle, or the crank and its target
/// cadence in rpm.
fn encode_joint(s: &StepSample, tracking: Tracking) -> serde_json::Result<[(Topic, Vec<u8>); 2]> {
    let (time_s, episode) = (s.time_s, s.episode);
    Ok(match tracking {
        Tracking::ElbowAngle => [
            (
                Topic::Elbow,
                serde_json::to_vec(&ElbowMsg {
                    time_s,
                    episode,
                    angle_deg: s.angle_deg,
                    velocity_deg_s: s.velocity_deg_s,
                })?,
            ),
            (
                Topic::Target,
                serde_json::to_vec(&TargetMsg {
                    time_s,
                    episode,
                    target_deg: s.target_deg,
                })?,
            ),
        ],
        Tracking::Cadence => [
            (
                Topic::Crank,
                serde_json::to_vec(&CrankMsg {
                    time_s,
                    episode,
                    crank_deg: s.angle_deg,
                    cadence_rpm: tracking.shown(s.angle_deg, s.velocity_deg_s),
                })?,
            ),
            (
                Topic::CrankTarget,
                serde_json::to_vec(&CrankTargetMsg {
                    time_s,
                    episode,
                    target_rpm: tracking.shown_target(s.target_deg),
                })?,
            ),
        ],
    })
}

fn encode_step(s: &StepSample, tracking: Tracking) -> serde_json::Result<Vec<(Topic, Vec<u8>)>> {
    let (time_s, episode) = (s.time_s, s.episode);
    let mut out = Vec::with_capacity(6);
    out.extend(encode_joint(s, tracking)?);
    out.push((
        Topic::Stimulation,
        serde_json::to_vec(&StimulationMsg {
            time_s,
            episode,
            levels: s.levels.iter().map(|l| l.get()).collect(),
            current_ma: s
                .intensities
                .iter()
                .map(|i| i.map(|i| i.current_ma))
                .collect(),
            pulse_width_us: s
                .intensities
                .iter()
                .map(|i| i.map(|i| i.pulse_width_us))
                .collect(),
            sublevels: s.sublevels.clone(),
        })?,
    ));
    for (topic, fatigue) in [
        (Topic::FatigueEstimated, &s.estimated_fatigue),
        (Topic::FatigueTrue, &s.true_fatigue),
    ] {
        if let Some(fatigue) = fatigue {
            out.push((
                topic,
                serde_json::to_vec(&FatigueMsg {
                    time_s,
                    episode,
                    fatigue: fatigue.clone(),
                })?,
            ));
        }
    }
    out.push((
        Topic::Controller,
        serde_json::to_vec(&ControllerMsg {
            time_s,
            episode,
            action: s.action.clone(),
            hidden: s.hidden.clone(),
            latency_us: s.latency_us,
            sensor_age_us: s.sensor_age_us,
            jitter_us: s.jitter_us,
        })?,
    ));
    Ok(out)
}
