//! Frame sources: image files (one file or a folder, in name order), and the simulator's
//! synthetic frames. The V4L2 camera (nokhwa) lives behind the `camera` feature.

use super::VisionError;
use super::register::Registration;
use super::synth::{Conditions, DropletLook, render};
use crate::board::SimChip;
use image::RgbImage;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use std::path::{Path, PathBuf};

/// Something that delivers camera frames.
pub trait FrameSource: Send {
    /// The next frame.
    fn grab(&mut self) -> Result<RgbImage, VisionError>;
    /// A short description for the console.
    fn describe(&self) -> String;
}

/// Largest image file read.
pub const MAX_IMAGE_BYTES: u64 = 64 << 20;
/// Widest and tallest frame decoded (a 4K camera's is 3840 × 2160).
const MAX_IMAGE_SIDE: u32 = 8192;
/// Most memory a frame's decoding may take (an 8-bit 8192 × 8192 RGBA frame: 256 MiB).
const MAX_DECODE_BYTES: u64 = 256 << 20;

/// Loads an image file (PNG or JPEG) as RGB.
pub fn load_image(path: &Path) -> Result<RgbImage, VisionError> {
    use std::io::Read;
    let err = |reason: String| VisionError::Image {
        path: path.display().to_string(),
        reason,
    };
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_IMAGE_BYTES + 1).read_to_end(&mut bytes))
        .map_err(|e| err(e.to_string()))?;
    if bytes.len() as u64 > MAX_IMAGE_BYTES {
        return Err(err(format!("larger than {MAX_IMAGE_BYTES} bytes: not a camera frame")));
    }
    decode_image(&bytes, path)
}

/// Decodes PNG or JPEG `bytes` as RGB, refusing frames over 8192 px a side or 256 MiB
/// decoded; `path` names the image in errors.
pub fn decode_image(bytes: &[u8], path: &Path) -> Result<RgbImage, VisionError> {
    let err = |e: image::ImageError| VisionError::Image {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| err(e.into()))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(MAX_DECODE_BYTES);
    reader.limits(limits);
    reader.decode().map(|i| i.to_rgb8()).map_err(err)
}

/// Frames from image files: one file, or every PNG/JPEG in a folder in name order (cycling).
#[derive(Debug, Clone)]
pub struct ImageFiles {
    paths: Vec<PathBuf>,
    next: usize,
}

impl ImageFiles {
    /// A source over `path` (a file or a folder).
    pub fn open(path: &Path) -> Result<Self, VisionError> {
        let err = |reason: String| VisionError::Image {
            path: path.display().to_string(),
            reason,
        };
        let mut paths = if path.is_dir() {
            std::fs::read_dir(path)
                .map_err(|e| err(e.to_string()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.extension()
                        .and_then(|x| x.to_str())
                        .is_some_and(|x| matches!(x.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
                })
                .collect()
        } else {
            vec![path.to_path_buf()]
        };
        paths.sort();
        if paths.is_empty() {
            return Err(err("no PNG or JPEG images in this folder".into()));
        }
        Ok(Self { paths, next: 0 })
    }
}

impl FrameSource for ImageFiles {
    fn grab(&mut self) -> Result<RgbImage, VisionError> {
        let p = &self.paths[self.next % self.paths.len()];
        self.next += 1;
        load_image(p)
    }

    fn describe(&self) -> String {
        format!("images ({} files)", self.paths.len())
    }
}

/// Synthetic frames of a simulated chip: each grab renders the droplets where the simulator has
/// them, dyed and clear droplets alternating by id, with fresh noise each frame.
#[derive(Debug, Clone)]
pub struct SimFrames {
    chip: SimChip,
    reg: Registration,
    resolution: [u32; 2],
    conditions: Conditions,
    frame: u64,
}

impl SimFrames {
    /// A source rendering `chip` through `reg` at `resolution` under `conditions`.
    pub fn new(chip: SimChip, reg: Registration, resolution: [u32; 2], conditions: Conditions) -> Self {
        Self {
            chip,
            reg,
            resolution,
            conditions,
            frame: 0,
        }
    }

    /// The frame of the empty chip under the same conditions (a detection reference).
    pub fn reference(&self) -> RgbImage {
        render(&self.reg, self.resolution, &[], &self.conditions)
    }
}

impl FrameSource for SimFrames {
    fn grab(&mut self) -> Result<RgbImage, VisionError> {
        let droplets: Vec<_> = self
            .chip
            .lock()
            .droplets()
            .iter()
            .map(|d| {
                (
                    d.pos,
                    if d.id % 2 == 1 {
                        DropletLook::Dyed
                    } else {
                        DropletLook::Clear
                    },
                )
            })
            .collect();
        self.frame += 1;
        let mut rng = Pcg64Mcg::seed_from_u64(self.conditions.seed ^ self.frame);
        let cond = Conditions {
            seed: rand::Rng::random(&mut rng),
            ..self.conditions
        };
        Ok(render(&self.reg, self.resolution, &droplets, &cond))
    }

    fn describe(&self) -> String {
        "simulator frames".into()
    }
}
