//! `stimloop bench`: throughput of the simulator, against MuJoCo's elbow or OpenSim's cycling
//! model in the same run.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use stimloop::control::rl::config::RlConfig;
use stimloop::units::CONTROL_PERIOD_S;

#[derive(clap::Subcommand, Debug)]
pub enum BenchCommand {
    /// Simulated seconds per wall second of the vertical arm or the legs on the bike, with
    /// fatigue, one thread.
    Sim(SimBenchArgs),
    /// SAC gradient steps per second and GRU training throughput.
    Learner(LearnerBenchArgs),
    /// Frozen, fine-tuned and PID sessions on the same simulated patients, paired per episode.
    Adapt(super::bench_adapt::AdaptBenchArgs),
    /// How much learning on each patient's own parameters takes off the policy's error: the
    /// ceiling for fine-tuning.
    Headroom(super::bench_headroom::HeadroomBenchArgs),
    /// Pre-training around each patient's twin against the population-pretrained policy, on
    /// the same patients.
    Personalise(super::bench_personalise::PersonaliseBenchArgs),
    /// How close the PID (and a policy) come to an oracle that plans on a copy of each
    /// simulated patient, knowing the whole trajectory: the room above the PID.
    Oracle(super::bench_oracle::OracleBenchArgs),
}

#[derive(clap::Args, Debug)]
pub struct LearnerBenchArgs {
    /// SAC gradient steps to time.
    #[arg(long, default_value_t = 500)]
    pub steps: usize,
    /// Width of the actor's and critics' two hidden layers (`train --layer-width`).
    #[arg(long, value_name = "N", default_value_t = RlConfig::default().layer_width)]
    pub layer_width: i64,
    /// Also time Stable-Baselines3's SAC at the same sizes (benches/sb3_sac.py) and print the ratio.
    #[arg(long)]
    pub compare_sb3: bool,
    /// Python with `stable-baselines3` installed (default: the tools venv of `make reference-tools`).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct SimBenchArgs {
    /// The vertical arm, or the legs on the bike (`cycling`).
    #[arg(long, value_enum, default_value = "vertical-arm")]
    pub plant: BenchPlant,
    /// Simulated seconds per repeat.
    #[arg(long, default_value_t = 600.0)]
    pub seconds: f64,
    /// Repeats; the median is reported.
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Also run MuJoCo's 6-muscle elbow (benches/mujoco_elbow.py) and report the ratio.
    #[arg(long)]
    pub compare_mujoco: bool,
    /// Also run OpenSim's cycling model (benches/opensim_cycling.py) and report the ratio.
    #[arg(long)]
    pub compare_opensim: bool,
    /// Python with `mujoco` or `opensim` installed (default: the tools venv of
    /// `make reference-tools`).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchPlant {
    VerticalArm,
    Cycling,
}

pub fn run(command: &BenchCommand) -> Result<()> {
    match command {
        BenchCommand::Sim(args) => sim(args),
        BenchCommand::Learner(args) => learner(args),
        BenchCommand::Adapt(args) => super::bench_adapt::run(args),
        BenchCommand::Headroom(args) => super::bench_headroom::run(args),
        BenchCommand::Personalise(args) => super::bench_personalise::run(args),
        BenchCommand::Oracle(args) => super::bench_oracle::run(args),
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median real-time factor of `drive` over fresh plants from `build`, after a warm-up.
fn realtime_factor<P>(
    args: &SimBenchArgs,
    build: impl Fn() -> P,
    drive: impl Fn(&mut P, usize) -> f64,
) -> f64 {
    let steps = (args.seconds / CONTROL_PERIOD_S).round() as usize;
    let simulated = steps as f64 * CONTROL_PERIOD_S;
    // Warm up (curve tables, geometry fit, caches).
    drive(&mut build(), 100);
    median(
        (0..args.repeats)
            .map(|_| {
                let mut plant = build();
                let start = Instant::now();
                std::hint::black_box(drive(&mut plant, steps));
                simulated / start.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

fn sim(args: &SimBenchArgs) -> Result<()> {
    if args.repeats == 0 || args.seconds <= 0.0 {
        bail!("--repeats and --seconds must be positive");
    }
    // Each plant has its own peer: refused before any work, not after.
    match args.plant {
        BenchPlant::VerticalArm if args.compare_opensim => {
            bail!("--compare-opensim is cycling's peer; the arm's is --compare-mujoco")
        }
        BenchPlant::Cycling if args.compare_mujoco => {
            bail!("--compare-mujoco is the arm's peer; cycling's is --compare-opensim")
        }
        BenchPlant::VerticalArm => sim_arm(args),
        BenchPlant::Cycling => sim_cycling(args),
    }
}

/// Our line: the real-time factor and what it means in substeps.
fn print_ours(what: &str, ours: f64, substep: f64, repeats: usize) {
    println!(
        "stimloop {what}: {ours:.0}x real time ({:.0} substeps/s of {} ms; median of {repeats})",
        ours / substep,
        substep * 1e3,
    );
}

fn sim_arm(args: &SimBenchArgs) -> Result<()> {
    use stimloop::bench::{drive, vertical_arm_with_fatigue};
    let ours = realtime_factor(args, vertical_arm_with_fatigue, drive);
    let substep = vertical_arm_with_fatigue().params().substep;
    print_ours("vertical arm + fatigue", ours, substep, args.repeats);
    if args.compare_mujoco {
        let mujoco = mujoco_realtime_factor(args)?;
        println!("mujoco myoelbow (6 muscles, 2 ms steps): {mujoco:.0}x real time");
        println!("ratio stimloop / mujoco: {:.1}x", ours / mujoco);
    }
    Ok(())
}

fn sim_cycling(args: &SimBenchArgs) -> Result<()> {
    use stimloop::bench::{cycling_with_fatigue, drive_cycling};
    let ours = realtime_factor(args, cycling_with_fatigue, drive_cycling);
    let substep = cycling_with_fatigue().params().substep;
    print_ours(
        "cycling (18 muscles) + fatigue",
        ours,
        substep,
        args.repeats,
    );
    if args.compare_opensim {
        let seconds = format!("{}", args.seconds.min(10.0));
        let opensim = run_peer(
            &args.python,
            "opensim_cycling.py",
            &["--seconds".into(), seconds],
        )?["realtime_factor"]
            .as_f64()
            .context("no realtime_factor in the OpenSim benchmark output")?;
        println!("opensim fes_cycling_closed (18 muscles, accuracy 1e-6): {opensim:.2}x real time");
        println!("ratio stimloop / opensim: {:.0}x", ours / opensim);
    }
    Ok(())
}

/// The tools venv's Python, or the one given.
fn peer_python(given: &Option<PathBuf>) -> PathBuf {
    given.clone().unwrap_or_else(|| {
        let cache = std::env::var_os("XDG_CACHE_HOME")
            .map(PathBuf::from)
            .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
            .unwrap_or_default();
        cache.join("stimloop/tools-venv/bin/python")
    })
}

/// Runs a peer benchmark script from benches/ and returns the JSON line it prints last.
fn run_peer(python: &Option<PathBuf>, script: &str, args: &[String]) -> Result<serde_json::Value> {
    let python = peer_python(python);
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("benches")
        .join(script);
    let output = Command::new(&python)
        .arg(&script)
        .args(args)
        .output()
        .with_context(|| {
            format!(
                "running {} (install it with `make reference-tools`)",
                python.display()
            )
        })?;
    if !output.status.success() {
        bail!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .with_context(|| format!("{} printed no JSON line", script.display()))?;
    Ok(serde_json::from_str(line)?)
}

fn mujoco_realtime_factor(args: &SimBenchArgs) -> Result<f64> {
    let seconds = format!("{}", args.seconds.min(120.0));
    run_peer(
        &args.python,
        "mujoco_elbow.py",
        &["--seconds".into(), seconds],
    )?["realtime_factor"]
        .as_f64()
        .context("no realtime_factor in the MuJoCo benchmark output")
}

fn learner(args: &LearnerBenchArgs) -> Result<()> {
    use stimloop::control::rl::replay::Replay;
    use stimloop::control::rl::sac::Sac;
    let layer_width = super::at_least_one("--layer-width", args.layer_width)?;
    stimloop::control::rl::trainer::use_one_torch_thread();
    let config = RlConfig {
        layer_width,
        ..RlConfig::default()
    };
    let observation = config.observation_size(2, 1);
    let mut sac = Sac::new(observation, 1, &config)?;
    let replay = Replay::random(100_000, observation, 1);
    for _ in 0..20 {
        sac.update(&replay.sample(config.batch_size));
    }
    let start = Instant::now();
    for _ in 0..args.steps {
        sac.update(&replay.sample(config.batch_size));
    }
    let per_s = args.steps as f64 / start.elapsed().as_secs_f64();
    println!(
        "SAC: {per_s:.0} gradient steps/s (batch {}, two hidden layers of {}, observation {observation}, 1 action; torch threads {})",
        config.batch_size,
        config.layer_width,
        tch::get_num_threads()
    );
    if args.compare_sb3 {
        let peer = run_peer(
            &args.python,
            "sb3_sac.py",
            &[
                "--steps".into(),
                args.steps.to_string(),
                "--threads".into(),
                "1".into(),
                "--observation".into(),
                observation.to_string(),
                "--width".into(),
                config.layer_width.to_string(),
            ],
        )?;
        let theirs = peer["gradient_steps_per_s"]
            .as_f64()
            .context("no gradient_steps_per_s in the SB3 benchmark output")?;
        println!("Stable-Baselines3 SAC, same sizes, 1 torch thread: {theirs:.0} gradient steps/s");
        println!("ratio stimloop / SB3: {:.2}x", per_s / theirs);
    }
    state_model_throughput()?;
    control_step_latency(config)
}

/// State-model training: series steps learnt per second (truncated BPTT minibatches of 128 chunks
/// of 60 steps, the trainer's setting), on four synthetic 1800-step series.
fn state_model_throughput() -> Result<()> {
    use stimloop::control::rl::state_model::{CHUNK_STEPS, ChunkBatch, SeriesTensors, StateModel};
    use tch::nn::OptimizerConfig;
    let opts = (tch::Kind::Float, tch::Device::Cpu);
    let steps = 1800;
    let series: Vec<SeriesTensors> = (0..4)
        .map(|_| SeriesTensors {
            inputs: tch::Tensor::randn([steps, 3], opts),
            observations: tch::Tensor::randn([steps + 1, 2], opts),
            targets: tch::Tensor::rand([steps], opts),
            tracked: tch::Tensor::rand([steps + 1], opts),
            features: stimloop::control::rl::features::Features::of(
                stimloop::units::Tracking::ElbowAngle,
            ),
            fatigue: Some(tch::Tensor::rand([steps, 1], opts)),
            residual_base: None,
            dose: tch::Tensor::rand([steps, 1], opts),
        })
        .collect();
    let vs = tch::nn::VarStore::new(tch::Device::Cpu);
    let model = StateModel::new(&vs.root(), 2, 1, 20);
    let mut opt = tch::nn::Adam::default().build(&vs, 1e-3)?;
    let batch = ChunkBatch::new(&model, &series).with_fatigue_weight(1.0);
    let updates = 20;
    let start = Instant::now();
    for _ in 0..updates {
        opt.backward_step(&batch.minibatch_loss(&model, 128));
    }
    let seconds = start.elapsed().as_secs_f64();
    let learnt = (updates as i64 * 128.min(batch.chunks()) * CHUNK_STEPS) as f64;
    println!(
        "GRU state model: {:.0} series steps/s trained ({:.1} updates/s of 128 chunks x {CHUNK_STEPS} steps, hidden 20)",
        learnt / seconds,
        f64::from(updates) / seconds
    );
    Ok(())
}

/// Real-time inference: one control step of the shipped recipe (residual PID, GRU step, actor
/// mean, what was sent, the fatigue estimate) at the benchmark's sizes, p50 and p99 over 5000
/// steps.
fn control_step_latency(config: RlConfig) -> Result<()> {
    use stimloop::closed_loop::{Controller, Target};
    use stimloop::control::rl::agent::Agent;
    use stimloop::units::Observation;
    use stimloop::units::{PidGains, Plant};
    let config = config.residual_on_arms(Plant::VerticalArm, PidGains::tuned(Plant::VerticalArm));
    let agent = Agent::new(Plant::VerticalArm, config)?;
    let mut controller = agent.controller(false);
    let mut times: Vec<f64> = (0..5200)
        .map(|k| {
            let o = Observation {
                time_s: 0.1 * f64::from(k),
                angle_rad: 1.0 + 0.5 * (0.01 * f64::from(k)).sin(),
                velocity_rad_s: 0.2,
            };
            let start = Instant::now();
            let output = controller.act(&o, &Target::hold(1.2));
            controller.delivered(&output);
            std::hint::black_box(controller.estimated_fatigue());
            start.elapsed().as_secs_f64() * 1e3
        })
        .skip(200)
        .collect();
    times.sort_by(f64::total_cmp);
    let at = |q: f64| times[((times.len() - 1) as f64 * q) as usize];
    println!(
        "control step (residual PID, GRU step, actor mean, fatigue estimate): p50 {:.3} ms, p99 \
         {:.3} ms, max {:.3} ms",
        at(0.5),
        at(0.99),
        times[times.len() - 1]
    );
    Ok(())
}
