//! Finding the electrode array in a frame: the pads are the bright region; each of its four
//! edges is fitted as a straight line through the region's outline (points off the line, such as
//! glare touching the array, left out), the corners are where the lines meet, and the grid's own
//! pattern (the gaps between pads) places the array's outer edge half a gap beyond the pads'.
//! A frame without such a region, or whose region shows no grid of the profile's size, is
//! refused.

use super::VisionError;
use super::register::{CELL_PX, Registration};
use image::{GrayImage, Luma, RgbImage};
use imageproc::distance_transform::Norm;
use imageproc::region_labelling::{Connectivity, connected_components};

/// The array found in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FoundArray {
    /// The array's outer corners: TL, TR, BR, BL.
    pub corners: [[f64; 2]; 4],
    /// RMS distance, in pixels, of the pads' outline from the four fitted edges.
    pub residual_px: f64,
    /// How much darker the gaps between pads are than the pads (0–1 of the bright mask).
    pub grid_contrast: f64,
}

/// Least difference (grey levels) between the bright and dark classes of a frame with an array.
const MIN_LEVELS: f64 = 25.0;
/// Smallest share of the frame the array covers.
const MIN_AREA: f64 = 0.01;
/// Least darker share of gap points than pad points for the grid to count as found.
const MIN_GRID_CONTRAST: f64 = 0.25;
/// How far below the best gap contrast a margin may score and still count as aligned.
const PLATEAU: f64 = 0.03;
/// Distance from a candidate edge within which an outline point supports it, pixels.
const INLIER_PX: f64 = 2.0;
/// Widest gap between the pads' outline and the array's outer edge, in pitches.
const MAX_MARGIN: f64 = 0.25;

/// Finds the `rows`×`cols` array in `frame`.
pub fn find_array(frame: &RgbImage, rows: usize, cols: usize) -> Result<FoundArray, VisionError> {
    let mask = bright_mask(frame)?;
    let region = largest_region(&mask)?;
    let (w, h) = mask.dimensions();
    if region
        .iter()
        .any(|&(x, y)| x == 0 || y == 0 || x + 1 == w || y + 1 == h)
    {
        return Err(VisionError::NoArray(
            "the bright region runs off the frame's edge (is the whole array in view?)".into(),
        ));
    }
    let (edges, residual_px) = fit_edges(&region)?;
    let pads = corners_of(&edges).ok_or_else(|| VisionError::NoArray("the fitted edges do not meet".into()))?;
    Registration::from_corners(pads, rows, cols)
        .map_err(|_| VisionError::NoArray(format!("the pads' outline {pads:?} is not a quadrilateral")))?;
    let (corners, grid_contrast) = place_grid(&mask, pads, rows, cols);
    if grid_contrast < MIN_GRID_CONTRAST {
        return Err(VisionError::NoArray(format!(
            "no {rows}x{cols} grid of pads in the bright region (gap contrast {grid_contrast:.2}; is the profile's grid right?)"
        )));
    }
    Ok(FoundArray {
        corners,
        residual_px,
        grid_contrast,
    })
}

/// The pads: pixels brighter than the frame's Otsu level, or an error when the frame has no
/// contrast.
fn bright_mask(frame: &RgbImage) -> Result<GrayImage, VisionError> {
    let lum = GrayImage::from_fn(frame.width(), frame.height(), |x, y| {
        let p = frame.get_pixel(x, y);
        Luma([((u16::from(p[0]) + u16::from(p[1]) + u16::from(p[2])) / 3) as u8])
    });
    let t = imageproc::contrast::otsu_level(&lum);
    let (mut sum, mut n) = ([0f64; 2], [0f64; 2]);
    for p in lum.pixels() {
        let k = usize::from(p[0] > t);
        sum[k] += f64::from(p[0]);
        n[k] += 1.0;
    }
    if n[0] == 0.0 || n[1] == 0.0 || sum[1] / n[1] - sum[0] / n[0] < MIN_LEVELS {
        return Err(VisionError::NoArray(
            "the frame has no bright pads on a darker board".into(),
        ));
    }
    Ok(GrayImage::from_fn(lum.width(), lum.height(), |x, y| {
        Luma([if lum.get_pixel(x, y)[0] > t { 255 } else { 0 }])
    }))
}

/// The pixels of the largest bright region once the gaps between pads are closed.
fn largest_region(mask: &GrayImage) -> Result<Vec<(u32, u32)>, VisionError> {
    let closed = imageproc::morphology::close(mask, Norm::LInf, 4);
    let labels = connected_components(&closed, Connectivity::Eight, Luma([0u8]));
    let mut area = std::collections::HashMap::<u32, usize>::new();
    for p in labels.pixels().filter(|p| p[0] != 0) {
        *area.entry(p[0]).or_default() += 1;
    }
    let Some((&label, &n)) = area.iter().max_by_key(|(l, n)| (**n, std::cmp::Reverse(**l))) else {
        return Err(VisionError::NoArray("no bright region".into()));
    };
    let (w, h) = mask.dimensions();
    if (n as f64) < MIN_AREA * f64::from(w) * f64::from(h) {
        return Err(VisionError::NoArray(format!(
            "the largest bright region is {n} pixels, under {:.0}% of the frame",
            100.0 * MIN_AREA
        )));
    }
    Ok(labels
        .enumerate_pixels()
        .filter(|(_, _, p)| p[0] == label)
        .map(|(x, y, _)| (x, y))
        .collect())
}

/// A straight edge: across = slope·along + offset (along x for the top and bottom edges, along
/// y for the left and right).
#[derive(Debug, Clone, Copy)]
struct Edge {
    slope: f64,
    offset: f64,
}

/// The top, right, bottom and left edges fitted through the region's outline, and the RMS
/// distance of the outline points kept. The outline is taken twice: over the region's bounding
/// box, then between the corners the first fit found (glare touching the array widens the box).
fn fit_edges(region: &[(u32, u32)]) -> Result<([Edge; 4], f64), VisionError> {
    let (x0, x1) = (region.iter().map(|p| p.0).min(), region.iter().map(|p| p.0).max());
    let (y0, y1) = (region.iter().map(|p| p.1).min(), region.iter().map(|p| p.1).max());
    let (Some(x0), Some(x1), Some(y0), Some(y1)) = (x0, x1, y0, y1) else {
        return Err(VisionError::NoArray("no bright region".into()));
    };
    let (x0, x1, y0, y1) = (f64::from(x0), f64::from(x1) + 1.0, f64::from(y0), f64::from(y1) + 1.0);
    let mut spans = [(x0, x1), (y0, y1), (x0, x1), (y0, y1)];
    let mut fitted = None;
    for _ in 0..2 {
        let (edges, residual) = fit_once(region, spans)?;
        let c = corners_of(&edges).ok_or_else(|| VisionError::NoArray("the fitted edges do not meet".into()))?;
        spans = [
            (c[0][0], c[1][0]),
            (c[1][1], c[2][1]),
            (c[3][0], c[2][0]),
            (c[0][1], c[3][1]),
        ];
        fitted = Some((edges, residual));
    }
    fitted.ok_or_else(|| VisionError::NoArray("no bright region".into()))
}

/// One fit of the four edges through the outline over the middle 80% of each side's `spans`.
fn fit_once(region: &[(u32, u32)], spans: [(f64, f64); 4]) -> Result<([Edge; 4], f64), VisionError> {
    let outline = outlines(region, spans);
    let mut edges = [Edge {
        slope: 0.0,
        offset: 0.0,
    }; 4];
    let (mut sq, mut n) = (0.0, 0.0);
    for (k, points) in outline.iter().enumerate() {
        let (edge, kept) = robust_line(points).ok_or_else(|| {
            VisionError::NoArray(format!("the {} edge of the bright region is not straight", SIDES[k]))
        })?;
        edges[k] = edge;
        for &(a, c) in &kept {
            sq += (c - (edge.slope * a + edge.offset)).powi(2);
            n += 1.0;
        }
    }
    Ok((edges, (sq / n).sqrt()))
}

const SIDES: [&str; 4] = ["top", "right", "bottom", "left"];

/// The region's outline as (along, across) points per edge, over the middle 80% of each side's
/// span (along x for top and bottom, along y for right and left): the topmost and bottommost
/// pixel per column, the rightmost and leftmost per row.
fn outlines(region: &[(u32, u32)], spans: [(f64, f64); 4]) -> [Vec<(f64, f64)>; 4] {
    let mut extreme: [std::collections::BTreeMap<u32, u32>; 4] = Default::default();
    let within = |v: u32, (a, b): (f64, f64)| {
        let (lo, hi) = (a.min(b), a.max(b));
        let m = (hi - lo) / 10.0;
        (lo + m..=hi - m).contains(&(f64::from(v) + 0.5))
    };
    for &(x, y) in region {
        for (k, (along, across, keep_min)) in [(x, y, true), (y, x, false), (x, y, false), (y, x, true)]
            .into_iter()
            .enumerate()
        {
            if !within(along, spans[k]) {
                continue;
            }
            let e = extreme[k].entry(along).or_insert(across);
            *e = if keep_min { (*e).min(across) } else { (*e).max(across) };
        }
    }
    // A pixel's outer side is the region's edge: +0 for top/left, +1 for bottom/right.
    let outer = [0.0, 1.0, 1.0, 0.0];
    std::array::from_fn(|k| {
        extreme[k]
            .iter()
            .map(|(a, c)| (f64::from(*a) + 0.5, f64::from(*c) + outer[k]))
            .collect()
    })
}

/// A line through `points` robust to outliers (glare touching the array can cover a third of a
/// side): of the lines through pairs of points on an even spread, the one with the most points
/// within [`INLIER_PX`]; then least squares over the points within 2.5 robust deviations (and at
/// least 1.5 px) of the line, refitted; `None` when under half the points stay.
fn robust_line(points: &[(f64, f64)]) -> Option<(Edge, Vec<(f64, f64)>)> {
    let step = (points.len() / 24).max(1);
    let near = |e: &Edge| {
        points
            .iter()
            .filter(|&&(a, c)| (c - (e.slope * a + e.offset)).abs() <= INLIER_PX)
            .count()
    };
    let mut edge = (0..points.len())
        .step_by(step)
        .flat_map(|i| {
            (i + step..points.len())
                .step_by(step)
                .map(move |j| (points[i], points[j]))
        })
        .filter(|(p, q)| q.0 != p.0)
        .map(|(p, q)| {
            let slope = (q.1 - p.1) / (q.0 - p.0);
            Edge {
                slope,
                offset: p.1 - slope * p.0,
            }
        })
        .max_by_key(|e| near(e))?;
    let mut kept = Vec::new();
    for _ in 0..4 {
        let mut dev: Vec<f64> = points
            .iter()
            .map(|&(a, c)| (c - (edge.slope * a + edge.offset)).abs())
            .collect();
        let limit = (2.5 * 1.4826 * median_of(&mut dev)?).max(1.5);
        kept = points
            .iter()
            .copied()
            .filter(|&(a, c)| (c - (edge.slope * a + edge.offset)).abs() <= limit)
            .collect();
        edge = least_squares(&kept)?;
    }
    (kept.len() * 2 >= points.len() && kept.len() >= 4).then_some((edge, kept))
}

fn median_of(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable_by(mid, f64::total_cmp).1)
}

fn least_squares(points: &[(f64, f64)]) -> Option<Edge> {
    let n = points.len() as f64;
    let (sa, sc) = points.iter().fold((0.0, 0.0), |s, p| (s.0 + p.0, s.1 + p.1));
    let (ma, mc) = (sa / n, sc / n);
    let (saa, sac) = points.iter().fold((0.0, 0.0), |s, p| {
        (s.0 + (p.0 - ma).powi(2), s.1 + (p.0 - ma) * (p.1 - mc))
    });
    (saa > 0.0).then(|| {
        let slope = sac / saa;
        Edge {
            slope,
            offset: mc - slope * ma,
        }
    })
}

/// Where the fitted edges meet: TL, TR, BR, BL.
fn corners_of(edges: &[Edge; 4]) -> Option<[[f64; 2]; 4]> {
    let [top, right, bottom, left] = edges;
    // Horizontal edge y = a·x + b meets vertical edge x = c·y + d at x = c·(a·x + b) + d.
    let meet = |hz: &Edge, vt: &Edge| {
        let x = (vt.slope * hz.offset + vt.offset) / (1.0 - vt.slope * hz.slope);
        let p = [x, hz.slope * x + hz.offset];
        p.iter().all(|v| v.is_finite()).then_some(p)
    };
    Some([
        meet(top, left)?,
        meet(top, right)?,
        meet(bottom, right)?,
        meet(bottom, left)?,
    ])
}

/// The array's outer corners beyond the pads' outline `pads`, by the margin (per axis, in
/// pitches) that lines the grid's interior gaps up with the darkest lines of the mask, and that
/// fit's contrast (pad points' bright share minus gap points').
fn place_grid(mask: &GrayImage, pads: [[f64; 2]; 4], rows: usize, cols: usize) -> ([[f64; 2]; 4], f64) {
    let Ok(outline) = Registration::from_corners(pads, rows, cols) else {
        return (pads, 0.0);
    };
    let steps = (MAX_MARGIN / 0.005) as usize;
    // A sampled line lies inside a gap for a range of margins as wide as the gap: take the
    // middle of the range that scores (within a little) the best.
    let best = |vertical: bool| {
        let scored: Vec<(f64, f64)> = (0..=steps)
            .map(|s| {
                let m = s as f64 * 0.005;
                (m, gap_contrast(mask, &outline, rows, cols, m, vertical))
            })
            .collect();
        let top = scored.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        let near: Vec<f64> = scored.iter().filter(|p| p.1 >= top - PLATEAU).map(|p| p.0).collect();
        (near.iter().sum::<f64>() / near.len().max(1) as f64, top)
    };
    let ((mx, cx), (my, cy)) = (best(true), best(false));
    let (w, h) = (cols as f64, rows as f64);
    let at = |u: f64, v: f64| {
        let (x, y) = outline.chip_to_image((u * f64::from(CELL_PX)) as f32, (v * f64::from(CELL_PX)) as f32);
        [f64::from(x), f64::from(y)]
    };
    let corners = [at(-mx, -my), at(w + mx, -my), at(w + mx, h + my), at(-mx, h + my)];
    (corners, cx.min(cy))
}

/// With the array's edge `margin` pitches beyond the pads' outline, the bright share of points
/// at cell centres minus that of points on the interior gap lines (vertical: the lines between
/// columns; otherwise between rows).
fn gap_contrast(
    mask: &GrayImage,
    outline: &Registration,
    rows: usize,
    cols: usize,
    margin: f64,
    vertical: bool,
) -> f64 {
    let (lines, across) = if vertical { (cols, rows) } else { (rows, cols) };
    let pitch = (lines as f64 + 2.0 * margin) / lines as f64;
    let bright = |along: f64, at: f64| {
        let (u, v) = if vertical { (along, at) } else { (at, along) };
        let (x, y) = outline.chip_to_image((u * f64::from(CELL_PX)) as f32, (v * f64::from(CELL_PX)) as f32);
        let (x, y) = (x.floor() as i64, y.floor() as i64);
        let inside = x >= 0 && y >= 0 && (x as u32) < mask.width() && (y as u32) < mask.height();
        f64::from(u8::from(inside && mask.get_pixel(x as u32, y as u32)[0] > 0))
    };
    let (mut pad, mut gap, mut n) = (0.0, 0.0, 0.0);
    for k in 1..lines {
        let line = -margin + k as f64 * pitch;
        for j in 0..across * 8 {
            let at = (j as f64 + 0.5) / 8.0;
            gap += bright(line, at);
            pad += bright(line - pitch / 2.0, at);
            n += 1.0;
        }
    }
    if n == 0.0 { 1.0 } else { (pad - gap) / n }
}
