//! `stimloop twin`: fits a patient's twin (a simulated-patient TOML) to their recordings and says
//! how well it fits, how well it predicts an episode it did not see, and how sure each parameter
//! is.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use stimloop::output::PendingFile;
use stimloop::session::calibration_record::CalibrationRecord;
use stimloop::session::review::Recording;
use stimloop::session::review::twin::{self, TwinData, TwinReport};

#[derive(clap::Args, Debug)]
pub struct TwinArgs {
    /// A recording of the patient (MCAP); give several for several sessions, oldest first.
    #[arg(
        long = "recording",
        value_name = "FILE.mcap",
        required_unless_present = "calibrations"
    )]
    pub recordings: Vec<PathBuf>,
    /// A calibration of the patient (the app's `calibration <patient> <time>.json`, or
    /// `stimloop calibrate`'s); its bursts are fitted before the recordings, oldest first.
    #[arg(long = "calibration", value_name = "FILE.json")]
    pub calibrations: Vec<PathBuf>,
    /// Where to write the twin (simulated-patient TOML, as `--patient` takes; replaced if there).
    #[arg(long, value_name = "patient.toml")]
    pub out: PathBuf,
    /// Keep the last episode of the last recording out of the fit and report how well the twin
    /// predicts it.
    #[arg(long)]
    pub hold_out: bool,
    /// Replays of the recordings the search may use.
    #[arg(long, default_value_t = 1500)]
    pub evaluations: usize,
    /// Print the fit as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &TwinArgs) -> Result<()> {
    let recordings = args
        .recordings
        .iter()
        .map(|p| Recording::open(p))
        .collect::<Result<Vec<_>, _>>()?;
    let calibrations = args
        .calibrations
        .iter()
        .map(|p| Ok((CalibrationRecord::load(p)?, p.display().to_string())))
        .collect::<Result<Vec<_>>>()?;
    let data = TwinData {
        calibrations: calibrations.iter().map(|(r, f)| (r, f.clone())).collect(),
        recordings: &recordings,
    };
    let report = twin::fit_recordings(&data, args.hold_out, args.evaluations)?;
    let mut file = PendingFile::beside(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    file.file()
        .write_all(report.fit.params.to_toml().as_bytes())?;
    file.replace()
        .with_context(|| format!("writing {}", args.out.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", text(&report));
    }
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

fn text(r: &TwinReport) -> String {
    use std::fmt::Write;
    let f = &r.fit;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "fit        angle RMSE {:.2} deg on the fitted episodes (population-mean patient {:.2} deg); {} replays in {:.1} s",
        f.fit_rmse_deg, f.population_fit_rmse_deg, f.evaluations, f.seconds
    );
    if let Some(h) = &r.held_out {
        let _ = writeln!(
            t,
            "held out   episode {} of {}: twin {:.2} deg, population-mean patient {:.2} deg",
            h.episode + 1,
            h.recording,
            h.twin_rmse_deg,
            h.population_rmse_deg
        );
    }
    let _ = writeln!(
        t,
        "parameters (value +- one standard deviation; box searched)"
    );
    for p in &f.parameters {
        let sd =
            p.sd.map_or_else(|| "not identifiable".to_owned(), |sd| format!("+- {sd:.4}"));
        let _ = writeln!(
            t,
            "  {:<44} {:>12.4} {:<18} [{}, {}]",
            p.name, p.value, sd, p.low, p.high
        );
    }
    t
}
