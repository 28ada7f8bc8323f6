//! Droplet detection on a registered frame: per electrode, the central patch is compared with
//! the same patch of a reference frame of the empty chip (or, in single-frame mode, with the
//! median electrode of the frame itself). Lighting is divided out as a smooth field estimated
//! from the neighbouring electrodes; a droplet shows as a colour shift (dyed) or a darkening
//! (clear) against it. Cells near the decision threshold are reported as ambiguous.

use super::register::{CELL_PX, Registration};
use crate::chip::Coord;
use image::RgbImage;
use serde::Serialize;

/// Score above which an electrode is called occupied.
pub const THRESHOLD: f32 = 1.0;
/// Scores within this factor of the threshold are ambiguous.
pub const AMBIGUITY: f32 = 1.6;
/// Colour shift (difference of blue and red log ratios) that scores 1.
const CHROMA_UNIT: f32 = 0.35;
/// Darkening (log ratio of luminance) that scores 1.
const DARK_UNIT: f32 = 0.16;
/// Radius of the central patch, pixels of the rectified cell.
const PATCH: u32 = 4;
/// Inner and outer radius of the meniscus ring, pixels of the rectified cell.
const RING: (f32, f32) = (5.2, 6.9);
/// How much darker the ring is than the centre (log ratio) to score 1: a clear droplet's
/// meniscus bends light away and shows as a dark ring; smooth lighting and glare do not.
const RING_UNIT: f32 = 0.15;
/// A centre this much brighter (log ratio) than its neighbours is glare, not a meniscus.
const GLARE_LUM: f32 = 0.06;

/// A detected droplet.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DetectedDroplet {
    /// The electrode it sits on.
    pub pos: Coord,
    /// 0–1: how far its score is from the threshold.
    pub confidence: f32,
}

/// The detector's view of one frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Detection {
    /// Array rows.
    pub rows: usize,
    /// Array columns.
    pub cols: usize,
    /// Occupancy score per electrode (≥ 1 = occupied), row-major.
    pub score: Vec<f32>,
    /// Occupied electrodes, row-major.
    pub occupied: Vec<bool>,
    /// Droplets (one per group of occupied electrodes).
    pub droplets: Vec<DetectedDroplet>,
    /// Electrodes the detector could not decide, and droplets spread over several electrodes.
    pub ambiguous: Vec<Coord>,
}

/// Per-cell mean log ratios (R, G, B) of the live central patch over the base, and the mean
/// luminance log ratio of the ring where a droplet's meniscus lies
fn cell_ratios(
    live: &RgbImage,
    base: &RgbImage,
    base_is_template: bool,
    rows: usize,
    cols: usize,
) -> Vec<([f32; 3], f32)> {
    let mut out = Vec::with_capacity(rows * cols);
    let half = CELL_PX as f32 / 2.0;
    for r in 0..rows as u32 {
        for c in 0..cols as u32 {
            let (x0, y0) = (c * CELL_PX, r * CELL_PX);
            let mut centre = [0f32; 3];
            let mut n_centre = 0f32;
            let (mut ring, mut n_ring) = ([0f32; 4], [0f32; 4]);
            for dy in 0..CELL_PX {
                for dx in 0..CELL_PX {
                    let d = ((dx as f32 + 0.5 - half).powi(2) + (dy as f32 + 0.5 - half).powi(2)).sqrt();
                    let in_centre = d <= PATCH as f32;
                    let in_ring = (RING.0..=RING.1).contains(&d);
                    if !in_centre && !in_ring {
                        continue;
                    }
                    let l = live.get_pixel(x0 + dx, y0 + dy).0;
                    let b = if base_is_template {
                        base.get_pixel(dx, dy).0
                    } else {
                        base.get_pixel(x0 + dx, y0 + dy).0
                    };
                    let lr = |k: usize| ((f32::from(l[k]) + 4.0) / (f32::from(b[k]) + 4.0)).ln();
                    if in_centre {
                        for (k, v) in centre.iter_mut().enumerate() {
                            *v += lr(k);
                        }
                        n_centre += 1.0;
                    } else {
                        let q = usize::from(dx as f32 + 0.5 >= half) + 2 * usize::from(dy as f32 + 0.5 >= half);
                        ring[q] += (lr(0) + lr(1) + lr(2)) / 3.0;
                        n_ring[q] += 1.0;
                    }
                }
            }
            let ring = ring.iter().sum::<f32>() / n_ring.iter().sum::<f32>();
            out.push((centre.map(|v| v / n_centre), ring));
        }
    }
    out
}

fn median(v: &mut [f32]) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The per-pixel median electrode of a rectified frame (single-frame mode's reference).
fn template(rect: &RgbImage, rows: usize, cols: usize) -> RgbImage {
    let mut t = RgbImage::new(CELL_PX, CELL_PX);
    let mut vals = Vec::with_capacity(rows * cols);
    for y in 0..CELL_PX {
        for x in 0..CELL_PX {
            let mut px = [0u8; 3];
            for (k, p) in px.iter_mut().enumerate() {
                vals.clear();
                for r in 0..rows as u32 {
                    for c in 0..cols as u32 {
                        vals.push(rect.get_pixel(c * CELL_PX + x, r * CELL_PX + y).0[k]);
                    }
                }
                vals.sort_unstable();
                *p = vals[vals.len() / 2];
            }
            t.put_pixel(x, y, image::Rgb(px));
        }
    }
    t
}

/// Detects droplets in camera frames of one registered array.
#[derive(Debug, Clone)]
pub struct Detector {
    reg: Registration,
    reference: Option<RgbImage>,
}

impl Detector {
    /// A single-frame detector (no reference: each frame is compared with its own median cell).
    pub fn single_frame(reg: Registration) -> Self {
        Self { reg, reference: None }
    }

    /// A detector comparing against `empty`, a frame of the chip without droplets.
    pub fn with_reference(reg: Registration, empty: &RgbImage) -> Self {
        let reference = Some(reg.rectify(empty));
        Self { reg, reference }
    }

    /// The registration in use.
    pub fn registration(&self) -> &Registration {
        &self.reg
    }

    /// Detects droplets in one camera frame.
    pub fn detect(&self, frame: &RgbImage) -> Detection {
        let (rows, cols) = self.reg.size();
        let rect = self.reg.rectify(frame);
        let ratios = match &self.reference {
            Some(reference) => cell_ratios(&rect, reference, false, rows, cols),
            None => cell_ratios(&rect, &template(&rect, rows, cols), true, rows, cols),
        };
        let score = cell_scores(&ratios, rows, cols);
        let occupied: Vec<bool> = score.iter().map(|s| *s >= THRESHOLD).collect();
        let mut ambiguous: Vec<Coord> = (0..rows * cols)
            .filter(|i| score[*i] > THRESHOLD / AMBIGUITY && score[*i] < THRESHOLD * AMBIGUITY)
            .map(|i| Coord::new(i / cols, i % cols))
            .collect();
        let mut droplets = Vec::new();
        for group in occupied_groups(&occupied, rows, cols) {
            let best = group
                .iter()
                .copied()
                .max_by(|a, b| score[*a].total_cmp(&score[*b]))
                .unwrap_or(group[0]);
            if group.len() > 1 {
                ambiguous.extend(group.iter().map(|i| Coord::new(i / cols, i % cols)));
            }
            let confidence = ((score[best] - THRESHOLD) / THRESHOLD).clamp(0.0, 1.0);
            droplets.push(DetectedDroplet {
                pos: Coord::new(best / cols, best % cols),
                confidence,
            });
        }
        ambiguous.sort();
        ambiguous.dedup();
        Detection {
            rows,
            cols,
            score,
            occupied,
            droplets,
            ambiguous,
        }
    }
}

/// Each cell's droplet score against its surroundings. Lighting is a smooth field, estimated per
/// cell as the median of its 5×5 neighbourhood; glare brightens a cell's centre above its
/// neighbours while a droplet darkens it, and neighbours share misregistration and pad texture,
/// so the meniscus ring is compared with theirs too.
fn cell_scores(ratios: &[([f32; 3], f32)], rows: usize, cols: usize) -> Vec<f32> {
    let mut score = vec![0f32; rows * cols];
    let (mut neigh_l, mut neigh_c, mut neigh_m) =
        (Vec::with_capacity(25), Vec::with_capacity(25), Vec::with_capacity(25));
    for r in 0..rows {
        for c in 0..cols {
            neigh_l.clear();
            neigh_c.clear();
            neigh_m.clear();
            for rr in r.saturating_sub(2)..(r + 3).min(rows) {
                for cc in c.saturating_sub(2)..(c + 3).min(cols) {
                    if (rr, cc) != (r, c) {
                        let (m, ring) = ratios[rr * cols + cc];
                        neigh_m.push((m[0] + m[1] + m[2]) / 3.0 - ring);
                        neigh_l.push((m[0] + m[1] + m[2]) / 3.0);
                        neigh_c.push(m[2] - m[0]);
                    }
                }
            }
            let (m, ring) = ratios[r * cols + c];
            let centre = (m[0] + m[1] + m[2]) / 3.0;
            let lum = centre - median(&mut neigh_l);
            let chroma = (m[2] - m[0]) - median(&mut neigh_c);
            let meniscus = if lum < GLARE_LUM {
                (centre - ring - median(&mut neigh_m)) / RING_UNIT
            } else {
                0.0
            };
            score[r * cols + c] = (chroma.abs() / CHROMA_UNIT).max(-lum / DARK_UNIT).max(meniscus);
        }
    }
    score
}

/// The 8-connected groups of occupied cells, each in the order a depth-first search meets them
/// (one droplet per group), groups in order of their first cell.
fn occupied_groups(occupied: &[bool], rows: usize, cols: usize) -> Vec<Vec<usize>> {
    let mut seen = vec![false; rows * cols];
    let mut groups = Vec::new();
    for start in 0..rows * cols {
        if !occupied[start] || seen[start] {
            continue;
        }
        let mut stack = vec![start];
        let mut group = Vec::new();
        seen[start] = true;
        while let Some(i) = stack.pop() {
            group.push(i);
            let (r, c) = (i / cols, i % cols);
            for rr in r.saturating_sub(1)..(r + 2).min(rows) {
                for cc in c.saturating_sub(1)..(c + 2).min(cols) {
                    let j = rr * cols + cc;
                    if occupied[j] && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        groups.push(group);
    }
    groups
}
