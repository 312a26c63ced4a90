use super::*;

fn bin(start_s: f64, mae_fresh: f64, mae_fatigued: f64) -> Bin {
    Bin {
        start_s,
        mae_fresh,
        mae_fatigued,
    }
}

#[test]
fn the_estimate_is_trusted_over_the_longest_run_of_bins_within_tolerance() {
    let errors = |worst: &[f64]| -> Vec<Bin> {
        (worst.iter().enumerate())
            .map(|(k, &e)| bin(k as f64 * BIN_S, e, e / 2.0))
            .collect()
    };
    // Out at first, then within to the end: trusted from then on.
    let bins = errors(&[0.15, 0.04, 0.06, 0.03, 0.04, 0.05]);
    assert_eq!(trusted_window(&bins, 0.05), Some((30.0, None)));
    // Fresh and other patients both count.
    let both = [
        bin(0.0, 0.01, 0.06),
        bin(10.0, 0.01, 0.01),
        bin(20.0, 0.01, 0.01),
    ];
    assert_eq!(trusted_window(&both, 0.05), None, "20 s is too short");
    assert_eq!(trusted_window(&both, 0.1), Some((0.0, None)));
    // Within until the error grows late in the episode: shown until then.
    let drifting = errors(&[0.02, 0.03, 0.04, 0.04, 0.05, 0.051, 0.053]);
    assert_eq!(trusted_window(&drifting, 0.05), Some((0.0, Some(50.0))));
    // The longest run wins; of equal ones, the earliest.
    let runs = errors(&[0.01, 0.01, 0.01, 0.09, 0.01, 0.01, 0.01, 0.01, 0.09]);
    assert_eq!(trusted_window(&runs, 0.05), Some((40.0, Some(80.0))));
    let equal = errors(&[0.01, 0.01, 0.01, 0.09, 0.01, 0.01, 0.01]);
    assert_eq!(trusted_window(&equal, 0.05), Some((0.0, Some(30.0))));
    // A group without samples does not count; a bin without any is not trusted.
    let sparse = [
        bin(0.0, 0.1, 0.1),
        bin(10.0, f64::NAN, 0.01),
        bin(20.0, 0.01, f64::NAN),
        bin(30.0, 0.01, 0.01),
    ];
    assert_eq!(trusted_window(&sparse, 0.05), Some((10.0, None)));
    let empty = [bin(0.0, f64::NAN, f64::NAN); 4];
    assert_eq!(trusted_window(&empty, 0.05), None);
    assert_eq!(trusted_window(&[], 0.05), None);
}

#[test]
fn fatigue_recovers_at_the_populations_rate_while_resting() {
    use crate::model::fatigue::ELBOW_RECOVERY_RATE;
    let after = recovered(&[0.4, 0.0], 60.0);
    let exponential = 0.4 * (-ELBOW_RECOVERY_RATE * 60.0).exp();
    assert!(
        (after[0] - exponential).abs() < 1e-3,
        "{after:?} vs {exponential}"
    );
    assert!(after[0] < 0.4 && after[1] == 0.0);
    assert_eq!(recovered(&[0.3], 0.0), vec![0.3]);
}

#[test]
fn the_calibration_withholds_until_the_measured_time() {
    let sample = |time_s: f64, estimate: f64, fresh: bool| Sample {
        time_s,
        estimate: vec![estimate],
        truth: vec![if fresh { 0.0 } else { 0.2 }],
        fresh,
        episode: 0,
        hidden: Vec::new(),
        dose: Vec::new(),
        start: Vec::new(),
        // The known-start head: within 0.01 of the truth for the rested patients from the
        // start, 0.1 off the others' until 20 s.
        estimate_from_start: Some(vec![match fresh {
            true => 0.01,
            false if time_s < 20.0 => 0.3,
            false => 0.2,
        }]),
    };
    // Over 60 s, fresh patients read 0.15 for the first 10 s, then the truth to within 0.01,
    // and from 50 s on 0.09 off.
    let fresh_estimate = |t: f64| match t {
        t if t < 10.0 => 0.15,
        t if t < 50.0 => 0.01,
        _ => 0.09,
    };
    let samples: Vec<Sample> = (0..600)
        .flat_map(|k| {
            let t = k as f64 * 0.1;
            // A rested patient's next episode, its start carried over: the general estimate
            // (0.7 off) is not shown there and does not count; the known-start head is 0.07
            // off until 30 s.
            let later = Sample {
                episode: 1,
                estimate: vec![0.9],
                estimate_from_start: Some(vec![if t < 30.0 { 0.27 } else { 0.2 }]),
                ..sample(t, 0.0, false)
            };
            [
                sample(t, fresh_estimate(t), true),
                sample(t, 0.21, false),
                later,
            ]
        })
        .collect();
    let c = Calibration::measure(&samples, 0.05, 2, 0, None).unwrap();
    assert_eq!(
        (c.trusted_after_s, c.trusted_until_s),
        (Some(10.0), Some(50.0))
    );
    assert!(!c.trusted(0.0) && !c.trusted(9.9) && c.trusted(10.0) && c.trusted(49.9));
    assert!(!c.trusted(50.0) && !c.trusted(500.0));
    assert!((c.mae_trusted - 0.01).abs() < 1e-9, "{}", c.mae_trusted);
    assert!((c.mae_fresh - (0.15 + 4.0 * 0.01 + 0.09) / 6.0).abs() < 1e-9);
    // Each known-start group on its own estimates and its own patients.
    let rested = c.rested.as_deref().unwrap();
    let carried = c.carried.as_deref().unwrap();
    assert_eq!(
        (rested.trusted_after_s, carried.trusted_after_s),
        (Some(0.0), Some(30.0))
    );
    assert_eq!(
        (rested.trusted_until_s, carried.trusted_until_s),
        (None, None)
    );
    assert!(rested.trusted(500.0), "within to the end: from then on");
    assert_eq!((rested.patients, carried.patients), (1, 1));
    assert!((rested.mae - 0.01).abs() < 1e-9 && rested.rested.is_none());
    // Carried: the later episode only (the other patient's first, 0.1 off, is for fitting).
    assert!((carried.mae - 0.07 * 0.5).abs() < 1e-6, "{}", carried.mae);
    assert!(carried.mae_fresh.is_nan() && carried.mae_trusted.abs() < 1e-6);
    assert!(
        (c.mae - (c.mae_fresh + 0.01) / 2.0).abs() < 1e-9,
        "first episodes only"
    );
    let every = Calibration::score(&samples, 0.05, 2, 0, None).unwrap();
    assert!(every.mae > c.mae + 0.2 && every.rested.is_none());
    let text = serde_json::to_string(&c).unwrap();
    let back: Calibration = serde_json::from_str(&text).unwrap();
    assert_eq!(
        serde_json::to_string(&back).unwrap(),
        text,
        "NaN (null) included"
    );
    let never = Calibration {
        trusted_after_s: None,
        ..c
    };
    assert!(!never.trusted(1e6));
    assert!(Calibration::measure(&[], 0.05, 0, 0, None).is_none());
}
