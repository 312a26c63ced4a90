//! `stimloop curves`: learning curves of several trainings (seeds) in one figure.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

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
    let mut runs = Vec::new();
    let mut units = Vec::new();
    for dir in &args.runs {
        let (unit, errors) = read_errors(&dir.join("learning_curve.csv"))?;
        units.push(unit);
        runs.push(errors);
    }
    if runs.iter().any(Vec::is_empty) {
        bail!("a learning curve has no episodes");
    }
    if units.windows(2).any(|w| w[0] != w[1]) {
        bail!("the runs track different things (errors in {units:?}): draw each plant's apart");
    }
    let unit = &units[0];
    stimloop::report::plot_learning_curves(&args.out, &args.title, unit, &runs)?;
    let last: Vec<String> = runs
        .iter()
        .map(|r| format!("{:.2}", r[r.len() - 1]))
        .collect();
    println!("final mean abs error per run ({unit}): {}", last.join(", "));
    println!("wrote {}", args.out.display());
    Ok(())
}

/// The unit and the `mean_abs_error_deg` (`_rpm` for cycling) column of a `learning_curve.csv`.
/// Only that column must be a number: the GRU loss is NaN after an episode too short to train
/// the state model on (one the gate stopped early).
fn read_errors(path: &std::path::Path) -> Result<(String, Vec<f64>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines().enumerate();
    let header = lines.next().map(|(_, h)| h).unwrap_or_default();
    let Some(unit) = ["deg", "rpm"]
        .into_iter()
        .find(|u| header.starts_with(&format!("episode,mean_abs_error_{u},")))
    else {
        bail!(
            "{}: not a learning curve (header `{header}`, expected `episode,mean_abs_error_deg,...` or `_rpm`)",
            path.display()
        );
    };
    let errors = lines
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, line)| {
            let field = line.split(',').nth(1).unwrap_or_default();
            match field.trim().parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => bail!(
                    "{}:{}: column `mean_abs_error_{unit}`: expected a finite number, found `{field}`",
                    path.display(),
                    i + 1
                ),
            }
        })
        .collect::<Result<_>>()?;
    Ok((unit.to_owned(), errors))
}
