//! Time as the loop sees it, injected: the wall clock (sessions on a patient, live demos), or a
//! simulated clock that moves only when the loop advances it (evaluation, training, sessions run
//! as fast as possible). Everything that stamps or judges a sample asks this clock, never
//! `Instant::now()` itself, so a simulated run is the same run however fast the computer is.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub enum Clock {
    Wall,
    /// Starts at `base` and moves by [`Clock::advance`] only.
    Simulated {
        base: Instant,
        elapsed_ns: Arc<AtomicU64>,
    },
}

impl Clock {
    pub fn simulated() -> Self {
        Clock::Simulated {
            base: Instant::now(),
            elapsed_ns: Arc::new(AtomicU64::new(0)),
        }
    }

    pub fn is_simulated(&self) -> bool {
        matches!(self, Clock::Simulated { .. })
    }

    pub fn now(&self) -> Instant {
        match self {
            Clock::Wall => Instant::now(),
            Clock::Simulated { base, elapsed_ns } => {
                *base + Duration::from_nanos(elapsed_ns.load(Ordering::Acquire))
            }
        }
    }

    /// Moves simulated time on by `by`; the wall clock moves by itself.
    pub fn advance(&self, by: Duration) {
        if let Clock::Simulated { elapsed_ns, .. } = self {
            elapsed_ns.fetch_add(by.as_nanos() as u64, Ordering::AcqRel);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simulated_time_moves_only_when_advanced_and_is_shared_by_clones() {
        let clock = Clock::simulated();
        let other = clock.clone();
        let t0 = clock.now();
        std::thread::sleep(Duration::from_millis(2));
        assert_eq!(clock.now(), t0);
        other.advance(Duration::from_millis(100));
        assert_eq!(clock.now() - t0, Duration::from_millis(100));
        assert!(!clock.is_simulated() || Clock::Wall.now() >= t0);
    }
}
