//! Opening the RehaStim 1 and the elbow sensor as a session's rig.

use std::path::Path;

use crate::hw::rehastim::{RehaStim, Timeouts};
use crate::hw::rig::HardwareRig;
use crate::hw::sensor_port::SensorPort;
use crate::profile::Profile;

use crate::closed_loop::rig::Rig;

#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("stimulator {path}: {why}")]
    Stimulator { path: String, why: String },
    #[error("sensor {path}: {why}")]
    Sensor { path: String, why: String },
    #[error("profile: {0}")]
    Profile(String),
}

/// Opens both ports (115200 8N2 RTS/CTS for the stimulator) and checks that the profile's
/// outputs and frequency make a valid Channel List Mode; nothing is stimulated yet.
pub fn open_rig(
    profile: &Profile,
    stimulator: &Path,
    sensor: &Path,
) -> Result<Box<dyn Rig>, OpenError> {
    let stim_path = stimulator.display().to_string();
    let sensor_path = sensor.display().to_string();
    let stim =
        RehaStim::open(&stim_path, Timeouts::default()).map_err(|e| OpenError::Stimulator {
            path: stim_path.clone(),
            why: e.to_string(),
        })?;
    let sensor = SensorPort::open(&sensor_path).map_err(|e| OpenError::Sensor {
        path: sensor_path,
        why: e.to_string(),
    })?;
    let rig =
        HardwareRig::new(profile, stim, sensor).map_err(|e| OpenError::Profile(e.to_string()))?;
    Ok(Box::new(rig))
}
