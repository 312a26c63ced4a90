//! The closed leg-crank linkage as functions of the crank angle.
//!
//! With the pelvis fixed, the ankles locked and each foot held on its pedal axle, the crank angle
//! fixes every joint, every muscle's length, the system's inertia and its gravity potential.
//! `data/cycling_geometry.csv` holds them every degree with their derivatives by the crank angle,
//! computed from the OpenSim model by `tests/reference/opensim_cycling.py` (its own kinematics:
//! the knee's moving centre, the muscles' path points); periodic cubic Hermite splines through
//! values and derivatives give them in between, so each muscle's moment arm about the crank is
//! exactly the slope of its length. Where a conditional path point joins or leaves a muscle's
//! path, OpenSim's length jumps (up to 0.4 mm, the gastrocnemius) and its slope changes;
//! `data/cycling_length_breaks.csv` lists those places and the spline breaks there, as OpenSim
//! does (smoothing over them put a 10 % error on the rectus femoris' moment arm within a degree
//! of top dead centre, where a crank starting from rest rocks).

use crate::model::spline::{Ends, Hermite};

/// The table: crank_deg, then value and derivative columns (see the module documentation).
const TABLE: &str = include_str!("../data/cycling_geometry.csv");

/// Breaks of the muscle lengths: muscle, crank_rad, length and slope before and after.
const BREAKS: &str = include_str!("../data/cycling_length_breaks.csv");

pub const MUSCLE_COUNT: usize = 18;

/// Joint angles reported with the crank: hip_flexion_r, knee_angle_r, hip_flexion_l, knee_angle_l.
pub const JOINT_COUNT: usize = 4;

/// Everything the crank angle fixes, at one crank angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrankPose {
    /// Inertia about the crank (kinetic energy = inertia * speed^2 / 2), kg m^2, and its
    /// derivative by the crank angle.
    pub inertia: f64,
    pub d_inertia: f64,
    /// Derivative of the gravity potential by the crank angle, J/rad (minus the gravity torque).
    pub d_potential: f64,
    /// Musculotendon lengths, m.
    pub length: [f64; MUSCLE_COUNT],
    /// Their derivatives by the crank angle, m/rad (minus the moment arms about the crank).
    pub d_length: [f64; MUSCLE_COUNT],
}

#[derive(Debug, Clone)]
pub struct CrankGeometry {
    joints: [Hermite; JOINT_COUNT],
    inertia: Hermite,
    potential: Hermite,
    lengths: [Hermite; MUSCLE_COUNT],
}

impl CrankGeometry {
    /// The model's table, parsed once.
    pub fn shared() -> &'static CrankGeometry {
        static GEOMETRY: std::sync::OnceLock<CrankGeometry> = std::sync::OnceLock::new();
        GEOMETRY.get_or_init(|| Self::parse(TABLE, BREAKS))
    }

    fn parse(table: &str, breaks: &str) -> Self {
        let names: Vec<&str> = table
            .lines()
            .next()
            .expect("crank table header")
            .split(',')
            .skip(5 + 2 * JOINT_COUNT)
            .step_by(2)
            .collect();
        let rows: Vec<Vec<f64>> = table
            .lines()
            .skip(1)
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                l.split(',')
                    .map(|v| v.trim().parse().expect("embedded crank table is numeric"))
                    .collect()
            })
            .collect();
        let column = |c: usize| rows.iter().map(|r| r[c]).collect::<Vec<f64>>();
        let step = (rows[1][0] - rows[0][0]).to_radians();
        let x0 = rows[0][0].to_radians();
        // Value in column c, its derivative in c + 1.
        let spline = |c: usize| Hermite::new(x0, step, &column(c), &column(c + 1), Ends::Periodic);
        let mut lengths: [Hermite; MUSCLE_COUNT] =
            std::array::from_fn(|m| spline(5 + 2 * JOINT_COUNT + 2 * m));
        for line in breaks.lines().skip(1).filter(|l| !l.trim().is_empty()) {
            let mut cells = line.split(',');
            let name = cells.next().expect("break's muscle");
            let v: Vec<f64> = cells
                .map(|c| c.trim().parse().expect("embedded break table is numeric"))
                .collect();
            let m = names
                .iter()
                .position(|n| *n == name)
                .expect("a break names a muscle of the table");
            lengths[m].add_break(v[0], (v[1], v[3]), (v[2], v[4]));
        }
        Self {
            joints: std::array::from_fn(|j| spline(1 + 2 * j)),
            inertia: spline(1 + 2 * JOINT_COUNT),
            potential: spline(3 + 2 * JOINT_COUNT),
            lengths,
        }
    }

    /// Inertia, gravity and muscle lengths with the crank at `crank_rad`.
    #[inline]
    pub fn pose(&self, crank_rad: f64) -> CrankPose {
        // Every spline is on the same grid: find the interval once.
        let (i, t) = self.inertia.locate(crank_rad);
        let (inertia, d_inertia) = self.inertia.eval_located(i, t);
        let mut length = [0.0; MUSCLE_COUNT];
        let mut d_length = [0.0; MUSCLE_COUNT];
        for (m, spline) in self.lengths.iter().enumerate() {
            (length[m], d_length[m]) = spline.eval_located(i, t);
        }
        CrankPose {
            inertia,
            d_inertia,
            d_potential: self.potential.eval_located(i, t).1,
            length,
            d_length,
        }
    }

    /// Hip and knee angles (rad) with the crank at `crank_rad`, in [`JOINT_COUNT`]'s order.
    pub fn joints(&self, crank_rad: f64) -> [f64; JOINT_COUNT] {
        self.joints.each_ref().map(|j| j.eval(crank_rad).0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_lists_the_models_muscles_in_order() {
        let header = TABLE.lines().next().expect("header");
        let names: Vec<&str> = header
            .split(',')
            .skip(5 + 2 * JOINT_COUNT)
            .step_by(2)
            .collect();
        let expected: Vec<&str> = super::super::MUSCLES.iter().map(|m| m.name).collect();
        assert_eq!(names, expected);
    }

    #[test]
    fn the_legs_are_mirror_images_half_a_turn_apart() {
        let g = CrankGeometry::shared();
        for deg in [0.0f64, 37.5, 123.0, 250.0, 359.9] {
            let q = deg.to_radians();
            let right = g.joints(q);
            let left = g.joints(q + std::f64::consts::PI);
            assert!(
                (right[0] - left[2]).abs() < 1e-6,
                "{deg}: {right:?} {left:?}"
            );
            assert!((right[1] - left[3]).abs() < 1e-6);
            let (a, b) = (g.pose(q), g.pose(q + std::f64::consts::PI));
            for m in 0..9 {
                assert!((a.length[m] - b.length[m + 9]).abs() < 1e-6, "muscle {m}");
            }
        }
    }

    #[test]
    fn each_slope_is_the_derivative_of_its_function() {
        let g = CrankGeometry::shared();
        let h = 1e-6;
        for q in [-1.0, 0.3, 2.0, 5.5, 9.0] {
            let (p, plus, minus) = (g.pose(q), g.pose(q + h), g.pose(q - h));
            assert!(((plus.inertia - minus.inertia) / (2.0 * h) - p.d_inertia).abs() < 1e-6);
            for m in 0..MUSCLE_COUNT {
                let numeric = (plus.length[m] - minus.length[m]) / (2.0 * h);
                assert!((numeric - p.d_length[m]).abs() < 1e-7);
            }
        }
        // One turn later, the same pose.
        let (now, later) = (g.joints(1.0), g.joints(1.0 + std::f64::consts::TAU));
        assert!(now.iter().zip(later).all(|(a, b)| (a - b).abs() < 1e-12));
    }
}
