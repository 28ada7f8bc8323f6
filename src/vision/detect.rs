//! Droplet detection on a registered frame: per electrode, the central patch is compared with
//! the same patch of a reference frame of the empty chip (or, in single-frame mode, with the
//! median electrode of the frame itself). Lighting is divided out as a smooth field estimated
//! from the neighbouring electrodes; a droplet shows as a colour shift (dyed) or a darkening
//! (clear) against it. Cells near the decision threshold are reported as ambiguous. Only the
//! pixels the comparison reads are taken from a frame, through a map made once per registration
//! and frame size (`vision::sample`), so no frame is rectified whole.

use super::register::Registration;
use super::sample::{Part, SampleMap, cell_pattern};
use crate::chip::Coord;
use image::RgbImage;
use serde::Serialize;
use std::sync::OnceLock;

/// Score above which an electrode is called occupied.
pub const THRESHOLD: f32 = 1.0;
/// Most cells the single-frame template is counted over (an even spread of them).
const TEMPLATE_CELLS: usize = 400;
/// Scores within this factor of the threshold are ambiguous.
pub const AMBIGUITY: f32 = 1.6;
/// Colour shift (difference of blue and red log ratios) that scores 1.
const CHROMA_UNIT: f32 = 0.35;
/// Darkening (log ratio of luminance) that scores 1.
const DARK_UNIT: f32 = 0.16;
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

/// What a frame's samples are compared with: the same samples of a reference frame, or (single
/// frame) the median cell's sample at each pattern position.
enum Base<'a> {
    Reference(&'a [[u8; 3]]),
    Template(&'a [[u8; 3]]),
}

/// Per-cell mean log ratios (R, G, B) of the live central patch over the base, and the mean
/// luminance log ratio of the ring where a droplet's meniscus lies.
fn cell_ratios(live: &[[u8; 3]], base: Base, pattern: &[(u32, u32, Part)], cells: usize) -> Vec<([f32; 3], f32)> {
    let ln: [f32; 256] = std::array::from_fn(|v| (v as f32 + 4.0).ln());
    let n = pattern.len();
    (0..cells)
        .map(|cell| {
            let (mut centre, mut n_centre) = ([0f32; 3], 0f32);
            let (mut ring, mut n_ring) = (0f32, 0f32);
            for (j, &(_, _, part)) in pattern.iter().enumerate() {
                let l = live[cell * n + j];
                let b = match base {
                    Base::Reference(r) => r[cell * n + j],
                    Base::Template(t) => t[j],
                };
                let lr = |k: usize| ln[usize::from(l[k])] - ln[usize::from(b[k])];
                match part {
                    Part::Centre => {
                        for (k, v) in centre.iter_mut().enumerate() {
                            *v += lr(k);
                        }
                        n_centre += 1.0;
                    }
                    Part::Ring(_) => {
                        ring += (lr(0) + lr(1) + lr(2)) / 3.0;
                        n_ring += 1.0;
                    }
                }
            }
            (centre.map(|v| v / n_centre), ring / n_ring)
        })
        .collect()
}

fn median(v: &mut [f32]) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
}

/// The median cell of a frame's samples, per pattern position and channel (single-frame mode's
/// reference), by counting: the value a sort would put in the middle. One pass over the samples
/// in memory order fills every position's histograms; past [`TEMPLATE_CELLS`] cells, an even
/// spread of that many stands for the chip (the median of hundreds of cells moves by less than
/// a grey level, and counting every cell of a 35×35 chip cost more than the rest of detection).
fn template(live: &[[u8; 3]], n: usize, cells: usize) -> Vec<[u8; 3]> {
    let stride = cells.div_ceil(TEMPLATE_CELLS).max(1);
    let cells = cells.div_ceil(stride);
    let mut counts = vec![0u16; n * 3 * 256];
    for cell in live.chunks_exact(n).step_by(stride).take(cells) {
        for (j, v) in cell.iter().enumerate() {
            for (k, &x) in v.iter().enumerate() {
                counts[(j * 3 + k) * 256 + usize::from(x)] += 1;
            }
        }
    }
    let mid = cells / 2;
    let median = |histogram: &[u16]| {
        let mut seen = 0;
        (0..=255u8)
            .find(|&v| {
                seen += usize::from(histogram[usize::from(v)]);
                seen > mid
            })
            .unwrap_or(0)
    };
    (0..n)
        .map(|j| std::array::from_fn(|k| median(&counts[(j * 3 + k) * 256..][..256])))
        .collect()
}

/// Detects droplets in camera frames of one registered array.
#[derive(Debug, Clone)]
pub struct Detector {
    reg: Registration,
    pattern: Vec<(u32, u32, Part)>,
    /// The sample map for the frame size seen first (or the reference's).
    map: OnceLock<SampleMap>,
    reference: Option<Vec<[u8; 3]>>,
}

impl Detector {
    /// A single-frame detector (no reference: each frame is compared with its own median cell).
    pub fn single_frame(reg: Registration) -> Self {
        Self {
            reg,
            pattern: cell_pattern(),
            map: OnceLock::new(),
            reference: None,
        }
    }

    /// A detector comparing against `empty`, a frame of the chip without droplets.
    pub fn with_reference(reg: Registration, empty: &RgbImage) -> Self {
        let map = SampleMap::new(&reg, empty.dimensions());
        let mut samples = Vec::new();
        map.read_into(empty, &mut samples);
        Self {
            reg,
            pattern: cell_pattern(),
            map: OnceLock::from(map),
            reference: Some(samples),
        }
    }

    /// The registration in use.
    pub fn registration(&self) -> &Registration {
        &self.reg
    }

    /// `frame`'s samples, through the kept map when the frame has its size.
    fn samples(&self, frame: &RgbImage) -> Vec<[u8; 3]> {
        let map = self.map.get_or_init(|| SampleMap::new(&self.reg, frame.dimensions()));
        let mut out = Vec::new();
        if map.size() == frame.dimensions() {
            map.read_into(frame, &mut out);
        } else {
            SampleMap::new(&self.reg, frame.dimensions()).read_into(frame, &mut out);
        }
        out
    }

    /// Detects droplets in one camera frame.
    pub fn detect(&self, frame: &RgbImage) -> Detection {
        let (rows, cols) = self.reg.size();
        let live = self.samples(frame);
        let n = self.pattern.len();
        let ratios = match &self.reference {
            Some(reference) => cell_ratios(&live, Base::Reference(reference), &self.pattern, rows * cols),
            None => {
                let t = template(&live, n, rows * cols);
                cell_ratios(&live, Base::Template(&t), &self.pattern, rows * cols)
            }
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
