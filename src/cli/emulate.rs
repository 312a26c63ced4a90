//! `stimloop emulate`: a simulated patient behind two pseudo-terminals, until Ctrl-C/SIGTERM.

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result};
use stimloop::hw::emulator::{AppliedOutput, Emulator, EmulatorConfig, Fault, ReceivedCommand};
use stimloop::profile::Profile;
use stimloop::units::Tracking;

use super::patient_choice::PatientChoice;

#[derive(clap::Args, Debug)]
pub struct EmulateArgs {
    /// Patient profile: which stimulator outputs drive which muscle group, and the plant.
    #[arg(long, value_name = "FILE.toml")]
    pub profile: PathBuf,
    #[command(flatten)]
    pub patient: PatientChoice,
    /// Elbow angle at the start, deg (default: the plant's rest angle; the bike starts in its
    /// model's pose).
    #[arg(long, value_name = "DEG")]
    pub angle: Option<f64>,
    /// Fault to inject, KIND@AT[:DURATION] in s from the start (repeatable): nak, no-answer,
    /// slow-answer=MS, electrode-off, sensor-silent, sensor-garbage, sensor-frozen (valid
    /// packets, angle stuck), sensor-uncalibrated (CALIBRATED flag off), sensor-fault
    /// (SENSOR_FAULT flag, angle 0). E.g. `nak@5`, `sensor-silent@10:2`, `slow-answer=80@3`,
    /// `sensor-frozen@10:3`.
    #[arg(long = "fault", value_name = "SPEC")]
    pub faults: Vec<Fault>,
    /// Write every frame received to this CSV at exit.
    #[arg(long, value_name = "FILE.csv")]
    pub log: Option<PathBuf>,
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    STOP.store(true, Ordering::Relaxed);
}

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn describe(r: &ReceivedCommand) -> String {
    match &r.decoded {
        Ok(cmd) => format!("{cmd:?}"),
        Err(e) => format!("refused: {e}"),
    }
}

/// "off", or "ON (channel 1 at 20 mA / 200 us, ...)": what the device was applying.
fn outputs_text(outputs: &[AppliedOutput]) -> String {
    if outputs.is_empty() {
        return "off".into();
    }
    let each: Vec<String> = outputs.iter().map(ToString::to_string).collect();
    format!("ON ({})", each.join(", "))
}

fn write_log(path: &PathBuf, received: &[ReceivedCommand]) -> Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    w.write_record(["t_s", "bytes", "command", "applied", "ack", "ack_t_s"])?;
    for r in received {
        w.write_record([
            format!("{:.4}", r.at_s),
            hex(&r.raw),
            describe(r),
            r.applied.to_string(),
            r.ack.map(|a| format!("{a:02X}")).unwrap_or_default(),
            r.acked_at_s.map(|t| format!("{t:.4}")).unwrap_or_default(),
        ])?;
    }
    w.flush()?;
    Ok(())
}

pub fn run(args: &EmulateArgs) -> Result<()> {
    let profile = Profile::load(&args.profile)?;
    let mut rng = args.patient.rng();
    let patient = args.patient.spec(profile.plant, &mut rng)?;
    let joint = match profile.plant.tracking() {
        Tracking::ElbowAngle => "elbow",
        Tracking::Cadence => "crank",
    };
    let mut config = EmulatorConfig::new(profile, patient);
    config.seed = args.patient.seed;
    if let Some(deg) = args.angle {
        config.initial_angle_deg = deg;
    }
    config.faults = args.faults.clone();
    let handler = on_signal as extern "C" fn(libc::c_int) as *const () as libc::sighandler_t;
    // SAFETY: installing a handler that only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
    let emulator = Emulator::start(config)?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "stimulator: {}", emulator.stimulator_path().display())?;
    writeln!(out, "sensor: {}", emulator.sensor_path().display())?;
    out.flush()?;
    while !STOP.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let received = emulator.received();
    let stats = emulator.stats();
    let elbow_deg = emulator.elbow_deg();
    let outputs = emulator.outputs();
    emulator.shutdown();
    let count = |pred: fn(&ReceivedCommand) -> bool| received.iter().filter(|r| pred(r)).count();
    use stimloop::hw::sciencemode::Command as C;
    writeln!(
        out,
        "received {} commands (init {}, update {}, stop {}, single pulse {}), {} refused frames; \
         acks {} ok, {} error, {} unanswered; sensor packets {}, sensor commands {}; \
         {joint} {elbow_deg:.1} deg",
        stats.commands,
        count(|r| matches!(r.decoded, Ok(C::Init(_)))),
        count(|r| matches!(r.decoded, Ok(C::Update(_)))),
        count(|r| matches!(r.decoded, Ok(C::Stop))),
        count(|r| matches!(r.decoded, Ok(C::SinglePulse { .. }))),
        stats.decode_errors,
        stats.acks_ok,
        stats.acks_error,
        stats.unanswered,
        stats.sensor_packets,
        stats.sensor_commands,
    )?;
    // Last, on its own line: whether the stimulator was left stimulating.
    writeln!(out, "outputs at exit: {}", outputs_text(&outputs))?;
    if let Some(path) = &args.log {
        write_log(path, &received).with_context(|| format!("writing {}", path.display()))?;
        writeln!(out, "wrote {}", path.display())?;
    }
    Ok(())
}
