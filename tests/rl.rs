//! The learning controller with real networks, CI-sized: the GRU learns, hindsight and replay
//! regeneration do what the paper says, policies save and load, a tiny training beats doing
//! nothing.

use rand::SeedableRng;
use stimloop::closed_loop::episode::simulated_episode;
use stimloop::closed_loop::{Controller, PREVIEW_STEPS, Target};
use stimloop::control::rl::agent::{Agent, PolicyError};
use stimloop::control::rl::config::RlConfig;
use stimloop::control::rl::replay::Replay;
use stimloop::control::rl::state_model::{ChunkBatch, SeriesTensors, StateModel, persistence_loss};
use stimloop::control::rl::trainer::Trainer;
use stimloop::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use stimloop::task::builtin::TaskName;
use stimloop::task::episode::EpisodeLog;
use stimloop::units::Observation;
use stimloop::units::Plant;
use tch::nn::OptimizerConfig;

/// Overwrites every weight of `vs` from a seeded stream (uniform within 1 / sqrt(fan-in), as
/// the layers start), so a test's untrained networks do not hang on libtorch's one generator,
/// which the tests of this binary draw from at once on their threads.
fn seed_weights(vs: &tch::nn::VarStore, seed: u64) {
    use rand::RngExt;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut variables: Vec<(String, tch::Tensor)> = vs.variables().into_iter().collect();
    variables.sort_by(|a, b| a.0.cmp(&b.0));
    tch::no_grad(|| {
        for (_, v) in &variables {
            let size = v.size();
            let fan_in = if size.len() > 1 {
                size[size.len() - 1]
            } else {
                1
            };
            let bound = 1.0 / (fan_in as f64).sqrt();
            let values: Vec<f32> = (0..v.numel())
                .map(|_| rng.random_range(-bound..bound) as f32)
                .collect();
            v.shallow_clone()
                .copy_(&tch::Tensor::from_slice(&values).view(size.as_slice()));
        }
    });
}

/// Piecewise-constant random stimulation held for 1 s: rich data for the state model.
struct Babble(rand_chacha::ChaCha8Rng, f64, usize);

impl Controller for Babble {
    fn name(&self) -> &str {
        "babble"
    }
    fn reset(&mut self) {}
    fn act(&mut self, _: &Observation, _: &Target) -> Vec<f64> {
        use rand::RngExt;
        if self.2.is_multiple_of(10) {
            self.1 = self.0.random_range(0.0..0.8);
        }
        self.2 += 1;
        vec![self.1]
    }
}

struct Off;

impl Controller for Off {
    fn name(&self) -> &str {
        "off"
    }
    fn reset(&mut self) {}
    fn act(&mut self, _: &Observation, _: &Target) -> Vec<f64> {
        vec![0.0]
    }
}

fn episode_with(controller: &mut dyn Controller, seed: u64) -> EpisodeLog {
    episode_on(TaskName::Random, controller, seed)
}

/// An episode of `task` on a sampled vertical-arm patient, both drawn from `seed`.
fn episode_on(task: TaskName, controller: &mut dyn Controller, seed: u64) -> EpisodeLog {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let params = PatientParams::sample(&mut rng);
    let trajectory = task.trajectory(Plant::VerticalArm, &mut rng);
    let patient = SimulatedPatient::new(
        Plant::VerticalArm,
        params,
        rest_angle(Plant::VerticalArm),
        true,
    );
    simulated_episode(patient, None, controller, &trajectory).expect("simulated")
}

fn babble(seed: u64) -> SeriesTensors {
    let mut controller = Babble(rand_chacha::ChaCha8Rng::seed_from_u64(seed + 100), 0.0, 0);
    SeriesTensors::from_log(&episode_with(&mut controller, seed)).expect("a whole episode")
}

#[test]
fn state_model_predicts_far_better_than_persistence_on_unseen_series() {
    tch::manual_seed(0);
    let vs = tch::nn::VarStore::new(tch::Device::Cpu);
    let model = StateModel::new(&vs.root(), 2, 1, 20);
    let mut opt = tch::nn::Adam::default().build(&vs, 3e-3).expect("adam");
    let train = [babble(1), babble(2)];
    let held_out = [babble(3)];
    for round in 0..8 {
        let batch = ChunkBatch::new(&model, &train);
        for _ in 0..40 {
            opt.backward_step(&batch.loss(&model));
        }
        println!(
            "round {round}: train loss {}",
            batch.loss(&model).double_value(&[])
        );
    }
    let test = ChunkBatch::new(&model, &held_out)
        .loss(&model)
        .double_value(&[]);
    let trivial = persistence_loss(&held_out);
    println!("held-out loss {test:.5}, persistence {trivial:.5}");
    assert!(test < 0.3 * trivial, "GRU {test} vs persistence {trivial}");
}

#[test]
fn hindsight_copies_target_the_angle_reached_with_zero_reward() {
    let vs = tch::nn::VarStore::new(tch::Device::Cpu);
    let model = StateModel::new(&vs.root(), 2, 1, 20);
    let series = [babble(4)];
    let steps = series[0].steps();
    let plain = Replay::build(
        &model,
        &series,
        &RlConfig {
            hindsight: false,
            ..RlConfig::paper()
        },
    );
    let with = Replay::build(&model, &series, &RlConfig::paper());
    assert_eq!(plain.len(), steps);
    assert_eq!(with.len(), 2 * steps);
    let copy_rewards = with.rewards().narrow(0, steps, steps);
    assert_eq!(copy_rewards.abs().max().double_value(&[]), 0.0);
    assert!(
        plain.rewards().max().double_value(&[]) < 0.0,
        "real targets are missed somewhat"
    );
    // The copy's target feature (last column) is the angle reached at the end of each step,
    // which is the next step's angle feature (column hidden + 0).
    let obs = with.observations().narrow(0, steps, steps);
    let target = obs.narrow(1, 22, 1).narrow(0, 0, steps - 1);
    let next_angle = obs.narrow(1, 20, 1).narrow(0, 1, steps - 1);
    assert!((target - next_angle).abs().max().double_value(&[]) < 1e-5);
    // Actions are the same in both copies.
    assert!(
        (with.actions().narrow(0, 0, steps) - with.actions().narrow(0, steps, steps))
            .abs()
            .max()
            .double_value(&[])
            == 0.0
    );
}

/// With n-step returns a transition's reward sums the next n discounted one-step rewards and its
/// target bootstraps n steps on; the last n - 1 steps, with fewer rewards left, give none.
#[test]
fn n_step_returns_sum_the_next_discounted_rewards_and_bootstrap_n_steps_on() {
    let vs = tch::nn::VarStore::new(tch::Device::Cpu);
    let model = StateModel::new(&vs.root(), 2, 1, 20);
    let series = [babble(5)];
    let steps = series[0].steps();
    let config = |n_step| RlConfig {
        hindsight: false,
        n_step,
        ..RlConfig::paper()
    };
    let one = Replay::build(&model, &series, &config(1));
    let three = Replay::build(&model, &series, &config(3));
    assert_eq!(three.len(), steps - 2);
    let max_gap = |a: &tch::Tensor, b: &tch::Tensor| (a - b).abs().max().double_value(&[]);
    let g = config(3).gamma;
    let r = |from| one.rewards().narrow(0, from, steps - 2);
    let expected = r(0) + r(1) * g + r(2) * (g * g);
    assert!(max_gap(three.rewards(), &expected) < 1e-6);
    assert!(
        max_gap(
            three.observations(),
            &one.observations().narrow(0, 0, steps - 2)
        ) == 0.0
    );
    let next = one.observations().narrow(0, 1, steps - 1);
    assert!(max_gap(&one.bootstrap_observations().narrow(0, 0, steps - 1), &next) == 0.0);
    let ahead = one.observations().narrow(0, 3, steps - 3);
    assert!(
        max_gap(
            &three.bootstrap_observations().narrow(0, 0, steps - 3),
            &ahead
        ) == 0.0
    );
}

/// The replay of `log`'s episode built without a reward cost and with it at `weight`
/// (`config` sets the cost's weight), on the same untrained state model.
fn replays_without_and_with(
    log: &EpisodeLog,
    weight: f64,
    config: impl Fn(f64) -> RlConfig,
) -> (Replay, Replay) {
    let series = [SeriesTensors::from_log(log).expect("a whole episode")];
    let vs = tch::nn::VarStore::new(tch::Device::Cpu);
    let model = StateModel::new(&vs.root(), 2, log.channels.len() as i64, 20);
    let free = Replay::build(&model, &series, &config(0.0));
    let costed = Replay::build(&model, &series, &config(weight));
    (free, costed)
}

/// The vertical arm's PID, continuously, on `task` for a patient drawn from `seed`.
fn pid_episode(task: TaskName, seed: u64) -> EpisodeLog {
    let plant = Plant::VerticalArm;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let patient = SimulatedPatient::new(
        plant,
        PatientParams::sample(&mut rng),
        rest_angle(plant),
        true,
    );
    let trajectory = task.trajectory(plant, &mut rng);
    let mut pid = stimloop::control::baseline(plant, stimloop::units::PidGains::tuned(plant));
    simulated_episode(patient, None, pid.as_mut(), &trajectory).expect("simulated")
}

/// The overshoot cost charges what the elbow moved away from its target in steps that end past
/// it by more than the band, on the far side, and nothing else: checked step by step against the
/// episode's own angles and targets (a PID on the periodic task, which overshoots).
#[test]
fn the_overshoot_cost_charges_motion_away_past_the_target_only() {
    let log = pid_episode(TaskName::Periodic, 3);
    assert!(log.metrics().overshoot_count > 0, "the PID overshoots here");
    let (free, costed) = replays_without_and_with(&log, 2.5, |overshoot_penalty| RlConfig {
        hindsight: false,
        overshoot_penalty,
        ..RlConfig::default()
    });
    let cost = Vec::<f32>::try_from((free.rewards() - costed.rewards()).view([-1])).unwrap();
    let angles = log.states_rad();
    let band = stimloop::task::metrics::OVERSHOOT_BAND_DEG.to_radians();
    let mut charged = 0;
    for (k, &c) in cost.iter().enumerate() {
        let target = log.records[k].target_deg.to_radians();
        let (before, after) = (angles[k].0, angles[k + 1].0);
        let error = target - after;
        let away = (-error.signum() * (after - before)).max(0.0);
        let expected = if error.abs() > band { 2.5 * away } else { 0.0 };
        assert!(
            (f64::from(c) - expected).abs() < 1e-5,
            "step {k}: {c} {expected}"
        );
        charged += usize::from(expected > 0.0);
    }
    assert!(charged > 10, "{charged} steps charged");
    assert!(charged < cost.len() / 2, "approaching is free: {charged}");
}

/// Past `quadratic_beyond_deg` the tracking cost is the reverse Huber of the error, below it the
/// paper's |e|: checked step by step against the episode's own angles and targets (a PID on the
/// ramps task: small errors while holding, large ones after each step).
#[test]
fn the_tracking_cost_turns_quadratic_past_its_threshold_only() {
    let log = pid_episode(TaskName::Ramps, 4);
    let (linear, quadratic) =
        replays_without_and_with(&log, 5.0, |quadratic_beyond_deg| RlConfig {
            hindsight: false,
            quadratic_beyond_deg,
            ..RlConfig::paper()
        });
    let rewards = |r: &Replay| Vec::<f32>::try_from(r.rewards().view([-1])).unwrap();
    let (linear, quadratic) = (rewards(&linear), rewards(&quadratic));
    let angles = log.states_rad();
    let beyond = 5f64.to_radians();
    let mut past = 0;
    for (k, (&l, &q)) in linear.iter().zip(&quadratic).enumerate() {
        let error = (log.records[k].target_deg.to_radians() - angles[k + 1].0).abs();
        let expected = if error > beyond {
            (error * error + beyond * beyond) / (2.0 * beyond)
        } else {
            error
        };
        assert!((f64::from(l) + error).abs() < 1e-5, "step {k}: {l} {error}");
        assert!(
            (f64::from(q) + expected).abs() < 1e-5,
            "step {k}: {q} {expected}"
        );
        past += usize::from(error > beyond);
    }
    assert!(past > 5, "{past} steps past the threshold");
    assert!(past < linear.len() / 4, "holding costs |e|: {past}");
}

/// Biceps and triceps each babbling on their own (held 1 s each): both on at once at times.
struct Antagonists(rand_chacha::ChaCha8Rng, [f64; 2], usize);

impl Controller for Antagonists {
    fn name(&self) -> &str {
        "antagonists"
    }
    fn reset(&mut self) {}
    fn act(&mut self, _: &Observation, _: &Target) -> Vec<f64> {
        use rand::RngExt;
        if self.2.is_multiple_of(10) {
            self.1 = [self.0.random_range(0.0..0.6), self.0.random_range(0.0..0.6)];
        }
        self.2 += 1;
        self.1.to_vec()
    }
}

#[test]
fn co_contraction_costs_what_both_antagonists_get_at_once() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let plant = Plant::HorizontalArm;
    let patient = SimulatedPatient::new(
        plant,
        PatientParams::sample(&mut rng),
        rest_angle(plant),
        true,
    );
    let trajectory = TaskName::Random.trajectory(plant, &mut rng);
    let mut controller = Antagonists(rand_chacha::ChaCha8Rng::seed_from_u64(9), [0.0; 2], 0);
    let log = simulated_episode(patient, None, &mut controller, &trajectory).expect("simulated");
    let (free, costed) = replays_without_and_with(&log, 0.7, |co_contraction_penalty| RlConfig {
        hindsight: false,
        co_contraction_penalty,
        ..RlConfig::paper()
    });
    // Actions are what was sent, 2s - 1 per channel.
    let sent = (costed.actions() + 1.0) * 0.5;
    let both = sent.narrow(1, 0, 1).minimum(&sent.narrow(1, 1, 1));
    assert!(
        both.max().double_value(&[]) > 0.1,
        "both on at once at times"
    );
    let cost = free.rewards() - costed.rewards();
    assert!((cost - both * 0.7).abs().max().double_value(&[]) < 1e-6);
}

#[test]
fn replay_regenerates_hidden_states_after_a_state_model_update() {
    tch::manual_seed(1);
    let vs = tch::nn::VarStore::new(tch::Device::Cpu);
    let model = StateModel::new(&vs.root(), 2, 1, 20);
    let series = [babble(5)];
    let before = Replay::build(&model, &series, &RlConfig::default());
    let mut opt = tch::nn::Adam::default().build(&vs, 1e-2).expect("adam");
    let batch = ChunkBatch::new(&model, &series);
    for _ in 0..5 {
        opt.backward_step(&batch.loss(&model));
    }
    let after = Replay::build(&model, &series, &RlConfig::default());
    let hidden = |r: &Replay| r.observations().narrow(1, 0, 20).shallow_clone();
    let rest = |r: &Replay| r.observations().narrow(1, 20, 3).shallow_clone();
    assert!(
        (hidden(&before) - hidden(&after))
            .abs()
            .max()
            .double_value(&[])
            > 1e-3,
        "hidden states changed"
    );
    assert_eq!(
        (rest(&before) - rest(&after)).abs().max().double_value(&[]),
        0.0,
        "observations and targets did not"
    );
    assert_eq!(
        (before.rewards() - after.rewards())
            .abs()
            .max()
            .double_value(&[]),
        0.0
    );
}

fn tiny() -> RlConfig {
    RlConfig {
        gradient_steps: 500,
        model_steps: 15,
        ..RlConfig::default()
    }
}

#[test]
fn a_few_training_episodes_beat_no_stimulation() {
    let mut trainer = Trainer::new(Plant::VerticalArm, tiny(), 3).expect("trainer");
    for _ in 0..3 {
        let r = trainer.run_episode().expect("episode");
        println!(
            "episode {}: MAE {:.2} deg, {:.1} s learning",
            r.episode, r.mean_abs_error_deg, r.learn.learning_s
        );
    }
    let agent = trainer.into_agent();
    let learnt = episode_with(&mut agent.controller(false), 77)
        .metrics()
        .mae_deg;
    let off = episode_with(&mut Off, 77).metrics().mae_deg;
    println!("learnt {learnt:.2} deg, off {off:.2} deg");
    assert!(learnt < 0.6 * off, "learnt {learnt} vs off {off}");
}

#[test]
fn policies_round_trip_and_refuse_the_wrong_plant() {
    let dir = tempfile::tempdir().expect("temp dir");
    tch::manual_seed(2);
    let agent = Agent::new(Plant::HorizontalArm, RlConfig::default()).expect("agent");
    agent.save(dir.path()).expect("save");
    let loaded = Agent::load(dir.path(), Some(Plant::HorizontalArm)).expect("load");
    let o = Observation {
        time_s: 0.0,
        angle_rad: 0.7,
        velocity_rad_s: 0.3,
    };
    let (mut a, mut b) = (agent.controller(false), loaded.controller(false));
    for k in 0..5 {
        let target = 0.5 + 0.1 * f64::from(k);
        let target = Target::hold(target);
        assert_eq!(a.act(&o, &target), b.act(&o, &target));
    }
    assert_eq!(a.hidden(), b.hidden());
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("manifest.json")).expect("manifest"),
    )
    .expect("json");
    assert_eq!(manifest["plant"], "horizontal-arm");
    assert_eq!(manifest["config"]["hidden_size"], 20);
    match Agent::load(dir.path(), Some(Plant::VerticalArm)) {
        Err(e @ PolicyError::Mismatch { .. }) => {
            assert!(
                e.to_string()
                    .contains("the policy is for horizontal-arm, not vertical-arm"),
                "{e}"
            )
        }
        other => panic!("expected a mismatch, got {:?}", other.err()),
    }
    std::fs::write(dir.path().join("manifest.json"), "{").expect("write");
    assert!(matches!(
        Agent::load(dir.path(), None),
        Err(PolicyError::Manifest { .. })
    ));
}

#[test]
fn actions_stay_in_the_stimulation_range() {
    let agent = Agent::new(Plant::HorizontalArm, RlConfig::default()).expect("agent");
    let mut c = agent.controller(true);
    for k in 0..200 {
        let o = Observation {
            time_s: 0.0,
            angle_rad: f64::from(k % 30) * 0.08,
            velocity_rad_s: 3.0,
        };
        let a = c.act(&o, &Target::hold(1.0));
        assert_eq!(a.len(), 2);
        assert!(a.iter().all(|x| (0.0..=1.0).contains(x)), "{a:?}");
    }
}

#[test]
fn training_through_a_profile_records_it_and_refuses_another_arm() {
    let profile = stimloop::profile::Profile::demo();
    let mut horizontal = Trainer::new(Plant::HorizontalArm, tiny(), 1).expect("trainer");
    let refused = horizontal.deliver_through(profile.clone()).unwrap_err();
    assert!(
        refused.to_string().contains("is for the vertical-arm"),
        "{refused}"
    );
    let mut trainer = Trainer::new(
        Plant::VerticalArm,
        RlConfig {
            gradient_steps: 20,
            model_steps: 2,
            ..RlConfig::default()
        },
        1,
    )
    .expect("trainer");
    trainer.deliver_through(profile).expect("same arm");
    trainer.run_episode().expect("episode");
    let dir = tempfile::tempdir().expect("temp dir");
    trainer.agent().save(dir.path()).expect("save");
    let loaded = Agent::load(dir.path(), Some(Plant::VerticalArm)).expect("load");
    assert_eq!(
        loaded.manifest().training.delivery.as_deref(),
        Some("profile demo: levels up to 18 of 20, rise 3 per step, pulse-width resolution")
    );
}

/// Train what is deployed: the observations the replay rebuilds from an episode's log are the
/// ones the controller acted on, target rate and preview (short and long) included, so the
/// actor's mean action on each rebuilt observation is the action the controller took there.
#[test]
fn the_replay_rebuilds_what_the_controller_saw() {
    use stimloop::control::rl::replay::agent_observations;
    use stimloop::control::rl::state_model::hidden_states;
    for (long_preview, points) in [(false, 2), (true, PREVIEW_STEPS.len())] {
        tch::manual_seed(4);
        let config = RlConfig {
            target_rate_input: true,
            target_preview: true,
            long_preview,
            ..RlConfig::default()
        };
        assert_eq!(config.preview_steps().len(), points);
        let agent = Agent::new(Plant::VerticalArm, config).expect("agent");
        let log = episode_on(TaskName::Mixed, &mut agent.controller(false), 8);
        let series = SeriesTensors::from_log(&log).expect("series");
        let hidden = hidden_states(&agent.model, std::slice::from_ref(&series));
        let seen = agent_observations(&hidden[0], &series, &series.targets, &agent.config);
        assert_eq!(seen.size()[1], agent.config.observation_size(2, 1));
        let steps = series.steps();
        let rebuilt = tch::no_grad(|| agent.sac.actor.mean_action(&seen.narrow(0, 0, steps)));
        let taken = series.inputs.narrow(1, 2, 1);
        let worst = (rebuilt - &taken).abs().max().double_value(&[]);
        assert!(
            worst < 1e-4,
            "long preview {long_preview}: largest action difference {worst}"
        );
        // The target moved (ramps, sinusoids, steps): the rate and every preview column are
        // not all zero.
        let hidden_size = agent.config.hidden_size;
        let rates = seen.narrow(1, hidden_size + 3, 1);
        assert!(rates.abs().max().double_value(&[]) > 0.1);
        for point in 0..points as i64 {
            let ahead = seen.narrow(1, hidden_size + 4 + point, 1);
            assert!(
                ahead.abs().max().double_value(&[]) > 0.05,
                "preview point {point}"
            );
        }
    }
}

/// A snapshot taken before learning brings back the very policy (every weight, the temperature
/// too), and a saved policy keeps its temperature.
#[test]
fn a_snapshot_restores_the_policy_after_learning_and_the_temperature_is_saved() {
    let mut trainer = Trainer::new(Plant::VerticalArm, tiny(), 5).expect("trainer");
    trainer.run_episode().expect("episode");
    let actions = |agent: &Agent| episode_with(&mut agent.controller(false), 9).records;
    let before = actions(trainer.agent());
    let alpha = trainer.agent().sac.alpha();
    let snapshot = trainer.agent().snapshot();
    trainer.run_episode().expect("episode");
    assert_ne!(
        actions(trainer.agent()),
        before,
        "learning changed the policy"
    );
    trainer.agent_mut().restore(&snapshot);
    assert_eq!(actions(trainer.agent()), before);
    assert_eq!(trainer.agent().sac.alpha(), alpha);
    let dir = tempfile::tempdir().expect("temp dir");
    trainer.agent().save(dir.path()).expect("save");
    let loaded = Agent::load(dir.path(), None).expect("load");
    assert!(loaded.has_saved_temperature());
    assert_eq!(loaded.sac.alpha(), alpha);
    assert_ne!(alpha, 0.1, "training moved the temperature");
}

/// A residual policy outputs its PID's ask plus a bounded correction, and the replay rebuilds
/// both: the PID rerun over the recorded episode (through a profile's levels and rise limit,
/// which its anti-windup hears about) asks what it asked live, and the actor's correction on the
/// rebuilt observation gives the very output sent to the gate.
#[test]
fn a_residual_policy_corrects_its_pid_and_the_replay_rebuilds_both() {
    use stimloop::control::rl::replay::agent_observations;
    use stimloop::control::rl::residual::{self, BaseSeries};
    use stimloop::control::rl::state_model::hidden_states;
    use stimloop::profile::Profile;
    use stimloop::session::controller::pid_gains;
    let profile = Profile::load(std::path::Path::new("profiles/demo.toml")).expect("profile");
    let gains = pid_gains(&profile);
    let config = RlConfig {
        residual_on: Some(gains),
        ..RlConfig::default()
    };
    let agent = Agent::new(Plant::VerticalArm, config).expect("agent");
    // The untrained correction decides whether the PID has to lift the arm at all: the same
    // networks every run, whatever the other tests draw meanwhile.
    seed_weights(agent.model_vs(), 6);
    seed_weights(&agent.sac.actor_vs, 7);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
    let trajectory = TaskName::Mixed.trajectory(Plant::VerticalArm, &mut rng);
    let patient = SimulatedPatient::new(
        Plant::VerticalArm,
        PatientParams::sample(&mut rng),
        rest_angle(Plant::VerticalArm),
        true,
    );
    let mut controller = agent.controller(false);
    let log = simulated_episode(patient, Some(&profile), &mut controller, &trajectory)
        .expect("simulated");
    let mut series = SeriesTensors::from_log(&log).expect("series");
    let steps = series.steps();
    let base = BaseSeries::of(gains, &log, steps as usize);
    // The live PID, run beside it on what the policy saw, asked what the rerun says.
    let hidden = hidden_states(&agent.model, std::slice::from_ref(&series));
    let mut seen = agent_observations(&hidden[0], &series, &series.targets, &agent.config);
    seen = tch::Tensor::cat(&[seen, &base.own * 2.0 - 1.0], -1);
    assert_eq!(
        seen.size()[1],
        agent.config.observation_size(2, 1),
        "the observation ends with what the PID asks"
    );
    let correction = tch::no_grad(|| agent.sac.actor.mean_action(&seen.narrow(0, 0, steps)));
    let asked: Vec<f64> = Vec::<f32>::try_from(base.own.narrow(0, 0, steps).view([-1]))
        .expect("base")
        .into_iter()
        .map(f64::from)
        .collect();
    let corrections: Vec<f64> = Vec::<f32>::try_from(correction.view([-1]))
        .expect("correction")
        .into_iter()
        .map(f64::from)
        .collect();
    let range = agent.config.residual_range;
    let mut worst: f64 = 0.0;
    for ((record, b), a) in log.records.iter().zip(&asked).zip(&corrections) {
        let output = residual::combine(&[*b], &[*a], range);
        worst = worst.max((output[0] - record.action[0]).abs());
        assert!((record.action[0] - b).abs() <= range + 1e-6);
    }
    assert!(worst < 1e-4, "largest output difference {worst}");
    // The PID did the lifting.
    assert!(
        asked.iter().any(|&b| b > 0.2),
        "the PID asked for stimulation"
    );
    // The replay keeps every transition of the episode's own targets, as corrections that give
    // what was sent (where the output was 0, any correction taking it there is the same one).
    let asked = base.own.narrow(0, 0, steps).view([-1]);
    series.residual_base = Some(base);
    let replay = Replay::build(
        &agent.model,
        std::slice::from_ref(&series),
        &RlConfig {
            hindsight: false,
            ..agent.config.clone()
        },
    );
    assert_eq!(replay.len(), steps);
    let reproduced = (asked + replay.actions().view([-1]) * range).clamp(0.0, 1.0);
    let sent: Vec<f32> = log.records[..steps as usize]
        .iter()
        .map(|r| r.action[0] as f32)
        .collect();
    let worst = (reproduced - tch::Tensor::from_slice(&sent))
        .abs()
        .max()
        .double_value(&[]);
    assert!(worst < 1e-4, "largest output difference {worst}");
}

/// On the horizontal arm a residual policy corrects its PID's net drive (biceps minus triceps)
/// by one bounded number: it never stimulates both muscles at once, and the replay rebuilds
/// from the episode the one correction that gave every output.
#[test]
fn a_net_drive_policy_never_stimulates_both_muscles_and_the_replay_rebuilds_its_correction() {
    use stimloop::control::rl::residual::{self, BaseSeries};
    use stimloop::units::PidGains;
    let plant = Plant::HorizontalArm;
    let gains = PidGains::tuned(plant);
    let config = RlConfig {
        hindsight: false,
        ..RlConfig::default().residual_on_arms(plant, gains)
    };
    assert!(config.net_drive);
    let agent = Agent::new(plant, config).expect("agent");
    seed_weights(agent.model_vs(), 6);
    seed_weights(&agent.sac.actor_vs, 7);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    let trajectory = TaskName::Mixed.trajectory(plant, &mut rng);
    let patient = SimulatedPatient::new(
        plant,
        PatientParams::sample(&mut rng),
        rest_angle(plant),
        true,
    );
    let log = simulated_episode(patient, None, &mut agent.controller(false), &trajectory)
        .expect("simulated");
    let mut series = SeriesTensors::from_log(&log).expect("series");
    let steps = series.steps();
    let base = BaseSeries::of(gains, &log, steps as usize);
    let asked = Vec::<f32>::try_from(base.own.narrow(0, 0, steps).reshape([-1])).expect("asked");
    let range = agent.config.residual_range;
    let mut corrected = 0.0;
    for (record, asked) in log.records.iter().zip(asked.chunks(2)) {
        let [biceps, triceps] = record.action[..] else {
            panic!("two channels")
        };
        assert!(biceps.min(triceps) == 0.0, "both on: {biceps}, {triceps}");
        let correction = (biceps - triceps) - f64::from(asked[0] - asked[1]);
        assert!(correction.abs() <= range + 1e-6);
        corrected += correction.abs() / steps as f64;
    }
    assert!(
        corrected > 0.01,
        "the policy corrected its PID ({corrected})"
    );
    series.residual_base = Some(base);
    let replay = Replay::build(&agent.model, std::slice::from_ref(&series), &agent.config);
    assert_eq!(
        replay.actions().size(),
        [steps, 1],
        "one correction per step, every step kept"
    );
    let rebuilt = Vec::<f32>::try_from(replay.actions().reshape([-1])).expect("corrections");
    let mut worst: f64 = 0.0;
    for ((record, asked), a) in log.records.iter().zip(asked.chunks(2)).zip(&rebuilt) {
        let asked = [f64::from(asked[0]), f64::from(asked[1])];
        let output = residual::combine(&asked, &[f64::from(*a)], range);
        for (o, sent) in output.iter().zip(&record.action) {
            worst = worst.max((o - sent).abs());
        }
    }
    assert!(worst < 1e-4, "largest output difference {worst}");
}
