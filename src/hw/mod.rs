//! Hardware side of the loop: the pure RehaStim 1 wire codec and the elbow sensor's protocol,
//! the serial driver and the sensor's port reader built on them, the rig that puts both behind
//! the session's `Rig` trait, and the process-wide Stop on every way out.
pub mod emulator;
pub mod imu;
pub mod rehastim;
pub mod rig;
pub mod sciencemode;
pub mod sensor_port;
pub mod shutdown;

#[cfg(test)]
pub(crate) mod pty_device;
