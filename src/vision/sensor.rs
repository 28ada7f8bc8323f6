//! The camera as the engine's droplet sensor: grab a frame, detect, report positions. A lost
//! camera, a frame too dark or too bright to show droplets, or an ambiguous detection is an
//! error, and the engine pauses actuation on it. The
//! operator can move the registration's corners while it runs (the console's camera view).

use super::VisionError;
use super::calibrate::overlay_thumbnail;
use super::detect::{Detection, Detector};
use super::register::Registration;
use super::source::FrameSource;
use crate::board::{Camera, CameraView, DropletSensor, SensorError, Thumbnail};
use crate::chip::Coord;
use image::RgbImage;

/// A droplet sensor made of a frame source and a detector.
pub struct CameraSensor<S: FrameSource> {
    source: S,
    detector: Detector,
    corners: [[f64; 2]; 4],
    /// The empty chip's frame, kept so that moved corners get a detector against it too.
    reference: Option<RgbImage>,
    /// The board's calibrated threshold (used against the reference).
    calibrated: Option<f32>,
    /// Cells with no electrode, row-major.
    missing: Vec<bool>,
    last: Option<Detection>,
    last_frame: Option<RgbImage>,
}

impl<S: FrameSource> CameraSensor<S> {
    /// A sensor over `source` for an array of `rows` × `cols` whose corners sit at `corners` in
    /// the frame, detecting against `reference` (a frame of the empty chip) when given, else each
    /// frame on its own; against the reference with the board's occupancy `threshold` when it
    /// has one (a calibration learns it against a reference), else with each frame's own.
    pub fn new(
        source: S,
        corners: [[f64; 2]; 4],
        (rows, cols): (usize, usize),
        reference: Option<RgbImage>,
        threshold: Option<f32>,
    ) -> Result<Self, VisionError> {
        let reg = Registration::from_corners(corners, rows, cols)?;
        let mut sensor = Self {
            source,
            detector: Detector::single_frame(reg),
            corners,
            reference,
            calibrated: threshold,
            missing: Vec::new(),
            last: None,
            last_frame: None,
        };
        sensor.detector = sensor.detector_for(reg);
        Ok(sensor)
    }

    /// The same sensor leaving out the cells `missing` marks (the profile's missing
    /// electrodes), row-major.
    pub fn with_missing(mut self, missing: &[bool]) -> Self {
        self.missing = missing.to_vec();
        self.detector = self.detector_for(*self.detector.registration());
        self
    }

    fn detector_for(&self, reg: Registration) -> Detector {
        Detector::for_board(reg, self.reference.as_ref(), self.calibrated, &self.missing)
    }

    /// The last detection (for the console's overlay).
    pub fn last(&self) -> Option<&Detection> {
        self.last.as_ref()
    }
}

impl<S: FrameSource> DropletSensor for CameraSensor<S> {
    fn observe(&mut self) -> Result<Vec<Coord>, SensorError> {
        let frame = self.source.grab().map_err(|e| SensorError::Lost(e.to_string()))?;
        if let Some(problem) = super::exposure::problem(&frame) {
            self.last_frame = Some(frame);
            return Err(SensorError::Blind(problem));
        }
        let d = self.detector.detect(&frame);
        self.last_frame = Some(frame);
        let result = if d.ambiguous.is_empty() {
            Ok(d.droplets.iter().map(|x| x.pos).collect())
        } else {
            let cells: Vec<String> = d.ambiguous.iter().take(6).map(|c| c.to_string()).collect();
            Err(SensorError::Ambiguous(format!(
                "cannot tell droplet from background at {}",
                cells.join(" ")
            )))
        };
        self.last = Some(d);
        result
    }

    fn camera(&mut self) -> Option<&mut dyn Camera> {
        Some(self)
    }
}

impl<S: FrameSource> Camera for CameraSensor<S> {
    fn view(&mut self, thumbnail: Option<(u32, u32)>) -> CameraView {
        let frame = self.last_frame.as_ref();
        let resolution = frame.map_or([0, 0], |f| [f.width(), f.height()]);
        let thumbnail = thumbnail.zip(frame).map(|(fit, f)| {
            let t = overlay_thumbnail(f, self.detector.registration(), fit);
            Thumbnail {
                width: t.width(),
                height: t.height(),
                rgb: t.into_raw(),
            }
        });
        CameraView {
            corners: self.corners,
            resolution,
            thumbnail,
        }
    }

    fn nudge_corner(&mut self, corner: usize, dx: f64, dy: f64) -> Result<[[f64; 2]; 4], SensorError> {
        if corner >= 4 || !(dx.is_finite() && dy.is_finite()) {
            return Err(SensorError::Corners(format!(
                "corner {corner} by ({dx}, {dy}): corners are 0-3 and moves finite"
            )));
        }
        let mut corners = self.corners;
        corners[corner] = [corners[corner][0] + dx, corners[corner][1] + dy];
        let size = self.detector.registration().size();
        let [x, y] = corners[corner];
        let folded = SensorError::Corners(format!(
            "corner {} at ({x:.1}, {y:.1}) would make the corners cross or fold (they run clockwise round the array)",
            corner + 1
        ));
        let reg = Registration::from_corners(corners, size.0, size.1).map_err(|_| folded)?;
        self.detector = self.detector_for(reg);
        self.corners = corners;
        Ok(corners)
    }
}
