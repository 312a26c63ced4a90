//! arm26 musculotendon geometry: lengths and moment arms of the six elbow muscles over the elbow angle.
//!
//! OpenSim computes them from path points and wrapping surfaces; `data/arm26_muscle_geometry.csv`
//! holds its lengths and moment arms every 10 degrees. Each length is a cubic Hermite spline
//! through those lengths with slopes minus the moment arms, so the moment arm is exactly
//! -dL/dq (the work a muscle does is consistent) and both match OpenSim at every sample.

/// OpenSim's geometry table (elbow_deg, then per muscle length m, moment arm m, two forces).
const TABLE: &str = include_str!("data/arm26_muscle_geometry.csv");

pub const MUSCLE_COUNT: usize = 6;

/// Length and moment arm of one muscle as a function of the elbow angle.
#[derive(Debug, Clone, PartialEq)]
pub struct PathFit {
    /// First sample angle and spacing, rad.
    q0: f64,
    step: f64,
    /// Per interval, cubic coefficients in the interval's local variable t in 0..1.
    cubics: Vec<[f64; 4]>,
}

impl PathFit {
    /// Musculotendon length (m) and moment arm (m, flexion positive) at elbow angle q (rad).
    /// Outside the table the length continues linearly with the end moment arm.
    #[inline]
    pub fn length_and_moment_arm(&self, q: f64) -> (f64, f64) {
        let s = (q - self.q0) / self.step;
        let last = self.cubics.len() - 1;
        let (i, t) = if s < 0.0 {
            (0, s)
        } else if s >= (last + 1) as f64 {
            (last, s - last as f64)
        } else {
            let i = s as usize;
            (i, s - i as f64)
        };
        let [c0, c1, c2, c3] = self.cubics[i];
        // Linear continuation beyond the ends.
        let (value, slope) = if t < 0.0 {
            (c0 + c1 * t, c1)
        } else if t > 1.0 {
            let end_slope = c1 + 2.0 * c2 + 3.0 * c3;
            (c0 + c1 + c2 + c3 + end_slope * (t - 1.0), end_slope)
        } else {
            (
                c0 + t * (c1 + t * (c2 + t * c3)),
                c1 + t * (2.0 * c2 + t * 3.0 * c3),
            )
        };
        (value, -slope / self.step)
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
    let step = samples.q[1] - samples.q[0];
    let cubics = (0..samples.q.len() - 1)
        .map(|i| {
            let (y0, y1) = (samples.length[i], samples.length[i + 1]);
            // Slopes per unit of the local variable: dL/dq * step = -r * step.
            let (m0, m1) = (
                -samples.moment_arm[i] * step,
                -samples.moment_arm[i + 1] * step,
            );
            [
                y0,
                m0,
                3.0 * (y1 - y0) - 2.0 * m0 - m1,
                2.0 * (y0 - y1) + m0 + m1,
            ]
        })
        .collect();
    PathFit {
        q0: samples.q[0],
        step,
        cubics,
    }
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
