//! arm26 musculotendon geometry: lengths and moment arms of the six elbow muscles over the elbow angle.
//!
//! OpenSim computes them from path points and wrapping surfaces; `data/arm26_muscle_geometry.csv`
//! holds its lengths and moment arms every 10 degrees. Each length is a cubic Hermite spline
//! through those lengths with slopes minus the moment arms, so the moment arm is exactly
//! -dL/dq (the work a muscle does is consistent) and both match OpenSim at every sample.

use super::spline::{Ends, Hermite};

/// OpenSim's geometry table (elbow_deg, then per muscle length m, moment arm m, two forces).
const TABLE: &str = include_str!("data/arm26_muscle_geometry.csv");

pub const MUSCLE_COUNT: usize = 6;

/// Length and moment arm of one muscle as a function of the elbow angle.
#[derive(Debug, Clone, PartialEq)]
pub struct PathFit(Hermite);

impl PathFit {
    /// Musculotendon length (m) and moment arm (m, flexion positive) at elbow angle q (rad).
    /// Outside the table the length continues linearly with the end moment arm.
    #[inline]
    pub fn length_and_moment_arm(&self, q: f64) -> (f64, f64) {
        let (length, slope) = self.0.eval(q);
        (length, -slope)
    }
}

/// Samples of one muscle's path from the table.
struct PathSamples {
    q: Vec<f64>,
    length: Vec<f64>,
    moment_arm: Vec<f64>,
}

fn parse_table() -> Vec<PathSamples> {
    let mut samples: Vec<PathSamples> = (0..MUSCLE_COUNT)
        .map(|_| PathSamples {
            q: vec![],
            length: vec![],
            moment_arm: vec![],
        })
        .collect();
    for line in TABLE.lines().skip(1).filter(|l| !l.trim().is_empty()) {
        let v: Vec<f64> = line
            .split(',')
            .map(|s| {
                s.trim()
                    .parse()
                    .expect("embedded geometry table is numeric")
            })
            .collect();
        let q = v[0].to_radians();
        for (m, s) in samples.iter_mut().enumerate() {
            s.q.push(q);
            s.length.push(v[1 + 4 * m]);
            s.moment_arm.push(v[2 + 4 * m]);
        }
    }
    samples
}

fn fit(samples: &PathSamples) -> PathFit {
    let slopes: Vec<f64> = samples.moment_arm.iter().map(|r| -r).collect();
    let step = samples.q[1] - samples.q[0];
    PathFit(Hermite::new(
        samples.q[0],
        step,
        &samples.length,
        &slopes,
        Ends::Linear,
    ))
}

/// The six paths, in the order TRIlong, TRIlat, TRImed, BIClong, BICshort, BRA. Built once.
pub fn arm26_paths() -> &'static [PathFit; MUSCLE_COUNT] {
    static PATHS: std::sync::OnceLock<[PathFit; MUSCLE_COUNT]> = std::sync::OnceLock::new();
    PATHS.get_or_init(|| {
        let fits: Vec<PathFit> = parse_table().iter().map(fit).collect();
        fits.try_into().expect("six muscles in the table")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_table_at_every_sample() {
        let paths = arm26_paths();
        for (m, samples) in parse_table().iter().enumerate() {
            for i in 0..samples.q.len() {
                let (l, r) = paths[m].length_and_moment_arm(samples.q[i]);
                assert!(
                    (l - samples.length[i]).abs() < 1e-9,
                    "muscle {m} length at {i}"
                );
                assert!(
                    (r - samples.moment_arm[i]).abs() < 1e-9,
                    "muscle {m} arm at {i}"
                );
            }
        }
    }

    #[test]
    fn moment_arm_is_minus_length_slope() {
        let path = &arm26_paths()[3];
        let h = 1e-6;
        for q in [-0.1, 0.2, 1.0, 2.0, 2.5] {
            let slope = (path.length_and_moment_arm(q + h).0 - path.length_and_moment_arm(q - h).0)
                / (2.0 * h);
            assert!((slope + path.length_and_moment_arm(q).1).abs() < 1e-7);
        }
    }
}
