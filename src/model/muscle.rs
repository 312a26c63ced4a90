//! Hill-type musculotendon with a compliant tendon (Millard 2012 damped equilibrium model) and
//! first-order activation dynamics, as OpenSim's Millard2012EquilibriumMuscle.
//!
//! Fibre and tendon are in series and carry the same force along the tendon:
//! `(a fAL(l) fV(v) + fPE(l) + beta v) cos(phi) = fT(l_T / l_slack)`, all in units of F_max.
//! Given the fibre length (the state) this fixes the fibre velocity. A rigid tendon would be
//! simpler and faster, but it misses the tendon stretch that shortens the fibres at the forces
//! FES produces: OpenSim's own rigid-tendon arm26 differs from the compliant one by 1.5-5 deg
//! RMSE on the reference runs, beyond the fidelity budget (docs/MODEL.md).
//!
//! The fibre-tendon pair is stiff (time constants down to a fraction of a millisecond at low
//! activation), so each step is implicit Euler on the fibre length, solved with one Newton step
//! from the previous velocity: stable at any step size, no iteration loop in the hot path. The
//! bike's muscles take the trapezoidal rule instead ([`Musculotendon::trapezoidal`]): second
//! order, so 1 ms substeps follow OpenSim as closely as 0.25 ms of implicit Euler would.

use super::curves::MuscleCurves;

/// Smallest activation OpenSim's Millard muscle allows.
pub const MIN_ACTIVATION: f64 = 0.01;

/// Fibre damping of the damped equilibrium model, in F_max per (l_opt * v_max / s).
pub const FIBER_DAMPING: f64 = 0.1;

/// Shortest fibre, in optimal lengths (keeps the pennation below 90 deg).
const MIN_FIBER_LENGTH: f64 = 0.2;

/// Constant properties of one musculotendon unit.
#[derive(Debug, Clone, PartialEq)]
pub struct MuscleParams {
    pub name: &'static str,
    /// Maximum isometric force, N.
    pub max_isometric_force: f64,
    /// Optimal fibre length, m.
    pub optimal_fiber_length: f64,
    /// Tendon slack length, m.
    pub tendon_slack_length: f64,
    /// Pennation angle at optimal fibre length, rad.
    pub pennation_at_optimal: f64,
    /// Maximum contraction velocity, optimal fibre lengths per second.
    pub max_contraction_velocity: f64,
    /// Activation time constant, s.
    pub activation_time_constant: f64,
    /// Deactivation time constant, s.
    pub deactivation_time_constant: f64,
}

impl MuscleParams {
    /// A Millard muscle with OpenSim's defaults for the rest: v_max 10 optimal lengths per
    /// second, activation and deactivation time constants 10 ms and 40 ms (arm26's and the
    /// cycling model's muscles all use them).
    pub const fn millard(
        name: &'static str,
        max_isometric_force: f64,
        optimal_fiber_length: f64,
        tendon_slack_length: f64,
        pennation_at_optimal: f64,
    ) -> Self {
        Self {
            name,
            max_isometric_force,
            optimal_fiber_length,
            tendon_slack_length,
            pennation_at_optimal,
            max_contraction_velocity: 10.0,
            activation_time_constant: 0.01,
            deactivation_time_constant: 0.04,
        }
    }
}

/// The fibre's state: its length and the velocity of the last step.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Fiber {
    /// Fibre length, m.
    pub length: f64,
    /// Fibre velocity in optimal lengths times v_max per second (shortening negative).
    pub velocity_norm: f64,
    /// Tendon force, N.
    pub tendon_force: f64,
}

/// Residual of the force balance and its partial derivatives.
struct Balance {
    residual: f64,
    d_length: f64,
    d_velocity: f64,
    tendon_force_norm: f64,
    /// d(tendon force)/d(fibre length): a longer fibre leaves a shorter, less stretched tendon.
    tendon_d_length: f64,
}

/// A musculotendon ready to simulate: the parameters with the constants the hot path needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Musculotendon {
    pub params: MuscleParams,
    /// Fibre height l_opt sin(phi_0), squared, m^2 (constant under pennation).
    height_sq: f64,
    pennated: bool,
    inv_optimal_length: f64,
    inv_slack_length: f64,
    /// Fibre length per normalised velocity per second: l_opt v_max, m/s.
    velocity_scale: f64,
    min_length: f64,
    /// Where in the substep the fibre velocity is taken: 1 implicit Euler, 0.5 trapezoidal.
    theta: f64,
}

impl Musculotendon {
    pub fn new(params: MuscleParams) -> Self {
        let l_opt = params.optimal_fiber_length;
        let height = l_opt * params.pennation_at_optimal.sin();
        Self {
            height_sq: height * height,
            pennated: height > 0.0,
            inv_optimal_length: 1.0 / l_opt,
            inv_slack_length: 1.0 / params.tendon_slack_length,
            velocity_scale: l_opt * params.max_contraction_velocity,
            min_length: (MIN_FIBER_LENGTH * l_opt).max(1.01 * height),
            theta: 1.0,
            params,
        }
    }

    /// The same musculotendon stepped by the trapezoidal rule (second order, A-stable).
    pub fn trapezoidal(params: MuscleParams) -> Self {
        Self {
            theta: 0.5,
            ..Self::new(params)
        }
    }

    /// Force balance along the tendon (units of F_max) at fibre length `l` (m) and normalised fibre
    /// velocity `v`, with musculotendon length `l_mt` and effective activation `a`.
    #[inline]
    fn balance(&self, curves: &MuscleCurves, l: f64, v: f64, l_mt: f64, a: f64) -> Balance {
        // Pennation: the fibre's projection on the tendon line and cos(phi); d cos / d l.
        let (along, cos, inv_cos, d_cos) = if self.pennated {
            let along = (l * l - self.height_sq).sqrt();
            let inv_l = 1.0 / l;
            let cos = along * inv_l;
            let inv_cos = l / along;
            (
                along,
                cos,
                inv_cos,
                self.height_sq * inv_l * inv_l * inv_l * inv_cos,
            )
        } else {
            (l, 1.0, 1.0, 0.0)
        };
        let l_norm = l * self.inv_optimal_length;
        let (fal, dfal) = curves.active_force_length.eval_with_slope(l_norm);
        let (fpe, dfpe) = curves.passive_force_length.eval_with_slope(l_norm);
        let (fv, dfv) = curves.force_velocity.eval_with_slope(v);
        let strain = (l_mt - along) * self.inv_slack_length;
        let (ft, dft) = curves.tendon_force_length.eval_with_slope(strain);
        let fiber = a * fal * fv + fpe + FIBER_DAMPING * v;
        // d strain / d l = -1 / (cos l_slack).
        let tendon_d_length = -dft * inv_cos * self.inv_slack_length;
        Balance {
            residual: fiber * cos - ft,
            d_length: (a * dfal * fv + dfpe) * self.inv_optimal_length * cos + fiber * d_cos
                - tendon_d_length,
            d_velocity: (a * fal * dfv + FIBER_DAMPING) * cos,
            tendon_force_norm: ft,
            tendon_d_length,
        }
    }

    /// The fibre at rest (zero velocity) in equilibrium with the tendon, as OpenSim's
    /// `equilibrateMuscles` at zero speed.
    pub fn equilibrium(&self, curves: &MuscleCurves, l_mt: f64, activation: f64) -> Fiber {
        // Residual rises with the fibre length (fibre force up, tendon force down): bisection.
        let mut lo = self.min_length;
        let mut hi = ((l_mt - 0.5 * self.params.tendon_slack_length).powi(2) + self.height_sq)
            .sqrt()
            .max(lo * 1.01);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if self.balance(curves, mid, 0.0, l_mt, activation).residual > 0.0 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let length = 0.5 * (lo + hi);
        let b = self.balance(curves, length, 0.0, l_mt, activation);
        Fiber {
            length,
            velocity_norm: 0.0,
            tendon_force: b.tendon_force_norm.max(0.0) * self.params.max_isometric_force,
        }
    }

    /// Advances the fibre by `dt` to musculotendon length `l_mt` (its value at the end of the
    /// step) with effective activation `a`: implicit Euler, one Newton step from the previous
    /// velocity. Updates the tendon force.
    #[inline]
    pub fn fiber_step(&self, curves: &MuscleCurves, fiber: &mut Fiber, l_mt: f64, a: f64, dt: f64) {
        let k = dt * self.velocity_scale;
        let (l0, v0) = (fiber.length, fiber.velocity_norm);
        let guess = (l0 + k * v0).max(self.min_length);
        let b = self.balance(curves, guess, v0, l_mt, a);
        // Newton along the step's line l = l0 + k (theta v + (1 - theta) v0).
        let theta = self.theta;
        let v = v0 - b.residual / (b.d_length * theta * k + b.d_velocity);
        let length = (l0 + k * (theta * v + (1.0 - theta) * v0)).max(self.min_length);
        // Tendon force at the new length, linearised from the guess.
        let ft = b.tendon_force_norm + (length - guess) * b.tendon_d_length;
        let velocity_norm = if k <= 0.0 {
            v0
        } else if theta == 1.0 {
            (length - l0) / k
        } else {
            v
        };
        *fiber = Fiber {
            length,
            velocity_norm,
            tendon_force: ft.max(0.0) * self.params.max_isometric_force,
        };
    }

    /// Activation after `dt` seconds of excitation `u`, from activation `a` (OpenSim's first-order
    /// model: faster rise than fall, both depending on the activation). The time constant is taken at
    /// the start of the step and the step is exact for it, so any dt is stable.
    #[inline]
    pub fn activation_step(&self, a: f64, u: f64, dt: f64) -> f64 {
        let u = u.clamp(MIN_ACTIVATION, 1.0);
        if a == u {
            return a;
        }
        let tau = if u > a {
            self.params.activation_time_constant * (0.5 + 1.5 * a)
        } else {
            self.params.deactivation_time_constant / (0.5 + 1.5 * a)
        };
        let decay = (-dt / tau).exp();
        (u + (a - u) * decay).clamp(MIN_ACTIVATION, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn biceps_long() -> Musculotendon {
        Musculotendon::new(biceps_params())
    }

    fn biceps_params() -> MuscleParams {
        MuscleParams {
            name: "BIClong",
            max_isometric_force: 624.3,
            optimal_fiber_length: 0.1157,
            tendon_slack_length: 0.2723,
            pennation_at_optimal: 0.0,
            max_contraction_velocity: 10.0,
            activation_time_constant: 0.01,
            deactivation_time_constant: 0.04,
        }
    }

    fn triceps_long() -> Musculotendon {
        Musculotendon::new(MuscleParams {
            name: "TRIlong",
            max_isometric_force: 798.52,
            optimal_fiber_length: 0.134,
            tendon_slack_length: 0.143,
            pennation_at_optimal: 0.20944,
            ..biceps_params()
        })
    }

    #[test]
    fn equilibrium_balances_fibre_and_tendon() {
        let curves = MuscleCurves::shared();
        for m in [biceps_long(), triceps_long()] {
            for a in [0.01, 0.3, 1.0] {
                let l_mt = m.params.optimal_fiber_length + m.params.tendon_slack_length * 1.02;
                let f = m.equilibrium(curves, l_mt, a);
                let b = m.balance(curves, f.length, 0.0, l_mt, a);
                assert!(
                    b.residual.abs() < 1e-9,
                    "{} a={a}: {}",
                    m.params.name,
                    b.residual
                );
                assert!(f.tendon_force > 0.0);
            }
        }
    }

    #[test]
    fn full_activation_at_optimal_length_gives_max_force() {
        let m = biceps_long();
        let curves = MuscleCurves::shared();
        // Musculotendon length that puts the fibre at l_opt when the tendon carries F_max
        // (tendon strain 0.049 at one normalised force).
        let p = &m.params;
        let l_mt = p.optimal_fiber_length + p.tendon_slack_length * 1.049;
        let f = m.equilibrium(curves, l_mt, 1.0);
        assert!(
            (f.length / p.optimal_fiber_length - 1.0).abs() < 0.01,
            "{f:?}"
        );
        assert!(
            (f.tendon_force / p.max_isometric_force - 1.0).abs() < 0.02,
            "{f:?}"
        );
    }

    #[test]
    fn steps_settle_on_the_equilibrium_and_stay_finite() {
        let m = biceps_long();
        let curves = MuscleCurves::shared();
        let l_mt = 0.39;
        let mut fiber = m.equilibrium(curves, l_mt, 0.01);
        for dt in [0.0005, 0.002, 0.01] {
            for _ in 0..(0.5 / dt) as usize {
                m.fiber_step(curves, &mut fiber, l_mt, 0.6, dt);
                assert!(fiber.length.is_finite() && fiber.tendon_force.is_finite());
            }
            let target = m.equilibrium(curves, l_mt, 0.6);
            assert!((fiber.length - target.length).abs() < 1e-5, "dt {dt}");
            assert!(
                (fiber.tendon_force - target.tendon_force).abs() < 0.5,
                "dt {dt}"
            );
        }
    }

    #[test]
    fn trapezoidal_steps_settle_on_the_same_equilibrium() {
        let m = Musculotendon::trapezoidal(biceps_params());
        let curves = MuscleCurves::shared();
        let l_mt = 0.39;
        for dt in [0.0005, 0.001, 0.002] {
            let mut fiber = m.equilibrium(curves, l_mt, 0.01);
            for _ in 0..(0.5 / dt) as usize {
                m.fiber_step(curves, &mut fiber, l_mt, 0.6, dt);
                assert!(fiber.length.is_finite() && fiber.tendon_force.is_finite());
            }
            let target = m.equilibrium(curves, l_mt, 0.6);
            assert!((fiber.length - target.length).abs() < 1e-5, "dt {dt}");
            assert!(fiber.velocity_norm.abs() < 1e-3, "dt {dt}: at rest");
        }
    }

    #[test]
    fn stretching_the_musculotendon_raises_its_force() {
        let m = biceps_long();
        let curves = MuscleCurves::shared();
        let mut fiber = m.equilibrium(curves, 0.38, 0.3);
        let before = fiber.tendon_force;
        for _ in 0..10 {
            m.fiber_step(curves, &mut fiber, 0.381, 0.3, 0.001);
        }
        assert!(fiber.tendon_force > before);
        assert!(fiber.velocity_norm > 0.0, "the fibre lengthens too");
    }

    #[test]
    fn activation_rises_faster_than_it_falls_and_stays_in_range() {
        let m = biceps_long();
        let mut up = MIN_ACTIVATION;
        let mut down = 1.0;
        for _ in 0..10 {
            up = m.activation_step(up, 1.0, 0.001);
            down = m.activation_step(down, 0.0, 0.001);
        }
        assert!(up - MIN_ACTIVATION > 1.0 - down, "rise {up} fall {down}");
        assert!((MIN_ACTIVATION..=1.0).contains(&up));
        assert!((MIN_ACTIVATION..=1.0).contains(&down));
        // A huge step lands on the excitation, not beyond it.
        assert!((m.activation_step(0.2, 0.7, 10.0) - 0.7).abs() < 1e-12);
        // The zero time step changes nothing.
        assert!((m.activation_step(0.3, 0.9, 0.0) - 0.3).abs() < 1e-12);
    }
}
