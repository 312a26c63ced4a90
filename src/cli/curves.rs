//! `stimloop curves`: learning curves of several trainings (seeds) in one figure.

use std::path::PathBuf;

use anyhow::{Result, bail};
use stimloop::input::read_numeric_csv;

#[derive(clap::Args, Debug)]
pub struct CurvesArgs {
    /// Training output directories (each with learning_curve.csv).
    #[arg(long, num_args = 1.., required = true, value_name = "DIR")]
    pub runs: Vec<PathBuf>,
    /// Output PNG.
    #[arg(long, value_name = "OUT.png")]
    pub out: PathBuf,
    /// Figure title.
    #[arg(long, default_value = "Learning curves")]
    pub title: String,
}

pub fn run(args: &CurvesArgs) -> Result<()> {
    let header = [
        "episode",
        "mean_abs_error_deg",
        "gru_loss",
        "critic_loss",
        "alpha",
        "learning_s",
    ];
    let mut runs = Vec::new();
    for dir in &args.runs {
        let rows = read_numeric_csv(&dir.join("learning_curve.csv"), &header)?;
        runs.push(rows.iter().map(|(_, r)| r[1]).collect::<Vec<f64>>());
    }
    if runs.iter().any(Vec::is_empty) {
        bail!("a learning curve has no episodes");
    }
    stimloop::report::plot_learning_curves(&args.out, &args.title, &runs)?;
    let last: Vec<String> = runs
        .iter()
        .map(|r| format!("{:.2}", r[r.len() - 1]))
        .collect();
    println!("final mean abs error per run (deg): {}", last.join(", "));
    println!("wrote {}", args.out.display());
    Ok(())
}
