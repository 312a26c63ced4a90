//! `stimloop profile history FILE`: a profile's audit trail, newest version first.

use std::path::PathBuf;

use anyhow::Result;
use stimloop::profile::history::{self, History};

#[derive(clap::Subcommand, Debug)]
pub enum ProfileCommand {
    /// Every saved version of a profile (`ID.history.jsonl` beside it), newest first: time,
    /// reason and what changed.
    History {
        /// The profile, e.g. profiles/demo.toml.
        #[arg(value_name = "FILE.toml")]
        file: PathBuf,
    },
}

pub fn run(command: &ProfileCommand) -> Result<()> {
    let ProfileCommand::History { file } = command;
    let trail = History::load(file)?;
    if trail.versions.is_empty() {
        println!(
            "{}: no history yet ({} is written at the first save in the app)",
            file.display(),
            history::path_of(file).display()
        );
        return Ok(());
    }
    for v in trail.versions.iter().rev() {
        println!("version {}  {}", v.version, v.time_shown());
        if let Some(reason) = &v.reason {
            println!("  reason: {reason}");
        }
        for change in &v.changes {
            println!("  {change}");
        }
    }
    Ok(())
}
