//! Cubic Hermite splines on a uniform grid: through given values with given slopes, so a
//! function and its derivative tabulated by OpenSim come back exactly at every sample and the
//! derivative is the spline's own slope (a muscle's work matches its moment arm). A break puts
//! a jump or a kink inside an interval (a path point joining a muscle's path).

/// What the spline does beyond its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ends {
    /// Continues linearly with the end slope.
    Linear,
    /// Repeats: the samples cover one period, the last interval joins the last sample to the first.
    Periodic,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Hermite {
    /// First sample's abscissa and the spacing.
    x0: f64,
    step: f64,
    ends: Ends,
    /// The samples, kept for breaks added later.
    values: Vec<f64>,
    slopes: Vec<f64>,
    pieces: Vec<Piece>,
}

/// Cubic coefficients in a local variable u in 0..1.
type Cubic = [f64; 4];

fn cubic(y0: f64, m0: f64, y1: f64, m1: f64) -> Cubic {
    [
        y0,
        m0,
        3.0 * (y1 - y0) - 2.0 * m0 - m1,
        2.0 * (y0 - y1) + m0 + m1,
    ]
}

/// Value and slope (per unit of u) of a cubic at u; linear beyond 0..1.
#[inline]
fn eval_cubic(c: &Cubic, u: f64) -> (f64, f64) {
    let [c0, c1, c2, c3] = *c;
    if u < 0.0 {
        (c0 + c1 * u, c1)
    } else if u > 1.0 {
        let end_slope = c1 + 2.0 * c2 + 3.0 * c3;
        (c0 + c1 + c2 + c3 + end_slope * (u - 1.0), end_slope)
    } else {
        (
            c0 + u * (c1 + u * (c2 + u * c3)),
            c1 + u * (2.0 * c2 + u * 3.0 * c3),
        )
    }
}

/// One interval of the grid: a cubic, or two where a break lies inside.
#[derive(Debug, Clone, PartialEq)]
enum Piece {
    Whole(Cubic),
    /// `before` covers t in 0..at, `after` t in at..1, each in its own u in 0..1.
    Split {
        at: f64,
        before: Cubic,
        after: Cubic,
    },
}

impl Hermite {
    /// Through `values` with `slopes` (per unit of x) at `x0 + i * step`.
    pub fn new(x0: f64, step: f64, values: &[f64], slopes: &[f64], ends: Ends) -> Self {
        assert!(values.len() == slopes.len() && values.len() >= 2 && step > 0.0);
        let n = values.len();
        let intervals = match ends {
            Ends::Linear => n - 1,
            Ends::Periodic => n,
        };
        let pieces = (0..intervals)
            .map(|i| {
                let j = (i + 1) % n;
                Piece::Whole(cubic(
                    values[i],
                    slopes[i] * step,
                    values[j],
                    slopes[j] * step,
                ))
            })
            .collect();
        Self {
            x0,
            step,
            ends,
            values: values.to_vec(),
            slopes: slopes.to_vec(),
            pieces,
        }
    }

    /// Adds a break at `x`, inside the samples' span: the function leaves the interval's first
    /// sample towards `before` (value, slope) and reaches its last sample from `after`.
    pub fn add_break(&mut self, x: f64, before: (f64, f64), after: (f64, f64)) {
        let (i, t) = self.locate(x);
        assert!(
            (0.0..1.0).contains(&t) && t > 0.0,
            "a break lies strictly inside an interval"
        );
        assert!(
            matches!(self.pieces[i], Piece::Whole(_)),
            "one break per interval"
        );
        let j = (i + 1) % self.values.len();
        let (left, right) = (t * self.step, (1.0 - t) * self.step);
        self.pieces[i] = Piece::Split {
            at: t,
            before: cubic(
                self.values[i],
                self.slopes[i] * left,
                before.0,
                before.1 * left,
            ),
            after: cubic(
                after.0,
                after.1 * right,
                self.values[j],
                self.slopes[j] * right,
            ),
        };
    }

    /// The interval of `x` and the position in it, t (outside 0..1 beyond the ends). Splines on
    /// the same grid can share it ([`Hermite::eval_located`]).
    #[inline]
    pub fn locate(&self, x: f64) -> (usize, f64) {
        let intervals = self.pieces.len();
        let mut s = (x - self.x0) / self.step;
        if self.ends == Ends::Periodic {
            let period = intervals as f64;
            // floor, not rem_euclid: this runs for every muscle in every substep.
            s -= period * (s / period).floor();
        }
        let last = intervals - 1;
        if s < 0.0 {
            (0, s)
        } else if s >= intervals as f64 {
            (last, s - last as f64)
        } else {
            let i = (s as usize).min(last);
            (i, s - i as f64)
        }
    }

    /// Value and slope at `x`.
    #[inline]
    pub fn eval(&self, x: f64) -> (f64, f64) {
        let (i, t) = self.locate(x);
        self.eval_located(i, t)
    }

    /// Value and slope at the place [`Hermite::locate`] found on this spline's grid.
    #[inline]
    pub fn eval_located(&self, i: usize, t: f64) -> (f64, f64) {
        let (value, slope) = match &self.pieces[i] {
            Piece::Whole(c) => eval_cubic(c, t),
            Piece::Split { at, before, after } => {
                if t < *at {
                    let (v, s) = eval_cubic(before, t / at);
                    (v, s / at)
                } else {
                    let (v, s) = eval_cubic(after, (t - at) / (1.0 - at));
                    (v, s / (1.0 - at))
                }
            }
        };
        (value, slope / self.step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_through_the_samples_with_their_slopes() {
        let xs: Vec<f64> = (0..10).map(|i| 0.3 * i as f64).collect();
        let values: Vec<f64> = xs.iter().map(|x| x.sin()).collect();
        let slopes: Vec<f64> = xs.iter().map(|x| x.cos()).collect();
        let h = Hermite::new(0.0, 0.3, &values, &slopes, Ends::Linear);
        for (i, x) in xs.iter().enumerate() {
            let (v, s) = h.eval(*x);
            assert!((v - values[i]).abs() < 1e-12 && (s - slopes[i]).abs() < 1e-12);
        }
        // Beyond the ends: linear with the end slope.
        let (v, s) = h.eval(-1.0);
        assert!((s - 1.0).abs() < 1e-12 && (v + 1.0).abs() < 1e-12);
        assert!((h.eval(2.7 + 1.0).1 - 2.7f64.cos()).abs() < 1e-12);
    }

    #[test]
    fn a_break_puts_a_jump_and_a_kink_inside_an_interval() {
        // |x| + a step of 0.5 at x = 0.25, sampled at -1, 0, 1, 2.
        let f = |x: f64| x.abs() + if x >= 0.25 { 0.5 } else { 0.0 };
        let xs = [-1.0, 0.0, 1.0, 2.0];
        let values = xs.map(f);
        let slopes = xs.map(|x: f64| if x < 0.0 { -1.0 } else { 1.0 });
        let mut h = Hermite::new(-1.0, 1.0, &values, &slopes, Ends::Linear);
        h.add_break(0.25, (0.25, 1.0), (0.75, 1.0));
        for x in [-0.5, 0.1, 0.2, 0.3, 0.9, 1.5] {
            let (v, s) = h.eval(x);
            if x != -0.5 {
                assert!((v - f(x)).abs() < 1e-12, "{x}: {v}");
                assert!((s - 1.0).abs() < 1e-12, "{x}: {s}");
            }
        }
        assert!((h.eval(0.25 - 1e-9).0 - 0.25).abs() < 1e-8);
        assert!((h.eval(0.25 + 1e-9).0 - 0.75).abs() < 1e-8);
    }

    #[test]
    fn a_periodic_spline_wraps_and_its_slope_is_the_derivative() {
        let n = 36;
        let step = std::f64::consts::TAU / n as f64;
        let xs: Vec<f64> = (0..n).map(|i| step * i as f64).collect();
        let values: Vec<f64> = xs.iter().map(|x| (2.0 * x).cos()).collect();
        let slopes: Vec<f64> = xs.iter().map(|x| -2.0 * (2.0 * x).sin()).collect();
        let h = Hermite::new(0.0, step, &values, &slopes, Ends::Periodic);
        for x in [-7.0, -0.01, 0.5, 3.0, 6.2, 6.29, 13.0] {
            let (v, s) = h.eval(x);
            assert!((v - (2.0 * x).cos()).abs() < 1e-4, "{x}");
            let d = 1e-6;
            let numeric = (h.eval(x + d).0 - h.eval(x - d).0) / (2.0 * d);
            assert!((numeric - s).abs() < 1e-6, "{x}");
        }
    }
}
