//! `stimloop gui` (also `stimloop` alone): the clinician's desktop app.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use stimloop::ui::{AppPaths, screenshots};

#[derive(Args, Debug)]
pub struct GuiArgs {
    /// Folder of patient profiles (*.toml); recordings and trained policies are kept beside it.
    #[arg(long, default_value = "profiles")]
    pub profiles: PathBuf,
    /// Folder for session recordings (default: `recordings` beside the profiles folder).
    #[arg(long)]
    pub recordings: Option<PathBuf>,
    /// Developer use: drive the app through a simulated session and review, saving
    /// `run.png` and `review.png` screenshots in this folder, then quit.
    #[arg(long, hide = true)]
    pub screenshots: Option<PathBuf>,
}

impl Default for GuiArgs {
    fn default() -> Self {
        Self {
            profiles: PathBuf::from("profiles"),
            recordings: None,
            screenshots: None,
        }
    }
}

pub fn run(args: &GuiArgs) -> anyhow::Result<()> {
    let mut paths = AppPaths::beside(args.profiles.clone());
    if let Some(r) = &args.recordings {
        paths.recordings = r.clone();
    }
    if !paths.profiles.is_dir() {
        anyhow::bail!(
            "{}: no profiles folder (run from the repository, or pass --profiles DIR)",
            paths.profiles.display()
        );
    }
    let script = args.screenshots.clone().map(screenshots::Script::new);
    stimloop::ui::run_native(paths, script)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("the app window failed")
}
