//! `dmfb render`: a synthetic camera frame of the simulated chip.

use super::CmdError;
use super::args::ProfileArg;
use crate::chip::Coord;
use crate::profile::Profile;
use crate::vision::register::Registration;
use crate::vision::synth::{Conditions, DropletLook, render};
use crate::vision::{VisionError, camera_or_default};
use clap::Args;
use image::RgbImage;
use std::path::PathBuf;

/// `dmfb render`.
#[derive(Debug, Clone, Args)]
pub struct RenderArgs {
    #[command(flatten)]
    profile: ProfileArg,
    /// Droplet at ROW,COL (repeatable; dyed and clear alternate).
    #[arg(long = "droplet")]
    droplets: Vec<Coord>,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Seed of light, glare and noise.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    seed: u64,
    /// Even light, no glare.
    #[arg(long)]
    plain: bool,
}

/// Renders a synthetic frame of `profile`'s chip with droplets (dyed first, then alternating).
pub fn render_frame(profile: &Profile, droplets: &[Coord], seed: u64, plain: bool) -> Result<RgbImage, VisionError> {
    let cam = camera_or_default(profile);
    let reg = Registration::from_corners(cam.corners, profile.grid.rows, profile.grid.cols)?;
    let looks: Vec<(Coord, DropletLook)> = droplets
        .iter()
        .enumerate()
        .map(|(k, c)| {
            (
                *c,
                if k % 2 == 0 {
                    DropletLook::Dyed
                } else {
                    DropletLook::Clear
                },
            )
        })
        .collect();
    let cond = if plain {
        Conditions {
            noise: 3.0,
            seed,
            ..Conditions::default()
        }
    } else {
        use rand::SeedableRng;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        Conditions::random(&mut rng, cam.resolution[0], cam.resolution[1])
    };
    Ok(render(&reg, cam.resolution, &looks, &cond))
}

/// Runs `dmfb render`.
pub fn run(args: RenderArgs) -> Result<(), CmdError> {
    let profile = args.profile.load()?;
    let grid = profile.grid();
    if let Some(c) = args.droplets.iter().find(|c| !grid.is_electrode(**c)) {
        return Err(CmdError::NotAnElectrode {
            flag: "--droplet",
            at: *c,
            chip: profile.name.clone(),
        });
    }
    let img = render_frame(&profile, &args.droplets, args.seed, args.plain)?;
    img.save(&args.out).map_err(CmdError::image(&args.out))?;
    println!(
        "{}: {}x{} frame, {} droplets",
        args.out.display(),
        img.width(),
        img.height(),
        args.droplets.len()
    );
    Ok(())
}
