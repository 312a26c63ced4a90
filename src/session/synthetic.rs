//! Session events from a real simulated patient, PID and safety gate, produced in one call without
//! the session runner's threads and clock: fixtures for the view model's tests and the plots'
//! frame-time measurement (a 30-minute session is 18,000 steps). No egui.

use crate::closed_loop::episode::start_episode;
use crate::closed_loop::step::{StepEnd, StepInput, step};
use crate::closed_loop::{Clock, Rig, SimulatedRig, Target};
use crate::control::pid::Pid;
use crate::model::patient::{GroupCondition, PatientParams, SimulatedPatient, rest_angle};
use crate::profile::Profile;
use crate::safety::{LimitCounts, SafetyGate};
use crate::session::events::{
    EndReason, FinalStop, SessionEvent, SessionInfo, StepExtras, StepSample, Timing,
};
use crate::task::metrics::Metrics;
use crate::units::PidGains;
use crate::units::{CONTROL_PERIOD_S, ControllerKind};

/// Rest between episodes, s (the session time of the events leaves it out: the steps follow one
/// another every 100 ms).
const REST_S: f64 = 60.0;

/// A patient who tires slowly (the slow end of the paper's range) and recovers well in rests:
/// the PID can hold the targets for the whole fixture without the gate stopping it.
fn steady_patient() -> PatientParams {
    let (slow, _) = GroupCondition::fatigue_rate_range();
    let group = GroupCondition {
        fatigue_rate: slow,
        rest_recovery_multiplier: 3.0,
        ..GroupCondition::typical()
    };
    PatientParams {
        biceps: group,
        triceps: group,
    }
}

/// `steps` control steps of the PID on a steady simulated patient through the profile's
/// gate (the one step every loop runs), following a target that alternates between 20 and 45
/// deg every 10 s, in episodes of `episode_steps`. A gate stop ends it, as it ends a session.
pub fn pid_session(profile: &Profile, steps: usize, episode_steps: usize) -> Vec<SessionEvent> {
    let plant = profile.plant;
    let channels = plant.channels().to_vec();
    // Starts at the first target, inside the profile's elbow range (at rest the forearm hangs at
    // 0 deg, below it, and the gate would stop at once).
    let start = 20f64.to_radians().max(rest_angle(plant));
    let clock = Clock::simulated();
    let patient = SimulatedPatient::new(plant, steady_patient(), start, true);
    let mut rig = SimulatedRig::new(patient, clock.clone());
    let mut pid = Pid::new(PidGains::tuned(plant), channels.len());
    let mut gate = SafetyGate::new(profile.clone());
    let mut events = vec![SessionEvent::Started(Box::new(SessionInfo {
        profile: profile.clone(),
        plant,
        channels: channels.clone(),
        controller: ControllerKind::Pid,
        policy: None,
        simulated: true,
        task: "synthetic".into(),
        episodes: steps.div_ceil(episode_steps.max(1)),
        episode_s: episode_steps as f64 * CONTROL_PERIOD_S,
        rest_s: REST_S,
        software_version: env!("CARGO_PKG_VERSION").into(),
        started_unix_ns: 0,
        fatigue_estimate_after_s: None,
        profile_version: None,
    }))];
    let mut records = Vec::new();
    let mut ended = EndReason::Completed;
    let mut limits = LimitCounts::default();
    let period = std::time::Duration::from_secs_f64(CONTROL_PERIOD_S);
    for k in 0..steps {
        let time_s = k as f64 * CONTROL_PERIOD_S;
        let episode = k / episode_steps.max(1);
        let in_episode = k % episode_steps.max(1);
        if in_episode == 0 {
            if episode > 0 {
                // A rest between episodes, as in a session: stimulation off, the muscle recovers.
                events.push(SessionEvent::RestStarted {
                    time_s,
                    seconds: REST_S,
                });
                for _ in 0..(REST_S / CONTROL_PERIOD_S) as usize {
                    rig.idle(CONTROL_PERIOD_S);
                    clock.advance(period);
                }
            }
            events.push(SessionEvent::EpisodeStarted { time_s, episode });
            if start_episode(&mut rig, &mut pid, &mut gate).is_err() {
                break;
            }
        }
        let target_deg: f64 = if ((time_s / 10.0) as usize).is_multiple_of(2) {
            20.0
        } else {
            45.0
        };
        let input = StepInput {
            step: in_episode,
            target: Target::hold(target_deg.to_radians()),
            dt_s: CONTROL_PERIOD_S,
            now: clock.now(),
        };
        let done = match step(&mut rig, &mut pid, &mut gate, input) {
            Ok(done) => done,
            Err(StepEnd::Stopped {
                reason,
                events: stops,
            }) => {
                events.extend(
                    stops
                        .into_iter()
                        .map(|event| SessionEvent::Safety { time_s, event }),
                );
                ended = EndReason::Safety(reason.to_string());
                break;
            }
            Err(StepEnd::Fault(fault)) => {
                ended = EndReason::Fault(fault.to_string());
                break;
            }
        };
        clock.advance(period);
        limits.add(done.limited);
        events.push(SessionEvent::Step(StepSample::new(
            time_s,
            episode,
            &done.record,
            StepExtras::default(),
        )));
        records.push(done.record);
        if (k + 1) % episode_steps.max(1) == 0 || k + 1 == steps {
            events.push(SessionEvent::EpisodeEnded {
                time_s: time_s + CONTROL_PERIOD_S,
                episode,
                metrics: Metrics::of_steps(&std::mem::take(&mut records), plant.tracking()),
                limits: std::mem::take(&mut limits),
            });
        }
    }
    events.push(SessionEvent::Ended {
        time_s: steps as f64 * CONTROL_PERIOD_S,
        reason: ended,
        timing: Timing::default(),
        stop: FinalStop::Confirmed,
    });
    events
}
