//! `dmfb profile check`: validate a profile; `dmfb profile import`: a chip file of another tool
//! (PurpleDrop, BioViz) as a profile, with what could not be mapped said.

use super::CmdError;
use crate::profile::Profile;
use crate::profile::import::{Format, import};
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
    /// Make a profile from another tool's chip file; what cannot be mapped is listed.
    Import {
        /// The chip file.
        file: PathBuf,
        /// Its format.
        #[arg(long = "from", value_enum)]
        from: Format,
        /// Where to write the profile (TOML).
        #[arg(long)]
        out: PathBuf,
        /// The chip's name (default: the file's stem).
        #[arg(long)]
        name: Option<String>,
        /// The camera's resolution, WxH, for corners from registration control points.
        #[arg(long, value_parser = parse_resolution)]
        resolution: Option<[u32; 2]>,
        /// Replace --out if it exists.
        #[arg(long)]
        force: bool,
    },
}

/// A `--resolution` that is not `WxH` with sides from 16 to 8192.
#[derive(Debug, Clone, Copy, thiserror::Error)]
#[error("expected WxH with whole numbers from 16 to 8192, e.g. 640x480")]
pub struct ResolutionError;

fn parse_resolution(s: &str) -> Result<[u32; 2], ResolutionError> {
    let (w, h) = s.split_once(['x', 'X']).ok_or(ResolutionError)?;
    let n = |v: &str| v.trim().parse::<u32>().ok().filter(|n| (16..=8192).contains(n));
    match (n(w), n(h)) {
        (Some(w), Some(h)) => Ok([w, h]),
        _ => Err(ResolutionError),
    }
}

/// Runs `dmfb profile ACTION`.
pub fn run(action: ProfileAction) -> Result<(), CmdError> {
    let path = match action {
        ProfileAction::Check { path } => path,
        ProfileAction::Import {
            file,
            from,
            out,
            name,
            resolution,
            force,
        } => return run_import(&file, from, &out, name, resolution, force),
    };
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

fn run_import(
    file: &std::path::Path,
    from: Format,
    out: &std::path::Path,
    name: Option<String>,
    resolution: Option<[u32; 2]>,
    force: bool,
) -> Result<(), CmdError> {
    let output = crate::files::Output::new("--out", out, &[("FILE", file)])?;
    if out.exists() && !force {
        return Err(CmdError::BadArg {
            flag: "--out",
            value: out.display().to_string(),
            reason: "exists; give --force to replace it".into(),
        });
    }
    let stem = file
        .file_stem()
        .map_or("imported".into(), |s| s.to_string_lossy().to_string());
    let imported = import(file, from, &name.unwrap_or(stem), resolution)?;
    let mut text = format!(
        "# Imported by `dmfb profile import --from {}` from {}.\n",
        from.name(),
        file.display()
    );
    for note in &imported.notes {
        text.push_str(&format!("# note: {note}\n"));
    }
    text.push_str(&toml::to_string(&imported.profile).map_err(|e| CmdError::Write {
        path: out.to_path_buf(),
        reason: e.to_string(),
    })?);
    output.write_bytes(text.as_bytes())?;
    for note in &imported.notes {
        eprintln!("note: {note}");
    }
    let p = &imported.profile;
    println!(
        "{}: {}x{} electrodes ({} missing), {} reservoirs, {} modules{}{}",
        out.display(),
        p.grid.rows,
        p.grid.cols,
        p.grid.missing.len(),
        p.reservoirs.len(),
        p.modules.len(),
        if p.wiring.is_some() { ", wiring" } else { "" },
        if p.camera.is_some() { ", camera corners" } else { "" }
    );
    Ok(())
}
