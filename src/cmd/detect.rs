//! `dmfb detect`: droplet detection on one camera image, against a frame of the empty chip
//! or in single-frame mode.

use super::CmdError;
use super::args::{JsonArg, ProfileArg, to_json};
use crate::chip::Coord;
use crate::profile::Profile;
use crate::vision::VisionError;
use crate::vision::camera_or_default;
use crate::vision::detect::{Detection, Detector, ThresholdFrom};
use crate::vision::register::Registration;
use crate::vision::source::load_image;
use clap::Args;
use image::RgbImage;
use std::path::{Path, PathBuf};

/// `dmfb detect`.
#[derive(Debug, Clone, Args)]
pub struct DetectArgs {
    #[command(flatten)]
    profile: ProfileArg,
    /// The image (PNG or JPEG).
    #[arg(long)]
    image: PathBuf,
    /// A frame of the empty chip to compare with (default: single-frame mode).
    #[arg(long)]
    reference: Option<PathBuf>,
    #[command(flatten)]
    json: JsonArg,
}

/// The detector for `profile`'s camera: against `reference` with its calibrated threshold
/// when given, else single-frame with each frame's own; its missing electrodes left out.
pub fn detector(profile: &Profile, reference: Option<&RgbImage>) -> Result<Detector, VisionError> {
    let cam = camera_or_default(profile);
    let reg = Registration::from_corners(cam.corners, profile.grid.rows, profile.grid.cols)?;
    Ok(Detector::for_board(
        reg,
        reference,
        cam.threshold,
        profile.grid().missing_mask(),
    ))
}

/// Runs detection on an image file.
pub fn detect(profile: &Profile, image: &Path, reference_path: Option<&Path>) -> Result<Detection, VisionError> {
    let frame = load_image(image)?;
    let reference = reference_path.map(load_image).transpose()?;
    let cam = camera_or_default(profile);
    if frame.dimensions() != (cam.resolution[0], cam.resolution[1]) {
        return Err(VisionError::Resolution {
            path: image.display().to_string(),
            got: frame.dimensions(),
            want: (cam.resolution[0], cam.resolution[1]),
        });
    }
    if let (Some(r), Some(path)) = (&reference, reference_path)
        && r.dimensions() != frame.dimensions()
    {
        return Err(VisionError::ReferenceSize {
            path: path.display().to_string(),
            got: r.dimensions(),
            want: frame.dimensions(),
        });
    }
    let frames = std::iter::once((image, &frame)).chain(reference_path.zip(reference.as_ref()));
    for (path, f) in frames {
        if let Some(problem) = crate::vision::exposure::problem(f) {
            eprintln!(
                "dmfb: warning: {}: {problem}; what follows cannot be trusted",
                path.display()
            );
        }
    }
    Ok(detector(profile, reference.as_ref())?.detect(&frame))
}

/// A text picture of a detection: `#` occupied, `?` ambiguous, `.` empty.
pub fn picture(d: &Detection) -> String {
    let mut s = String::new();
    for r in 0..d.rows {
        for c in 0..d.cols {
            let ch = if d.ambiguous.contains(&Coord::new(r, c)) {
                '?'
            } else if d.occupied[r * d.cols + c] {
                '#'
            } else {
                '.'
            };
            s.push(ch);
            s.push(' ');
        }
        s.push('\n');
    }
    s
}

/// Runs `dmfb detect`.
pub fn run(args: DetectArgs) -> Result<(), CmdError> {
    let profile = args.profile.load()?;
    let d = detect(&profile, &args.image, args.reference.as_deref())?;
    if args.json.json {
        println!("{}", to_json(&d)?);
        return Ok(());
    }
    print!("{}", picture(&d));
    for x in &d.droplets {
        println!("droplet at {} (confidence {:.2})", x.pos, x.confidence);
    }
    if !d.ambiguous.is_empty() {
        let cells: Vec<String> = d.ambiguous.iter().map(|c| c.to_string()).collect();
        println!("ambiguous: {}", cells.join(" "));
    }
    let from = match d.threshold_from {
        ThresholdFrom::Default => "dmfb's default",
        ThresholdFrom::Calibrated => "the board's calibration, against the reference",
    };
    println!("threshold {:.2} ({from})", d.threshold);
    Ok(())
}
