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

/// Widest spacing of a cell's samples, in camera pixels, that [`sample_step`] allows.
const WIDEST_SPACING: f32 = 1.5;

/// Rectified pixels between a cell's ring samples in `reg`: 1 (every pixel of the 16×16 cell)
/// unless its electrodes are so small in the camera that every second or fourth still lands
/// within `WIDEST_SPACING` camera pixels of the next (a 35×35 array in a 640×480 frame: 10 px
/// per electrode, sampled every 1.3 px). Denser samples there only re-read the same camera
/// pixels, at a cost that grows with the electrodes.
pub fn sample_step(reg: &Registration) -> u32 {
    let camera_per_rectified = reg.smallest_cell_px() / CELL_PX as f32;
    [4, 2]
        .into_iter()
        .find(|&s| s as f32 * camera_per_rectified <= WIDEST_SPACING)
        .unwrap_or(1)
}

/// The positions of every `step`-th rectified pixel of a cell in each direction, each at the
/// middle of the `step`×`step` block it stands for, with its offset from the cell's centre.
fn grid(step: u32) -> impl Iterator<Item = ((f32, f32), (f32, f32))> {
    let (half, step) = (CELL_PX as f32 / 2.0, step.clamp(1, CELL_PX));
    let middle = (step - 1) as f32 / 2.0;
    let along = move || (0..CELL_PX).step_by(step as usize).map(move |v| v as f32 + middle);
    along().flat_map(move |y| along().map(move |x| ((x, y), (x + 0.5 - half, y + 0.5 - half))))
}

/// The sampled positions of one rectified cell (rectified pixels from its top-left corner) at
/// ring step `step` ([`sample_step`]), with their parts: the central patch's first, then the
/// ring's, each in raster order (so a cell's parts are read as two plain runs). The patch, whose
/// colour decides, keeps twice the ring's density: at step 1 every pixel, at step 2 or 4 every
/// other pixel of the grid of half the step (a checkerboard).
pub fn cell_pattern(step: u32) -> Vec<(f32, f32, Part)> {
    let step = step.clamp(1, CELL_PX);
    let dist = |(fx, fy): (f32, f32)| (fx * fx + fy * fy).sqrt();
    let patch_step = (step / 2).max(1);
    let per_row = (CELL_PX / patch_step) as usize;
    let mut out: Vec<(f32, f32, Part)> = grid(patch_step)
        .enumerate()
        .filter(|(i, _)| step == 1 || (i % per_row + i / per_row).is_multiple_of(2))
        .filter(|(_, (_, off))| dist(*off) <= PATCH)
        .map(|(_, ((x, y), _))| (x, y, Part::Centre))
        .collect();
    out.extend(
        grid(step)
            .filter(|(_, off)| (RING.0..=RING.1).contains(&dist(*off)))
            .map(|((x, y), (fx, fy))| {
                let q = usize::from(fx >= 0.0) + 2 * usize::from(fy >= 0.0);
                (x, y, Part::Ring(q))
            }),
    );
    out
}

/// Fixed-point steps per pixel of a pre-image's position (a pixel's weight is the product of
/// two such fractions; the four sum to `WEIGHT_STEPS²`).
const WEIGHT_STEPS: u32 = 64;
/// log₂ of the weights' sum.
const WEIGHT_SHIFT: u32 = 12;

/// One sampled pixel's bilinear pre-image: the byte offset of the 2×2 block of camera pixels
/// around it and the weights of its left and right columns and of its top and bottom rows (a
/// pixel's weight is its column's times its row's; pixels outside the frame weigh nothing: they
/// read as black).
#[derive(Debug, Clone, Copy)]
struct Tap {
    offset: u32,
    /// Left, right, top, bottom: each 0–[`WEIGHT_STEPS`].
    weights: [u8; 4],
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
        Self {
            offset: (3 * (y0 * w + x0)) as u32,
            weights: [wx[0], wx[1], wy[0], wy[1]].map(|v| v as u8),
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
    /// The map of `reg`'s cells (row-major, each in [`cell_pattern`] order at `reg`'s
    /// [`sample_step`]) in frames of `size`.
    pub fn new(reg: &Registration, size: (u32, u32)) -> Self {
        let (rows, cols) = reg.size();
        let pattern = cell_pattern(sample_step(reg));
        let to_image = reg.chip_to_image_projection();
        let mut taps = Vec::with_capacity(rows * cols * pattern.len());
        for r in 0..rows as u32 {
            for c in 0..cols as u32 {
                let (x0, y0) = ((c * CELL_PX) as f32, (r * CELL_PX) as f32);
                for &(dx, dy, _) in &pattern {
                    let (px, py) = to_image * (x0 + dx, y0 + dy);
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
        out.resize(self.taps.len(), [0; 3]);
        for (sample, t) in out.iter_mut().zip(&self.taps) {
            let i = t.offset as usize;
            let (Some(a), Some(b)) = (raw.get(i..i + 6), raw.get(i + row..i + row + 6)) else {
                continue;
            };
            let [left, right, top, bottom] = t.weights.map(u32::from);
            // Separable: each row blended across, then the two rows down (the same integer sum
            // as weighing each of the four pixels by its column's and row's weights).
            let channel = |k: usize| {
                let upper = u32::from(a[k]) * left + u32::from(a[k + 3]) * right;
                let lower = u32::from(b[k]) * left + u32::from(b[k + 3]) * right;
                let sum = upper * top + lower * bottom;
                ((sum + (1 << (WEIGHT_SHIFT - 1))) >> WEIGHT_SHIFT) as u8
            };
            *sample = [channel(0), channel(1), channel(2)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_are_centred_and_thin_out_only_for_small_electrodes() {
        let mut sizes = Vec::new();
        for step in [1, 2, 4] {
            let pattern = cell_pattern(step);
            let patch = pattern.iter().take_while(|p| p.2 == Part::Centre).count();
            assert!(
                pattern[patch..].iter().all(|p| p.2 != Part::Centre),
                "step {step}: patch first"
            );
            for part in [&pattern[..patch], &pattern[patch..]] {
                let n = part.len() as f32;
                let (mx, my) = part.iter().fold((0.0, 0.0), |(x, y), p| (x + p.0 / n, y + p.1 / n));
                let middle = CELL_PX as f32 / 2.0 - 0.5;
                assert!(
                    (mx - middle).abs() < 1e-3 && (my - middle).abs() < 1e-3,
                    "step {step}: {mx}, {my}"
                );
            }
            sizes.push((patch, pattern.len() - patch));
        }
        assert_eq!(sizes[0].0, 52, "every pixel within 4 of the centre");
        assert!(
            sizes.windows(2).all(|w| w[1].0 < w[0].0 && w[1].1 <= w[0].1),
            "{sizes:?}"
        );
        assert!(sizes.iter().all(|(patch, ring)| *patch >= 4 && *ring >= 8), "{sizes:?}");
        let step_of = |px: f64, cells: usize| {
            let corners = [
                [0.0, 0.0],
                [px * cells as f64, 0.0],
                [px * cells as f64, px * cells as f64],
                [0.0, px * cells as f64],
            ];
            sample_step(&Registration::from_corners(corners, cells, cells).expect("registration"))
        };
        assert_eq!(
            [
                step_of(36.0, 10),
                step_of(16.5, 35),
                step_of(10.3, 35),
                step_of(5.0, 35)
            ],
            [1, 1, 2, 4]
        );
    }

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
        assert_eq!(sample_step(&reg), 1, "47+ px per electrode: every rectified pixel");
        let pattern = cell_pattern(1);
        let (mut k, mut worst, mut total) = (0, 0u8, 0u64);
        for r in 0..7u32 {
            for c in 0..9u32 {
                for &(dx, dy, _) in &pattern {
                    let want = rect.get_pixel(c * CELL_PX + dx as u32, r * CELL_PX + dy as u32).0;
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
