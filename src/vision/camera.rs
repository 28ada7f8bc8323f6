//! The V4L2 camera as a frame source (nokhwa, feature `camera`). The camera lives on its own
//! capture thread, which answers each grab; a camera that stops answering is reported lost.

use super::VisionError;
use super::source::FrameSource;
use image::RgbImage;
use nokhwa::pixel_format::RgbFormat;
use nokhwa::utils::{CameraIndex, RequestedFormat, RequestedFormatType, Resolution};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::Duration;

/// How long a grab may take before the camera counts as lost.
pub const GRAB_TIMEOUT: Duration = Duration::from_secs(3);

/// A camera opened from the profile's `[camera]` section.
pub struct V4l2Camera {
    requests: Sender<()>,
    frames: Receiver<Result<RgbImage, VisionError>>,
    label: String,
}

/// The camera index of a device string: `/dev/video2` → 2, `1` → 1.
pub fn device_index(device: &str) -> Result<u32, VisionError> {
    let digits: String = device
        .chars()
        .rev()
        .take_while(|c| c.is_ascii_digit())
        .collect::<String>()
        .chars()
        .rev()
        .collect();
    digits
        .parse()
        .map_err(|_| VisionError::Lost(format!("camera.device '{device}' names no camera index")))
}

impl V4l2Camera {
    /// Opens camera `device` at `resolution` on a capture thread.
    pub fn open(device: &str, resolution: [u32; 2]) -> Result<Self, VisionError> {
        let index = device_index(device)?;
        let (req_tx, req_rx) = channel::<()>();
        let (frame_tx, frame_rx) = channel();
        let (ready_tx, ready_rx) = channel();
        let [w, h] = resolution;
        std::thread::Builder::new()
            .name("dmfb-camera".into())
            .spawn(move || {
                let format =
                    RequestedFormat::new::<RgbFormat>(RequestedFormatType::HighestResolution(Resolution::new(w, h)));
                let mut cam = match nokhwa::Camera::new(CameraIndex::Index(index), format).and_then(|mut c| {
                    c.open_stream()?;
                    Ok(c)
                }) {
                    Ok(c) => {
                        let _ = ready_tx.send(Ok(()));
                        c
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e.to_string()));
                        return;
                    }
                };
                while req_rx.recv().is_ok() {
                    let frame = cam
                        .frame()
                        .and_then(|f| f.decode_image::<RgbFormat>())
                        .map_err(|e| VisionError::Lost(e.to_string()))
                        .and_then(|img| {
                            let (fw, fh) = (img.width(), img.height());
                            RgbImage::from_raw(fw, fh, img.into_raw())
                                .ok_or_else(|| VisionError::Lost("frame buffer has the wrong size".into()))
                        });
                    if frame_tx.send(frame).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| VisionError::Lost(e.to_string()))?;
        match ready_rx.recv_timeout(Duration::from_secs(10)) {
            Ok(Ok(())) => Ok(Self {
                requests: req_tx,
                frames: frame_rx,
                label: format!("camera {device}"),
            }),
            Ok(Err(e)) => Err(VisionError::Lost(format!("{device}: {e}"))),
            Err(_) => Err(VisionError::Lost(format!(
                "{device}: the camera did not open within 10 s"
            ))),
        }
    }
}

impl FrameSource for V4l2Camera {
    fn grab(&mut self) -> Result<RgbImage, VisionError> {
        self.requests
            .send(())
            .map_err(|_| VisionError::Lost("the capture thread stopped".into()))?;
        match self.frames.recv_timeout(GRAB_TIMEOUT) {
            Ok(frame) => frame,
            Err(_) => Err(VisionError::Lost(format!(
                "no frame within {} s",
                GRAB_TIMEOUT.as_secs()
            ))),
        }
    }

    fn describe(&self) -> String {
        self.label.clone()
    }
}
