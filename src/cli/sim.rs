//! `stimloop sim`: open-loop simulation from an excitation CSV.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use stimloop::model::patient::PatientParams;
use stimloop::task::open_loop::{self, ExcitationSchedule};
use stimloop::units::Plant;

/// Output sample interval, s.
const SAMPLE_S: f64 = 0.01;

#[derive(clap::Args, Debug)]
pub struct SimArgs {
    /// Which arm to simulate.
    #[arg(long, value_enum)]
    pub plant: Plant,
    /// Excitation CSV: `t,TRIlong,TRIlat,TRImed,BIClong,BICshort,BRA`, each row held until the next.
    #[arg(long, value_name = "FILE.csv")]
    pub excitation: PathBuf,
    /// Initial elbow angle, rad.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub q0: f64,
    /// Simulated duration, s (default: the time of the excitation file's last row).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Simulated patient (default: fresh muscles of average fatigue rate and arm26 strength).
    #[arg(long, value_name = "FILE.toml")]
    pub patient: Option<PathBuf>,
    /// Switch muscle fatigue off.
    #[arg(long)]
    pub no_fatigue: bool,
    /// Output CSV, one row every 10 ms.
    #[arg(long, value_name = "FILE.csv")]
    pub out: PathBuf,
}

pub fn run(args: &SimArgs) -> Result<()> {
    let schedule = ExcitationSchedule::load_csv(&args.excitation)?;
    let duration = args.duration.unwrap_or(schedule.last_time());
    if !(duration > 0.0 && duration.is_finite()) {
        bail!(
            "{}: the run would last {duration} s; give --duration when the file has a single row",
            args.excitation.display()
        );
    }
    let patient = match &args.patient {
        Some(path) => PatientParams::load(path)?,
        None => PatientParams::typical(),
    };
    tracing::info!(?patient, duration, q0 = args.q0, "open-loop run");
    let mut arm = patient.build_arm(args.plant, args.q0, !args.no_fatigue);
    let samples = open_loop::run(&mut arm, &schedule, duration, SAMPLE_S);
    open_loop::write_csv(&args.out, &samples)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let last = samples.last().map_or(args.q0, |s| s.angle);
    println!(
        "simulated {duration:.2} s of the {}: final elbow angle {:.2} deg; wrote {}",
        args.plant,
        last.to_degrees(),
        args.out.display()
    );
    Ok(())
}
