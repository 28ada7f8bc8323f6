//! Registration: the homography from the array's four image corners to a rectified image with
//! a fixed number of pixels per electrode (imageproc's `Projection`).

use super::VisionError;
use image::RgbImage;
use imageproc::geometric_transformations::{Border, Interpolation, Projection, warp_into};

/// Pixels per electrode side in the rectified image.
pub const CELL_PX: u32 = 16;

/// The mapping between camera pixels and the electrode array.
#[derive(Debug, Clone, Copy)]
pub struct Registration {
    to_chip: Projection,
    to_image: Projection,
    rows: usize,
    cols: usize,
}

impl Registration {
    /// From the image points of the array's top-left, top-right, bottom-right and bottom-left
    /// corners (outer edges of the corner electrodes).
    pub fn from_corners(corners: [[f64; 2]; 4], rows: usize, cols: usize) -> Result<Self, VisionError> {
        if !crate::profile::convex_clockwise(&corners) {
            return Err(VisionError::BadCorners(corners));
        }
        let (w, h) = ((cols as u32 * CELL_PX) as f32, (rows as u32 * CELL_PX) as f32);
        let image = corners.map(|c| (c[0] as f32, c[1] as f32));
        let chip = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)];
        let to_chip = Projection::from_control_points(image, chip).ok_or(VisionError::BadCorners(corners))?;
        let to_image = Projection::from_control_points(chip, image).ok_or(VisionError::BadCorners(corners))?;
        Ok(Self {
            to_chip,
            to_image,
            rows,
            cols,
        })
    }

    /// Array rows and columns.
    pub fn size(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// Camera pixel → rectified pixel.
    pub fn image_to_chip(&self, x: f32, y: f32) -> (f32, f32) {
        self.to_chip * (x, y)
    }

    /// Rectified pixel → camera pixel.
    pub fn chip_to_image(&self, x: f32, y: f32) -> (f32, f32) {
        self.to_image * (x, y)
    }

    /// The side of the array's smallest electrode in camera pixels, as the shortest of its four
    /// edges divided by the electrodes along it.
    pub fn smallest_cell_px(&self) -> f32 {
        let (w, h) = ((self.cols as u32 * CELL_PX) as f32, (self.rows as u32 * CELL_PX) as f32);
        let corner = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)].map(|(x, y)| self.chip_to_image(x, y));
        let edge = |a: usize, b: usize, cells: usize| {
            let ((ax, ay), (bx, by)) = (corner[a], corner[b]);
            (ax - bx).hypot(ay - by) / cells.max(1) as f32
        };
        let (rows, cols) = (self.rows, self.cols);
        [edge(0, 1, cols), edge(3, 2, cols), edge(0, 3, rows), edge(1, 2, rows)]
            .into_iter()
            .fold(f32::INFINITY, f32::min)
    }

    /// The projection from rectified pixels to camera pixels that [`Registration::rectify`] samples
    /// through (the inverse of the camera → chip one, as imageproc's warp takes it).
    pub fn chip_to_image_projection(&self) -> Projection {
        self.to_chip.invert()
    }

    /// The rectified view of `frame`: `cols·CELL_PX` × `rows·CELL_PX`, one square per electrode.
    pub fn rectify(&self, frame: &RgbImage) -> RgbImage {
        let mut out = RgbImage::new(self.cols as u32 * CELL_PX, self.rows as u32 * CELL_PX);
        warp_into(
            frame,
            self.to_chip,
            Interpolation::Bilinear,
            Border::Constant(image::Rgb([0, 0, 0])),
            &mut out,
        );
        out
    }
}
