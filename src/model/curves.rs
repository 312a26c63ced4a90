//! Millard 2012 default muscle curves as chains of quintic Bezier segments.
//!
//! Each curve passes through knots `(x, y, dy/dx)`. Between two knots a quintic Bezier segment is
//! built whose tangents meet at the corner point C; `curviness` in 0..1 pulls the inner control
//! points from the knots towards C. Outside the first and last knot the curve continues linearly
//! with the end slope. The exact curves are evaluated by solving `x(u) = x` for the Bezier
//! parameter; the simulator uses [`CurveTable`], a dense cubic Hermite table of the same curve.

/// A knot of a curve: a point and the curve's slope there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Knot {
    pub x: f64,
    pub y: f64,
    pub slope: f64,
}

const fn knot(x: f64, y: f64, slope: f64) -> Knot {
    Knot { x, y, slope }
}

/// One quintic Bezier segment: six control points in x and in y.
#[derive(Debug, Clone, Copy)]
struct Segment {
    x: [f64; 6],
    y: [f64; 6],
}

impl Segment {
    fn new(k0: Knot, k1: Knot, curviness: f64) -> Self {
        // Corner where the two end tangents meet; parallel tangents meet at the midpoint.
        let (xc, yc) = if (k0.slope - k1.slope).abs() > 1e-12 {
            let xc = (k1.y - k0.y - k1.x * k1.slope + k0.x * k0.slope) / (k0.slope - k1.slope);
            (xc, (xc - k1.x) * k1.slope + k1.y)
        } else {
            (0.5 * (k0.x + k1.x), 0.5 * (k0.y + k1.y))
        };
        let c = 0.1 + 0.8 * curviness;
        let (x0, y0) = (k0.x + c * (xc - k0.x), k0.y + c * (yc - k0.y));
        let (x1, y1) = (k1.x + c * (xc - k1.x), k1.y + c * (yc - k1.y));
        Self {
            x: [k0.x, x0, x0, x1, x1, k1.x],
            y: [k0.y, y0, y0, y1, y1, k1.y],
        }
    }

    fn bernstein(u: f64) -> [f64; 6] {
        let v = 1.0 - u;
        let (u2, v2) = (u * u, v * v);
        [
            v2 * v2 * v,
            5.0 * u * v2 * v2,
            10.0 * u2 * v2 * v,
            10.0 * u2 * u * v2,
            5.0 * u2 * u2 * v,
            u2 * u2 * u,
        ]
    }

    /// Derivative of the Bernstein basis with respect to u.
    fn bernstein_du(u: f64) -> [f64; 6] {
        let v = 1.0 - u;
        let (u2, v2) = (u * u, v * v);
        [
            -5.0 * v2 * v2,
            5.0 * v2 * v2 - 20.0 * u * v2 * v,
            20.0 * u * v2 * v - 30.0 * u2 * v2,
            30.0 * u2 * v2 - 20.0 * u2 * u * v,
            20.0 * u2 * u * v - 5.0 * u2 * u2,
            5.0 * u2 * u2,
        ]
    }

    fn dot(b: &[f64; 6], p: &[f64; 6]) -> f64 {
        b.iter().zip(p).map(|(b, p)| b * p).sum()
    }

    /// Solves x(u) = x for u in 0..1 (x(u) is monotonic): Newton steps kept inside a bisection bracket.
    fn parameter_at(&self, x: f64) -> f64 {
        let (mut lo, mut hi) = (0.0, 1.0);
        let mut u = (x - self.x[0]) / (self.x[5] - self.x[0]);
        u = u.clamp(0.0, 1.0);
        for _ in 0..100 {
            let fx = Self::dot(&Self::bernstein(u), &self.x) - x;
            if fx.abs() < 1e-14 {
                break;
            }
            if fx > 0.0 {
                hi = u;
            } else {
                lo = u;
            }
            let dx = Self::dot(&Self::bernstein_du(u), &self.x);
            let newton = u - fx / dx;
            u = if dx.abs() > 1e-14 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if hi - lo < 1e-15 {
                break;
            }
        }
        u
    }

    /// Value and slope dy/dx at x.
    fn eval(&self, x: f64) -> (f64, f64) {
        let u = self.parameter_at(x);
        let y = Self::dot(&Self::bernstein(u), &self.y);
        let db = Self::bernstein_du(u);
        let dx = Self::dot(&db, &self.x);
        let dy = Self::dot(&db, &self.y);
        let slope = if dx.abs() > 1e-14 { dy / dx } else { 0.0 };
        (y, slope)
    }
}

/// A curve made of quintic Bezier segments between knots, linear outside them.
#[derive(Debug, Clone)]
pub struct BezierCurve {
    knots: Vec<Knot>,
    segments: Vec<Segment>,
}

impl BezierCurve {
    /// `curviness[i]` shapes the segment between knots i and i + 1.
    pub fn new(knots: &[Knot], curviness: &[f64]) -> Self {
        assert!(knots.len() >= 2, "a curve needs two knots");
        assert_eq!(
            curviness.len(),
            knots.len() - 1,
            "one curviness per segment"
        );
        let segments = knots
            .windows(2)
            .zip(curviness)
            .map(|(k, &c)| Segment::new(k[0], k[1], c))
            .collect();
        Self {
            knots: knots.to_vec(),
            segments,
        }
    }

    pub fn x_range(&self) -> (f64, f64) {
        (self.knots[0].x, self.knots[self.knots.len() - 1].x)
    }

    /// Value and slope at x.
    pub fn eval_with_slope(&self, x: f64) -> (f64, f64) {
        let first = self.knots[0];
        let last = self.knots[self.knots.len() - 1];
        if x <= first.x {
            return (first.y + first.slope * (x - first.x), first.slope);
        }
        if x >= last.x {
            return (last.y + last.slope * (x - last.x), last.slope);
        }
        let i = self.knots.partition_point(|k| k.x <= x) - 1;
        self.segments[i.min(self.segments.len() - 1)].eval(x)
    }

    pub fn eval(&self, x: f64) -> f64 {
        self.eval_with_slope(x).0
    }
}

/// A dense uniform table of a curve: per cell the cubic Hermite polynomial through the values
/// and slopes at its ends. The same curve to about 1e-9, for a few multiply-adds per evaluation.
#[derive(Debug, Clone)]
pub struct CurveTable {
    x0: f64,
    inv_h: f64,
    /// Per cell, coefficients in the cell's local variable t in 0..1.
    cells: Vec<[f64; 4]>,
    /// Linear continuation outside the table.
    first: Knot,
    last: Knot,
}

impl CurveTable {
    pub fn new(curve: &BezierCurve, intervals: usize) -> Self {
        let (x0, x1) = curve.x_range();
        let h = (x1 - x0) / intervals as f64;
        let samples: Vec<(f64, f64)> = (0..=intervals)
            .map(|i| curve.eval_with_slope(x0 + h * i as f64))
            .collect();
        let cells = samples
            .windows(2)
            .map(|w| {
                let ((y0, s0), (y1, s1)) = (w[0], w[1]);
                let (m0, m1) = (s0 * h, s1 * h);
                [
                    y0,
                    m0,
                    3.0 * (y1 - y0) - 2.0 * m0 - m1,
                    2.0 * (y0 - y1) + m0 + m1,
                ]
            })
            .collect();
        Self {
            x0,
            inv_h: 1.0 / h,
            cells,
            first: curve.knots[0],
            last: curve.knots[curve.knots.len() - 1],
        }
    }

    /// Value and slope at x.
    #[inline]
    pub fn eval_with_slope(&self, x: f64) -> (f64, f64) {
        let s = (x - self.x0) * self.inv_h;
        if s <= 0.0 {
            return (
                self.first.y + self.first.slope * (x - self.first.x),
                self.first.slope,
            );
        }
        let i = s as usize;
        let Some(&[c0, c1, c2, c3]) = self.cells.get(i) else {
            return (
                self.last.y + self.last.slope * (x - self.last.x),
                self.last.slope,
            );
        };
        let t = s - i as f64;
        let y = c0 + t * (c1 + t * (c2 + t * c3));
        let dy = (c1 + t * (2.0 * c2 + 3.0 * t * c3)) * self.inv_h;
        (y, dy)
    }

    #[inline]
    pub fn eval(&self, x: f64) -> f64 {
        self.eval_with_slope(x).0
    }
}

/// Active force-length: normalised fibre length -> force multiplier (minimum 0, as in the damped
/// equilibrium model). OpenSim's default curviness 1 (c = 0.9) matches its samples to 1e-6.
pub fn active_force_length() -> BezierCurve {
    BezierCurve::new(
        &[
            knot(0.4441, 0.0, 0.0),
            knot(0.58705, 0.405224, 3.543407),
            knot(0.84, 0.905224, 0.8616),
            knot(1.0, 1.0, 0.0),
            knot(1.43115, 0.5, -1.403903),
            knot(1.8123, 0.0, 0.0),
        ],
        &[1.0; 5],
    )
}

/// Passive fibre force-length: normalised fibre length -> normalised force.
pub fn passive_force_length() -> BezierCurve {
    BezierCurve::new(
        &[
            knot(1.0, 0.0, 0.0),
            knot(1.035, 0.0035, 0.2),
            knot(1.7, 1.0, 2.857),
        ],
        &[0.75; 2],
    )
}

/// Force-velocity: fibre velocity in l_opt * v_max per second (shortening negative) -> multiplier.
pub fn force_velocity() -> BezierCurve {
    BezierCurve::new(
        &[
            knot(-1.0, 0.0, 0.0),
            knot(-0.9, 0.0125, 0.25),
            knot(0.0, 1.0, 5.0),
            knot(0.9, 1.3925, 0.15),
            knot(1.0, 1.4, 0.0),
        ],
        &[0.6, 0.6, 0.9, 0.9],
    )
}

/// Tendon force-length: tendon length / slack length -> normalised force.
pub fn tendon_force_length() -> BezierCurve {
    BezierCurve::new(
        &[
            knot(1.0, 0.0, 0.0),
            knot(1.014477, 0.166667, 15.482),
            knot(1.037121, 0.666667, 28.061),
        ],
        &[0.5; 2],
    )
}

/// The curves the simulator evaluates, tabulated once per process.
#[derive(Debug)]
pub struct MuscleCurves {
    pub active_force_length: CurveTable,
    pub passive_force_length: CurveTable,
    pub force_velocity: CurveTable,
    pub tendon_force_length: CurveTable,
}

impl MuscleCurves {
    /// Shared tables: building them takes milliseconds, so do it once.
    pub fn shared() -> &'static MuscleCurves {
        static CURVES: std::sync::OnceLock<MuscleCurves> = std::sync::OnceLock::new();
        CURVES.get_or_init(|| MuscleCurves {
            active_force_length: CurveTable::new(&active_force_length(), 4096),
            passive_force_length: CurveTable::new(&passive_force_length(), 4096),
            force_velocity: CurveTable::new(&force_velocity(), 4096),
            tendon_force_length: CurveTable::new(&tendon_force_length(), 4096),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_through_knots_with_their_slopes() {
        for curve in [
            active_force_length(),
            passive_force_length(),
            force_velocity(),
            tendon_force_length(),
        ] {
            for k in &curve.knots {
                let (y, s) = curve.eval_with_slope(k.x);
                assert!((y - k.y).abs() < 1e-9, "y at knot {k:?}: {y}");
                assert!((s - k.slope).abs() < 1e-6, "slope at knot {k:?}: {s}");
            }
        }
    }

    #[test]
    fn extrapolates_linearly() {
        let fpe = passive_force_length();
        assert!((fpe.eval(1.9) - (1.0 + 0.2 * 2.857)).abs() < 1e-12);
        assert_eq!(fpe.eval(0.5), 0.0);
        let fv = force_velocity();
        assert!((fv.eval(1.5) - 1.4).abs() < 1e-12);
    }

    #[test]
    fn table_matches_exact_curve() {
        for curve in [
            active_force_length(),
            passive_force_length(),
            force_velocity(),
            tendon_force_length(),
        ] {
            let table = CurveTable::new(&curve, 4096);
            let (x0, x1) = curve.x_range();
            for i in 0..=1000 {
                let x = x0 - 0.1 + (x1 - x0 + 0.2) * f64::from(i) / 1000.0;
                let (ye, se) = curve.eval_with_slope(x);
                let (yt, st) = table.eval_with_slope(x);
                assert!((ye - yt).abs() < 1e-8, "value at {x}: {ye} vs {yt}");
                assert!((se - st).abs() < 1e-3 * (1.0 + se.abs()), "slope at {x}");
            }
        }
    }
}
