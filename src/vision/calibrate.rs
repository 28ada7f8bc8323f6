//! Calibration aids: learning a board's occupancy threshold from a frame with a droplet at a
//! known electrode, and drawing the registered grid over a frame to check a calibration by eye
//! (finding the array is `vision::corners`).

use super::VisionError;
use super::detect::Detector;
use super::register::{CELL_PX, Registration};
use crate::chip::Coord;
use image::RgbImage;

/// How a droplet's electrode and the empty electrodes scored in one detection mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contrast {
    /// The score of the droplet's electrode.
    pub signal: f32,
    /// The highest score of an electrode away from the droplet.
    pub noise: f32,
}

impl Contrast {
    /// Whether the droplet stands out by `MIN_CONTRAST`.
    pub fn distinct(&self) -> bool {
        self.signal >= self.noise * MIN_CONTRAST && self.signal > 0.0
    }
}

/// A threshold learnt from a frame with a droplet at a known electrode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Learnt {
    /// The threshold: the geometric mean of the reference mode's signal and noise.
    pub threshold: f32,
    /// The scores against the empty frame (the mode the threshold is learnt in).
    pub reference: Contrast,
    /// The scores in single-frame mode (no reference), for the operator's information.
    pub single_frame: Contrast,
}

/// Lowest score of the calibration droplet that a threshold is learnt from (twice the lowest
/// threshold a profile takes).
const MIN_SIGNAL: f32 = 0.1;
/// How far apart (as a ratio) the droplet's score and the empty electrodes' must be.
const MIN_CONTRAST: f32 = 2.0;

/// Learns the score threshold that tells the droplet at `at` in `droplet` from the empty
/// electrodes against `empty` (a frame of the chip without droplets), and how well single-frame
/// mode tells them apart. Electrodes touching the droplet's group (cells scoring at least a
/// third of its) are left out of the noise.
pub fn learn_threshold(
    reg: Registration,
    empty: &RgbImage,
    droplet: &RgbImage,
    at: Coord,
) -> Result<Learnt, VisionError> {
    let (rows, cols) = reg.size();
    if at.row >= rows || at.col >= cols {
        return Err(VisionError::NotOnArray { at, rows, cols });
    }
    let contrast = |score: Vec<f32>| {
        let signal = score[at.row * cols + at.col];
        let near = droplet_area(&score, rows, cols, at, signal / 3.0);
        let noise = (0..rows * cols)
            .filter(|i| !near[*i])
            .map(|i| score[i])
            .fold(0.0, f32::max);
        Contrast { signal, noise }
    };
    let reference = contrast(Detector::with_reference(reg, empty).detect(droplet).score);
    let single_frame = contrast(Detector::single_frame(reg).detect(droplet).score);
    if !reference.distinct() || reference.signal < MIN_SIGNAL {
        return Err(VisionError::Indistinct {
            at,
            signal: reference.signal,
            noise: reference.noise,
        });
    }
    let range = crate::profile::Camera::THRESHOLD_RANGE;
    Ok(Learnt {
        threshold: (reference.signal * reference.noise.max(reference.signal / 20.0))
            .sqrt()
            .clamp(*range.start(), *range.end()),
        reference,
        single_frame,
    })
}

/// The cells of the group scoring at least `floor` around `at`, and every cell touching one.
fn droplet_area(score: &[f32], rows: usize, cols: usize, at: Coord, floor: f32) -> Vec<bool> {
    let mut group = vec![false; rows * cols];
    let mut stack = vec![at.row * cols + at.col];
    group[stack[0]] = true;
    while let Some(i) = stack.pop() {
        for j in neighbours(i, rows, cols) {
            if !group[j] && score[j] >= floor {
                group[j] = true;
                stack.push(j);
            }
        }
    }
    let mut near = group.clone();
    for i in (0..rows * cols).filter(|i| group[*i]) {
        for j in neighbours(i, rows, cols) {
            near[j] = true;
        }
    }
    near
}

/// The up to eight cells around cell `i`.
fn neighbours(i: usize, rows: usize, cols: usize) -> impl Iterator<Item = usize> {
    let (r, c) = (i / cols, i % cols);
    (r.saturating_sub(1)..(r + 2).min(rows))
        .flat_map(move |rr| (c.saturating_sub(1)..(c + 2).min(cols)).map(move |cc| rr * cols + cc))
        .filter(move |j| *j != i)
}

/// Draws the registered grid over a frame (for checking a calibration by eye).
pub fn overlay(frame: &RgbImage, reg: &Registration) -> RgbImage {
    let mut out = frame.clone();
    draw_grid(&mut out, reg, 1.0);
    out
}

/// The frame scaled down to fit within `fit` (width, height; at least one pixel each), keeping
/// its aspect, with the registered grid drawn at that scale: the console's camera view.
pub fn overlay_thumbnail(frame: &RgbImage, reg: &Registration, fit: (u32, u32)) -> RgbImage {
    let (w, h) = frame.dimensions();
    let scale = (fit.0.max(1) as f32 / w.max(1) as f32).min(fit.1.max(1) as f32 / h.max(1) as f32);
    let (tw, th) = (((w as f32 * scale) as u32).max(1), ((h as f32 * scale) as u32).max(1));
    let mut out = image::imageops::resize(frame, tw, th, image::imageops::FilterType::Triangle);
    draw_grid(&mut out, reg, tw as f32 / w.max(1) as f32);
    out
}

/// Draws the grid lines of `reg` onto `out`, whose pixels are `scale` camera pixels.
fn draw_grid(out: &mut RgbImage, reg: &Registration, scale: f32) {
    let (rows, cols) = reg.size();
    let px = CELL_PX as f32;
    let mut line = |a: (f32, f32), b: (f32, f32)| {
        let (p, q) = (reg.chip_to_image(a.0, a.1), reg.chip_to_image(b.0, b.1));
        let (p, q) = ((p.0 * scale, p.1 * scale), (q.0 * scale, q.1 * scale));
        imageproc::drawing::draw_line_segment_mut(out, p, q, image::Rgb([255, 0, 255]));
    };
    for r in 0..=rows {
        line((0.0, r as f32 * px), (cols as f32 * px, r as f32 * px));
    }
    for c in 0..=cols {
        line((c as f32 * px, 0.0), (c as f32 * px, rows as f32 * px));
    }
}
