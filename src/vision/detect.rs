//! Droplet detection on a registered frame: per electrode, the central patch is compared with
//! the same patch of a reference frame of the empty chip (or, in single-frame mode, with the
//! median electrode of the frame itself). Lighting is divided out as a smooth field estimated
//! from the neighbouring electrodes; a droplet shows as a colour shift (dyed) or a darkening
//! (clear) against it. Cells near the decision threshold, and cells the sensor clipped, are
//! reported as ambiguous. Only the
//! pixels the comparison reads are taken from a frame, through a map made once per registration
//! and frame size (`vision::sample`), so no frame is rectified whole.

use super::register::Registration;
use super::sample::{Part, SampleMap, cell_pattern, sample_step};
use crate::chip::Coord;
use image::RgbImage;
use serde::Serialize;
use std::sync::OnceLock;

/// Score above which an electrode is called occupied, unless a calibration learnt the board's
/// own (`camera.threshold`, used against a reference frame).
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

/// A detected droplet: one group of touching occupied electrodes (droplets on a chip never sit
/// side by side, so touching electrodes are one droplet).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DetectedDroplet {
    /// Its centre electrode: the middle of its footprint's bounding box (the upper-left of the
    /// middle ones when a side is even), or the footprint's electrode nearest to it.
    pub pos: Coord,
    /// 0–1: how far its best score is above the threshold.
    pub confidence: f32,
    /// Every electrode it covers, row-major.
    pub footprint: Vec<Coord>,
}

impl DetectedDroplet {
    /// The droplet covering `cells` (row-major indices of a `cols`-wide array).
    fn of_group(group: &[usize], cols: usize, best_score: f32, threshold: f32) -> Self {
        let mut footprint: Vec<Coord> = group.iter().map(|i| Coord::new(i / cols, i % cols)).collect();
        footprint.sort();
        let (r0, r1) = (
            footprint.iter().map(|c| c.row).min(),
            footprint.iter().map(|c| c.row).max(),
        );
        let (c0, c1) = (
            footprint.iter().map(|c| c.col).min(),
            footprint.iter().map(|c| c.col).max(),
        );
        let middle = match (r0, r1, c0, c1) {
            (Some(r0), Some(r1), Some(c0), Some(c1)) => Coord::new(r0 + (r1 - r0) / 2, c0 + (c1 - c0) / 2),
            _ => Coord::new(0, 0),
        };
        let pos = footprint
            .iter()
            .copied()
            .min_by_key(|c| (c.row.abs_diff(middle.row) + c.col.abs_diff(middle.col), *c))
            .unwrap_or(middle);
        Self {
            pos,
            confidence: ((best_score - threshold) / threshold).clamp(0.0, 1.0),
            footprint,
        }
    }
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
    /// Droplets (one per group of touching occupied electrodes).
    pub droplets: Vec<DetectedDroplet>,
    /// Electrodes whose score is too near the threshold to decide, or whose patch the sensor
    /// clipped (glare).
    pub ambiguous: Vec<Coord>,
    /// The threshold the electrodes were called at.
    pub threshold: f32,
    /// Where it came from.
    pub threshold_from: ThresholdFrom,
}

/// Where a detection's threshold came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ThresholdFrom {
    /// dmfb's default, [`THRESHOLD`] (tuned for dyed droplets).
    Default,
    /// The board's calibration (`camera.threshold`, learnt against a reference frame).
    Calibrated,
}

/// The samples a frame is compared with, as logs: a reference frame's (one run per cell) or the
/// single-frame template's (one run shared by every cell).
#[derive(Debug, Clone)]
struct BaseLog {
    /// Per sample, the log of each channel ([`log_level`]).
    ln: Vec<[f32; 3]>,
    /// Per sample, whether the sensor clipped it.
    clipped: Vec<bool>,
    /// Whether every cell has its own run (a reference) rather than sharing one (a template).
    per_cell: bool,
}

impl BaseLog {
    /// The logs of `samples`; `per_cell` as for a reference frame.
    fn of(samples: &[[u8; 3]], per_cell: bool) -> Self {
        let table = log_table();
        Self {
            ln: samples.iter().map(|p| p.map(|v| table[usize::from(v)])).collect(),
            clipped: samples.iter().map(|p| clipped(*p)).collect(),
            per_cell,
        }
    }
}

/// `ln(v + 4)` for every level `v` (the offset keeps black finite and damps the noise of dark
/// pixels), computed once.
fn log_table() -> &'static [f32; 256] {
    static TABLE: OnceLock<[f32; 256]> = OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|v| (v as f32 + 4.0).ln()))
}

/// A centre pixel this much brighter (luminance log ratio) than its patch's mean is a specular
/// highlight on the droplet and left out of the patch's colour.
const HIGHLIGHT: f32 = 0.3;

/// A channel this bright is clipped by the sensor.
const SATURATED: u8 = 250;

/// Whether the sensor clipped a sample in two channels or more (glare washed it out: it says
/// nothing of the board; one clipped channel, as on bright pads under a high exposure, still
/// shows a droplet in the others).
fn clipped(p: [u8; 3]) -> bool {
    u8::from(p[0] >= SATURATED) + u8::from(p[1] >= SATURATED) + u8::from(p[2] >= SATURATED) >= 2
}
/// Least share of a cell's central patch that must be unclipped for the cell to be judged.
const MIN_SEEN: usize = 4;

/// Per-cell mean log ratios (R, G, B) of the live central patch over the base (specular
/// highlights and clipped samples left out), and the mean luminance log ratio of the ring where
/// a droplet's meniscus lies; `None` for a cell whose patch is mostly clipped (glare). Each
/// cell's samples are its `patch` central ones, then its ring's.
fn cell_ratios(live: &[[u8; 3]], base: &BaseLog, patch: usize, cells: usize) -> Vec<Option<Ratios>> {
    let table = log_table();
    let n = live.len().checked_div(cells).unwrap_or(0);
    let mut centre_px = vec![[0f32; 3]; patch];
    let ratio = |l: [u8; 3], b: usize| {
        (!clipped(l) && !base.clipped[b]).then(|| {
            let bl = base.ln[b];
            // Spelled out: `array::from_fn` was not inlined here and cost a call per channel.
            [
                table[usize::from(l[0])] - bl[0],
                table[usize::from(l[1])] - bl[1],
                table[usize::from(l[2])] - bl[2],
            ]
        })
    };
    (0..cells)
        .map(|cell| {
            let (live, b0) = (&live[cell * n..][..n], if base.per_cell { cell * n } else { 0 });
            let mut seen = 0;
            for (j, &l) in live[..patch].iter().enumerate() {
                if let Some(lr) = ratio(l, b0 + j) {
                    centre_px[seen] = lr;
                    seen += 1;
                }
            }
            let (mut ring, mut n_ring) = (0f32, 0f32);
            for (j, &l) in live.iter().enumerate().skip(patch) {
                if let Some(lr) = ratio(l, b0 + j) {
                    ring += lr[0] + lr[1] + lr[2];
                    n_ring += 3.0;
                }
            }
            let centre = patch_colour(&centre_px[..seen]);
            (seen * MIN_SEEN >= patch && n_ring > 0.0).then(|| (centre, ring / n_ring))
        })
        .collect()
}

/// A cell's mean log ratios: its central patch's (R, G, B) and its ring's luminance.
type Ratios = ([f32; 3], f32);

/// The mean log ratios of a patch's pixels, those brighter than the patch's mean luminance by
/// more than [`HIGHLIGHT`] left out.
fn patch_colour(px: &[[f32; 3]]) -> [f32; 3] {
    let lum = |p: &[f32; 3]| (p[0] + p[1] + p[2]) / 3.0;
    let mean_lum = px.iter().map(lum).sum::<f32>() / px.len().max(1) as f32;
    let (mut sum, mut count) = ([0f32; 3], 0f32);
    for p in px.iter().filter(|p| lum(p) <= mean_lum + HIGHLIGHT) {
        for k in 0..3 {
            sum[k] += p[k];
        }
        count += 1.0;
    }
    sum.map(|v| v / count.max(1.0))
}

/// The middle value of `v` (the upper middle of an even count), found by rank: the value with
/// as many below it as the middle position, at most. A neighbourhood holds a few dozen values,
/// where counting (branch-free, vectorised) beat partitioning, whose branches the data steered.
fn median(v: &[f32]) -> f32 {
    let mid = v.len() / 2;
    let rank = mid as u32;
    for &x in v {
        let below: u32 = v.iter().map(|&y| u32::from(y < x)).sum();
        let up_to: u32 = v.iter().map(|&y| u32::from(y <= x)).sum();
        if below <= rank && rank < up_to {
            return x;
        }
    }
    // Only values that are not numbers reach here (no logs of the frame are).
    let mut sorted = v.to_vec();
    sorted.sort_unstable_by(f32::total_cmp);
    sorted.get(mid).copied().unwrap_or(0.0)
}

/// The median cell of a frame's samples, per pattern position and channel (single-frame mode's
/// reference), by counting: the value a sort would put in the middle. One pass over the samples
/// in memory order fills every position's histograms; past [`TEMPLATE_CELLS`] cells, an even
/// spread of that many stands for the chip (the median of hundreds of cells moves by less than
/// a grey level, and counting every cell of a 35×35 chip cost more than the rest of detection).
fn template(live: &[[u8; 3]], n: usize, cells: usize, missing: &[bool]) -> Vec<[u8; 3]> {
    let stride = cells.div_ceil(TEMPLATE_CELLS).max(1);
    let electrode = |i: &usize| !missing.get(*i).copied().unwrap_or(false);
    let kept: Vec<usize> = (0..cells).step_by(stride).filter(electrode).collect();
    let cells = kept.len().max(1);
    let mut counts = vec![0u16; n * 3 * 256];
    for cell in kept.iter().filter_map(|&i| live.get(i * n..(i + 1) * n)) {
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
    pattern: Vec<(f32, f32, Part)>,
    /// The sample map for the frame size seen first (or the reference's).
    map: OnceLock<SampleMap>,
    /// The reference frame's samples, as logs.
    reference: Option<BaseLog>,
    /// The calibrated threshold, if any (else [`THRESHOLD`]).
    threshold: Option<f32>,
    /// Cells with no electrode (never scored or reported), row-major; empty: none.
    missing: Vec<bool>,
}

impl Detector {
    /// A single-frame detector (no reference: each frame is compared with its own median cell).
    pub fn single_frame(reg: Registration) -> Self {
        Self {
            reg,
            pattern: cell_pattern(sample_step(&reg)),
            map: OnceLock::new(),
            reference: None,
            threshold: None,
            missing: Vec::new(),
        }
    }

    /// A detector comparing against `empty`, a frame of the chip without droplets.
    pub fn with_reference(reg: Registration, empty: &RgbImage) -> Self {
        let map = SampleMap::new(&reg, empty.dimensions());
        let mut samples = Vec::new();
        map.read_into(empty, &mut samples);
        Self {
            reg,
            pattern: cell_pattern(sample_step(&reg)),
            map: OnceLock::from(map),
            reference: Some(BaseLog::of(&samples, true)),
            threshold: None,
            missing: Vec::new(),
        }
    }

    /// The same detector calling electrodes occupied from score `threshold` (a board's
    /// calibrated one) instead of [`THRESHOLD`]; a threshold that is not a positive number
    /// leaves the default.
    pub fn with_threshold(mut self, threshold: f32) -> Self {
        if threshold.is_finite() && threshold > 0.0 {
            self.threshold = Some(threshold);
        }
        self
    }

    /// The same detector leaving out the cells `missing` marks (row-major): no electrode there,
    /// so nothing is scored, reported or learnt from them. A mask of another size is ignored.
    pub fn with_missing(mut self, missing: &[bool]) -> Self {
        let (rows, cols) = self.reg.size();
        if missing.len() == rows * cols {
            self.missing = missing.to_vec();
        }
        self
    }

    /// The board's detector: against `reference` with the board's `calibrated` threshold
    /// (learnt against a reference frame, so it belongs to that mode), or single-frame with
    /// each frame's own threshold; the cells `missing` marks left out.
    pub fn for_board(
        reg: Registration,
        reference: Option<&RgbImage>,
        calibrated: Option<f32>,
        missing: &[bool],
    ) -> Self {
        let d = match reference {
            Some(r) => Detector::with_reference(reg, r),
            None => Detector::single_frame(reg),
        };
        let d = match (reference, calibrated) {
            (Some(_), Some(t)) => d.with_threshold(t),
            _ => d,
        };
        d.with_missing(missing)
    }

    /// The occupancy threshold in use.
    pub fn threshold(&self) -> f32 {
        self.threshold.unwrap_or(THRESHOLD)
    }

    fn is_missing(&self, i: usize) -> bool {
        self.missing.get(i).copied().unwrap_or(false)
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
        let patch = self.pattern.iter().filter(|p| p.2 == Part::Centre).count();
        let mut ratios = match &self.reference {
            Some(reference) => cell_ratios(&live, reference, patch, rows * cols),
            None => {
                let t = BaseLog::of(&template(&live, n, rows * cols, &self.missing), false);
                cell_ratios(&live, &t, patch, rows * cols)
            }
        };
        for (i, r) in ratios.iter_mut().enumerate() {
            if self.is_missing(i) {
                *r = None;
            }
        }
        let (t, from, score) = self.scores(&ratios, rows, cols);
        let scored = |i: usize| !self.is_missing(i);
        let occupied: Vec<bool> = (0..rows * cols).map(|i| scored(i) && score[i] >= t).collect();
        let mut ambiguous: Vec<Coord> = (0..rows * cols)
            .filter(|&i| scored(i))
            .filter(|&i| ratios[i].is_none() || (score[i] > t / AMBIGUITY && score[i] < t * AMBIGUITY))
            .map(|i| Coord::new(i / cols, i % cols))
            .collect();
        let droplets = occupied_groups(&occupied, rows, cols)
            .iter()
            .map(|group| {
                let best = group.iter().map(|i| score[*i]).fold(0.0, f32::max);
                DetectedDroplet::of_group(group, cols, best, t)
            })
            .collect();
        ambiguous.sort();
        ambiguous.dedup();
        Detection {
            rows,
            cols,
            score,
            occupied,
            droplets,
            ambiguous,
            threshold: t,
            threshold_from: from,
        }
    }

    /// The cells' scores (none for missing cells) and the threshold they are called at.
    fn scores(&self, ratios: &[Option<Ratios>], rows: usize, cols: usize) -> (f32, ThresholdFrom, Vec<f32>) {
        let (t, from) = match self.threshold {
            Some(t) => (t, ThresholdFrom::Calibrated),
            None => (THRESHOLD, ThresholdFrom::Default),
        };
        let mut score = cell_scores(ratios, rows, cols, t);
        for (i, s) in score.iter_mut().enumerate() {
            if self.is_missing(i) {
                *s = 0.0;
            }
        }
        (t, from, score)
    }
}

/// Each cell's droplet score against its surroundings. Lighting is a smooth field, estimated per
/// cell as the median of its neighbourhood; glare brightens a cell's centre above its
/// neighbours while a droplet darkens it, and neighbours share misregistration and pad texture,
/// so the meniscus ring is compared with theirs too. A droplet covering several electrodes would
/// bias its own cells' neighbourhoods, so the scores are taken again with the cells that look
/// occupied (`floor` and above) left out of the neighbourhoods, until that set settles.
fn cell_scores(ratios: &[Option<Ratios>], rows: usize, cols: usize, floor: f32) -> Vec<f32> {
    let terms: Vec<Option<Terms>> = ratios.iter().map(|r| r.map(Terms::of)).collect();
    let blind: Vec<bool> = ratios.iter().map(Option::is_none).collect();
    let mut excluded = blind.clone();
    let (mut score, mut wide, mut dirty) = (
        vec![0f32; rows * cols],
        vec![false; rows * cols],
        vec![true; rows * cols],
    );
    for _ in 0..4 {
        let sets = Sets {
            excluded: &excluded,
            blind: &blind,
            dirty: &dirty,
        };
        rescore(&terms, (rows, cols), sets, &mut score, &mut wide);
        let candidates: Vec<bool> = score.iter().zip(&blind).map(|(s, b)| *s >= floor || *b).collect();
        if candidates == excluded {
            break;
        }
        dirty = near_changes(&excluded, &candidates, (rows, cols), &wide);
        excluded = candidates;
    }
    score
}

/// A cell's values that are compared with its neighbours': luminance, colour shift (blue over
/// red) and how much darker its ring is than its centre, all as log ratios over the base.
#[derive(Debug, Clone, Copy)]
struct Terms {
    lum: f32,
    chroma: f32,
    meniscus: f32,
}

impl Terms {
    fn of((m, ring): Ratios) -> Self {
        let lum = (m[0] + m[1] + m[2]) / 3.0;
        Self {
            lum,
            chroma: m[2] - m[0],
            meniscus: lum - ring,
        }
    }
}

/// The cells of one scoring pass: left out of neighbourhoods, clipped, and to be rescored.
#[derive(Clone, Copy)]
struct Sets<'a> {
    excluded: &'a [bool],
    blind: &'a [bool],
    dirty: &'a [bool],
}

/// The cells whose score may change once `now` replaces `before` as the excluded set: those
/// within two cells of a change (their 5×5 neighbourhood changed) and those that had to widen.
fn near_changes(before: &[bool], now: &[bool], (rows, cols): (usize, usize), wide: &[bool]) -> Vec<bool> {
    let mut dirty = wide.to_vec();
    for i in (0..rows * cols).filter(|i| before[*i] != now[*i]) {
        let (r, c) = (i / cols, i % cols);
        for rr in r.saturating_sub(2)..(r + 3).min(rows) {
            for cc in c.saturating_sub(2)..(c + 3).min(cols) {
                dirty[rr * cols + cc] = true;
            }
        }
    }
    dirty
}

/// Fewest cells a neighbourhood's median is taken over.
const MIN_NEIGHBOURS: usize = 5;

/// The cells around (`r`, `c`) that are not `excluded`: its 5×5 neighbourhood, widened until it
/// holds [`MIN_NEIGHBOURS`] of them (a few clean neighbours tell the light better than many a
/// droplet covers), or else the 5×5 with only `blind` cells left out; true when it is not the
/// plain 5×5.
fn neighbourhood(at: (usize, usize), size: (usize, usize), sets: Sets, out: &mut Vec<usize>) -> bool {
    let ((r, c), (rows, cols)) = (at, size);
    let mut gather = |reach: usize, skip: &[bool]| {
        out.clear();
        for rr in r.saturating_sub(reach)..(r + reach + 1).min(rows) {
            for cc in c.saturating_sub(reach)..(c + reach + 1).min(cols) {
                let i = rr * cols + cc;
                if (rr, cc) != (r, c) && !skip[i] {
                    out.push(i);
                }
            }
        }
        out.len() >= MIN_NEIGHBOURS
    };
    if gather(2, sets.excluded) {
        return false;
    }
    if !(3..=rows.max(cols)).any(|reach| gather(reach, sets.excluded)) {
        gather(2, sets.blind);
    }
    true
}

/// One pass of [`cell_scores`] over the `dirty` cells, `excluded` cells left out of every
/// neighbourhood; records which cells' neighbourhoods had to widen.
fn rescore(terms: &[Option<Terms>], size: (usize, usize), sets: Sets, score: &mut [f32], wide: &mut [bool]) {
    let (rows, cols) = size;
    let mut around = Vec::with_capacity(49);
    let (mut neigh_l, mut neigh_c, mut neigh_m) = (Vec::new(), Vec::new(), Vec::new());
    for i in (0..rows * cols).filter(|i| sets.dirty[*i]) {
        wide[i] = neighbourhood((i / cols, i % cols), size, sets, &mut around);
        let Some(t) = terms[i] else {
            score[i] = 0.0;
            continue;
        };
        neigh_l.clear();
        neigh_c.clear();
        neigh_m.clear();
        for n in around.iter().filter_map(|j| terms[*j]) {
            neigh_l.push(n.lum);
            neigh_c.push(n.chroma);
            neigh_m.push(n.meniscus);
        }
        let lum = t.lum - median(&neigh_l);
        let chroma = t.chroma - median(&neigh_c);
        let meniscus = if lum < GLARE_LUM {
            (t.meniscus - median(&neigh_m)) / RING_UNIT
        } else {
            0.0
        };
        score[i] = (chroma.abs() / CHROMA_UNIT).max(-lum / DARK_UNIT).max(meniscus);
    }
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
