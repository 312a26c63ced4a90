//! The `stimloop` command line.

mod cli;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "stimloop", version, about = "Learning FES control of the elbow", long_about = None)]
struct Args {
    /// More log output (repeat for more).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Without a subcommand the desktop app opens.
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// The clinician's desktop app (the default).
    Gui(cli::gui::GuiArgs),
    /// Open-loop simulation of the arm or the legs on the bike under given muscle excitations.
    Sim(cli::sim::SimArgs),
    /// Closed-loop evaluation of a controller on a simulated patient.
    Eval(cli::eval::EvalArgs),
    /// Train the GRU + SAC controller in simulation.
    Train(cli::train::TrainArgs),
    /// Learning curves of several trainings (mean and spread) as PNG.
    Curves(cli::curves::CurvesArgs),
    /// Fit a policy's fatigue estimate (hidden state -> fatigue) and score it on new patients.
    FatigueProbe(cli::probe::ProbeArgs),
    /// A therapy session on the stimulator or the simulated patient, recorded to MCAP.
    Session(Box<cli::session::SessionArgs>),
    /// Search of PID gains and lead on random-target episodes.
    TunePid(cli::tune::TuneArgs),
    /// Emulated RehaStim 1 and elbow sensor on pseudo-terminals, driving a simulated patient.
    Emulate(cli::emulate::EmulateArgs),
    /// A recorded session: summary, CSV of its steps, or recovery of a file cut off by a crash.
    Review(cli::review::ReviewArgs),
    /// Fit a patient's twin (a simulated patient) to their recordings and calibrations.
    Twin(cli::twin::TwinArgs),
    /// Calibration bursts, level after level, on a simulated patient: a calibration record.
    Calibrate(cli::calibrate::CalibrateArgs),
    /// A patient profile's saved versions.
    #[command(subcommand)]
    Profile(cli::profile::ProfileCommand),
    /// Throughput benchmarks.
    #[command(subcommand)]
    Bench(cli::bench::BenchCommand),
}

fn main() -> std::process::ExitCode {
    // Die quietly on a closed pipe (`stimloop eval ... | head`) as command-line tools do, instead
    // of panicking on the next print. Rust sets SIGPIPE to ignore before main. Programs that
    // stimulate ignore it again (`hw::shutdown::install`): they must end their session first.
    // SAFETY: restoring a signal's default disposition at start-up, before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let args = Args::parse();
    let level = match args.verbose {
        0 => tracing::Level::WARN,
        1 => tracing::Level::INFO,
        2 => tracing::Level::DEBUG,
        _ => tracing::Level::TRACE,
    };
    tracing_subscriber::fmt()
        .with_max_level(level)
        .with_writer(std::io::stderr)
        .init();
    let result = match args.command.unwrap_or(Command::Gui(Default::default())) {
        Command::Gui(a) => cli::gui::run(&a),
        Command::Sim(a) => cli::sim::run(&a),
        Command::Eval(a) => cli::eval::run(&a),
        Command::Train(a) => cli::train::run(&a),
        Command::Curves(a) => cli::curves::run(&a),
        Command::FatigueProbe(a) => cli::probe::run(&a),
        Command::TunePid(a) => cli::tune::run(&a),
        Command::Session(a) => cli::session::run(&a),
        Command::Emulate(a) => cli::emulate::run(&a),
        Command::Review(a) => cli::review::run(&a),
        Command::Twin(a) => cli::twin::run(&a),
        Command::Calibrate(a) => cli::calibrate::run(&a),
        Command::Profile(c) => cli::profile::run(&c),
        Command::Bench(c) => cli::bench::run(&c),
    };
    let signal = stimloop::hw::shutdown::termination_signal();
    match result {
        Ok(()) if signal.is_none() => std::process::ExitCode::SUCCESS,
        Ok(()) => signal_exit(signal),
        Err(e) => {
            eprintln!("error: {e:#}");
            signal_exit(signal)
        }
    }
}

/// 128 + the signal that ended the program (as shells report it), or 1.
fn signal_exit(signal: Option<i32>) -> std::process::ExitCode {
    signal.map_or(std::process::ExitCode::FAILURE, |sig| {
        std::process::ExitCode::from(stimloop::hw::shutdown::exit_code(sig))
    })
}
