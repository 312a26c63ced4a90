//! Paired statistics of the adaptation benchmark: a mean difference and its bootstrap interval.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Bootstrap resamples per interval.
const RESAMPLES: usize = 4000;

/// The mean of paired differences and its 95 % percentile-bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeanInterval {
    pub mean: f64,
    pub low: f64,
    pub high: f64,
}

pub fn mean(values: &[f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.iter().sum::<f64>() / values.len() as f64
}

/// Mean of `values` with a 95 % bootstrap interval (resampling `values` with replacement,
/// seeded: the same data give the same interval).
pub fn bootstrap_mean(values: &[f64], seed: u64) -> MeanInterval {
    let n = values.len();
    if n == 0 {
        return MeanInterval {
            mean: f64::NAN,
            low: f64::NAN,
            high: f64::NAN,
        };
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..RESAMPLES)
        .map(|_| (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * RESAMPLES as f64) as usize).min(RESAMPLES - 1)];
    MeanInterval {
        mean: mean(values),
        low: at(0.025),
        high: at(0.975),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_holds_the_mean_shrinks_with_data_and_excludes_zero_for_a_clear_shift() {
        let noisy: Vec<f64> = (0..10)
            .map(|i| -1.0 + 0.3 * ((i * 7 % 10) as f64 - 4.5))
            .collect();
        let few = bootstrap_mean(&noisy, 1);
        assert!(few.low < few.mean && few.mean < few.high, "{few:?}");
        assert!(few.high < 0.0, "a clear improvement: {few:?}");
        let many: Vec<f64> = noisy.iter().cycle().take(200).copied().collect();
        let tight = bootstrap_mean(&many, 1);
        assert!(
            tight.high - tight.low < 0.5 * (few.high - few.low),
            "{tight:?} {few:?}"
        );
        let none = bootstrap_mean(&[-1.0, 1.0, -0.5, 0.5, 0.2, -0.2], 3);
        assert!(none.low < 0.0 && none.high > 0.0, "{none:?}");
        assert_eq!(bootstrap_mean(&noisy, 1), few, "seeded");
    }
}
