//! Guided calibration of a channel's intensity table: single levels are tried one at a time as
//! a one-second burst through the safety gate, on the same rigs sessions drive (the simulated
//! patient, or the RehaStim 1 and the elbow sensor, real or emulated), while the elbow is
//! watched. The clinician marks the first level with a visible contraction and the highest level
//! the patient tolerates, and the table is re-spaced between the two.

use std::time::{Duration, Instant};

use crossbeam_channel::Receiver;

use crate::closed_loop::rig::{Rig, RigFault, StopOnDrop, await_fresh_sample};
use crate::closed_loop::step::{StepEnd, StepInput, step};
use crate::closed_loop::{Clock, Controller, Target};
use crate::profile::Profile;
use crate::safety::{EmergencyStop, SafetyGate, StopReason};
use crate::units::{CONTROL_PERIOD_S, Intensity, LEVELS, Level, Observation, Tracking};

use super::clock::{Ticker, Wake};
use super::runner::RigChoice;

/// Length of one test burst, s.
pub const BURST_S: f64 = 1.0;
/// How long the elbow is watched after the burst for its highest point, s.
const SETTLE_S: f64 = 0.5;
/// How long a burst waits for the sensor's first sample.
const SENSOR_WAIT: Duration = Duration::from_secs(2);

/// What one burst did.
#[derive(Debug, Clone, PartialEq)]
pub struct Burst {
    pub channel: usize,
    pub level: u8,
    /// The elbow (or the crank) before the burst, deg.
    pub start_deg: f64,
    /// Its highest reading during the burst and shortly after, deg; on the bike the start plus
    /// the crank's furthest turn from it either way (its angle followed through the wrap; a
    /// crank at rest in the model's start pose rolls back under the legs' weight, so the turn is
    /// what a clinician sees, not a measure of the contraction alone).
    pub peak_deg: f64,
    /// Set when the gate cut the burst short (emergency stop, elbow out of range, silent
    /// sensor); stimulation was stopped at once.
    pub stopped: Option<StopReason>,
    /// What the sensor read: the elbow, or the crank.
    pub joint: Tracking,
    /// When the burst's first step began, on the clock it ran on.
    pub at: Instant,
    /// Every period of the burst and of the watch after it, as sent and seen: what a twin
    /// fits (`session::calibration_record`).
    pub trace: Vec<BurstStep>,
}

/// One control period of a burst.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BurstStep {
    /// From the burst's start, s.
    pub time_s: f64,
    /// The reading at the period's start, deg.
    pub angle_deg: f64,
    /// The charge sent per channel for the period, nC (0: off).
    pub charge_nc: Vec<f64>,
}

impl Burst {
    pub fn rise_deg(&self) -> f64 {
        self.peak_deg - self.start_deg
    }

    /// The movement in words: "elbow rose 12.3 deg", or "crank turned 40 deg".
    pub fn movement(&self) -> String {
        match self.joint {
            Tracking::ElbowAngle => format!("elbow rose {:.1} deg", self.rise_deg()),
            Tracking::Cadence => {
                let turn = self.rise_deg();
                let way = if turn < 0.0 { "back" } else { "forward" };
                format!("crank turned {:.0} deg {way}", turn.abs())
            }
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BurstError {
    #[error("profile: {0}")]
    Profile(String),
    #[error("level {level} is above the profile's max level {max}: raise the limit to try it")]
    AboveMaxLevel { level: u8, max: u8 },
    #[error("channel {channel} has no level {level}")]
    NoSuchLevel { channel: usize, level: u8 },
    #[error(transparent)]
    Rig(#[from] RigFault),
}

/// The controller of a burst: the same output every step.
struct Hold(Vec<f64>);

impl Controller for Hold {
    fn name(&self) -> &str {
        "calibration burst"
    }

    fn reset(&mut self) {}

    fn act(&mut self, _: &Observation, _: &Target) -> Vec<f64> {
        self.0.clone()
    }
}

/// One burst of `level` (1-based) on `channel` through `gate` (fresh, for this burst only), as
/// the gate lets it rise, paced by `clock`; every other channel stays off. Ends with Stop on
/// every way out.
pub fn burst(
    rig: &mut dyn Rig,
    gate: &mut SafetyGate,
    channel: usize,
    level: u8,
    clock: &Clock,
) -> Result<Burst, BurstError> {
    let Some(profile) = gate.profile().cloned() else {
        return Err(BurstError::Profile(
            "calibration needs a profile's table".into(),
        ));
    };
    if let Some(problem) = profile.problem() {
        return Err(BurstError::Profile(problem));
    }
    let channels = profile.channels.len();
    if channel >= channels || level == 0 || usize::from(level) > LEVELS {
        return Err(BurstError::NoSuchLevel {
            channel: channel + 1,
            level,
        });
    }
    if level > profile.limits.max_level {
        return Err(BurstError::AboveMaxLevel {
            level,
            max: profile.limits.max_level,
        });
    }
    let result = stimulate(rig, gate, channel, level, clock);
    let stopped = rig.stop();
    let burst = result?;
    stopped?;
    Ok(burst)
}

fn stimulate(
    rig: &mut dyn Rig,
    gate: &mut SafetyGate,
    channel: usize,
    level: u8,
    clock: &Clock,
) -> Result<Burst, BurstError> {
    let fresh = Duration::from_millis(u64::from(gate.limits().sensor_timeout_ms));
    let first = await_fresh_sample(rig, clock, fresh, SENSOR_WAIT)?;
    rig.start()?;
    let mut outputs = vec![0.0; rig.channels().len()];
    outputs[channel] = Level::new(level).map_or(0.0, Level::fraction);
    let mut hold = Hold(outputs);
    let crank = gate.tracking() == Tracking::Cadence;
    let (mut turned_deg, mut last_deg) = (0.0, first.angle_deg);
    let mut burst = Burst {
        channel,
        level,
        start_deg: first.angle_deg,
        peak_deg: first.angle_deg,
        stopped: None,
        joint: gate.tracking(),
        at: clock.now(),
        trace: Vec::new(),
    };
    let off = vec![0.0; rig.channels().len()];
    let estop = gate.emergency_stop();
    let no_commands = crossbeam_channel::never::<()>();
    let mut ticker = Ticker::new(clock.clone(), CONTROL_PERIOD_S);
    let steps = (BURST_S / CONTROL_PERIOD_S).round() as usize;
    let settle = (SETTLE_S / CONTROL_PERIOD_S).round() as usize;
    for k in 0..steps + settle {
        if let Wake::EmergencyStop = ticker.wait(&no_commands, &estop) {
            let _ = gate.stop(StopReason::EmergencyStop);
        }
        let sample = rig.sample();
        if let Some(s) = sample {
            if crank {
                // 359 -> 1 deg is 2 deg forward, not 358 back.
                turned_deg += (s.angle_deg - last_deg + 180.0).rem_euclid(360.0) - 180.0;
                last_deg = s.angle_deg;
                if turned_deg.abs() > burst.rise_deg().abs() {
                    burst.peak_deg = first.angle_deg + turned_deg;
                }
            } else {
                burst.peak_deg = burst.peak_deg.max(s.angle_deg);
            }
        }
        let time_s = k as f64 * CONTROL_PERIOD_S;
        if k >= steps {
            // Stimulation is off (Stop was sent after the last pulse): only watch.
            if let Some(reason) = gate.stop_reason() {
                burst.stopped = Some(reason.clone());
                break;
            }
            if let Some(s) = sample {
                burst.trace.push(BurstStep {
                    time_s,
                    angle_deg: s.angle_deg,
                    charge_nc: off.clone(),
                });
            }
            rig.idle(CONTROL_PERIOD_S);
            continue;
        }
        let input = StepInput {
            step: k,
            target: Target::hold(first.angle_deg.to_radians()),
            dt_s: CONTROL_PERIOD_S,
            now: clock.now(),
        };
        match step(rig, &mut hold, gate, input) {
            Ok(done) => burst.trace.push(BurstStep {
                time_s,
                angle_deg: done.record.angle_deg,
                charge_nc: done
                    .record
                    .stimulus
                    .iter()
                    .map(|s| s.intensity().map_or(0.0, |i| f64::from(i.charge_nc())))
                    .collect(),
            }),
            Err(StepEnd::Stopped { reason, .. }) => {
                rig.stop()?;
                burst.stopped = Some(reason);
                break;
            }
            Err(StepEnd::Fault(fault)) => return Err(fault.into()),
        }
        if k + 1 == steps {
            rig.stop()?;
        }
    }
    Ok(burst)
}

/// How long a freshly opened simulated arm takes to come to rest, s: it starts straight and
/// hangs at its own angle (about 20 deg for the typical patient), where a real arm already is.
pub const SIMULATED_SETTLE_S: f64 = 3.0;

/// `seconds` with stimulation off (the patient rests); a simulated `clock` moves on with them.
pub fn rest(rig: &mut dyn Rig, clock: &Clock, seconds: f64) {
    let periods = (seconds / CONTROL_PERIOD_S).round() as usize;
    for _ in 0..periods {
        rig.idle(CONTROL_PERIOD_S);
        clock.advance(Duration::from_secs_f64(CONTROL_PERIOD_S));
    }
}

/// A burst running on its own thread, which opens the rig (ports included) and closes it after.
pub struct BurstHandle {
    pub result: Receiver<Result<Burst, String>>,
    estop: EmergencyStop,
}

impl BurstHandle {
    /// Starts one burst in real time; `wake` is called when its result is ready.
    pub fn spawn(
        profile: Profile,
        rig: RigChoice,
        channel: usize,
        level: u8,
        wake: impl Fn() + Send + 'static,
    ) -> Self {
        let mut gate = SafetyGate::new(profile.clone());
        let estop = gate.emergency_stop();
        let registration = crate::hw::shutdown::register_emergency_stop(estop.clone());
        let (tx, result) = crossbeam_channel::bounded(1);
        // A simulated patient is opened afresh for each burst: its arm first comes to rest
        // (computed at once, not waited for), or the burst would show it settling.
        let settle_s = match rig {
            RigChoice::Simulated { .. } => SIMULATED_SETTLE_S,
            _ => 0.0,
        };
        let thread = std::thread::Builder::new()
            .name("calibration".into())
            .spawn(move || {
                let _signals = registration;
                let clock = Clock::Wall;
                let outcome = rig
                    .open(&profile, &gate.emergency_stop(), &clock)
                    .and_then(|rig| {
                        let mut rig = StopOnDrop(rig);
                        rest(rig.0.as_mut(), &clock, settle_s);
                        burst(rig.0.as_mut(), &mut gate, channel, level, &clock)
                            .map_err(|e| e.to_string())
                    });
                let _ = tx.send(outcome);
                wake();
            });
        if let Err(e) = thread {
            let (tx, rx) = crossbeam_channel::bounded(1);
            let _ = tx.send(Err(format!("no calibration thread: {e}")));
            return Self { result: rx, estop };
        }
        Self { result, estop }
    }

    /// Stops the burst now (the thread sends Stop on its next period at the latest).
    pub fn emergency_stop(&self) {
        self.estop.press();
    }
}

impl Drop for BurstHandle {
    fn drop(&mut self) {
        self.estop.press();
    }
}

/// Re-spaces `channel`'s table: new level 1 is the old level `first` (first visible contraction),
/// new level 20 the old level `max` (highest tolerated), the levels between interpolated in
/// current (even mA) and pulse width. Levels are 1-based. Refused (table unchanged) when the
/// result would not be a valid, strictly increasing table.
pub fn respace(profile: &mut Profile, channel: usize, first: u8, max: u8) -> Result<(), String> {
    if first == 0 || max as usize > LEVELS || first >= max {
        return Err(format!(
            "the first contraction (level {first}) must be below the maximum tolerated (level {max})"
        ));
    }
    let table = &profile
        .channels
        .get(channel)
        .ok_or_else(|| format!("no channel {}", channel + 1))?
        .levels;
    let (lo, hi) = (table[usize::from(first) - 1], table[usize::from(max) - 1]);
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let levels: Vec<Intensity> = (0..LEVELS)
        .map(|i| {
            let t = i as f64 / (LEVELS - 1) as f64;
            let current = lerp(f64::from(lo.current_ma), f64::from(hi.current_ma), t);
            Intensity {
                current_ma: ((current / 2.0).round() * 2.0) as u8,
                pulse_width_us: lerp(
                    f64::from(lo.pulse_width_us),
                    f64::from(hi.pulse_width_us),
                    t,
                )
                .round() as u16,
            }
        })
        .collect();
    let mut candidate = profile.clone();
    candidate.channels[channel].levels = levels;
    candidate.limits.max_level = LEVELS as u8;
    if let Some(problem) = candidate.problem() {
        return Err(format!(
            "levels {first} and {max} are too close to spread over 20 levels ({problem})"
        ));
    }
    *profile = candidate;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::closed_loop::simulated::SimulatedRig;
    use crate::model::cycling::patient::CyclistParams;
    use crate::model::patient::{PatientParams, SimulatedPatient, rest_angle};

    fn demo() -> Profile {
        Profile::demo()
    }

    fn simulated_burst(profile: &Profile, level: u8) -> Result<Burst, BurstError> {
        let plant = profile.plant;
        let patient =
            SimulatedPatient::new(plant, PatientParams::typical(), rest_angle(plant), false);
        let clock = Clock::simulated();
        let mut rig = SimulatedRig::new(patient, clock.clone());
        let mut gate = SafetyGate::new(profile.clone());
        burst(&mut rig, &mut gate, 0, level, &clock)
    }

    #[test]
    fn stronger_bursts_lift_the_forearm_more_and_the_gate_stops_one_that_lifts_it_too_far() {
        let mut p = demo();
        p.limits.max_level = 20;
        let weak = simulated_burst(&p, 1).unwrap();
        let stronger = simulated_burst(&p, 4).unwrap();
        assert_eq!((&weak.stopped, &stronger.stopped), (&None, &None));
        assert!(
            stronger.rise_deg() > weak.rise_deg() + 1.0,
            "level 4: {stronger:?}, level 1: {weak:?}"
        );
        let strongest = simulated_burst(&p, 18).unwrap();
        assert!(
            matches!(strongest.stopped, Some(StopReason::AngleOutOfRange { .. })),
            "{strongest:?}"
        );
    }

    /// On the bike a burst is read off the crank at rest (nothing pushes it off): in the
    /// model's start pose the legs' weight rolls it back (69 deg in 1.5 s at level 1, a pulse
    /// below the contraction), and the right rectus femoris at level 18 holds it (9 deg): the
    /// burst follows the crank through the wrap and says which way it turned.
    #[test]
    fn a_cyclists_burst_is_read_off_the_crank_at_rest() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/demo-cycling.toml");
        let profile = Profile::load(&path).unwrap();
        let burst_of = |level| {
            let patient = SimulatedPatient::cyclist(CyclistParams::typical(), false);
            let clock = Clock::simulated();
            let mut rig = SimulatedRig::new(patient, clock.clone());
            let mut gate = SafetyGate::new(profile.clone());
            burst(&mut rig, &mut gate, 0, level, &clock).unwrap()
        };
        let (weak, strong) = (burst_of(1), burst_of(18));
        assert_eq!((&weak.stopped, &strong.stopped), (&None, &None));
        assert!(weak.rise_deg() < -40.0, "{weak:?}");
        assert!(
            strong.rise_deg() > weak.rise_deg() + 30.0,
            "{strong:?} vs {weak:?}"
        );
        assert!(weak.movement().starts_with("crank turned") && weak.movement().ends_with(" back"));
    }

    /// The app's simulated patient, opened afresh for a burst, is at rest when it begins: a
    /// level just above the typical threshold barely moves the arm (without the rest, the arm
    /// settling from straight to its hanging angle read as a 20 deg rise).
    #[test]
    fn a_burst_on_the_apps_simulated_patient_starts_from_an_arm_at_rest() {
        let handle = BurstHandle::spawn(
            demo(),
            RigChoice::Simulated {
                patient: crate::model::patient::PatientSpec::typical(
                    crate::units::Plant::VerticalArm,
                ),
            },
            0,
            1,
            || {},
        );
        let b = handle.result.recv().unwrap().unwrap();
        assert_eq!(b.stopped, None);
        assert!(b.start_deg > 10.0, "{b:?}");
        assert!(b.rise_deg() < 1.0, "{b:?}");
    }

    #[test]
    fn a_level_above_the_profile_limit_is_refused_before_anything_is_sent() {
        let mut p = demo();
        p.limits.max_level = 10;
        assert_eq!(
            simulated_burst(&p, 11),
            Err(BurstError::AboveMaxLevel { level: 11, max: 10 })
        );
        assert!(matches!(
            simulated_burst(&p, 0),
            Err(BurstError::NoSuchLevel { .. })
        ));
    }

    #[test]
    fn respacing_keeps_the_marked_ends_and_a_valid_table() {
        let mut p = demo();
        // Make room at both ends of the demo table (12..50 mA at 200 us), then mark its ends.
        let (lo, hi) = (p.channels[0].levels[0], p.channels[0].levels[19]);
        respace(&mut p, 0, 1, 20).unwrap();
        assert_eq!(
            p.channels[0].levels,
            demo().channels[0].levels,
            "the same ends: the same table"
        );
        p.channels[0].levels[19].pulse_width_us = 300;
        p.limits.max_pulse_width_us = 300;
        let hi = crate::units::Intensity {
            pulse_width_us: 300,
            ..hi
        };
        respace(&mut p, 0, 1, 20).unwrap();
        let t = &p.channels[0].levels;
        assert_eq!((t[0], t[19]), (lo, hi));
        assert_eq!(
            p.limits.max_level, 20,
            "the top of the table is now the tolerated maximum"
        );
        assert_eq!(p.problem(), None);
        let before = p.clone();
        assert!(respace(&mut p, 0, 6, 6).is_err());
        assert!(
            respace(&mut p, 0, 9, 10).is_err(),
            "too close to spread over 20 levels"
        );
        assert_eq!(p, before, "a refused re-spacing changes nothing");
    }
}
