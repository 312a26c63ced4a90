//! Residual learning on a PID (Johannink et al. 2019, Silver et al. 2018): the policy's output is
//! the PID's plus a learnt correction of at most its range per channel, and the agent sees
//! what the PID asks. An untrained policy (correction near 0) is the PID, and learning only has
//! to find what feedback misses: the feedforward a step or a ramp needs, the gravity a held angle
//! needs before the integral has built it up.
//!
//! The PID is part of the policy (its gains are in the manifest), so training, evaluation and
//! sessions run the same one. Its anti-windup is told what the gate did to its own share: what
//! was sent less the correction, so it counts as held back only when the gate cut the total.
//! The replay reruns it over a recorded episode (any targets, hindsight included) to rebuild
//! what it asked at every step.

use tch::Tensor;

use crate::closed_loop::{Controller, Target};
use crate::control::pid::Pid;
use crate::task::episode::EpisodeLog;
use crate::units::{Observation, PidGains};

/// Largest correction per channel, as a share of full stimulation, of the arms' residual
/// policies but the horizontal arm's ([`HORIZONTAL_RESIDUAL_RANGE`]), and of every policy saved
/// before the range was a setting.
pub const DEFAULT_RESIDUAL_RANGE: f64 = 0.25;

/// The horizontal arm's largest correction: its PID stimulates 0.05 of full on average (0.26..0.34
/// at most), so a quarter of full is several times what the arm needs, and the actor's noise
/// moves it as much as its learning does (docs/RL.md "Horizontal arm against its fair PID").
pub const HORIZONTAL_RESIDUAL_RANGE: f64 = 0.1;

/// The PID's output plus the correction `action` (-1..1) scaled to `range`, per channel, 0..1.
/// One correction for an antagonist pair corrects its net drive (biceps minus triceps), which
/// the pair then splits as the PID does: one muscle at a time, never both at once.
pub fn combine(base: &[f64], action: &[f64], range: f64) -> Vec<f64> {
    if let ([biceps, triceps], [a]) = (base, action) {
        let drive = biceps - triceps + range * a.clamp(-1.0, 1.0);
        return vec![drive.clamp(0.0, 1.0), (-drive).clamp(0.0, 1.0)];
    }
    base.iter()
        .zip(action)
        .map(|(b, a)| (b + range * a.clamp(-1.0, 1.0)).clamp(0.0, 1.0))
        .collect()
}

/// How many corrections a residual policy of `channels` makes: one for an antagonist pair
/// with `net_drive`, else one per channel.
pub fn corrections_for(channels: i64, net_drive: bool) -> i64 {
    if net_drive && channels == 2 {
        1
    } else {
        channels
    }
}

/// The PID of a residual policy, keeping its share of each output for its anti-windup.
#[derive(Debug, Clone)]
pub struct BasePid {
    pid: Pid,
    /// What the PID asked this step, per channel.
    asked: Vec<f64>,
    /// Output less the PID's share, per channel, of the last step.
    correction: Vec<f64>,
}

impl BasePid {
    pub fn new(gains: PidGains, channels: usize) -> Self {
        Self {
            pid: Pid::new(gains, channels),
            asked: vec![0.0; channels],
            correction: vec![0.0; channels],
        }
    }

    pub fn reset(&mut self) {
        self.pid.reset();
        self.asked.fill(0.0);
        self.correction.fill(0.0);
    }

    /// What the PID asks for this step.
    pub fn ask(&mut self, observation: &Observation, target: &Target) -> Vec<f64> {
        self.asked = self.pid.act(observation, target);
        self.asked.clone()
    }

    /// The output for this step: what the PID asked plus the correction `action` (-1..1) of at
    /// most `range`.
    pub fn correct(&mut self, action: &[f64], range: f64) -> Vec<f64> {
        let output = combine(&self.asked, action, range);
        self.sent_to_the_gate(&output);
        output
    }

    /// The output that went to the gate this step (the PID's ask and a correction).
    pub fn sent_to_the_gate(&mut self, output: &[f64]) {
        self.correction = output.iter().zip(&self.asked).map(|(o, b)| o - b).collect();
    }

    /// What the gate sent: the PID hears it less the correction.
    pub fn delivered(&mut self, stimulation: &[f64]) {
        let own: Vec<f64> = stimulation
            .iter()
            .zip(&self.correction)
            .map(|(s, c)| s - c)
            .collect();
        self.pid.delivered(&own);
    }
}

/// What the PID asked at every sample of `log` (T + 1 rows: the end state's too, for the last
/// transition's next observation) had the targets been `targets_rad` (one per step): the PID
/// rerun over the recorded samples, outputs and what the gate sent. [T + 1, channels], 0..1.
pub fn base_series(gains: PidGains, log: &EpisodeLog, targets_rad: &[f64]) -> Tensor {
    let channels = log.channels.len();
    let states = log.states_rad();
    let steps = targets_rad.len();
    let mut pid = BasePid::new(gains, channels);
    let mut rows: Vec<f32> = Vec::with_capacity((steps + 1) * channels);
    for (k, &(angle_rad, velocity_rad_s)) in states.iter().enumerate().take(steps + 1) {
        let observation = Observation {
            time_s: k as f64 * crate::units::CONTROL_PERIOD_S,
            angle_rad,
            velocity_rad_s,
        };
        let base = pid.ask(&observation, &Target::of_series(targets_rad, k));
        rows.extend(base.iter().map(|&b| b as f32));
        if let Some(record) = log.records.get(k).filter(|_| k < steps) {
            pid.sent_to_the_gate(&record.action);
            pid.delivered(&record.delivered());
        }
    }
    Tensor::from_slice(&rows).view([-1, channels as i64])
}

/// What a residual policy's PID asked along a kept series: for its own targets and for its
/// hindsight copy's (the angles reached), each [T + 1, channels].
#[derive(Debug)]
pub struct BaseSeries {
    pub own: Tensor,
    pub hindsight: Tensor,
}

impl BaseSeries {
    /// The PID rerun over `log` (`steps` transitions, those its series kept).
    pub fn of(gains: PidGains, log: &EpisodeLog, steps: usize) -> Self {
        let targets: Vec<f64> = log.records[..steps]
            .iter()
            .map(|r| r.target_deg.to_radians())
            .collect();
        let reached: Vec<f64> = log.states_rad()[1..=steps]
            .iter()
            .map(|&(angle, _)| angle)
            .collect();
        Self {
            own: base_series(gains, log, &targets),
            hindsight: base_series(gains, log, &reached),
        }
    }
}

/// The corrections (-1..1) that turn `base` into the recorded `output` ([T, c] each, 0..1), and
/// a [T] mask of the steps where one does: a hindsight copy's PID may ask so differently that
/// no correction within `range` gives what was sent. With `net_drive` a pair's one correction
/// of its net drive ([`combine`]).
pub fn corrections(
    base: &Tensor,
    output: &Tensor,
    net_drive: bool,
    range: f64,
) -> (Tensor, Tensor) {
    let (action, reproduced) = if corrections_for(base.size()[1], net_drive) < base.size()[1] {
        let net = |t: &Tensor| t.narrow(1, 0, 1) - t.narrow(1, 1, 1);
        let action = ((net(output) - net(base)) / range).clamp(-1.0, 1.0);
        let drive = net(base) + &action * range;
        let split = Tensor::cat(&[drive.clamp(0.0, 1.0), (-drive).clamp(0.0, 1.0)], 1);
        (action, split)
    } else {
        let action = ((output - base) / range).clamp(-1.0, 1.0);
        let reproduced = (base + &action * range).clamp(0.0, 1.0);
        (action, reproduced)
    };
    let exact = (reproduced - output).abs().le(1e-4).all_dim(-1, false);
    (action, exact)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_correction_adds_to_the_pid_within_its_range_and_full_scale() {
        let quarter = DEFAULT_RESIDUAL_RANGE;
        assert_eq!(combine(&[0.5], &[0.0], quarter), vec![0.5]);
        assert_eq!(combine(&[0.5], &[1.0], quarter), vec![0.75]);
        assert_eq!(combine(&[0.5], &[-3.0], quarter), vec![0.25]);
        assert_eq!(combine(&[0.5], &[-3.0], 0.1), vec![0.4]);
        assert_eq!(combine(&[0.1, 0.9], &[-1.0, 1.0], quarter), vec![0.0, 1.0]);
    }

    #[test]
    fn one_correction_of_a_pair_moves_its_net_drive_one_muscle_at_a_time() {
        let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
        // The PID drives the biceps at 0.1; the full correction down takes the drive to -0.15,
        // the triceps'.
        let quarter = DEFAULT_RESIDUAL_RANGE;
        assert!(close(&combine(&[0.1, 0.0], &[-1.0], quarter), &[0.0, 0.15]));
        assert!(close(&combine(&[0.0, 0.3], &[0.4], quarter), &[0.0, 0.2]));
        assert!(close(&combine(&[0.1, 0.0], &[-1.0], 0.1), &[0.0, 0.0]));
        assert_eq!(corrections_for(2, true), 1);
        assert_eq!(
            (corrections_for(2, false), corrections_for(1, true)),
            (2, 1)
        );
        // The replay finds the correction of a split drive, and drops an output with both on
        // (no correction of the drive gives it).
        let t = |rows: &[f32]| Tensor::from_slice(rows).view([-1, 2]);
        let base = t(&[0.1, 0.0, 0.1, 0.0]);
        let output = t(&[0.0, 0.15, 0.1, 0.05]);
        let (action, exact) = corrections(&base, &output, true, quarter);
        assert_eq!(action.size(), [2, 1]);
        assert!((action.double_value(&[0, 0]) + 1.0).abs() < 1e-6);
        assert_eq!(Vec::<bool>::try_from(&exact).unwrap(), vec![true, false]);
        // Within a smaller range the first output is out of reach too.
        let (_, exact) = corrections(&base, &output, true, 0.1);
        assert_eq!(Vec::<bool>::try_from(&exact).unwrap(), vec![false, false]);
    }

    #[test]
    fn the_pid_counts_as_held_back_only_where_the_gate_cut_the_total() {
        let gains = PidGains {
            kp: 1.0,
            ki: 1.0,
            kd: 0.0,
            lead_s: 0.0,
        };
        let observation = Observation {
            time_s: 0.0,
            angle_rad: 0.0,
            velocity_rad_s: 0.0,
        };
        let target = Target::hold(0.5);
        // Sent what was asked, correction included: the integral keeps growing.
        let mut base = BasePid::new(gains, 1);
        let mut plain = Pid::new(gains, 1);
        for _ in 0..5 {
            let b = base.ask(&observation, &target);
            let p = plain.act(&observation, &target);
            assert_eq!(b, p, "the base PID is the PID");
            let output = base.correct(&[0.4], DEFAULT_RESIDUAL_RANGE);
            assert_eq!(output, combine(&b, &[0.4], DEFAULT_RESIDUAL_RANGE));
            base.delivered(&output);
            plain.delivered(&p);
        }
        // The gate sent less than the total: the integral stops growing.
        base.ask(&observation, &target);
        let p = plain.act(&observation, &target);
        base.correct(&[0.4], DEFAULT_RESIDUAL_RANGE);
        base.delivered(&[0.0]);
        plain.delivered(&p);
        let held = base.ask(&observation, &target)[0];
        let free = plain.act(&observation, &target)[0];
        assert!(held < free, "{held} < {free}");
    }
}
