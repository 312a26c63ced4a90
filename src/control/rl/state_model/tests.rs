use super::*;
use crate::closed_loop::episode::simulated_episode;
use crate::closed_loop::{Controller, Target};
use crate::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use crate::task::trajectory::Trajectory;
use crate::units::{Observation, Plant};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::nn::OptimizerConfig;

#[test]
fn the_dose_counts_stimulation_times_time_per_channel() {
    let sent = vec![vec![1.0, 0.0]; 600];
    let d = dose(&sent);
    assert_eq!(d.len(), 600);
    // 60 s of full stimulation is one unit; the dose after the first step includes it.
    assert!((d[0][0] - CONTROL_PERIOD_S / DOSE_SCALE_S).abs() < 1e-12);
    assert!((d[599][0] - 1.0).abs() < 1e-9);
    assert_eq!(d[599][1], 0.0);
    assert!(dose(&[]).is_empty());
}

/// Random stimulation (0.3..1) held for 1 s.
struct Babble(ChaCha8Rng, f64, usize);

impl Controller for Babble {
    fn name(&self) -> &str {
        "babble"
    }
    fn reset(&mut self) {}
    fn act(&mut self, _: &Observation, _: &Target) -> Vec<f64> {
        if self.2.is_multiple_of(10) {
            self.1 = self.0.random_range(0.3..1.0);
        }
        self.2 += 1;
        vec![self.1]
    }
}

/// A `seconds`-long episode of random stimulation on a sampled patient, fresh at the start
/// (so that its fatigue is what the stimulation did, which the series shows).
fn series(seed: u64, seconds: f64) -> SeriesTensors {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut params = PatientParams::sample(&mut rng);
    params.biceps.initial_fatigue = 0.0;
    let plant = Plant::VerticalArm;
    let patient = SimulatedPatient::new(plant, params, rest_angle(plant), true);
    let trajectory = Trajectory::from_degrees(&[(0.0, 45.0), (seconds, 45.0)]);
    let mut babble = Babble(rng, 0.0, 0);
    let log = simulated_episode(patient, None, &mut babble, &trajectory).expect("simulated");
    SeriesTensors::from_log(&log).expect("a series")
}

fn without_truth(s: &SeriesTensors) -> SeriesTensors {
    SeriesTensors {
        inputs: s.inputs.shallow_clone(),
        observations: s.observations.shallow_clone(),
        targets: s.targets.shallow_clone(),
        tracked: s.tracked.shallow_clone(),
        features: s.features,
        fatigue: None,
        residual_base: None,
        dose: s.dose.shallow_clone(),
    }
}

fn head_weights(vs: &nn::VarStore) -> Vec<f32> {
    let vars = vs.variables();
    let mut names: Vec<&String> = vars
        .keys()
        .filter(|n| n.starts_with(FATIGUE_HEAD))
        .collect();
    names.sort();
    assert!(!names.is_empty());
    names
        .into_iter()
        .flat_map(|name| Vec::<f32>::try_from(&vars[name].view([-1])).unwrap())
        .collect()
}

/// Runs `check` on a model with each fatigue head: the linear one, and the one that reads the
/// dose.
fn with_each_head(hidden: i64, check: impl Fn(&nn::VarStore, &StateModel)) {
    for dose in [false, true] {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let model = if dose {
            StateModel::with_dose_head(&vs.root(), 2, 1, hidden)
        } else {
            StateModel::new(&vs.root(), 2, 1, hidden)
        };
        check(&vs, &model);
    }
}

#[test]
fn a_series_without_truth_trains_the_prediction_only() {
    with_each_head(8, without_truth_trains_the_prediction_only);
}

fn without_truth_trains_the_prediction_only(vs: &nn::VarStore, model: &StateModel) {
    let known = series(1, 12.0);
    assert_eq!(known.fatigue.as_ref().unwrap().size(), [known.steps(), 1]);
    let real = without_truth(&known);
    // Alone, a series without truth: a fatigue loss of exactly 0, and the head never moves.
    let batch = ChunkBatch::new(model, std::slice::from_ref(&real)).with_fatigue_weight(1.0);
    assert_eq!(batch.losses(model, None).fatigue.double_value(&[]), 0.0);
    let before = head_weights(vs);
    let gru_before = Vec::<f32>::try_from(&vs.variables()["gru.weight_ih_l0"].view([-1]));
    let mut opt = nn::Adam::default().build(vs, 1e-2).unwrap();
    for _ in 0..5 {
        opt.backward_step(&batch.loss(model));
    }
    assert_eq!(head_weights(vs), before, "the fatigue head is untouched");
    let gru_after = Vec::<f32>::try_from(&vs.variables()["gru.weight_ih_l0"].view([-1]));
    assert_ne!(gru_before.unwrap(), gru_after.unwrap(), "the GRU learns");
    // Beside one with truth, it adds nothing to the fatigue loss.
    let mixed = ChunkBatch::new(model, &[real, series(1, 12.0)]).with_fatigue_weight(1.0);
    let alone = ChunkBatch::new(model, &[known]).with_fatigue_weight(1.0);
    let (a, b) = (
        mixed.losses(model, None).fatigue.double_value(&[]),
        alone.losses(model, None).fatigue.double_value(&[]),
    );
    assert!(a > 0.0 && (a - b).abs() < 1e-7, "{a} vs {b}");
}

#[test]
fn the_fatigue_head_learns_better_than_a_constant() {
    with_each_head(16, head_learns_better_than_a_constant);
}

fn head_learns_better_than_a_constant(vs: &nn::VarStore, model: &StateModel) {
    let train: Vec<SeriesTensors> = (10..14).map(|s| series(s, 60.0)).collect();
    let test = [series(20, 60.0), series(21, 60.0)];
    let mut opt = nn::Adam::default().build(vs, 1e-2).unwrap();
    for _ in 0..8 {
        let batch = ChunkBatch::new(model, &train).with_fatigue_weight(1.0);
        for _ in 0..40 {
            opt.backward_step(&batch.loss(model));
        }
    }
    let truth = |s: &[SeriesTensors]| {
        Tensor::cat(
            &s.iter()
                .map(|s| s.fatigue.as_ref().unwrap().shallow_clone())
                .collect::<Vec<_>>(),
            0,
        )
    };
    // The best constant: the mean fatigue of the training series.
    let constant = truth(&train).mean(Kind::Float);
    let mse = |s: &[SeriesTensors]| {
        let head = ChunkBatch::new(model, s).losses(model, None).fatigue;
        let constant = (truth(s) - &constant).square().mean(Kind::Float);
        (head.double_value(&[]), constant.double_value(&[]))
    };
    let (fit, fit_constant) = mse(&train);
    let (held_out, held_out_constant) = mse(&test);
    println!(
        "fatigue MSE: head {fit:.5} (constant {fit_constant:.5}) on the training series, \
         {held_out:.5} ({held_out_constant:.5}) on unseen patients"
    );
    assert!(fit < fit_constant, "{fit} vs {fit_constant}");
    assert!(
        held_out < held_out_constant,
        "{held_out} vs {held_out_constant}"
    );
}

/// Every weight whose name does not start with `prefix`, by name.
fn weights_outside(vs: &nn::VarStore, prefix: &str) -> Vec<(String, Vec<f32>)> {
    let mut vars: Vec<(String, Vec<f32>)> = vs
        .variables()
        .into_iter()
        .filter(|(name, _)| !name.starts_with(prefix))
        .map(|(name, v)| (name, Vec::<f32>::try_from(&v.view([-1])).unwrap()))
        .collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars
}

#[test]
fn refitting_the_head_minimises_absolute_error_and_moves_nothing_else() {
    with_each_head(8, refit_minimises_absolute_error);
}

fn refit_minimises_absolute_error(vs: &nn::VarStore, model: &StateModel) {
    tch::manual_seed(1);
    let rows = 4000;
    let options = (Kind::Float, tch::Device::Cpu);
    // Inputs that tell nothing; 60 % of the truths are 0 (fresh), the others 0..0.3. The least
    // absolute error is the median, 0; the least squared error is the mean, 0.06.
    let hidden = Tensor::rand([rows, 8], options) * 2.0 - 1.0;
    let dose = Tensor::rand([rows, 1], options);
    let fresh = Tensor::rand([rows, 1], options).lt(0.6);
    let truth = Tensor::zeros([rows, 1], options)
        .where_self(&fresh, &(Tensor::rand([rows, 1], options) * 0.3));
    let others = |vs: &nn::VarStore| weights_outside(vs, FATIGUE_HEAD);
    let (others_before, head_before) = (others(vs), head_weights(vs));
    let fit = HeadFit {
        steps: 1500,
        batch: 1024,
        learning_rate: 3e-2,
    };
    let (before, after) = model
        .refit_fatigue_head(&hidden, &dose, &truth, &fit)
        .unwrap();
    assert_eq!(others(vs), others_before, "the GRU and the prediction stay");
    assert_ne!(head_weights(vs), head_before, "the head is refitted");
    let estimate = tch::no_grad(|| model.fatigue(&hidden, &dose));
    let installed = (&estimate - &truth)
        .abs()
        .mean(Kind::Float)
        .double_value(&[]);
    assert!((installed - after).abs() < 1e-6, "{installed} vs {after}");
    let mean = truth.mean(Kind::Float).double_value(&[]);
    let of_the_mean = (&truth - mean).abs().mean(Kind::Float).double_value(&[]);
    let typical = estimate.median().double_value(&[]);
    println!(
        "refit: error {before:.4} -> {after:.4} (the mean's {of_the_mean:.4}); typical \
         estimate {typical:.4}, mean truth {mean:.4}"
    );
    assert!(after < before && after < of_the_mean, "{after}");
    assert!(typical < 0.02 && mean > 0.05, "{typical} vs {mean}");
}

#[test]
fn the_known_start_head_reads_the_start_and_moves_nothing_else() {
    with_each_head(8, known_start_head_reads_the_start);
}

fn known_start_head_reads_the_start(vs: &nn::VarStore, model: &StateModel) {
    tch::manual_seed(2);
    let rows = 4000;
    let options = (Kind::Float, tch::Device::Cpu);
    // Half the patients start rested; the others 0..0.4 fatigued, which neither the hidden
    // state nor the dose tells: only the start does. Fatigue grows with the dose.
    let hidden = Tensor::rand([rows, 8], options) * 2.0 - 1.0;
    let dose = Tensor::rand([rows, 1], options);
    let rested = Tensor::rand([rows, 1], options).lt(0.5);
    let start = Tensor::zeros([rows, 1], options)
        .where_self(&rested, &(Tensor::rand([rows, 1], options) * 0.4));
    let truth = &start + &dose * 0.3;
    let outside = |vs: &nn::VarStore| weights_outside(vs, KNOWN_START_HEAD);
    let before = outside(vs);
    let error = |estimate: Tensor| {
        (estimate - &truth)
            .abs()
            .mean(Kind::Float)
            .double_value(&[])
    };
    let fit = HeadFit {
        steps: 600,
        batch: 1024,
        learning_rate: 1e-2,
    };
    let (_, without_start) = model
        .refit_fatigue_head(&hidden, &dose, &truth, &fit)
        .unwrap();
    let after_head = outside(vs);
    let (from, to) = model
        .refit_known_start_head(&hidden, &dose, &start, &truth, &fit)
        .unwrap();
    assert_eq!(outside(vs), after_head, "only the known-start head moves");
    assert_ne!(after_head, before, "(the fatigue head was refitted first)");
    let installed = error(tch::no_grad(|| {
        model.fatigue_from_start(&hidden, &dose, &start)
    }));
    assert!((installed - to).abs() < 1e-6, "{installed} vs {to}");
    println!("without the start {without_start:.4}; known-start head {from:.4} -> {to:.4}");
    assert!(to < 0.02 && without_start > 0.07, "{to} vs {without_start}");
}
