//! `stimloop tune-pid`: grid search of PID gains on random-target episodes of sampled patients.

use anyhow::Result;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use stimloop::closed_loop::episode::simulated_episode;
use stimloop::control::pid::{Pid, PidGains};
use stimloop::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use stimloop::task::builtin::TaskName;
use stimloop::units::Plant;

#[derive(clap::Args, Debug)]
pub struct TuneArgs {
    /// Which arm to tune for.
    #[arg(long, value_enum)]
    pub plant: Plant,
    /// Random-target episodes (3 min, sampled patients) per candidate.
    #[arg(long, default_value_t = 6)]
    pub episodes: u64,
    /// Seed of the first episode; episode i uses seed + i.
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
}

// Roughly log-spaced around the gains that work.
const KP: [f64; 8] = [0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0, 1.5];
const KI: [f64; 8] = [0.1, 0.2, 0.4, 0.8, 1.2, 1.6, 2.4, 3.2];
const KD: [f64; 6] = [0.0, 0.04, 0.07, 0.1, 0.15, 0.22];

/// Mean RMSE (deg) and mean overshoot count of `gains` over the episodes.
fn score(plant: Plant, gains: PidGains, episodes: u64, seed: u64) -> Result<(f64, f64)> {
    let mut rmse = 0.0;
    let mut overshoots = 0.0;
    for i in 0..episodes {
        let mut rng = ChaCha8Rng::seed_from_u64(seed + i);
        let params = PatientParams::sample(&mut rng);
        let trajectory = TaskName::Random.trajectory(plant, &mut rng);
        let patient = SimulatedPatient::new(plant, params, rest_angle(plant), true);
        let mut pid = Pid::new(gains, plant.channels().len());
        let m = simulated_episode(patient, None, &mut pid, &trajectory)?.metrics();
        rmse += m.rmse_deg;
        overshoots += m.overshoot_count as f64;
    }
    Ok((rmse / episodes as f64, overshoots / episodes as f64))
}

pub fn run(args: &TuneArgs) -> Result<()> {
    let mut results = Vec::new();
    for kp in KP {
        for ki in KI {
            for kd in KD {
                let gains = PidGains { kp, ki, kd };
                let (rmse, overshoots) = score(args.plant, gains, args.episodes, args.seed)?;
                tracing::debug!(?gains, rmse, overshoots, "candidate");
                results.push((rmse, overshoots, gains));
            }
        }
    }
    results.sort_by(|a, b| a.0.total_cmp(&b.0));
    println!(
        "PID gains on the {} ranked by mean RMSE over {} random-target episodes (seeds {}..{}):",
        args.plant,
        args.episodes,
        args.seed,
        args.seed + args.episodes
    );
    println!("      kp      ki      kd   RMSE deg  overshoots");
    for (rmse, overshoots, g) in results.iter().take(10) {
        println!(
            "  {:6.2}  {:6.2}  {:6.2}   {rmse:8.3}  {overshoots:10.1}",
            g.kp, g.ki, g.kd
        );
    }
    let current = PidGains::tuned(args.plant);
    let (rmse, overshoots) = score(args.plant, current, args.episodes, args.seed)?;
    println!(
        "shipped gains kp {} ki {} kd {}: RMSE {rmse:.3} deg, {overshoots:.1} overshoots",
        current.kp, current.ki, current.kd
    );
    Ok(())
}
