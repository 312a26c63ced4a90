//! Hardware side of the loop: the pure RehaStim 1 wire codec and the elbow sensor's protocol
//! (drivers and emulators build on them).
pub mod emulator;
pub mod imu;
pub mod sciencemode;
