//! Calibration aids: finding the electrode array's four corners in a frame, and drawing the
//! registered grid over a frame to check a calibration by eye.

use super::VisionError;
use super::register::{CELL_PX, Registration};
use image::RgbImage;

/// Finds the array's four corners in a frame: the electrode pads are the brightest large
/// region, and its extreme points along the diagonals are the corners (TL, TR, BR, BL).
pub fn find_corners(frame: &RgbImage) -> Result<[[f64; 2]; 4], VisionError> {
    let lum: Vec<u8> = frame
        .pixels()
        .map(|p| ((u16::from(p[0]) + u16::from(p[1]) + u16::from(p[2])) / 3) as u8)
        .collect();
    let gray = image::GrayImage::from_raw(frame.width(), frame.height(), lum).ok_or(VisionError::NoPads)?;
    let t = imageproc::contrast::otsu_level(&gray);
    let mut best = [
        (f64::INFINITY, [0.0, 0.0]),
        (f64::NEG_INFINITY, [0.0, 0.0]),
        (f64::NEG_INFINITY, [0.0, 0.0]),
        (f64::INFINITY, [0.0, 0.0]),
    ];
    let mut n = 0usize;
    for (x, y, p) in gray.enumerate_pixels() {
        if p[0] <= t {
            continue;
        }
        n += 1;
        let (fx, fy) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
        let (s, d) = (fx + fy, fx - fy);
        if s < best[0].0 {
            best[0] = (s, [fx, fy]);
        }
        if d > best[1].0 {
            best[1] = (d, [fx, fy]);
        }
        if s > best[2].0 {
            best[2] = (s, [fx, fy]);
        }
        if d < best[3].0 {
            best[3] = (d, [fx, fy]);
        }
    }
    if n < 100 {
        return Err(VisionError::NoPads);
    }
    Ok(best.map(|b| b.1))
}

/// Draws the registered grid over a frame (for checking a calibration by eye).
pub fn overlay(frame: &RgbImage, reg: &Registration) -> RgbImage {
    let mut out = frame.clone();
    let (rows, cols) = reg.size();
    let px = CELL_PX as f32;
    let mut line = |a: (f32, f32), b: (f32, f32)| {
        let (p, q) = (reg.chip_to_image(a.0, a.1), reg.chip_to_image(b.0, b.1));
        imageproc::drawing::draw_line_segment_mut(&mut out, p, q, image::Rgb([255, 0, 255]));
    };
    for r in 0..=rows {
        line((0.0, r as f32 * px), (cols as f32 * px, r as f32 * px));
    }
    for c in 0..=cols {
        line((c as f32 * px, 0.0), (c as f32 * px, rows as f32 * px));
    }
    out
}
