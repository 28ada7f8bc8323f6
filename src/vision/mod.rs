//! The camera pipeline: frame sources (image files, the simulator's synthetic frames, a V4L2
//! camera with feature `camera`), registration of the electrode array from its four image
//! corners, and per-electrode droplet detection.

pub mod calibrate;
#[cfg(feature = "camera")]
pub mod camera;
pub mod corners;
pub mod detect;
pub mod exposure;
pub mod register;
pub mod sample;
pub mod sensor;
pub mod source;
pub mod synth;

use crate::profile::{Camera, Profile};

/// Errors of the camera pipeline.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// An image could not be read or written.
    #[error("{path}: {reason}")]
    Image {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// The four corners do not define a usable mapping.
    #[error(
        "camera.corners {0:?} do not define a perspective mapping (TL, TR, BR, BL must go clockwise round a convex area)"
    )]
    BadCorners([[f64; 2]; 4]),
    /// The camera could not deliver a frame.
    #[error("camera lost: {0}")]
    Lost(String),
    /// The electrode array could not be found in a frame.
    #[error("no electrode array found in the frame: {0}; give its corners with --corners")]
    NoArray(String),
    /// A calibration droplet's electrode is not on the array.
    #[error("--at {at} is not an electrode of the {rows}x{cols} array")]
    NotOnArray {
        /// The electrode given.
        at: crate::chip::Coord,
        /// Array rows.
        rows: usize,
        /// Array columns.
        cols: usize,
    },
    /// The calibration droplet does not stand out from the empty electrodes.
    #[error(
        "the droplet at {at} scores {signal:.2}, empty electrodes up to {noise:.2}: not twice as high (or under 0.1), so no threshold tells them apart (is the droplet at --at, and the reference frame of the empty chip?)"
    )]
    Indistinct {
        /// The droplet's electrode.
        at: crate::chip::Coord,
        /// Its score against the empty frame.
        signal: f32,
        /// The highest score away from it.
        noise: f32,
    },
    /// A reference frame's size does not match the frame's.
    #[error("{path}: the reference is {}x{}, the frame is {}x{}", got.0, got.1, want.0, want.1)]
    ReferenceSize {
        /// The reference image.
        path: String,
        /// Its width and height.
        got: (u32, u32),
        /// The frame's.
        want: (u32, u32),
    },
    /// A frame's size does not match the profile's camera.
    #[error("{path}: image is {}x{}, the profile's camera is {}x{} (camera.resolution)", got.0, got.1, want.0, want.1)]
    Resolution {
        /// The image file.
        path: String,
        /// Its width and height.
        got: (u32, u32),
        /// The profile's camera resolution.
        want: (u32, u32),
    },
}

/// The camera settings of `profile`, or a default view of its array for simulated chips: a
/// 640×480 frame with a slight perspective, as from a camera a little off-axis.
pub fn camera_or_default(profile: &Profile) -> Camera {
    profile.camera.clone().unwrap_or_else(|| Camera {
        device: "simulated".into(),
        resolution: [640, 480],
        corners: [[150.0, 60.0], [500.0, 75.0], [520.0, 430.0], [130.0, 415.0]],
        threshold: None,
    })
}
