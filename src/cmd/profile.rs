//! `dmfb profile check`: validate a profile.

use super::CmdError;
use crate::profile::Profile;
use clap::Subcommand;
use std::path::PathBuf;

/// `dmfb profile …`.
#[derive(Debug, Clone, Subcommand)]
pub enum ProfileAction {
    /// Validate a profile: exit 0, or print what is wrong and where and exit 2.
    Check {
        /// The profile file.
        path: PathBuf,
    },
}

/// Runs `dmfb profile ACTION`.
pub fn run(action: ProfileAction) -> Result<(), CmdError> {
    let ProfileAction::Check { path } = action;
    let p = Profile::load(&path)?;
    println!(
        "{}: ok ({}x{} electrodes, {} reservoirs, {} modules)",
        path.display(),
        p.grid.rows,
        p.grid.cols,
        p.reservoirs.len(),
        p.modules.len()
    );
    Ok(())
}
