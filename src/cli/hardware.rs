//! Opening the hardware rig for `stimloop session`, and stopping on signals.

use std::path::Path;

use anyhow::{Result, bail};
use stimloop::profile::Profile;
use stimloop::safety::EmergencyStop;
use stimloop::session::rig::Rig;

pub fn open_rig(_profile: &Profile, stimulator: &Path, _sensor: &Path) -> Result<Box<dyn Rig>> {
    bail!(
        "{}: the RehaStim driver is being merged; use --simulate for now",
        stimulator.display()
    )
}

pub fn stop_on_signals(_estop: EmergencyStop) -> Result<()> {
    Ok(())
}
