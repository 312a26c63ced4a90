//! `--patient FILE | --seed N`: which simulated patient a command runs on.

use std::path::PathBuf;

use anyhow::Result;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use stimloop::model::patient::PatientSpec;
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
}

impl PatientChoice {
    /// The random stream of a run: the patient is drawn from it first, then random targets.
    pub fn rng(&self) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(self.seed)
    }

    /// The patient of `plant`, drawn from `rng` (which is drawn from either way, so the random
    /// targets after it are the same with a file).
    pub fn spec(&self, plant: Plant, rng: &mut ChaCha8Rng) -> Result<PatientSpec> {
        let sampled = PatientSpec::sample(plant, rng);
        Ok(match &self.patient {
            Some(path) => PatientSpec::load(plant, path)?,
            None => sampled,
        })
    }
}
