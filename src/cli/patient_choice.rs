//! `--patient FILE | --seed N [--population P]`: which simulated patient a command runs on.

use std::path::PathBuf;

use anyhow::{Result, bail};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use stimloop::model::patient::PatientSpec;
use stimloop::model::population::Population;
use stimloop::units::Plant;

#[derive(clap::Args, Debug, Clone)]
pub struct PatientChoice {
    /// Simulated patient file (TOML: initial fatigue, fatigue rates, strength, recruitment per
    /// muscle group; a cyclist's per stimulated muscle). Overrides --seed for the patient.
    #[arg(long, value_name = "FILE.toml")]
    pub patient: Option<PathBuf>,
    /// Seed for the sampled patient and the random task.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Where the sampled patient comes from: `training` (the population training draws from)
    /// or `clinic` (arms: recruitment curves, strengths and fatigue beyond it, as `bench adapt`
    /// draws them; its sensor noise is not simulated here).
    #[arg(long, default_value_t = Population::Training, value_name = "training|clinic")]
    pub population: Population,
}

impl PatientChoice {
    /// The random stream of a run: the patient is drawn from it first, then random targets.
    pub fn rng(&self) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(self.seed)
    }

    /// The patient of `plant`, drawn from `rng` (which is drawn from either way, so the random
    /// targets after it are the same with a file).
    pub fn spec(&self, plant: Plant, rng: &mut ChaCha8Rng) -> Result<PatientSpec> {
        let sampled = match (self.population, plant) {
            (Population::Training, _) => PatientSpec::sample(plant, rng),
            (Population::Clinic, Plant::Cycling) => {
                bail!("--population clinic: the clinic population is of arms (the bike has none)")
            }
            (Population::Clinic, _) => Population::Clinic.sample(rng).params.into(),
        };
        Ok(match &self.patient {
            Some(path) => PatientSpec::load(plant, path)?,
            None => sampled,
        })
    }
}
