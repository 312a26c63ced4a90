//! `stimloop sim`: open-loop simulation from an excitation CSV.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use stimloop::model::cycling::patient::CyclistParams;
use stimloop::model::cycling::{CyclingParams, stimulated_names};
use stimloop::model::patient::PatientParams;
use stimloop::task::open_loop::{self, ExcitationSchedule};
use stimloop::units::Plant;

/// Output sample interval, s.
const SAMPLE_S: f64 = 0.01;

/// What `sim` can simulate: either arm, or the legs on the bike.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SimPlant {
    VerticalArm,
    HorizontalArm,
    Cycling,
}

#[derive(clap::Args, Debug)]
pub struct SimArgs {
    /// What to simulate.
    #[arg(long, value_enum)]
    pub plant: SimPlant,
    /// Excitation CSV, each row held until the next: `t,TRIlong,TRIlat,TRImed,BIClong,BICshort,BRA`
    /// for an arm, `t,rect_fem_r,glut_max_r,hamstrings_r,rect_fem_l,glut_max_l,hamstrings_l`
    /// for cycling (every other leg muscle at the minimum, 0.01).
    #[arg(long, value_name = "FILE.csv")]
    pub excitation: PathBuf,
    /// Initial elbow angle, rad (arms only; default 0). The bike starts in the model's pose.
    #[arg(long, allow_negative_numbers = true)]
    pub q0: Option<f64>,
    /// Simulated duration, s (default: the time of the excitation file's last row).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Simulated patient (default: fresh muscles of average fatigue rate and the model's
    /// strength). For cycling, one table per stimulated muscle.
    #[arg(long, value_name = "FILE.toml")]
    pub patient: Option<PathBuf>,
    /// Switch muscle fatigue off.
    #[arg(long)]
    pub no_fatigue: bool,
    /// Output CSV, one row every 10 ms.
    #[arg(long, value_name = "FILE.csv")]
    pub out: PathBuf,
}

fn duration_of(args: &SimArgs, last_row_s: f64) -> Result<f64> {
    let duration = args.duration.unwrap_or(last_row_s);
    if !(duration > 0.0 && duration.is_finite()) {
        bail!(
            "{}: the run would last {duration} s; give --duration when the file has a single row",
            args.excitation.display()
        );
    }
    Ok(duration)
}

pub fn run(args: &SimArgs) -> Result<()> {
    match args.plant {
        SimPlant::VerticalArm => run_arm(args, Plant::VerticalArm),
        SimPlant::HorizontalArm => run_arm(args, Plant::HorizontalArm),
        SimPlant::Cycling => run_cycling(args),
    }
}

fn run_arm(args: &SimArgs, plant: Plant) -> Result<()> {
    let schedule = ExcitationSchedule::load_csv(&args.excitation, &open_loop::muscle_names())?;
    let duration = duration_of(args, schedule.last_time())?;
    let patient = match &args.patient {
        Some(path) => PatientParams::load(path)?,
        None => PatientParams::typical(),
    };
    let q0 = args.q0.unwrap_or(0.0);
    tracing::info!(?patient, duration, q0, "open-loop run");
    let mut arm = patient.build_arm(plant, q0, !args.no_fatigue);
    let samples = open_loop::run(&mut arm, &schedule, duration, SAMPLE_S);
    open_loop::write_csv(&args.out, &samples)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let last = samples.last().map_or(q0, |s| s.angle);
    println!(
        "simulated {duration:.2} s of the {plant}: final elbow angle {:.2} deg; wrote {}",
        last.to_degrees(),
        args.out.display()
    );
    Ok(())
}

fn run_cycling(args: &SimArgs) -> Result<()> {
    if args.q0.is_some() {
        bail!("--q0 is the elbow's start; the bike starts in the model's pose");
    }
    let schedule = ExcitationSchedule::load_csv(&args.excitation, &stimulated_names())?;
    let duration = duration_of(args, schedule.last_time())?;
    let patient = match &args.patient {
        Some(path) => CyclistParams::load(path)?,
        None => CyclistParams::typical(),
    };
    tracing::info!(?patient, duration, "open-loop cycling run");
    let mut bike = patient.build(CyclingParams::default(), !args.no_fatigue);
    let samples = open_loop::run_cycling(&mut bike, &schedule, duration, SAMPLE_S);
    open_loop::write_cycling_csv(&args.out, &samples)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let last = samples.last().map(|s| s.state).unwrap_or(*bike.state());
    println!(
        "simulated {duration:.2} s of cycling: crank at {:.2} rad turning at {:.1} rpm; wrote {}",
        last.crank_rad,
        last.crank_rad_s * 60.0 / std::f64::consts::TAU,
        args.out.display()
    );
    Ok(())
}
