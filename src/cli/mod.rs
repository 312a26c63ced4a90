//! Subcommands of the `stimloop` binary.
pub mod bench;
pub mod bench_adapt;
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
