//! `stimloop tune-pid`: grid search of PID gains on random-target episodes of sampled patients,
//! stimulated continuously or, with `--profile`, through the profile's table, cap and rise limit
//! (the PID told what the gate sent, as in a session).

use anyhow::Result;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use stimloop::closed_loop::episode::simulated_episode;
use stimloop::control::pid::Pid;
use stimloop::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use stimloop::profile::Profile;
use stimloop::task::builtin::TaskName;
use stimloop::units::PidGains;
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
    /// Tune through this profile's levels and limits (its plant is the one tuned); prints the
    /// `[controller.pid]` table to put in it.
    #[arg(long, value_name = "FILE.toml")]
    pub profile: Option<std::path::PathBuf>,
}

// Roughly log-spaced around the gains that work.
const KP: [f64; 8] = [0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0, 1.5];
const KI: [f64; 8] = [0.1, 0.2, 0.4, 0.8, 1.2, 1.6, 2.4, 3.2];
const KD: [f64; 6] = [0.0, 0.04, 0.07, 0.1, 0.15, 0.22];

/// Mean RMSE (deg) and mean overshoot count of `gains` over the episodes, through `delivery`'s
/// gate (continuous without one).
fn score(
    plant: Plant,
    delivery: Option<&Profile>,
    gains: PidGains,
    episodes: u64,
    seed: u64,
) -> Result<(f64, f64)> {
    let mut rmse = 0.0;
    let mut overshoots = 0.0;
    for i in 0..episodes {
        let mut rng = ChaCha8Rng::seed_from_u64(seed + i);
        let params = PatientParams::sample(&mut rng);
        let trajectory = TaskName::Random.trajectory(plant, &mut rng);
        let patient = SimulatedPatient::new(plant, params, rest_angle(plant), true);
        let mut pid = Pid::new(gains, plant.channels().len());
        let m = simulated_episode(patient, delivery, &mut pid, &trajectory)?.metrics();
        rmse += m.rmse_deg;
        overshoots += m.overshoot_count as f64;
    }
    Ok((rmse / episodes as f64, overshoots / episodes as f64))
}

pub fn run(args: &TuneArgs) -> Result<()> {
    let profile = args
        .profile
        .as_ref()
        .map(|p| Profile::load(p))
        .transpose()?;
    if let Some(p) = profile.as_ref().filter(|p| p.plant != args.plant) {
        anyhow::bail!(
            "profile {} is for the {}, not the {}",
            p.id,
            p.plant,
            args.plant
        );
    }
    let delivery = profile.as_ref();
    let mut results = Vec::new();
    for kp in KP {
        for ki in KI {
            for kd in KD {
                let gains = PidGains { kp, ki, kd };
                let (rmse, overshoots) =
                    score(args.plant, delivery, gains, args.episodes, args.seed)?;
                tracing::debug!(?gains, rmse, overshoots, "candidate");
                results.push((rmse, overshoots, gains));
            }
        }
    }
    results.sort_by(|a, b| a.0.total_cmp(&b.0));
    println!(
        "PID gains on the {} {} ranked by mean RMSE over {} random-target episodes (seeds {}..{}):",
        args.plant,
        delivery.map_or("with continuous stimulation".to_owned(), |p| format!(
            "through profile {}",
            p.id
        )),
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
    let (rmse, overshoots) = score(args.plant, delivery, current, args.episodes, args.seed)?;
    println!(
        "gains tuned on continuous stimulation, kp {} ki {} kd {}: RMSE {rmse:.3} deg, \
         {overshoots:.1} overshoots",
        current.kp, current.ki, current.kd
    );
    if let Some(own) = profile.as_ref().and_then(|p| p.controller.pid) {
        let (rmse, overshoots) = score(args.plant, delivery, own, args.episodes, args.seed)?;
        println!(
            "the profile's gains, kp {} ki {} kd {}: RMSE {rmse:.3} deg, {overshoots:.1} overshoots",
            own.kp, own.ki, own.kd
        );
    }
    if let (Some(_), Some((_, _, best))) = (&profile, results.first()) {
        println!(
            "for the profile:\n[controller.pid]\nkp = {}\nki = {}\nkd = {}",
            best.kp, best.ki, best.kd
        );
    }
    Ok(())
}
