//! The session's pacing: absolute 100 ms deadlines on the wall clock (no drift: each deadline is
//! `start + k * period`, never `last + period`), or no waiting at all on a simulated clock,
//! which each tick moves on by one period (the loop's [`Clock`], injected).
//! Waiting wakes early for a command from the clinician and for the emergency stop.
//!
//! When the loop comes back a whole period or more after a deadline (a slow step), the deadlines
//! missed are skipped and counted, never caught up, and the clock starts again: the next tick is
//! one period after that moment. Steps therefore never run back to back after a slow one, and
//! the rise limit holds per period of wall time.

use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};

use crate::closed_loop::Clock;
use crate::safety::EmergencyStop;

/// How fast a session runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// Wall-clock control periods (real patients, live demos).
    RealTime,
    /// As fast as the computer goes (simulation only).
    AsFastAsPossible,
}

/// What ended a wait.
#[derive(Debug)]
pub enum Wake<C> {
    /// The next step is due; it started this late after its deadline, us, and this many
    /// deadlines before it were missed (skipped, not caught up) because a step overran.
    Tick {
        jitter_us: u64,
        missed: u32,
    },
    Command(C),
    EmergencyStop,
}

/// How often a wait checks the emergency-stop flag (pressed from a signal handler, which
/// cannot send a message).
const ESTOP_POLL: Duration = Duration::from_millis(5);

impl Pace {
    /// The clock a loop at this pace runs on.
    pub fn clock(self) -> Clock {
        match self {
            Pace::RealTime => Clock::Wall,
            Pace::AsFastAsPossible => Clock::simulated(),
        }
    }
}

pub struct Ticker {
    clock: Clock,
    period: Duration,
    start: Instant,
    ticks: u32,
}

impl Ticker {
    pub fn new(clock: Clock, period_s: f64) -> Self {
        Self {
            start: clock.now(),
            clock,
            period: Duration::from_secs_f64(period_s),
            ticks: 0,
        }
    }

    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    /// Waits for the next deadline, a command or the emergency stop. The first tick is due at
    /// once.
    pub fn wait<C>(&mut self, commands: &Receiver<C>, estop: &EmergencyStop) -> Wake<C> {
        let mut deadline = self.start + self.period * self.ticks;
        let mut missed = 0u32;
        let simulated = self.clock.is_simulated();
        if simulated {
            // Simulated time: the deadline is reached by moving the clock to it.
            let now = self.clock.now();
            if deadline > now {
                self.clock.advance(deadline - now);
            }
        } else {
            let late = self.clock.now().saturating_duration_since(deadline);
            if late >= self.period {
                // The last step overran by a whole period or more: skip what was missed and
                // start again from now, one full period after that step ended.
                missed = 1 + (late.as_nanos() / self.period.as_nanos().max(1)) as u32;
                self.start = self.clock.now() + self.period;
                self.ticks = 0;
                deadline = self.start;
            }
        }
        loop {
            if estop.is_pressed() {
                return Wake::EmergencyStop;
            }
            let now = self.clock.now();
            if simulated || now >= deadline {
                if let Ok(c) = commands.try_recv() {
                    return Wake::Command(c);
                }
                self.ticks += 1;
                let jitter_us = now.saturating_duration_since(deadline).as_micros() as u64;
                return Wake::Tick { jitter_us, missed };
            }
            match commands.recv_timeout((deadline - now).min(ESTOP_POLL)) {
                Ok(c) => return Wake::Command(c),
                Err(RecvTimeoutError::Timeout) => {}
                // No one can send commands any more: keep the clock alone.
                Err(RecvTimeoutError::Disconnected) => {
                    std::thread::sleep((deadline - now).min(ESTOP_POLL));
                }
            }
        }
    }

    /// Re-anchors the deadlines at now (after a pause, so the loop does not rush to catch up).
    pub fn restart(&mut self) {
        self.start = self.clock.now();
        self.ticks = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn real_time_ticks_keep_to_absolute_deadlines() {
        let (_tx, rx) = crossbeam_channel::unbounded::<()>();
        let estop =
            crate::safety::SafetyGate::new(crate::profile::Profile::demo()).emergency_stop();
        let mut ticker = Ticker::new(Clock::Wall, 0.02);
        let t0 = Instant::now();
        for _ in 0..11 {
            assert!(matches!(ticker.wait(&rx, &estop), Wake::Tick { .. }));
            // Work that takes a varying part of the period must not accumulate as drift.
            std::thread::sleep(Duration::from_millis(7));
        }
        let elapsed = t0.elapsed().as_secs_f64();
        assert!(
            (0.207..0.230).contains(&elapsed),
            "10 periods took {elapsed} s"
        );
    }

    #[test]
    fn missed_deadlines_are_skipped_and_counted_never_caught_up() {
        let (_tx, rx) = crossbeam_channel::unbounded::<()>();
        let estop = EmergencyStop::new();
        let mut ticker = Ticker::new(Clock::Wall, 0.05);
        assert!(matches!(
            ticker.wait(&rx, &estop),
            Wake::Tick { missed: 0, .. }
        ));
        // A step that takes 3.4 periods: deadlines 1, 2 and 3 (50, 100, 150 ms) have passed
        // when it returns at 170 ms.
        std::thread::sleep(Duration::from_millis(170));
        let t0 = Instant::now();
        let Wake::Tick { missed, jitter_us } = ticker.wait(&rx, &estop) else {
            panic!("no tick")
        };
        assert_eq!(missed, 3, "deadlines 1, 2 and 3 skipped");
        assert!(jitter_us < 20_000, "{jitter_us} us");
        // Not at once: a full period after the slow step ended.
        let waited = t0.elapsed();
        assert!(
            waited >= Duration::from_millis(50) && waited < Duration::from_millis(120),
            "{waited:?}"
        );
        // And on the new grid from then on, nothing missed.
        assert!(matches!(
            ticker.wait(&rx, &estop),
            Wake::Tick { missed: 0, .. }
        ));
        let waited = t0.elapsed();
        assert!(
            waited >= Duration::from_millis(100) && waited < Duration::from_millis(170),
            "{waited:?}"
        );
    }

    #[test]
    fn a_command_or_the_emergency_stop_ends_the_wait_early() {
        let (tx, rx) = crossbeam_channel::unbounded();
        let estop =
            crate::safety::SafetyGate::new(crate::profile::Profile::demo()).emergency_stop();
        let mut ticker = Ticker::new(Clock::Wall, 10.0);
        assert!(matches!(ticker.wait(&rx, &estop), Wake::Tick { .. }));
        tx.send(7).unwrap();
        let t0 = Instant::now();
        assert!(matches!(ticker.wait(&rx, &estop), Wake::Command(7)));
        estop.press();
        assert!(matches!(ticker.wait(&rx, &estop), Wake::EmergencyStop));
        assert!(t0.elapsed() < Duration::from_millis(100));
    }
}
