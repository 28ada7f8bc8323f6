//! `dmfb calibrate`: find (or set) the array's four corners in a camera frame and write them
//! into the profile, keeping everything else as written.

use super::CmdError;
use crate::profile::Profile;
use crate::vision::calibrate::{find_corners, overlay};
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
    /// A camera frame of the chip.
    #[arg(long)]
    image: PathBuf,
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

/// Rewrites `[camera].corners` (creating `[camera]` if needed) in the profile text, keeping
/// everything else as written.
pub fn with_corners(text: &str, corners: [[f64; 2]; 4], resolution: [u32; 2]) -> Result<String, EditError> {
    let mut doc: toml::Table = text.parse()?;
    let camera = doc.entry("camera").or_insert_with(|| {
        let mut t = toml::Table::new();
        t.insert("device".into(), toml::Value::String("/dev/video0".into()));
        toml::Value::Table(t)
    });
    let table = camera.as_table_mut().ok_or(EditError::CameraNotTable)?;
    let round = |v: f64| toml::Value::Float((v * 10.0).round() / 10.0);
    let pts: Vec<toml::Value> = corners
        .iter()
        .map(|c| toml::Value::Array(vec![round(c[0]), round(c[1])]))
        .collect();
    let size = resolution.iter().map(|v| toml::Value::Integer(i64::from(*v))).collect();
    table.insert("corners".into(), toml::Value::Array(pts));
    table.insert("resolution".into(), toml::Value::Array(size));
    Ok(toml::to_string(&doc)?)
}

/// Runs `dmfb calibrate`.
pub fn run(args: CalibrateArgs) -> Result<(), CmdError> {
    let p = Profile::load(&args.profile)?;
    let frame = load_image(&args.image)?;
    let corners = match args.corners {
        Some(c) => c.0,
        None => find_corners(&frame).map_err(|e| CmdError::InFile {
            path: args.image.clone(),
            reason: e.to_string(),
        })?,
    };
    let reg = Registration::from_corners(corners, p.grid.rows, p.grid.cols)?;
    if let Some(o) = &args.overlay {
        overlay(&frame, &reg).save(o).map_err(CmdError::image(o))?;
        eprintln!("grid overlay written to {}", o.display());
    }
    let text = std::fs::read_to_string(&args.profile).map_err(CmdError::read(&args.profile))?;
    let updated = with_corners(&text, corners, [frame.width(), frame.height()]).map_err(|e| CmdError::InFile {
        path: args.profile.clone(),
        reason: e.to_string(),
    })?;
    Profile::from_toml(&updated, &args.profile.display().to_string())?;
    match args.out {
        Some(o) => {
            std::fs::write(&o, &updated).map_err(CmdError::write(&o))?;
            println!("corners {corners:?} written to {}", o.display());
        }
        None => print!("{updated}"),
    }
    Ok(())
}
