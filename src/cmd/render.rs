//! `dmfb render`: a synthetic camera frame of the simulated chip.

use super::CmdError;
use super::args::ProfileArg;
use crate::chip::Coord;
use crate::profile::Profile;
use crate::vision::register::Registration;
use crate::vision::synth::{BoardLook, Conditions, DropletLook, Scene, SceneDroplet, render_scene};
use crate::vision::{VisionError, camera_or_default};
use clap::Args;
use image::RgbImage;
use std::path::PathBuf;

/// `dmfb render`.
#[derive(Debug, Clone, Args)]
pub struct RenderArgs {
    #[command(flatten)]
    profile: ProfileArg,
    /// Droplet at ROW,COL (repeatable; dyed and clear alternate unless --look is given).
    #[arg(long = "droplet")]
    droplets: Vec<Coord>,
    /// How every droplet looks: dyed, clear, or tinted (clear on a gold board, as photographed).
    #[arg(long, value_enum)]
    look: Option<LookArg>,
    /// The board: the simulator's green chip or a fabricated gold PCB board with fiducials.
    #[arg(long, value_enum, default_value_t = BoardArg::Green)]
    board: BoardArg,
    /// Output image: PNG, or JPEG (quality 75) when it ends in .jpg or .jpeg.
    #[arg(long)]
    out: PathBuf,
    /// Seed of light, glare and noise.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    seed: u64,
    /// Even light, no glare.
    #[arg(long)]
    plain: bool,
}

/// `dmfb render --board`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BoardArg {
    /// Green solder mask, plain square pads.
    Green,
    /// Gold interdigitated electrodes on a yellowish board, fiducials off the corners.
    Gold,
}

/// `dmfb render --look`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LookArg {
    /// Food colouring.
    Dyed,
    /// Clear buffer: darker, with a dark meniscus.
    Clear,
    /// Clear on a gold board: a colour shift, mostly in blue.
    Tinted,
}

/// What to draw: the board and how the droplets look (`None`: dyed and clear alternate).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Looks {
    /// The board.
    pub board: BoardArg,
    /// Every droplet's look.
    pub droplet: Option<LookArg>,
}

/// Renders a synthetic frame of `profile`'s chip with unit droplets on `droplets`.
pub fn render_frame(
    profile: &Profile,
    droplets: &[Coord],
    looks: Looks,
    seed: u64,
    plain: bool,
) -> Result<RgbImage, VisionError> {
    let cam = camera_or_default(profile);
    let reg = Registration::from_corners(cam.corners, profile.grid.rows, profile.grid.cols)?;
    let look = |k: usize| match looks.droplet {
        Some(LookArg::Dyed) => DropletLook::Dyed,
        Some(LookArg::Clear) => DropletLook::Clear,
        Some(LookArg::Tinted) => DropletLook::Tinted,
        None if k.is_multiple_of(2) => DropletLook::Dyed,
        None => DropletLook::Clear,
    };
    let scene = Scene {
        board: match looks.board {
            BoardArg::Green => BoardLook::Green,
            BoardArg::Gold => BoardLook::Gold,
        },
        droplets: droplets
            .iter()
            .enumerate()
            .map(|(k, c)| SceneDroplet::unit(*c, look(k)))
            .collect(),
    };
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
    Ok(render_scene(&reg, cam.resolution, &scene, &cond))
}

/// Runs `dmfb render`.
pub fn run(args: RenderArgs) -> Result<(), CmdError> {
    let inputs: Vec<(&str, &std::path::Path)> = args
        .profile
        .profile
        .iter()
        .map(|p| ("--profile", p.as_path()))
        .collect();
    let out = super::args::image_out("--out", &args.out, &inputs)?;
    let profile = args.profile.load()?;
    super::args::check_electrodes("--droplet", &args.droplets, &profile)?;
    let looks = Looks {
        board: args.board,
        droplet: args.look,
    };
    let img = render_frame(&profile, &args.droplets, looks, args.seed, args.plain)?;
    super::args::save_image(&out, &img)?;
    println!(
        "{}: {}x{} frame, {} droplets",
        args.out.display(),
        img.width(),
        img.height(),
        args.droplets.len()
    );
    Ok(())
}
