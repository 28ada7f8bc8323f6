//! The store flags (`--store`, `--no-store`, `--chip`, `--keep-wear`, `--new-chip`) and opening a
//! chip's session in the store for a command's engine.

use super::CmdError;
use crate::store::{ProfileChange, StoreChoice, default_path};
use clap::Args;
use std::path::{Path, PathBuf};

/// The store flags.
#[derive(Debug, Clone, Default, Args)]
pub struct StoreArgs {
    /// The bench store, a SQLite file that keeps each chip's wear and every run (the console's
    /// default: dmfb/bench.sqlite in the user's data directory).
    #[arg(long, conflicts_with = "no_store")]
    pub store: Option<PathBuf>,
    /// Keep nothing: the chip starts unworn and the run is not recorded.
    #[arg(long)]
    pub no_store: bool,
    /// The chip's id in the store (default: the profile's serial, else BACKEND:PROFILE-NAME).
    #[arg(long, value_parser = chip_id)]
    pub chip: Option<String>,
    /// The chip's profile changed since the store saw it: keep its wear anyway.
    #[arg(long, conflicts_with = "new_chip")]
    pub keep_wear: bool,
    /// A new chip under the same id: retire the old record (its runs stay listed) and start unworn.
    #[arg(long)]
    pub new_chip: bool,
}

/// Why a `--chip` value is not an id.
#[derive(Debug, thiserror::Error)]
#[error("a chip id is 1 to 64 characters without spaces or control characters")]
pub struct ChipIdError;

/// `--chip`: 1 to 64 characters, no spaces, no control characters (as a profile's serial).
fn chip_id(s: &str) -> Result<String, ChipIdError> {
    let ok = (1..=64).contains(&s.chars().count()) && !s.chars().any(|c| c.is_control() || c.is_whitespace());
    ok.then(|| s.to_string()).ok_or(ChipIdError)
}

impl StoreArgs {
    /// The store to use: `--store`, else the default path when `default_on`, else none.
    pub fn path(&self, default_on: bool) -> Option<PathBuf> {
        if self.no_store {
            return None;
        }
        self.store.clone().or_else(|| default_on.then(default_path))
    }

    /// What the flags choose, with the default store when `default_on`; none for `--no-store`.
    /// A store that is one of the command's `inputs` (flag, path) is refused: SQLite would
    /// write its journal over it.
    pub fn choice(&self, default_on: bool, inputs: &[(&str, &Path)]) -> Result<Option<StoreChoice>, CmdError> {
        let Some(path) = self.path(default_on) else {
            return Ok(None);
        };
        // The default store's folder is made on first use; one the user names must exist.
        if let Some(dir) = self.store.as_deref().and_then(Path::parent)
            && !dir.as_os_str().is_empty()
            && !dir.is_dir()
        {
            return Err(crate::files::FileError::Unwritable {
                flag: "--store".into(),
                path,
                reason: format!("directory {} does not exist", dir.display()),
            }
            .into());
        }
        if let Some((flag, input)) = inputs.iter().find(|(_, i)| crate::files::same_file(&path, i)) {
            return Err(crate::files::FileError::SameFile {
                out_flag: "--store".into(),
                out: path,
                in_flag: (*flag).into(),
                input: input.to_path_buf(),
            }
            .into());
        }
        Ok(Some(StoreChoice {
            path,
            chip: self.chip.clone(),
            on_change: self.on_change(),
        }))
    }

    fn on_change(&self) -> ProfileChange {
        match (self.keep_wear, self.new_chip) {
            (true, _) => ProfileChange::KeepWear,
            (_, true) => ProfileChange::NewChip,
            _ => ProfileChange::Refuse,
        }
    }
}
