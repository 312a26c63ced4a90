//! The Millard 2012 default curves against OpenSim's own samples (reference/data/millard_curves.csv).

use stimloop::model::curves::{
    BezierCurve, active_force_length, force_velocity, passive_force_length, tendon_force_length,
};

const SAMPLES: &str = include_str!("data/millard_curves.csv");

fn column_pairs() -> Vec<Vec<f64>> {
    SAMPLES
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|v| v.trim().parse().expect("number"))
                .collect()
        })
        .collect()
}

/// The x columns are evenly spaced samples printed to 5 decimals; where a curve is steep (the
/// tendon's slope is 28) that rounding alone moves y by 1e-4. Snap each x back onto its grid.
fn exact_x(rows: &[Vec<f64>], col: usize) -> Vec<f64> {
    let (first, last) = (rows[0][col], rows[rows.len() - 1][col]);
    let step = (last - first) / (rows.len() - 1) as f64;
    rows.iter()
        .map(|r| {
            let snapped = first + ((r[col] - first) / step).round() * step;
            assert!(
                (snapped - r[col]).abs() < 5.1e-6,
                "column {col} is an even grid"
            );
            snapped
        })
        .collect()
}

fn max_error(curve: &BezierCurve, x_col: usize, y_col: usize) -> f64 {
    let rows = column_pairs();
    exact_x(&rows, x_col)
        .iter()
        .zip(&rows)
        .map(|(x, row)| (curve.eval(*x) - row[y_col]).abs())
        .fold(0.0, f64::max)
}

// Columns: x, fal_default(min0.1), fal_min0, fpe, x_v, fv, x_tendon, fse.

#[test]
fn active_force_length_matches_opensim() {
    let e = max_error(&active_force_length(), 0, 2);
    println!("max abs error {e:.1e}");
    assert!(e <= 1e-4, "max abs error {e}");
}

#[test]
fn passive_force_length_matches_opensim() {
    let e = max_error(&passive_force_length(), 0, 3);
    println!("max abs error {e:.1e}");
    assert!(e <= 1e-4, "max abs error {e}");
}

#[test]
fn force_velocity_matches_opensim() {
    let e = max_error(&force_velocity(), 4, 5);
    println!("max abs error {e:.1e}");
    assert!(e <= 1e-4, "max abs error {e}");
}

#[test]
fn tendon_force_length_matches_opensim() {
    let e = max_error(&tendon_force_length(), 6, 7);
    println!("max abs error {e:.1e}");
    assert!(e <= 1e-4, "max abs error {e}");
}
