//! The shipped policy loads and tracks: it is what a new user runs first.

use rand::SeedableRng;
use stimloop::closed_loop::episode::simulated_episode;
use stimloop::control::pid::Pid;
use stimloop::control::rl::agent::Agent;
use stimloop::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use stimloop::profile::Profile;
use stimloop::task::builtin::TaskName;
use stimloop::task::metrics::Metrics;
use stimloop::units::PidGains;
use stimloop::units::Plant;

/// The policy and the PID with the gains tuned on continuous stimulation on the same unseen
/// simulated patient and `task`, stimulated through `delivery`'s levels or continuously: their
/// metrics.
fn rl_and_pid(agent: &Agent, task: TaskName, delivery: Option<&Profile>) -> (Metrics, Metrics) {
    let plant = agent.plant;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(123);
    let params = PatientParams::sample(&mut rng);
    let trajectory = task.trajectory(plant, &mut rng);
    let run = |controller: &mut dyn stimloop::closed_loop::Controller| {
        let patient = SimulatedPatient::new(plant, params, rest_angle(plant), true);
        simulated_episode(patient, delivery, controller, &trajectory)
            .expect("simulated")
            .metrics()
    };
    let rl = run(&mut agent.controller(false));
    let pid = run(&mut Pid::new(
        PidGains::tuned(plant),
        agent.channels().len(),
    ));
    println!(
        "{}, unseen patient: rl RMSE {:.2} deg, pid {:.2} deg",
        task.name(),
        rl.rmse_deg,
        pid.rmse_deg
    );
    (rl, pid)
}

#[test]
fn shipped_vertical_arm_policy_tracks_about_as_well_as_the_pid() {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/pretrained/vertical-arm");
    let agent = Agent::load(&dir, Some(Plant::VerticalArm)).expect("the shipped policy loads");
    assert_eq!(agent.training.episodes, 30);
    let (rl, pid) = rl_and_pid(&agent, TaskName::Periodic, None);
    assert!(
        rl.rmse_deg < 1.25 * pid.rmse_deg,
        "rl {} vs pid {}",
        rl.rmse_deg,
        pid.rmse_deg
    );

    // Saved before the fatigue head existed: it loads, and estimates no fatigue.
    assert!(!agent.has_fatigue_head());
    assert_eq!(agent.controller(false).estimated_fatigue(), None);
}

/// The demo profile's policy, trained through that profile's levels: on the path sessions
/// deliver (levels, cap, ramp, the table's pulses), it beats the PID with the continuous gains on
/// an unseen patient. It does not yet beat the fair PID, tuned through the profile (docs/RL.md):
/// that is for the retrained policy of "Controller quality".
#[test]
fn shipped_demo_policy_beats_the_pid_through_the_demo_profile() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let profile = Profile::load(&root.join("profiles/demo.toml")).expect("demo profile");
    let dir = root.join(
        profile
            .controller
            .policy
            .as_ref()
            .expect("the demo runs a policy"),
    );
    let agent = Agent::load(&dir, Some(Plant::VerticalArm)).expect("the demo policy loads");
    assert_eq!(
        agent.training.delivery.as_deref(),
        Some("profile demo: levels up to 18 of 20, rise 3 per step")
    );
    let (rl, pid) = rl_and_pid(&agent, TaskName::Ramps, Some(&profile));
    assert!(
        rl.rmse_deg < 0.8 * pid.rmse_deg,
        "rl {} vs pid {}",
        rl.rmse_deg,
        pid.rmse_deg
    );
    assert!(!agent.has_fatigue_head(), "to be retrained with one");
}
