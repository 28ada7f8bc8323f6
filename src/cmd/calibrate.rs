//! `dmfb calibrate`: find (or set) the array's four corners in a camera frame and, given a
//! second frame with a droplet at a known electrode, learn the board's occupancy threshold;
//! write them into the profile, keeping everything else as written.

use super::CmdError;
use crate::chip::Coord;
use crate::files::Output;
use crate::profile::Profile;
use crate::vision::calibrate::{learn_threshold, overlay};
use crate::vision::corners::find_array;
use crate::vision::register::Registration;
use crate::vision::source::load_image;
use clap::Args;
use std::path::PathBuf;

/// `dmfb calibrate`.
#[derive(Debug, Clone, Args)]
pub struct CalibrateArgs {
    /// Chip profile to update.
    #[arg(long)]
    profile: PathBuf,
    /// A camera frame of the chip (of the empty chip when --droplet is given).
    #[arg(long)]
    image: PathBuf,
    /// A frame with one droplet centred on --at, to learn the board's occupancy threshold.
    #[arg(long, requires = "at")]
    droplet: Option<PathBuf>,
    /// ROW,COL: the electrode the --droplet frame's droplet is centred on.
    #[arg(long, requires = "droplet")]
    at: Option<Coord>,
    /// Corners "x,y;x,y;x,y;x,y" (TL, TR, BR, BL) instead of finding them.
    #[arg(long)]
    corners: Option<Corners>,
    /// Where to write the updated profile (default: print it).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Where to write the frame with the registered grid drawn on it.
    #[arg(long)]
    overlay: Option<PathBuf>,
}

/// Four image points, TL, TR, BR, BL: `x,y;x,y;x,y;x,y`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corners(pub [[f64; 2]; 4]);

/// Why a `--corners` text is not four points.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CornersParseError {
    /// A point without a comma.
    #[error("'{0}' is not x,y")]
    Point(String),
    /// A coordinate that is not a number.
    #[error("'{0}' is not a pixel coordinate (a finite number within ±1e6)")]
    Number(String),
    /// Not four points.
    #[error("needs 4 points (TL;TR;BR;BL), got {0}")]
    Count(usize),
}

impl std::str::FromStr for Corners {
    type Err = CornersParseError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let number = |v: &str| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && x.abs() <= 1e6)
                .ok_or_else(|| CornersParseError::Number(v.into()))
        };
        let pts: Vec<[f64; 2]> = text
            .split(';')
            .map(|p| {
                let (x, y) = p.split_once(',').ok_or_else(|| CornersParseError::Point(p.into()))?;
                Ok([number(x)?, number(y)?])
            })
            .collect::<Result<_, CornersParseError>>()?;
        let n = pts.len();
        pts.try_into().map(Corners).map_err(|_| CornersParseError::Count(n))
    }
}

/// Why a profile's text could not take the new corners.
#[derive(Debug, thiserror::Error)]
pub enum EditError {
    /// The text is not TOML.
    #[error(transparent)]
    Parse(#[from] toml::de::Error),
    /// `camera` is there but not a table.
    #[error("[camera] is not a table")]
    CameraNotTable,
    /// The edited document could not be written back as TOML.
    #[error(transparent)]
    Encode(#[from] toml::ser::Error),
}

/// The corners to a tenth of a pixel, as the profile keeps them.
fn rounded(corners: [[f64; 2]; 4]) -> [[f64; 2]; 4] {
    corners.map(|c| c.map(|v| (v * 10.0).round() / 10.0))
}

/// Rewrites `[camera].corners` and, when given, `[camera].threshold` (creating `[camera]` if
/// needed) in the profile text, keeping everything else as written.
pub fn with_calibration(
    text: &str,
    corners: [[f64; 2]; 4],
    resolution: [u32; 2],
    threshold: Option<f32>,
) -> Result<String, EditError> {
    let mut doc: toml::Table = text.parse()?;
    let camera = doc.entry("camera").or_insert_with(|| {
        let mut t = toml::Table::new();
        t.insert("device".into(), toml::Value::String("/dev/video0".into()));
        toml::Value::Table(t)
    });
    let table = camera.as_table_mut().ok_or(EditError::CameraNotTable)?;
    let pts: Vec<toml::Value> = rounded(corners)
        .iter()
        .map(|c| toml::Value::Array(vec![toml::Value::Float(c[0]), toml::Value::Float(c[1])]))
        .collect();
    let size = resolution.iter().map(|v| toml::Value::Integer(i64::from(*v))).collect();
    table.insert("corners".into(), toml::Value::Array(pts));
    table.insert("resolution".into(), toml::Value::Array(size));
    if let Some(t) = threshold {
        table.insert(
            "threshold".into(),
            toml::Value::Float((f64::from(t) * 1000.0).round() / 1000.0),
        );
    }
    Ok(toml::to_string(&doc)?)
}

/// The checked `--out` and `--overlay`: neither may be an input nor the other; `--out` may be
/// the profile itself, which it rewrites with the calibration added (written whole, then
/// renamed into place).
fn outputs(args: &CalibrateArgs) -> Result<(Option<Output>, Option<Output>), CmdError> {
    let mut inputs = vec![("--profile", args.profile.as_path()), ("--image", args.image.as_path())];
    inputs.extend(args.droplet.as_deref().map(|d| ("--droplet", d)));
    let overlay = args
        .overlay
        .as_deref()
        .map(|o| super::args::image_out("--overlay", o, &inputs))
        .transpose()?;
    let out = args
        .out
        .as_deref()
        .map(|o| Output::new("--out", o, &inputs[1..]))
        .transpose()?;
    if let (Some(a), Some(b)) = (&out, &overlay) {
        a.distinct_from(b)?;
    }
    Ok((out, overlay))
}

/// Runs `dmfb calibrate`.
pub fn run(args: CalibrateArgs) -> Result<(), CmdError> {
    let (out, overlay_out) = outputs(&args)?;
    let p = Profile::load(&args.profile)?;
    let frame = load_image(&args.image)?;
    let corners = match args.corners {
        Some(c) => c.0,
        None => {
            let found = find_array(&frame, p.grid.rows, p.grid.cols).map_err(|e| CmdError::InFile {
                path: args.image.clone(),
                reason: e.to_string(),
            })?;
            eprintln!(
                "array found: edges fit the pads' outline to {:.2} px RMS, gaps {:.0}% darker than pads",
                found.residual_px,
                100.0 * found.grid_contrast
            );
            found.corners
        }
    };
    let reg = Registration::from_corners(corners, p.grid.rows, p.grid.cols)?;
    if let Some(o) = &args.overlay {
        if let Some(o_out) = &overlay_out {
            super::args::save_image(o_out, &overlay(&frame, &reg))?;
        }
        eprintln!("grid overlay written to {}", o.display());
    }
    let threshold = match (&args.droplet, args.at) {
        (Some(path), Some(at)) => Some(threshold(reg, &frame, path, at)?),
        _ => None,
    };
    let text = std::fs::read_to_string(&args.profile).map_err(CmdError::read(&args.profile))?;
    let size = [frame.width(), frame.height()];
    let updated = with_calibration(&text, corners, size, threshold).map_err(|e| CmdError::InFile {
        path: args.profile.clone(),
        reason: e.to_string(),
    })?;
    Profile::from_toml(&updated, &args.profile.display().to_string())?;
    match args.out {
        Some(o) => {
            if let Some(out) = &out {
                out.write_bytes(updated.as_bytes())?;
            }
            let shown: Vec<String> = rounded(corners)
                .iter()
                .map(|c| format!("[{:.1}, {:.1}]", c[0], c[1]))
                .collect();
            println!("corners [{}] written to {}", shown.join(", "), o.display());
        }
        None => print!("{updated}"),
    }
    Ok(())
}

/// The threshold learnt from the droplet frame at `path` against the empty `frame`, said on
/// stderr.
fn threshold(reg: Registration, frame: &image::RgbImage, path: &std::path::Path, at: Coord) -> Result<f32, CmdError> {
    let droplet = load_image(path)?;
    if droplet.dimensions() != frame.dimensions() {
        return Err(crate::vision::VisionError::ReferenceSize {
            path: path.display().to_string(),
            got: droplet.dimensions(),
            want: frame.dimensions(),
        }
        .into());
    }
    let learnt = learn_threshold(reg, frame, &droplet, at).map_err(|e| CmdError::InFile {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let (r, f) = (learnt.reference, learnt.single_frame);
    eprintln!(
        "threshold {:.3}: against the empty frame the droplet at {at} scores {:.2}, empty electrodes up to {:.2}",
        learnt.threshold, r.signal, r.noise
    );
    if !f.distinct() {
        eprintln!(
            "warning: without a reference frame (detect with no --reference, the bench) this droplet scores {:.2} against empty electrodes' {:.2}: give detection a frame of the empty chip",
            f.signal, f.noise
        );
    }
    Ok(learnt.threshold)
}
