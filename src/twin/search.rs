//! The fit's optimisers: Nelder-Mead in the unit box, and the several starts of a search shared
//! among the machine's cores (each start's descent is its own; the ends come back in the starts'
//! order, so a fit is the same on one core or many).

/// Runs `descend` from every start, the starts shared among `cores` threads: the ends in the
/// starts' order, and the replays they used together.
pub(super) fn descend_all(
    starts: &[Vec<f64>],
    cores: usize,
    descend: impl Fn(&[f64]) -> ((f64, Vec<f64>), usize) + Sync,
) -> (Vec<(f64, Vec<f64>)>, usize) {
    let per_core = starts.len().div_ceil(cores.clamp(1, starts.len().max(1)));
    let done: Vec<((f64, Vec<f64>), usize)> = std::thread::scope(|scope| {
        let workers: Vec<_> = starts
            .chunks(per_core.max(1))
            .map(|chunk| scope.spawn(|| chunk.iter().map(|u| descend(u)).collect::<Vec<_>>()))
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().expect("a twin search start panicked"))
            .collect()
    });
    let replays = done.iter().map(|(_, n)| n).sum();
    (done.into_iter().map(|(end, _)| end).collect(), replays)
}

/// Nelder-Mead minimisation of `f` from `start` with an initial simplex of `step`, within
/// `budget` evaluations; returns the best point.
pub(super) fn nelder_mead(
    f: &mut impl FnMut(&[f64]) -> f64,
    start: &[f64],
    step: f64,
    budget: usize,
) -> Vec<f64> {
    let n = start.len();
    let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(n + 1);
    simplex.push((start.to_vec(), f(start)));
    for i in 0..n {
        let mut v = start.to_vec();
        v[i] = if v[i] + step <= 1.0 {
            v[i] + step
        } else {
            v[i] - step
        };
        let c = f(&v);
        simplex.push((v, c));
    }
    let mut used = n + 1;
    while used < budget {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let worst = simplex[n].clone();
        let centroid: Vec<f64> = (0..n)
            .map(|k| simplex[..n].iter().map(|(v, _)| v[k]).sum::<f64>() / n as f64)
            .collect();
        let towards = |t: f64| -> Vec<f64> {
            centroid
                .iter()
                .zip(&worst.0)
                .map(|(c, w)| (c + t * (w - c)).clamp(0.0, 1.0))
                .collect()
        };
        let reflected = towards(-1.0);
        let fr = f(&reflected);
        used += 1;
        if fr < simplex[0].1 {
            let expanded = towards(-2.0);
            let fe = f(&expanded);
            used += 1;
            simplex[n] = if fe < fr {
                (expanded, fe)
            } else {
                (reflected, fr)
            };
        } else if fr < simplex[n - 1].1 {
            simplex[n] = (reflected, fr);
        } else {
            let contracted = if fr < worst.1 {
                towards(-0.5)
            } else {
                towards(0.5)
            };
            let fc = f(&contracted);
            used += 1;
            if fc < worst.1.min(fr) {
                simplex[n] = (contracted, fc);
            } else {
                // Shrink towards the best.
                let best = simplex[0].0.clone();
                for entry in simplex.iter_mut().skip(1) {
                    let v: Vec<f64> = best
                        .iter()
                        .zip(&entry.0)
                        .map(|(b, x)| b + 0.5 * (x - b))
                        .collect();
                    let c = f(&v);
                    *entry = (v, c);
                }
                used += n;
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    simplex.swap_remove(0).0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_starts_end_the_same_however_many_cores_share_them() {
        let starts: Vec<Vec<f64>> = (0..5).map(|k| vec![0.1 * k as f64, 0.9]).collect();
        let descend = |u: &[f64]| {
            let mut f = |v: &[f64]| (v[0] - 0.3).powi(2) + (v[1] - 0.6).powi(4);
            let best = nelder_mead(&mut f, u, 0.2, 60);
            ((f(&best), best), 60)
        };
        let one = descend_all(&starts, 1, descend);
        assert_eq!(one.1, 300);
        for cores in [2, 3, 8] {
            assert_eq!(descend_all(&starts, cores, descend), one, "{cores} cores");
        }
    }

    #[test]
    fn nelder_mead_finds_the_minimum_of_a_bowl_in_the_box() {
        let mut f = |u: &[f64]| (u[0] - 0.3).powi(2) + 10.0 * (u[1] - 0.7).powi(2);
        let best = nelder_mead(&mut f, &[0.5, 0.5], 0.2, 400);
        assert!(
            (best[0] - 0.3).abs() < 1e-3 && (best[1] - 0.7).abs() < 1e-3,
            "{best:?}"
        );
    }
}
