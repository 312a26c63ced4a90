//! `stimloop tune-pid`: search of PID gains and lead on random-target episodes of sampled patients,
//! stimulated continuously or, with `--profile`, through the profile's table, cap and rise limit
//! (the PID told what the gate sent, as in a session).

use std::collections::BTreeMap;

use anyhow::Result;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use stimloop::closed_loop::episode::simulated_episode;
use stimloop::control::baseline;
use stimloop::model::patient::{PatientSpec, rest_angle};
use stimloop::profile::Profile;
use stimloop::task::builtin::TaskName;
use stimloop::units::{PidGains, Plant, Tracking};

#[derive(clap::Args, Debug)]
pub struct TuneArgs {
    /// Which plant to tune for (cycling: the PID with de Sousa's pattern).
    #[arg(long, value_enum)]
    pub plant: Plant,
    /// Random-target episodes (3 min, sampled patients) per candidate.
    #[arg(long, default_value_t = 6)]
    pub episodes: u64,
    /// Length of each episode, s: its first seconds (10..=180; a quick search).
    #[arg(long, default_value_t = 180.0, value_parser = episode_s)]
    pub episode_s: f64,
    /// Seed of the first episode; episode i uses seed + i.
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Tune through this profile's levels and limits (its plant is the one tuned); prints the
    /// `[controller.pid]` table to put in it.
    #[arg(long, value_name = "FILE.toml")]
    pub profile: Option<std::path::PathBuf>,
}

fn episode_s(text: &str) -> Result<f64, String> {
    let s: f64 = text.parse().map_err(|e| format!("{e}"))?;
    if (10.0..=180.0).contains(&s) {
        Ok(s)
    } else {
        Err(format!("must be within 10..180 s, got {s}"))
    }
}

/// The gains searched, roughly log-spaced around the gains that work.
struct Grid {
    kp: &'static [f64],
    ki: &'static [f64],
    kd: &'static [f64],
}

/// The arm's: stimulation per rad of elbow error.
const ARM: Grid = Grid {
    kp: &[0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0, 1.5],
    ki: &[0.1, 0.2, 0.4, 0.8, 1.2, 1.6, 2.4, 3.2],
    kd: &[0.0, 0.04, 0.07, 0.1, 0.15, 0.22],
};

/// Cycling's: stimulation per rad/s of cadence error (1 rpm is 0.105 rad/s), the derivative per
/// rad/s^2 of crank acceleration.
const CYCLING: Grid = Grid {
    kp: &[0.1, 0.2, 0.35, 0.5, 0.7, 1.0, 1.5, 2.2, 3.0, 4.5, 6.5],
    ki: &[0.003, 0.01, 0.03, 0.1, 0.3],
    kd: &[0.0, 0.01, 0.03, 0.1],
};

/// Leads, s, up to the preview's reach (0.6 s, `controller.pid.lead_s`).
const LEAD_S: [f64; 6] = [0.0, 0.1, 0.2, 0.3, 0.45, 0.6];
/// Most rounds of "the lead, then the gains around the best" after the grid at lead 0.
const ROUNDS: usize = 10;

/// A candidate as indexes into the grids: kp, ki, kd, lead.
type Candidate = [usize; 4];

impl Grid {
    fn of(plant: Plant) -> &'static Grid {
        match plant.tracking() {
            Tracking::ElbowAngle => &ARM,
            Tracking::Cadence => &CYCLING,
        }
    }

    fn gains(&self, [p, i, d, l]: Candidate) -> PidGains {
        PidGains {
            kp: self.kp[p],
            ki: self.ki[i],
            kd: self.kd[d],
            lead_s: LEAD_S[l],
        }
    }
}

/// The scored candidates of one search, each run once however often the search comes back to it.
struct Search<'a> {
    plant: Plant,
    grid: &'static Grid,
    delivery: Option<&'a Profile>,
    episodes: Episodes,
    scored: BTreeMap<Candidate, (f64, f64)>,
}

impl Search<'_> {
    fn try_candidate(&mut self, candidate: Candidate) -> Result<()> {
        if !self.scored.contains_key(&candidate) {
            let gains = self.grid.gains(candidate);
            let (rmse, overshoots) = score(self.plant, self.delivery, gains, &self.episodes)?;
            tracing::debug!(?gains, rmse, overshoots, "candidate");
            self.scored.insert(candidate, (rmse, overshoots));
        }
        Ok(())
    }

    /// The lowest mean RMSE so far (the first scored of equals).
    fn best(&self) -> Option<Candidate> {
        let by_rmse =
            |a: &(&Candidate, &(f64, f64)), b: &(&Candidate, &(f64, f64))| a.1.0.total_cmp(&b.1.0);
        self.scored.iter().min_by(by_rmse).map(|(c, _)| *c)
    }

    /// A coordinate search, as the full grid with the lead would take six times as long: every
    /// kp, ki, kd at lead 0 (the PID blind to the preview), then in turn every lead at the best
    /// gains and the gains one grid step around the best (each of kp, ki, kd down, same or up)
    /// at the best lead, until the best stays or after [`ROUNDS`] rounds.
    fn run(&mut self) -> Result<()> {
        let grid = self.grid;
        for p in 0..grid.kp.len() {
            for i in 0..grid.ki.len() {
                for d in 0..grid.kd.len() {
                    self.try_candidate([p, i, d, 0])?;
                }
            }
        }
        for round in 1..=ROUNDS {
            let Some(start) = self.best() else { break };
            tracing::debug!(round, best = ?grid.gains(start), "round");
            for l in 0..LEAD_S.len() {
                self.try_candidate([start[0], start[1], start[2], l])?;
            }
            let Some([p, i, d, l]) = self.best() else {
                break;
            };
            let near = |at: usize, len: usize| {
                (-1..=1).filter_map(move |step| at.checked_add_signed(step).filter(|n| *n < len))
            };
            for p in near(p, grid.kp.len()) {
                for i in near(i, grid.ki.len()) {
                    for d in near(d, grid.kd.len()) {
                        self.try_candidate([p, i, d, l])?;
                    }
                }
            }
            if self.best() == Some(start) {
                break;
            }
        }
        Ok(())
    }
}

/// Mean RMSE (deg, or rpm for cycling) and mean overshoot count of `gains` over the episodes,
/// through `delivery`'s gate (continuous without one).
fn score(
    plant: Plant,
    delivery: Option<&Profile>,
    gains: PidGains,
    episodes: &Episodes,
) -> Result<(f64, f64)> {
    let mut rmse = 0.0;
    let mut overshoots = 0.0;
    for i in 0..episodes.count {
        let mut rng = ChaCha8Rng::seed_from_u64(episodes.seed + i);
        let params = PatientSpec::sample(plant, &mut rng);
        let trajectory = TaskName::Random
            .trajectory(plant, &mut rng)
            .first(episodes.seconds);
        let patient = params
            .simulate(plant, rest_angle(plant), true)
            .map_err(anyhow::Error::msg)?;
        let mut pid = baseline(plant, gains);
        let m = simulated_episode(patient, delivery, pid.as_mut(), &trajectory)?.metrics();
        rmse += m.rmse_deg;
        overshoots += m.overshoot_count as f64;
    }
    let n = episodes.count as f64;
    Ok((rmse / n, overshoots / n))
}

/// The episodes every candidate is scored on: `count` random-target episodes of sampled
/// patients, seeds `seed..seed + count`, each its first `seconds`.
struct Episodes {
    count: u64,
    seed: u64,
    seconds: f64,
}

/// `kp 0.6 ki 2.4 kd 0.07 lead 0.1 s`.
fn shown(g: PidGains) -> String {
    format!("kp {} ki {} kd {} lead {} s", g.kp, g.ki, g.kd, g.lead_s)
}

pub fn run(args: &TuneArgs) -> Result<()> {
    let profile = super::delivery_profile(args.profile.as_ref(), args.plant)?;
    let delivery = profile.as_ref();
    let mut search = Search {
        plant: args.plant,
        grid: Grid::of(args.plant),
        delivery,
        episodes: Episodes {
            count: args.episodes,
            seed: args.seed,
            seconds: args.episode_s,
        },
        scored: BTreeMap::new(),
    };
    search.run()?;
    let mut results: Vec<(f64, f64, PidGains)> = search
        .scored
        .iter()
        .map(|(c, (rmse, overshoots))| (*rmse, *overshoots, search.grid.gains(*c)))
        .collect();
    results.sort_by(|a, b| a.0.total_cmp(&b.0));
    println!(
        "PID gains on the {} {} ranked by mean RMSE over {} random-target episodes of {} s \
         (seeds {}..{}), {} candidates (every kp, ki, kd at lead 0, then the lead and the gains \
         around the best):",
        args.plant,
        delivery.map_or("with continuous stimulation".to_owned(), |p| format!(
            "through profile {}",
            p.id
        )),
        args.episodes,
        args.episode_s,
        args.seed,
        args.seed + args.episodes,
        results.len()
    );
    let unit = args.plant.tracking().unit();
    println!("      kp      ki      kd  lead s   RMSE {unit}  overshoots");
    for (rmse, overshoots, g) in results.iter().take(10) {
        println!(
            "  {:6.2}  {:6.2}  {:6.2}  {:6.2}   {rmse:8.3}  {overshoots:10.1}",
            g.kp, g.ki, g.kd, g.lead_s
        );
    }
    let current = PidGains::tuned(args.plant);
    let (rmse, overshoots) = score(args.plant, delivery, current, &search.episodes)?;
    println!(
        "gains tuned on continuous stimulation, {}: RMSE {rmse:.3} {unit}, {overshoots:.1} overshoots",
        shown(current)
    );
    if let Some(own) = profile.as_ref().and_then(|p| p.controller.pid) {
        let (rmse, overshoots) = score(args.plant, delivery, own, &search.episodes)?;
        println!(
            "the profile's gains, {}: RMSE {rmse:.3} {unit}, {overshoots:.1} overshoots",
            shown(own)
        );
    }
    // `{:?}` writes 0 as 0.0: a TOML float, as the profile holds it.
    if let (Some(_), Some((_, _, best))) = (&profile, results.first()) {
        println!(
            "for the profile:\n[controller.pid]\nkp = {:?}\nki = {:?}\nkd = {:?}\nlead_s = {:?}",
            best.kp, best.ki, best.kd, best.lead_s
        );
    }
    Ok(())
}
