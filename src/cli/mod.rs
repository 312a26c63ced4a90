//! Subcommands of the `stimloop` binary.
pub mod bench;
pub mod bench_adapt;
pub mod bench_headroom;
pub mod bench_oracle;
pub mod bench_personalise;
pub mod calibrate;
pub mod curves;
pub mod emulate;
pub mod eval;
pub mod gui;
pub mod patient_choice;
pub mod probe;
pub mod profile;
pub mod review;
pub mod session;
pub mod sim;
pub mod train;
pub mod tune;
pub mod twin;

use anyhow::Result;
use stimloop::profile::Profile;
use stimloop::units::Plant;

/// The `--profile` a simulated run stimulates through, if one was given; one for another plant
/// is refused by name.
pub fn delivery_profile(
    path: Option<&std::path::PathBuf>,
    plant: Plant,
) -> Result<Option<Profile>> {
    let Some(path) = path else {
        return Ok(None);
    };
    let profile = Profile::load(path)?;
    if profile.plant != plant {
        anyhow::bail!(
            "profile {} is for the {}, not the {plant}",
            profile.id,
            profile.plant
        );
    }
    Ok(Some(profile))
}

/// A count flag's value, refused with the flag's name when it is below 1.
pub fn at_least_one(flag: &str, n: i64) -> Result<i64> {
    anyhow::ensure!(n >= 1, "{flag} must be 1 or more, not {n}");
    Ok(n)
}
