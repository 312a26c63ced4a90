//! Hardware side of the loop: the pure RehaStim 1 wire codec (drivers and emulators build on it).
pub mod sciencemode;
