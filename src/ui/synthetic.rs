//! Session events from a real simulated patient, PID and safety gate, produced in one call without
//! the session runner's threads and clock: fixtures for the view model's tests and the plots'
//! frame-time measurement (a 30-minute session is 18,000 steps). No egui.

use crate::control::Controller;
use crate::control::pid::{Pid, PidGains};
use crate::limb::Limb;
use crate::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use crate::profile::Profile;
use crate::safety::{LimitCounts, SafetyGate, SensorReading};
use crate::session::events::{EndReason, FinalStop, SessionEvent, SessionInfo, StepSample, Timing};
use crate::task::metrics::Metrics;
use crate::units::CONTROL_PERIOD_S;

/// `steps` control steps of the PID on the typical simulated patient, following a target that
/// alternates between 30 and 80 deg every 10 s, in episodes of `episode_steps`.
pub fn pid_session(profile: &Profile, steps: usize, episode_steps: usize) -> Vec<SessionEvent> {
    let plant = profile.plant;
    let channels = plant.channels().to_vec();
    // Starts at the first target, inside the profile's elbow range (at rest the forearm hangs at
    // 0 deg, below it, and the gate would stop at once).
    let start = 30f64.to_radians().max(rest_angle(plant));
    let mut patient = SimulatedPatient::new(plant, PatientParams::typical(), start, true);
    let mut pid = Pid::new(PidGains::tuned(plant), channels.len());
    let mut gate = SafetyGate::new(profile.clone());
    let mut events = vec![SessionEvent::Started(Box::new(SessionInfo {
        profile: profile.clone(),
        plant,
        channels: channels.clone(),
        controller: "pid".into(),
        policy: None,
        simulated: true,
        task: "synthetic".into(),
        episodes: steps.div_ceil(episode_steps.max(1)),
        episode_s: episode_steps as f64 * CONTROL_PERIOD_S,
        rest_s: 0.0,
        software_version: env!("CARGO_PKG_VERSION").into(),
        started_unix_ns: 0,
    }))];
    let mut observation = patient.observe();
    let mut episode_log: (Vec<f64>, Vec<f64>, Vec<Vec<f64>>) = Default::default();
    let mut limits = LimitCounts::default();
    for step in 0..steps {
        let time_s = step as f64 * CONTROL_PERIOD_S;
        let episode = step / episode_steps.max(1);
        if step % episode_steps.max(1) == 0 {
            events.push(SessionEvent::EpisodeStarted { time_s, episode });
            pid.reset();
        }
        let target_deg: f64 = if ((time_s / 10.0) as usize).is_multiple_of(2) {
            30.0
        } else {
            80.0
        };
        let action = pid.act(&observation, target_deg.to_radians());
        let reading = SensorReading::healthy(observation.angle_rad.to_degrees(), 0);
        let decision = gate.step(&action, Some(reading), CONTROL_PERIOD_S);
        limits.add(decision.limited);
        for event in decision.events.iter().cloned() {
            events.push(SessionEvent::Safety { time_s, event });
        }
        let sent: Vec<f64> = decision
            .levels
            .iter()
            .map(|&l| f64::from(l) / crate::units::LEVELS as f64)
            .collect();
        let Ok(next) = patient.step(&sent) else { break };
        observation = next;
        let angle_deg = observation.angle_rad.to_degrees();
        let true_fatigue = channels
            .iter()
            .map(|&g| 1.0 - patient.group_capacity(g))
            .collect();
        episode_log.0.push(target_deg);
        episode_log.1.push(angle_deg);
        episode_log.2.push(sent.clone());
        events.push(SessionEvent::Step(StepSample {
            time_s: time_s + CONTROL_PERIOD_S,
            episode,
            angle_deg,
            velocity_deg_s: observation.velocity_rad_s.to_degrees(),
            target_deg,
            action,
            levels: decision.levels,
            intensities: decision.intensities,
            estimated_fatigue: None,
            true_fatigue: Some(true_fatigue),
            hidden: None,
            latency_us: 0,
            sensor_age_us: 0,
            jitter_us: 0,
        }));
        if (step + 1) % episode_steps.max(1) == 0 || step + 1 == steps {
            let (t, a, s) = std::mem::take(&mut episode_log);
            events.push(SessionEvent::EpisodeEnded {
                time_s: time_s + CONTROL_PERIOD_S,
                episode,
                metrics: Metrics::compute(&t, &a, &s),
                limits: std::mem::take(&mut limits),
            });
        }
    }
    events.push(SessionEvent::Ended {
        time_s: steps as f64 * CONTROL_PERIOD_S,
        reason: EndReason::Completed,
        timing: Timing::default(),
        stop: FinalStop::Confirmed,
    });
    events
}
