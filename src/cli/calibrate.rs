//! `stimloop calibrate`: the app's calibration bursts, level after level, on a simulated patient
//! in simulated time, kept as a calibration record (what the app writes beside a patient's
//! recordings) for `stimloop twin --calibration`.

use std::path::PathBuf;

use anyhow::{Result, bail};
use stimloop::closed_loop::Clock;
use stimloop::profile::Profile;
use stimloop::safety::SafetyGate;
use stimloop::session::calibration::{SIMULATED_SETTLE_S, burst, rest};
use stimloop::session::calibration_record::CalibrationRecord;
use stimloop::session::runner::RigChoice;
use stimloop::units::LEVELS;

use super::patient_choice::PatientChoice;

#[derive(clap::Args, Debug)]
pub struct CalibrateArgs {
    /// The patient's profile: its table, limits and safety gate.
    #[arg(long, value_name = "FILE.toml")]
    pub profile: PathBuf,
    #[command(flatten)]
    pub patient: PatientChoice,
    /// The channel to calibrate (1-based); every channel of the profile when left out.
    #[arg(long)]
    pub channel: Option<usize>,
    /// The levels tried, lowest first, up to the profile's max level.
    #[arg(long, value_name = "FIRST-LAST", default_value = "1-20")]
    pub levels: String,
    /// Rest between two bursts, s.
    #[arg(long, default_value_t = 5.0)]
    pub rest_s: f64,
    /// Where to write the record (JSON; replaced if there).
    #[arg(long, value_name = "FILE.json")]
    pub out: PathBuf,
}

pub fn run(args: &CalibrateArgs) -> Result<()> {
    let profile = Profile::load(&args.profile)?;
    if let Some(problem) = profile.problem() {
        bail!("{}: {problem}", args.profile.display());
    }
    let (first, last) = levels(&args.levels)?;
    let last = last.min(profile.limits.max_level);
    if first > last {
        bail!(
            "--levels {}: the profile's max level is {}",
            args.levels,
            profile.limits.max_level
        );
    }
    if !(args.rest_s.is_finite() && args.rest_s >= 0.0) {
        bail!("--rest-s must be >= 0");
    }
    let channels: Vec<usize> = match args.channel {
        Some(c) if c == 0 || c > profile.channels.len() => {
            bail!("--channel {c}: the profile has {}", profile.channels.len())
        }
        Some(c) => vec![c - 1],
        None => (0..profile.channels.len()).collect(),
    };
    let mut rng = args.patient.rng();
    let patient = args.patient.spec(profile.plant, &mut rng)?;
    let clock = Clock::simulated();
    let gate = SafetyGate::new(profile.clone());
    let mut rig = RigChoice::Simulated { patient }
        .open(&profile, &gate.emergency_stop(), &clock)
        .map_err(anyhow::Error::msg)?;
    let mut record = CalibrationRecord::new(&profile.id, profile.plant);
    let mut started = None;
    for &channel in &channels {
        for level in first..=last {
            // The arm comes to rest first (a simulated one starts straight).
            rest(rig.as_mut(), &clock, args.rest_s.max(SIMULATED_SETTLE_S));
            // A fresh gate per burst, as the app's: one burst's stop does not carry over.
            let mut gate = SafetyGate::new(profile.clone());
            let b = burst(rig.as_mut(), &mut gate, channel, level, &clock)?;
            record.push(&b, started);
            started.get_or_insert(b.at);
            match &b.stopped {
                None => println!("channel {} level {level:>2}: {}", channel + 1, b.movement()),
                Some(why) => {
                    println!(
                        "channel {} level {level:>2}: stopped ({why}), {}; no higher level tried",
                        channel + 1,
                        b.movement()
                    );
                    break;
                }
            }
        }
    }
    record.save(&args.out)?;
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

/// `FIRST-LAST` (or one level), within 1..=20.
fn levels(text: &str) -> Result<(u8, u8)> {
    let parse = |s: &str| -> Result<u8> {
        match s.trim().parse::<u8>() {
            Ok(l) if (1..=LEVELS as u8).contains(&l) => Ok(l),
            _ => bail!("--levels {text}: levels are 1..={LEVELS}"),
        }
    };
    let (a, b) = text.split_once('-').unwrap_or((text, text));
    let (a, b) = (parse(a)?, parse(b)?);
    if a > b {
        bail!("--levels {text}: the first level is above the last");
    }
    Ok((a, b))
}
