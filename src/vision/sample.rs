//! The pixels detection reads, mapped once per registration and frame size: for every electrode,
//! the rectified pixels of its central patch and its meniscus ring, each with the four camera
//! pixels and weights of its bilinear pre-image. A frame is then read at those pixels only, with
//! the same arithmetic as imageproc's bilinear warp (two truncating blends), so the values equal
//! those of the fully rectified frame at a fraction of the cost and independent of how the
//! electrodes divide the image.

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

/// One sampled pixel's bilinear pre-image: its top-left camera pixel and the right and bottom
/// weights (pixels outside the frame read as black).
#[derive(Debug, Clone, Copy)]
struct Tap {
    left: i32,
    top: i32,
    right: f32,
    bottom: f32,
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
                    let (left, top) = (px.floor(), py.floor());
                    taps.push(Tap {
                        left: left.clamp(-2.0, 1e6) as i32,
                        top: top.clamp(-2.0, 1e6) as i32,
                        right: px - left,
                        bottom: py - top,
                    });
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
        let (w, h) = (frame.width() as i32, frame.height() as i32);
        let row = 3 * w as usize;
        let px = |x: i32, y: i32| -> [u8; 3] {
            if (0..w).contains(&x) && (0..h).contains(&y) {
                let i = 3 * (y as usize * w as usize + x as usize);
                [raw[i], raw[i + 1], raw[i + 2]]
            } else {
                [0; 3]
            }
        };
        out.clear();
        out.extend(self.taps.iter().map(|t| {
            let quad = if t.left >= 0 && t.top >= 0 && t.left + 1 < w && t.top + 1 < h {
                let i = 3 * (t.top as usize * w as usize + t.left as usize);
                let (a, b) = (&raw[i..i + 6], &raw[i + row..i + row + 6]);
                [
                    [a[0], a[1], a[2]],
                    [a[3], a[4], a[5]],
                    [b[0], b[1], b[2]],
                    [b[3], b[4], b[5]],
                ]
            } else {
                [
                    px(t.left, t.top),
                    px(t.left + 1, t.top),
                    px(t.left, t.top + 1),
                    px(t.left + 1, t.top + 1),
                ]
            };
            let [tl, tr, bl, br] = quad;
            let blend = |a: u8, b: u8, w: f32| truncate((1.0 - w) * f32::from(a) + w * f32::from(b));
            std::array::from_fn(|k| {
                let top = blend(tl[k], tr[k], t.right);
                let bottom = blend(bl[k], br[k], t.right);
                blend(top, bottom, t.bottom)
            })
        }));
    }
}

/// imageproc's clamp of a blended value to a byte (truncating).
fn truncate(v: f32) -> u8 {
    if v >= 255.0 {
        255
    } else if v > 0.0 {
        v as u8
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_pixels_equal_the_rectified_frame_there() {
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
        let mut k = 0;
        for r in 0..7u32 {
            for c in 0..9u32 {
                for &(dx, dy, _) in &pattern {
                    assert_eq!(
                        got[k],
                        rect.get_pixel(c * CELL_PX + dx, r * CELL_PX + dy).0,
                        "cell ({r},{c}) +({dx},{dy})"
                    );
                    k += 1;
                }
            }
        }
    }
}
