//! Step latency, jitter and sensor age over a session, summarised as p50 / p99, and the
//! deadlines missed (skipped) because a step was late.

use super::events::Timing;

#[derive(Debug, Default)]
pub struct TimingStats {
    latency_us: Vec<u64>,
    jitter_us: Vec<u64>,
    sensor_age_us: Vec<u64>,
    missed_ticks: u64,
}

/// The `q` quantile (0..1) of `values`, nearest rank; 0 when empty.
fn quantile(values: &[u64], q: f64) -> u64 {
    let mut sorted = values.to_vec();
    sorted.sort_unstable();
    if sorted.is_empty() {
        return 0;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

impl TimingStats {
    /// Deadlines skipped before a step (see [`super::clock::Wake::Tick`]).
    pub fn missed(&mut self, ticks: u32) {
        self.missed_ticks += u64::from(ticks);
    }

    pub fn add(&mut self, latency_us: u64, jitter_us: u64, sensor_age_us: u64) {
        self.latency_us.push(latency_us);
        self.jitter_us.push(jitter_us);
        self.sensor_age_us.push(sensor_age_us);
    }

    pub fn summary(&self) -> Timing {
        Timing {
            steps: self.latency_us.len(),
            latency_p50_us: quantile(&self.latency_us, 0.5),
            latency_p99_us: quantile(&self.latency_us, 0.99),
            jitter_p50_us: quantile(&self.jitter_us, 0.5),
            jitter_p99_us: quantile(&self.jitter_us, 0.99),
            sensor_age_p50_us: quantile(&self.sensor_age_us, 0.5),
            sensor_age_p99_us: quantile(&self.sensor_age_us, 0.99),
            missed_ticks: self.missed_ticks,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let values: Vec<u64> = (1..=100).collect();
        assert_eq!(quantile(&values, 0.5), 50);
        assert_eq!(quantile(&values, 0.99), 99);
        assert_eq!(quantile(&[7], 0.99), 7);
        assert_eq!(quantile(&[], 0.5), 0);
    }
}
