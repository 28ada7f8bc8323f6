//! The pixels detection reads, mapped once per registration and frame size: for every electrode,
//! the rectified pixels of its central patch and its meniscus ring, each with the byte offset of
//! the 2×2 camera pixels around its pre-image and their bilinear weights in fixed point. A frame
//! is then read at those pixels only — four loads and an integer weighted sum per channel — so
//! the values match the fully rectified frame (within two levels of imageproc's float warp) at a
//! fraction of the cost, independent of how the electrodes divide the image.

use super::register::{CELL_PX, Registration};
use image::RgbImage;

/// Radius of the central patch, pixels of the rectified cell.
pub const PATCH: f32 = 4.0;
/// Inner and outer radius of the meniscus ring, pixels of the rectified cell.
pub const RING: (f32, f32) = (5.2, 6.9);

/// Which part of its cell a sampled pixel belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// The central patch.
    Centre,
    /// The meniscus ring, in quadrant 0–3 (left/right + 2 × top/bottom).
    Ring(usize),
}

/// The sampled positions of one rectified cell, with their parts.
pub fn cell_pattern() -> Vec<(u32, u32, Part)> {
    let half = CELL_PX as f32 / 2.0;
    let mut out = Vec::new();
    for dy in 0..CELL_PX {
        for dx in 0..CELL_PX {
            let (fx, fy) = (dx as f32 + 0.5 - half, dy as f32 + 0.5 - half);
            let d = (fx * fx + fy * fy).sqrt();
            if d <= PATCH {
                out.push((dx, dy, Part::Centre));
            } else if (RING.0..=RING.1).contains(&d) {
                let q = usize::from(dx as f32 + 0.5 >= half) + 2 * usize::from(dy as f32 + 0.5 >= half);
                out.push((dx, dy, Part::Ring(q)));
            }
        }
    }
    out
}

/// Fixed-point steps per pixel of a pre-image's position (its weights are products of two
/// such fractions and sum to `WEIGHT_STEPS²`).
const WEIGHT_STEPS: u32 = 64;
/// log₂ of the weights' sum.
const WEIGHT_SHIFT: u32 = 12;

/// One sampled pixel's bilinear pre-image: the byte offset of the 2×2 block of camera pixels
/// around it and the weights of its top-left, top-right, bottom-left and bottom-right pixels
/// (pixels outside the frame weigh nothing: they read as black).
#[derive(Debug, Clone, Copy)]
struct Tap {
    offset: u32,
    weights: [u16; 4],
}

impl Tap {
    /// The tap of camera position (`px`, `py`) in a frame of `size` (at least 2×2).
    fn at(px: f32, py: f32, size: (u32, u32)) -> Self {
        let (w, h) = (size.0 as i64, size.1 as i64);
        let axis = |p: f32, len: i64| -> (i64, [u32; 2]) {
            let left = p.floor().clamp(-2.0, 1e9) as i64;
            let frac = (((p - p.floor()) * WEIGHT_STEPS as f32).round() as u32).min(WEIGHT_STEPS);
            let origin = left.clamp(0, (len - 2).max(0));
            let mut out = [0u32; 2];
            for (k, weight) in [WEIGHT_STEPS - frac, frac].into_iter().enumerate() {
                let (x, slot) = (left + k as i64, left + k as i64 - origin);
                if (0..len).contains(&x) && (0..2).contains(&slot) {
                    out[slot as usize] += weight;
                }
            }
            (origin, out)
        };
        let ((x0, wx), (y0, wy)) = (axis(px, w), axis(py, h));
        let weights = [wx[0] * wy[0], wx[1] * wy[0], wx[0] * wy[1], wx[1] * wy[1]].map(|v| v as u16);
        Self {
            offset: (3 * (y0 * w + x0)) as u32,
            weights,
        }
    }
}

/// Every cell's sampled pixels in a camera frame of one size.
#[derive(Debug, Clone)]
pub struct SampleMap {
    size: (u32, u32),
    taps: Vec<Tap>,
}

impl SampleMap {
    /// The map of `reg`'s cells (row-major, each in [`cell_pattern`] order) in frames of `size`.
    pub fn new(reg: &Registration, size: (u32, u32)) -> Self {
        let (rows, cols) = reg.size();
        let pattern = cell_pattern();
        let to_image = reg.chip_to_image_projection();
        let mut taps = Vec::with_capacity(rows * cols * pattern.len());
        for r in 0..rows as u32 {
            for c in 0..cols as u32 {
                for &(dx, dy, _) in &pattern {
                    let (px, py) = to_image * ((c * CELL_PX + dx) as f32, (r * CELL_PX + dy) as f32);
                    taps.push(Tap::at(px, py, size));
                }
            }
        }
        Self { size, taps }
    }

    /// The frame size the map is for.
    pub fn size(&self) -> (u32, u32) {
        self.size
    }

    /// The sampled pixels of `frame` (of the map's size), in the map's order, into `out`.
    pub fn read_into(&self, frame: &RgbImage, out: &mut Vec<[u8; 3]>) {
        let raw = frame.as_raw();
        let row = 3 * frame.width() as usize;
        out.clear();
        out.extend(self.taps.iter().map(|t| {
            let i = t.offset as usize;
            let (Some(a), Some(b)) = (raw.get(i..i + 6), raw.get(i + row..i + row + 6)) else {
                return [0; 3];
            };
            let w = t.weights.map(u32::from);
            let channel = |k: usize| {
                let sum = u32::from(a[k]) * w[0]
                    + u32::from(a[k + 3]) * w[1]
                    + u32::from(b[k]) * w[2]
                    + u32::from(b[k + 3]) * w[3];
                ((sum + (1 << (WEIGHT_SHIFT - 1))) >> WEIGHT_SHIFT) as u8
            };
            // Spelled out: `array::from_fn` was not inlined here and cost a call per channel.
            [channel(0), channel(1), channel(2)]
        }));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_pixels_match_the_rectified_frame_there() {
        let reg = Registration::from_corners([[101.3, 52.7], [530.2, 61.9], [548.8, 441.4], [88.1, 430.6]], 7, 9)
            .expect("registration");
        let frame = RgbImage::from_fn(640, 480, |x, y| {
            image::Rgb([(x * 7 % 256) as u8, (y * 5 % 256) as u8, ((x + y) * 3 % 256) as u8])
        });
        let rect = reg.rectify(&frame);
        let map = SampleMap::new(&reg, frame.dimensions());
        let mut got = Vec::new();
        map.read_into(&frame, &mut got);
        let pattern = cell_pattern();
        let (mut k, mut worst, mut total) = (0, 0u8, 0u64);
        for r in 0..7u32 {
            for c in 0..9u32 {
                for &(dx, dy, _) in &pattern {
                    let want = rect.get_pixel(c * CELL_PX + dx, r * CELL_PX + dy).0;
                    for i in 0..3 {
                        let off = got[k][i].abs_diff(want[i]);
                        worst = worst.max(off);
                        total += u64::from(off);
                    }
                    k += 1;
                }
            }
        }
        // imageproc truncates after each of its two float blends; the map rounds one integer
        // sum of weights quantised to 1/64 px. On this frame's steep ramps and wrap-around edges
        // that differs by a few levels at most, and by well under one on average.
        let mean = total as f64 / (3 * k) as f64;
        eprintln!("worst {worst}, mean {mean:.3} levels over {k} samples");
        assert!(worst <= 4 && mean < 1.0, "worst {worst}, mean {mean:.3}");
    }
}
