//! The camera as the engine's droplet sensor: grab a frame, detect, report positions. A lost
//! camera or an ambiguous detection is an error, and the engine pauses actuation on it.

use super::detect::{Detection, Detector};
use super::source::FrameSource;
use crate::board::{DropletSensor, SensorError};
use crate::chip::Coord;

/// A droplet sensor made of a frame source and a detector.
pub struct CameraSensor<S: FrameSource> {
    source: S,
    detector: Detector,
    last: Option<Detection>,
}

impl<S: FrameSource> CameraSensor<S> {
    /// A sensor over `source` with `detector`.
    pub fn new(source: S, detector: Detector) -> Self {
        Self {
            source,
            detector,
            last: None,
        }
    }

    /// The last detection (for the console's overlay).
    pub fn last(&self) -> Option<&Detection> {
        self.last.as_ref()
    }
}

impl<S: FrameSource> DropletSensor for CameraSensor<S> {
    fn observe(&mut self) -> Result<Vec<Coord>, SensorError> {
        let frame = self.source.grab().map_err(|e| SensorError::Lost(e.to_string()))?;
        let d = self.detector.detect(&frame);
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
}
