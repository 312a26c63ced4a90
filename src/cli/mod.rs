//! Subcommands of the `stimloop` binary.
pub mod bench;
pub mod eval;
pub mod patient_choice;
pub mod sim;
pub mod train;
pub mod tune;
