//! Target trajectories: piecewise linear in time, with steps where two points share a time.

use std::path::Path;

use rand::{Rng, RngExt};

use crate::input::{InputError, check_times, read_numeric_csv};
use crate::units::Tracking;

/// A target over time: the elbow angle, or the cadence. Between points the target is
/// interpolated linearly; two points at the same time make a step (the later point holds from
/// that time on).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// (time s, target in SI: rad, or rad/s), times non-decreasing, the first at 0.
    points: Vec<(f64, f64)>,
}

impl Trajectory {
    /// From (time s, target deg) points; times must be non-decreasing and start at 0.
    pub fn from_degrees(points: &[(f64, f64)]) -> Self {
        Self::from_shown(Tracking::ElbowAngle, points)
    }

    /// From (time s, target as shown: deg or rpm) points; times must be non-decreasing and
    /// start at 0.
    pub fn from_shown(tracking: Tracking, points: &[(f64, f64)]) -> Self {
        assert!(!points.is_empty(), "a trajectory needs a point");
        assert!(points.windows(2).all(|w| w[1].0 >= w[0].0), "times ascend");
        Self {
            points: points
                .iter()
                .map(|&(t, y)| (t, tracking.to_si(y)))
                .collect(),
        }
    }

    /// Reads a `t,target_deg` CSV (`t,target_rpm` for cadence; seconds from the start). The run
    /// lasts until the last time.
    pub fn load_csv(path: &Path, tracking: Tracking) -> Result<Self, InputError> {
        let (column, range) = match tracking {
            Tracking::ElbowAngle => ("target_deg", -10.0..=150.0),
            Tracking::Cadence => ("target_rpm", 0.0..=60.0),
        };
        let rows = read_numeric_csv(path, &["t", column])?;
        check_times(path, &rows, true)?;
        for (line, row) in &rows {
            if !range.contains(&row[1]) {
                return Err(InputError::line(
                    path,
                    *line,
                    format!(
                        "{column} must be within {}..{} {}, got {}",
                        range.start(),
                        range.end(),
                        tracking.unit(),
                        row[1]
                    ),
                ));
            }
        }
        let mut points: Vec<(f64, f64)> = rows.iter().map(|(_, r)| (r[0], r[1])).collect();
        if points[0].0 > 0.0 {
            points.insert(0, (0.0, points[0].1));
        }
        let t = Self::from_shown(tracking, &points);
        if t.duration() < crate::units::CONTROL_PERIOD_S {
            return Err(InputError::file(
                path,
                "the trajectory must last at least one control period (0.1 s)",
            ));
        }
        Ok(t)
    }

    /// Random steps as in the paper's training: a new uniform target in `range` (as shown: deg
    /// or rpm) every `hold_s` seconds, for `duration_s`.
    pub fn random_steps(
        rng: &mut impl Rng,
        duration_s: f64,
        hold_s: f64,
        tracking: Tracking,
        range: (f64, f64),
    ) -> Self {
        let mut points = Vec::new();
        let mut t = 0.0;
        while t < duration_s - 1e-9 {
            let target = rng.random_range(range.0..range.1);
            let end = (t + hold_s).min(duration_s);
            points.push((t, target));
            points.push((end, target));
            t = end;
        }
        Self::from_shown(tracking, &points)
    }

    /// A mix of what a clinician asks of an arm, for `duration_s`: steps to a new target and
    /// holds, ramps of varied speed, and sinusoids of varied period and amplitude, chosen at
    /// random segment by segment (each a third of the time), all inside `range` (as shown: deg
    /// or rpm; the rates and swings are the arm's in its units). Training on this rather than
    /// on steps alone shows the policy moving targets.
    pub fn mixed(
        rng: &mut impl Rng,
        duration_s: f64,
        tracking: Tracking,
        range: (f64, f64),
    ) -> Self {
        let (low, high) = range;
        let mut points = vec![(0.0, rng.random_range(low..high))];
        let mut t = 0.0;
        let mut y = points[0].1;
        while t < duration_s - 1e-9 {
            match rng.random_range(0..3) {
                0 => {
                    // Step, then hold 3..8 s.
                    y = rng.random_range(low..high);
                    points.push((t, y));
                    t += rng.random_range(3.0..8.0);
                }
                1 => {
                    // Ramp at 3..30 deg/s, then hold 1..5 s.
                    let to = rng.random_range(low..high);
                    t += (to - y).abs() / rng.random_range(3.0..30.0);
                    y = to;
                    points.push((t, y));
                    t += rng.random_range(1.0..5.0);
                }
                _ => {
                    // Whole cycles of a sinusoid that starts and ends at the current target and
                    // swings up or down by 10..40 deg (kept in range), period 3..12 s.
                    let room_up = high - y;
                    let room_down = y - low;
                    let swing = rng.random_range(10.0..40.0_f64);
                    let amplitude = if room_up >= room_down {
                        swing.min(room_up)
                    } else {
                        -swing.min(room_down)
                    };
                    let period = rng.random_range(3.0..12.0);
                    let cycles = rng.random_range(1..=3);
                    let samples = (period * f64::from(cycles) / 0.25).round() as u32;
                    for k in 1..=samples {
                        let s = f64::from(k) * 0.25;
                        let phase = std::f64::consts::TAU * s / period;
                        points.push((t + s, y + amplitude * (1.0 - phase.cos()) / 2.0));
                    }
                    t += f64::from(samples) * 0.25;
                    points.last_mut().expect("a sample was pushed").1 = y;
                }
            }
            points.push((t, y));
        }
        // Nothing past the end: clip the last segment at `duration_s`.
        let end = tracking.from_si(Self::from_shown(tracking, &points).target_at(duration_s));
        points.retain(|p| p.0 < duration_s);
        points.push((duration_s, end));
        Self::from_shown(tracking, &points)
    }

    /// The first `seconds` of this trajectory (all of it if it is shorter). It ends at the value
    /// it reached (a step exactly at the cut is not taken).
    pub fn first(&self, seconds: f64) -> Self {
        if seconds >= self.duration() {
            return self.clone();
        }
        // The first point at or after the cut closes the segment the cut lies on.
        let i = self.points.partition_point(|p| p.0 < seconds).max(1);
        let ((t0, y0), (t1, y1)) = (self.points[i - 1], self.points[i]);
        let end = y0 + (y1 - y0) * (seconds - t0) / (t1 - t0);
        let mut points = self.points[..i].to_vec();
        points.push((seconds, end));
        Self { points }
    }

    pub fn duration(&self) -> f64 {
        self.points[self.points.len() - 1].0
    }

    /// Target at time t (SI: rad, or rad/s); right-continuous at steps.
    pub fn target_at(&self, t: f64) -> f64 {
        // Index of the first point later than t (a small tolerance keeps k * 0.1 on its step).
        let i = self.points.partition_point(|p| p.0 <= t + 1e-9);
        if i == 0 {
            return self.points[0].1;
        }
        if i == self.points.len() {
            return self.points[i - 1].1;
        }
        let (t0, y0) = self.points[i - 1];
        let (t1, y1) = self.points[i];
        y0 + (y1 - y0) * (t - t0) / (t1 - t0)
    }

    /// (time s, target as shown: deg or rpm) points, for writing the trajectory back out.
    pub fn points_shown(&self, tracking: Tracking) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.points
            .iter()
            .map(move |&(t, y)| (t, tracking.from_si(y)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn interpolates_and_steps() {
        let t = Trajectory::from_degrees(&[(0.0, 10.0), (10.0, 30.0), (10.0, 50.0), (20.0, 50.0)]);
        assert!((t.target_at(5.0).to_degrees() - 20.0).abs() < 1e-9);
        assert!((t.target_at(10.0).to_degrees() - 50.0).abs() < 1e-9);
        assert!((t.target_at(9.99).to_degrees() - 29.98).abs() < 1e-6);
        assert!((t.target_at(99.0).to_degrees() - 50.0).abs() < 1e-9);
        assert_eq!(t.duration(), 20.0);
    }

    #[test]
    fn the_first_seconds_of_a_trajectory_are_its_own() {
        let t = Trajectory::from_degrees(&[(0.0, 10.0), (10.0, 30.0), (10.0, 50.0), (20.0, 50.0)]);
        let short = t.first(5.0);
        assert_eq!(short.duration(), 5.0);
        for k in 0..=50 {
            let time = f64::from(k) * 0.1;
            assert!((short.target_at(time) - t.target_at(time)).abs() < 1e-12);
        }
        let at_step = t.first(10.0);
        assert!(
            (at_step.target_at(10.0).to_degrees() - 30.0).abs() < 1e-9,
            "before the step"
        );
        assert_eq!(t.first(99.0), t);
    }

    #[test]
    fn random_steps_hold_and_stay_in_range() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let t = Trajectory::random_steps(&mut rng, 180.0, 5.0, Tracking::ElbowAngle, (10.0, 120.0));
        assert_eq!(t.duration(), 180.0);
        for k in 0..1800 {
            let time = f64::from(k) * 0.1;
            let deg = t.target_at(time).to_degrees();
            assert!((10.0..120.0).contains(&deg));
            // Constant within each 5 s block.
            let block_start = (time / 5.0 + 1e-9).floor() * 5.0;
            assert!((t.target_at(block_start) - t.target_at(time)).abs() < 1e-12);
        }
    }

    #[test]
    fn mixed_targets_step_ramp_and_swing_within_range() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let t = Trajectory::mixed(&mut rng, 180.0, Tracking::ElbowAngle, (10.0, 110.0));
        assert_eq!(t.duration(), 180.0);
        let degrees: Vec<f64> = (0..=1800)
            .map(|k| t.target_at(f64::from(k) * 0.1).to_degrees())
            .collect();
        assert!(
            degrees
                .iter()
                .all(|d| (10.0 - 1e-9..=110.0 + 1e-9).contains(d))
        );
        let rates: Vec<f64> = degrees.windows(2).map(|w| (w[1] - w[0]) / 0.1).collect();
        let holds = rates.iter().filter(|r| r.abs() < 1e-9).count();
        let steps = rates.iter().filter(|r| r.abs() > 40.0).count();
        let moving = rates.len() - holds - steps;
        assert!(
            holds > 300 && moving > 300 && steps >= 3,
            "{holds} {moving} {steps}"
        );
        // Sinusoids: the rate itself changes smoothly between steps of 0.1 s.
        let curving = rates
            .windows(2)
            .filter(|w| (w[1] - w[0]).abs() > 0.05 && (w[1] - w[0]).abs() < 5.0)
            .count();
        assert!(curving > 100, "{curving}");
        let other = Trajectory::mixed(&mut rng, 180.0, Tracking::ElbowAngle, (10.0, 110.0));
        assert_ne!(t, other);
    }

    #[test]
    fn csv_errors_name_the_line() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("traj.csv");
        std::fs::write(&path, "t,target_deg\n0,20\n5,200\n").expect("write");
        let e = Trajectory::load_csv(&path, Tracking::ElbowAngle)
            .unwrap_err()
            .to_string();
        assert!(
            e.ends_with("traj.csv:3: target_deg must be within -10..150 deg, got 200"),
            "{e}"
        );
        std::fs::write(&path, "t,target_deg\n1,20\n5,40\n").expect("write");
        let t = Trajectory::load_csv(&path, Tracking::ElbowAngle).expect("valid");
        assert_eq!(t.target_at(0.0), 20f64.to_radians());
        // Cadence: its own column and range, and rpm in, rad/s out.
        let e = Trajectory::load_csv(&path, Tracking::Cadence)
            .unwrap_err()
            .to_string();
        assert!(e.contains("target_rpm"), "{e}");
        std::fs::write(&path, "t,target_rpm\n0,30\n5,70\n").expect("write");
        let e = Trajectory::load_csv(&path, Tracking::Cadence)
            .unwrap_err()
            .to_string();
        assert!(
            e.ends_with("traj.csv:3: target_rpm must be within 0..60 rpm, got 70"),
            "{e}"
        );
        std::fs::write(&path, "t,target_rpm\n0,30\n5,45\n").expect("write");
        let t = Trajectory::load_csv(&path, Tracking::Cadence).expect("valid");
        assert!(
            (t.target_at(0.0) - std::f64::consts::PI).abs() < 1e-12,
            "30 rpm = pi rad/s"
        );
        let shown: Vec<_> = t.points_shown(Tracking::Cadence).collect();
        assert!((shown[1].1 - 45.0).abs() < 1e-12);
    }
}
