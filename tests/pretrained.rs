//! The shipped policy loads and tracks: it is what a new user runs first.

use rand::SeedableRng;
use stimloop::closed_loop::Target;
use stimloop::closed_loop::episode::simulated_episode;
use stimloop::control::baseline;
use stimloop::control::rl::agent::Agent;
use stimloop::model::patient::{PatientSpec, rest_angle};
use stimloop::profile::Profile;
use stimloop::session::controller::pid_gains;
use stimloop::task::builtin::TaskName;
use stimloop::task::metrics::Metrics;
use stimloop::units::PidGains;
use stimloop::units::Plant;

/// The policy and the PID on the same unseen simulated patient and `task`, stimulated through
/// `delivery`'s levels or continuously: their metrics. The PID has the profile's gains (tuned
/// through its table) or, continuously, the gains tuned on continuous stimulation: each the fair
/// baseline of its path.
fn rl_and_pid(agent: &Agent, task: TaskName, delivery: Option<&Profile>) -> (Metrics, Metrics) {
    let plant = agent.plant;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(123);
    let params = PatientSpec::sample(plant, &mut rng);
    let trajectory = task.trajectory(plant, &mut rng);
    let run = |controller: &mut dyn stimloop::closed_loop::Controller| {
        let patient = params
            .simulate(plant, rest_angle(plant), true)
            .expect("a patient of the policy's plant");
        simulated_episode(patient, delivery, controller, &trajectory)
            .expect("simulated")
            .metrics()
    };
    let rl = run(&mut agent.controller(false));
    let gains = delivery.map_or(PidGains::tuned(plant), pid_gains);
    let pid = run(baseline(plant, gains).as_mut());
    let unit = plant.tracking().unit();
    println!(
        "{}, unseen patient: rl RMSE {:.2} {unit}, change {:.4} per step; pid {:.2} {unit}, {:.4}",
        task.name(),
        rl.rmse_deg,
        rl.mean_stimulation_change,
        pid.rmse_deg,
        pid.mean_stimulation_change
    );
    (rl, pid)
}

/// The continuous policy, residual learning on the plant's PID with its tuned lead (the fair
/// baseline), with the quadratic and overshoot costs: it tracks an unseen patient better than
/// that PID, more smoothly, and overshoots less.
#[test]
fn shipped_vertical_arm_policy_beats_the_leading_pid_it_corrects() {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/pretrained/vertical-arm");
    let agent = Agent::load(&dir, Some(Plant::VerticalArm)).expect("the shipped policy loads");
    assert_eq!(agent.training.episodes, 30);
    let gains = PidGains::tuned(Plant::VerticalArm);
    assert!(gains.lead_s > 0.0);
    assert_eq!(agent.config.residual_on, Some(gains));
    let (rl, pid) = rl_and_pid(&agent, TaskName::Periodic, None);
    assert!(
        rl.rmse_deg < 0.99 * pid.rmse_deg,
        "rl {} vs pid {}",
        rl.rmse_deg,
        pid.rmse_deg
    );

    // Smooth: it changes its output less per step than the PID, and overshoots less.
    assert!(rl.mean_stimulation_change < pid.mean_stimulation_change);
    assert!(
        rl.overshoot_count < pid.overshoot_count,
        "rl {} vs pid {} overshoots",
        rl.overshoot_count,
        pid.overshoot_count
    );
    assert_fatigue_head(&agent, &dir);
}

/// The shipped cycling policy (60 episodes, seed 0, effort penalty 0.5) pedals an unseen cyclist
/// closer to the target cadence than the PID with de Sousa's pattern and its tuned lead, with
/// less stimulation change per step and at most 2.5x its stimulation (docs/RL.md "Cycling": 0.69x
/// the RMSE over 12 cyclists and three tasks, 1.9x the stimulation).
#[test]
fn shipped_cycling_policy_pedals_closer_to_the_cadence_than_the_pattern_pid() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/pretrained/cycling");
    let agent = Agent::load(&dir, Some(Plant::Cycling)).expect("the shipped policy loads");
    assert_eq!(agent.training.episodes, 60);
    assert_eq!(agent.channels().len(), 6);
    assert_pedals_better_than_the_pid(&agent, None, 2.5);
    assert_fatigue_head(&agent, &dir);
}

/// The demo cyclist's policy, trained through that profile's delivery: on the path its sessions
/// deliver, it pedals an unseen cyclist closer to the cadence than the pattern PID tuned through
/// the same profile (docs/RL.md: 0.66x over 12 cyclists and three tasks), changes its stimulation
/// less per step on steps and ramps, and uses under 3x its stimulation (2.4x there).
#[test]
fn shipped_demo_cyclist_policy_beats_the_fair_pattern_pid_through_its_profile() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let profile = Profile::load(&root.join("profiles/demo-cycling.toml")).expect("the cyclist");
    let dir = root.join(profile.controller.policy.as_ref().expect("a policy"));
    let agent = Agent::load(&dir, Some(Plant::Cycling)).expect("the demo cyclist's policy loads");
    assert_eq!(
        agent.training.delivery.as_deref(),
        Some(
            "profile demo-cycling: levels up to 18 of 20, rise 3 per step, pulse-width resolution"
        )
    );
    assert_pedals_better_than_the_pid(&agent, Some(&profile), 3.0);
    assert!(dir.join("fatigue_estimate.json").exists());
}

/// On cadence steps and ramps, an unseen cyclist through `delivery` (or continuously): the cycling
/// policy pedals to under 0.85x the pattern PID's RMSE without a stop, changes its stimulation
/// less per step, and uses under `stimulation_ratio` times the PID's stimulation.
fn assert_pedals_better_than_the_pid(
    agent: &Agent,
    delivery: Option<&Profile>,
    stimulation_ratio: f64,
) {
    for task in [TaskName::CadenceSteps, TaskName::CadenceRamps] {
        let (rl, pid) = rl_and_pid(agent, task, delivery);
        assert!(rl.steps == 1800 && pid.steps == 1800, "no stop");
        assert!(
            rl.rmse_deg < 0.85 * pid.rmse_deg,
            "{}: rl {} vs pid {} rpm",
            task.name(),
            rl.rmse_deg,
            pid.rmse_deg
        );
        assert!(rl.mean_stimulation_change < pid.mean_stimulation_change);
        assert!(
            rl.mean_stimulation < stimulation_ratio * pid.mean_stimulation,
            "{} vs {}",
            rl.mean_stimulation,
            pid.mean_stimulation
        );
    }
}

/// The policy has a trained fatigue head and its calibration: an estimate per channel, 0..1.
fn assert_fatigue_head(agent: &Agent, dir: &std::path::Path) {
    assert!(agent.has_fatigue_head());
    let mut controller = agent.controller(false);
    let o = stimloop::units::Observation {
        time_s: 0.0,
        angle_rad: 0.5,
        velocity_rad_s: 0.0,
    };
    use stimloop::closed_loop::Controller;
    controller.act(&o, &Target::hold(0.6));
    let estimate = controller.estimated_fatigue().expect("an estimate");
    assert_eq!(estimate.len(), agent.channels().len());
    assert!(
        estimate.iter().all(|f| (0.0..=1.0).contains(f)),
        "{estimate:?}"
    );
    assert!(dir.join("fatigue_estimate.json").exists());
    // Its start known (a rested patient), the known-start head estimates too, calibrated for
    // rested and carried starts alike.
    assert!(agent.has_known_start_head());
    controller.know_start(Some(vec![0.0; estimate.len()]));
    let from_start = controller
        .estimated_fatigue_from_start()
        .expect("an estimate from the start");
    assert!(
        from_start.iter().all(|f| (0.0..=1.0).contains(f)),
        "{from_start:?}"
    );
    let calibration = stimloop::control::rl::fatigue_estimate::Calibration::load(dir)
        .expect("the calibration reads")
        .expect("a calibration");
    assert!(calibration.rested.is_some() && calibration.carried.is_some());
}

/// The demo profile's policy, residual learning on the profile's own PID (tuned through its
/// table, with its lead) and trained through that profile's delivery: on the path sessions
/// deliver (levels and pulse widths, cap, ramp), it tracks better than that PID alone on an
/// unseen patient (0.85..0.96x over 30 runs, not the 0.8x; docs/RL.md), and smoothly:
/// under 0.03 stimulation change per step.
#[test]
fn shipped_demo_policy_beats_the_fair_pid_it_corrects_and_smoothly() {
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
        Some("profile demo: levels up to 18 of 20, rise 3 per step, pulse-width resolution")
    );
    assert_eq!(
        agent.config.residual_on,
        Some(pid_gains(&profile)),
        "the policy corrects the profile's own PID"
    );
    let (rl, pid) = rl_and_pid(&agent, TaskName::Mixed, Some(&profile));
    assert!(
        rl.rmse_deg < 0.95 * pid.rmse_deg,
        "rl {} vs pid {}",
        rl.rmse_deg,
        pid.rmse_deg
    );
    assert!(rl.mean_stimulation_change < 0.03);
    assert_fatigue_head(&agent, &dir);
}
