//! Fitting a twin: the simulated patient whose replay of the recorded pulses comes nearest the
//! recorded angles. Per stimulated channel: the recruitment curve (threshold, midpoint, spread,
//! reach), the group's strength, fatigue and recovery rates, and each session's initial fatigue.
//! The search runs in the box of plausible values from several starts (the population-mean
//! patient first): Nelder-Mead, then Levenberg-Marquardt from its best; the uncertainty is the Gauss-Newton estimate at the optimum
//! (residual variance times the inverse of J'J), None where the data cannot tell a parameter from
//! the others.

use std::time::Instant;

use nalgebra::DMatrix;
use rand::{RngExt, SeedableRng};
use serde::Serialize;

use super::replay::{Replay, rmse};
use super::search::{descend_all, nelder_mead};
use crate::model::patient::{GroupCondition, PatientParams};
use crate::units::MuscleGroup;

/// One fitted number.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FittedParameter {
    /// As in the patient file: `biceps.recruitment.threshold_nc`, ...
    pub name: String,
    pub value: f64,
    /// One standard deviation; None: not identifiable from these data.
    pub sd: Option<f64>,
    pub low: f64,
    pub high: f64,
}

/// The data: each session's replay and which of its episodes the fit sees.
pub struct FitData<'a> {
    pub sessions: Vec<(&'a Replay, Vec<usize>)>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TwinFit {
    /// The twin, with the last session's initial fatigue.
    #[serde(skip)]
    pub params: PatientParams,
    pub parameters: Vec<FittedParameter>,
    /// Angle RMSE on the fitted episodes, deg: the twin's and the population-mean patient's.
    pub fit_rmse_deg: f64,
    pub population_fit_rmse_deg: f64,
    pub evaluations: usize,
    pub seconds: f64,
}

/// The middle of the population StimLoop trains on (`GroupCondition::sample`): where the search
/// starts, and the baseline a twin must beat.
pub fn population_mean() -> PatientParams {
    let group = GroupCondition {
        initial_fatigue: 0.15,
        recruitment: crate::model::recruitment::Recruitment {
            saturation: 0.275,
            ..Default::default()
        },
        ..GroupCondition::typical()
    };
    PatientParams {
        biceps: group,
        triceps: group,
    }
}

/// A parameter of the search: its name, its box, and where it lives in the patient.
struct Axis {
    name: String,
    low: f64,
    high: f64,
    /// Group it belongs to, and for initial fatigue the session.
    group: MuscleGroup,
    kind: Kind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Threshold,
    /// Midpoint above the threshold (the file stores the midpoint itself).
    MidpointGap,
    Spread,
    Reach,
    Strength,
    FatigueRate,
    RecoveryRate,
    InitialFatigue {
        session: usize,
    },
}

fn axes(groups: &[MuscleGroup], sessions: usize) -> Vec<Axis> {
    let mut axes = Vec::new();
    for &g in groups {
        let name = g.name();
        let mut add = |field: &str, low, high, kind| {
            axes.push(Axis {
                name: format!("{name}.{field}"),
                low,
                high,
                group: g,
                kind,
            })
        };
        add("recruitment.threshold_nc", 0.0, 15_000.0, Kind::Threshold);
        add(
            "recruitment.half_nc - threshold_nc",
            200.0,
            15_000.0,
            Kind::MidpointGap,
        );
        add("recruitment.spread_nc", 100.0, 8_000.0, Kind::Spread);
        add("recruitment.saturation", 0.05, 1.0, Kind::Reach);
        add("strength", 0.3, 3.0, Kind::Strength);
        add("fatigue_rate", 0.0, 0.1, Kind::FatigueRate);
        add("recovery_rate", 0.0, 0.05, Kind::RecoveryRate);
        for session in 0..sessions {
            add(
                &format!("initial_fatigue (session {})", session + 1),
                0.0,
                0.9,
                Kind::InitialFatigue { session },
            );
        }
    }
    axes
}

fn value_of(p: &PatientParams, a: &Axis) -> f64 {
    let g = p.group(a.group).expect("an arm twin's axes are arm groups");
    let r = &g.recruitment;
    match a.kind {
        Kind::Threshold => r.threshold_nc,
        Kind::MidpointGap => r.half_nc - r.threshold_nc,
        Kind::Spread => r.spread_nc,
        Kind::Reach => r.saturation,
        Kind::Strength => g.strength,
        Kind::FatigueRate => g.fatigue_rate,
        Kind::RecoveryRate => g.recovery_rate,
        Kind::InitialFatigue { .. } => g.initial_fatigue,
    }
}

/// The patient of session `session` at the point `x` (natural units).
fn patient_at(base: &PatientParams, axes: &[Axis], x: &[f64], session: usize) -> PatientParams {
    let mut p = *base;
    for (a, &v) in axes.iter().zip(x) {
        let Some(g) = p.group_mut(a.group) else {
            continue; // an arm twin's axes are arm groups
        };
        match a.kind {
            Kind::Threshold => g.recruitment.threshold_nc = v,
            Kind::MidpointGap => {}
            Kind::Spread => g.recruitment.spread_nc = v,
            Kind::Reach => g.recruitment.saturation = v,
            Kind::Strength => g.strength = v,
            Kind::FatigueRate => g.fatigue_rate = v,
            Kind::RecoveryRate => g.recovery_rate = v,
            Kind::InitialFatigue { session: s } if s == session => g.initial_fatigue = v,
            Kind::InitialFatigue { .. } => {}
        }
    }
    // The midpoint after the threshold it sits above.
    for (a, &v) in axes.iter().zip(x) {
        if a.kind == Kind::MidpointGap {
            let Some(g) = p.group_mut(a.group) else {
                continue; // an arm twin's axes are arm groups
            };
            g.recruitment.half_nc = g.recruitment.threshold_nc + v;
        }
    }
    p
}

/// Every fitted angle's residual (predicted - measured), deg, over the sessions.
fn residuals(data: &FitData<'_>, base: &PatientParams, axes: &[Axis], x: &[f64]) -> Vec<f64> {
    let mut r = Vec::new();
    for (s, (replay, episodes)) in data.sessions.iter().enumerate() {
        let p = patient_at(base, axes, x, s);
        let predicted = replay.predict(&p, episodes);
        let measured = replay.measured(episodes);
        r.extend(predicted.iter().zip(&measured).map(|(a, b)| a - b));
    }
    r
}

fn sse(r: &[f64]) -> f64 {
    let s: f64 = r.iter().map(|v| v * v).sum();
    if s.is_finite() { s } else { f64::INFINITY }
}

/// The search in the unit box: each axis scaled to 0..1 of its range.
struct Search<'a> {
    data: &'a FitData<'a>,
    base: PatientParams,
    axes: &'a [Axis],
    /// The population mean in the unit box.
    prior: &'a [f64],
    /// Replays of the whole data so far.
    replays: usize,
}

impl Search<'_> {
    fn x(&self, u: &[f64]) -> Vec<f64> {
        self.axes
            .iter()
            .zip(u)
            .map(|(a, &u)| a.low + u.clamp(0.0, 1.0) * (a.high - a.low))
            .collect()
    }

    /// The angle residuals, deg, then the prior's: each axis's distance from the population
    /// mean in units of PRIOR_WIDTH of its box.
    fn residuals(&mut self, u: &[f64]) -> Vec<f64> {
        self.replays += 1;
        let mut r = residuals(self.data, &self.base, self.axes, &self.x(u));
        r.extend(
            u.iter()
                .zip(self.prior)
                .map(|(u, p)| (u.clamp(0.0, 1.0) - p) / PRIOR_WIDTH),
        );
        r
    }

    /// d residual / d u by central differences (one-sided at the box's edges).
    fn jacobian(&mut self, u: &[f64], n: usize) -> DMatrix<f64> {
        let p = u.len();
        let mut j = DMatrix::<f64>::zeros(n, p);
        for k in 0..p {
            let h = 1e-4;
            let (mut up, mut down) = (u.to_vec(), u.to_vec());
            up[k] = (u[k] + h).min(1.0);
            down[k] = (u[k] - h).max(0.0);
            let (ru, rd) = (self.residuals(&up), self.residuals(&down));
            let du = up[k] - down[k];
            for i in 0..n.min(ru.len()).min(rd.len()) {
                j[(i, k)] = (ru[i] - rd[i]) / du;
            }
        }
        j
    }

    /// Levenberg-Marquardt from `u` within `budget` replays (each step costs 2p + 1 or more).
    fn levenberg_marquardt(&mut self, mut u: Vec<f64>, budget: usize) -> Vec<f64> {
        let p = u.len();
        let mut r = self.residuals(&u);
        let mut cost = sse(&r);
        let mut lambda = 1e-2;
        let start = self.replays;
        while self.replays - start + 2 * p < budget && cost.is_finite() {
            let j = self.jacobian(&u, r.len());
            let jt = j.transpose();
            let jtj = &jt * &j;
            let g = &jt * nalgebra::DVector::from_column_slice(&r);
            let mut improved = false;
            while self.replays - start < budget && lambda < 1e8 {
                let mut a = jtj.clone();
                for k in 0..p {
                    a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
                }
                let Some(step) = a.lu().solve(&(-&g)) else {
                    lambda *= 10.0;
                    continue;
                };
                let trial: Vec<f64> = u
                    .iter()
                    .zip(step.iter())
                    .map(|(u, d)| (u + d).clamp(0.0, 1.0))
                    .collect();
                let rt = self.residuals(&trial);
                let ct = sse(&rt);
                if ct < cost {
                    improved = (cost - ct) > 1e-9 * cost;
                    (u, r, cost) = (trial, rt, ct);
                    lambda = (lambda / 3.0).max(1e-9);
                    break;
                }
                lambda *= 4.0;
            }
            if !improved {
                break;
            }
        }
        u
    }

    /// A short Nelder-Mead from `from`, then Levenberg-Marquardt from its best, within `budget`
    /// replays: the point reached and its cost.
    fn descend(&mut self, from: &[f64], budget: usize) -> (f64, Vec<f64>) {
        let near = {
            let mut cost = |u: &[f64]| sse(&self.residuals(u));
            nelder_mead(&mut cost, from, 0.2, budget / 3)
        };
        let u = self.levenberg_marquardt(near, budget - budget / 3);
        (sse(&self.residuals(&u)), u)
    }

    /// One standard deviation per parameter (natural units) at `u`: the residual variance times
    /// the inverse of J'J.
    fn uncertainty(&mut self, u: &[f64], r: &[f64]) -> Vec<Option<f64>> {
        let (n, p) = (r.len(), u.len());
        if n <= p {
            return vec![None; p];
        }
        let j = self.jacobian(u, n);
        let s2 = sse(r) / (n - p) as f64;
        let Some(inverse) = (j.transpose() * &j).try_inverse() else {
            return vec![None; p];
        };
        self.axes
            .iter()
            .enumerate()
            .map(|(k, a)| {
                let v = s2 * inverse[(k, k)];
                (v.is_finite() && v >= 0.0).then(|| v.sqrt() * (a.high - a.low))
            })
            .collect()
    }
}

/// Starts of the search.
const STARTS: usize = 6;

/// Where the data say nothing (the recruitment curve beyond the charges used, a reach traded
/// against strength), the fit stays near the population mean: a prior whose one standard
/// deviation is this share of each box, weighed as one degree of angle error.
const PRIOR_WIDTH: f64 = 0.25;

/// Fits the twin with about `evaluations` replays of all the data, shared by [`STARTS`] starts
/// (the machine's cores share them): a third of each for Nelder-Mead, the rest for
/// Levenberg-Marquardt from its best.
pub fn fit(data: &FitData<'_>, evaluations: usize) -> TwinFit {
    let started = Instant::now();
    let plant = data.sessions[0].0.plant;
    let base = population_mean();
    let axes = axes(plant.channels(), data.sessions.len());
    let start: Vec<f64> = axes
        .iter()
        .map(|a| (value_of(&base, a) - a.low) / (a.high - a.low))
        .collect();
    let searcher = |replays| Search {
        data,
        base,
        axes: &axes,
        prior: &start,
        replays,
    };
    // Several starts, since the recruitment curve, the reach and the strength trade off against
    // each other: the population mean, then points spread over the box (a fixed sequence, so a
    // fit is reproducible however many cores share the starts).
    let per_start = (evaluations / STARTS).max(2 * start.len() + 2);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let starts: Vec<Vec<f64>> = (0..STARTS)
        .map(|k| {
            if k == 0 {
                start.clone()
            } else {
                (0..start.len())
                    .map(|_| rng.random_range(0.05..0.95))
                    .collect()
            }
        })
        .collect();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (ends, replays) = descend_all(&starts, cores, |from| {
        let mut s = searcher(0);
        let end = s.descend(from, per_start);
        (end, s.replays)
    });
    // The best end; the first of equals, whatever order the cores finished in.
    let best = ends
        .into_iter()
        .reduce(|a, b| if b.0 < a.0 { b } else { a })
        .map_or(start.clone(), |(_, u)| u);
    let mut search = searcher(replays);
    let mut r = search.residuals(&best);
    let sd = search.uncertainty(&best, &r);
    let x = search.x(&best);
    let mut population = search.residuals(&start);
    // The fit's figures are the angles' alone.
    let prior = start.len();
    for v in [&mut r, &mut population] {
        v.truncate(v.len() - prior);
    }
    let parameters = search
        .axes
        .iter()
        .zip(&x)
        .zip(&sd)
        .map(|((a, &value), &sd)| FittedParameter {
            name: a.name.clone(),
            value,
            sd,
            low: a.low,
            high: a.high,
        })
        .collect();
    let zero = vec![0.0; r.len()];
    TwinFit {
        params: patient_at(&base, &axes, &x, data.sessions.len() - 1),
        parameters,
        fit_rmse_deg: rmse(&r, &zero),
        population_fit_rmse_deg: rmse(&population, &zero),
        evaluations: search.replays,
        seconds: started.elapsed().as_secs_f64(),
    }
}
