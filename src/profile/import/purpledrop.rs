//! PurpleDrop board definitions (JSON). `layout.grid` is a 2-D array of pin numbers (`null` or
//! -1 for no electrode), or `layout.grids` a list of `{origin, pitch, pins}` in board units
//! (mm). As in PurpleDrop's own layout code, cell (row, col) of a grid spans
//! `(col, row) * pitch + origin` to one pitch further: a whole coordinate is an electrode's
//! top-left corner, its centre half a pitch in. A profile is one square lattice, so the grids
//! of the pitch with the most electrodes that sit on one lattice are imported and every other
//! grid is named as not mapped; rows and columns with no electrode at the array's edges are
//! left out. Peripherals of class `reservoir` become reservoirs whose port is the edge
//! electrode nearest the peripheral's origin; `registration.control_points` (board → image)
//! give the camera corners (the array's outer edge) through a fitted homography.

use super::{Draft, ImportError};
use crate::chip::Coord;
use crate::profile::Camera;
use serde_json::Value;

/// Rows of optional pin numbers (`None`: no electrode there).
type PinRows = Vec<Vec<Option<usize>>>;

/// Where the imported array lies on the board: the outer corner of its cell (0, 0) and the
/// pitch, in board units.
#[derive(Debug, Clone, Copy)]
struct Lattice {
    origin: [f64; 2],
    pitch: f64,
}

impl Lattice {
    /// Board point (x, y) in cells of the array (its cell (r, c) spans c..c+1, r..r+1).
    fn cells(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        [(x - self.origin[0]) / self.pitch, (y - self.origin[1]) / self.pitch]
    }

    /// Cell coordinates (x, y) as a board point.
    fn board(&self, [u, v]: [f64; 2]) -> [f64; 2] {
        [self.origin[0] + u * self.pitch, self.origin[1] + v * self.pitch]
    }
}

pub(super) fn parse(text: &str, file: &str, resolution: Option<[u32; 2]>) -> Result<Draft, ImportError> {
    let bad = |at: &str, reason: String| ImportError::Malformed {
        path: file.into(),
        at: at.into(),
        reason,
    };
    let doc: Value = serde_json::from_str(text).map_err(|e| bad(&format!("line {}", e.line()), e.to_string()))?;
    let layout = doc
        .get("layout")
        .ok_or_else(|| bad("layout", "missing: not a PurpleDrop board definition".into()))?;
    let mut notes = Vec::new();
    let (pins, lattice) = grid_pins(layout, file, &mut notes)?;
    let (pins, lattice) = trim(pins, lattice);
    let mut d = Draft {
        rows: pins.len(),
        cols: pins.iter().map(Vec::len).max().unwrap_or(0),
        notes,
        ..Draft::default()
    };
    let side = crate::profile::validate::MAX_SIDE;
    if d.rows > side || d.cols > side {
        return Err(ImportError::NotMapped {
            path: file.into(),
            reason: format!("the grid is {}x{}, more than {side}x{side}", d.rows, d.cols),
        });
    }
    for (r, row) in pins.iter().enumerate() {
        for c in 0..d.cols {
            match row.get(c).copied().flatten() {
                Some(pin) => d.pins.push((Coord::new(r, c), pin)),
                None => d.missing.push(Coord::new(r, c)),
            }
        }
    }
    reservoirs(layout, lattice, &mut d, file)?;
    note_extras(&doc, &mut d);
    d.camera = camera(&doc, &d, lattice, resolution, file)?;
    if d.camera.is_none() && doc.pointer("/registration/control_points").is_some() {
        d.notes
            .push("registration control points found: give --resolution WxH to write [camera] corners".into());
    }
    Ok(d)
}

/// The parts of a board file a profile has no place for.
fn note_extras(doc: &Value, d: &mut Draft) {
    if doc
        .get("oversized_electrodes")
        .and_then(Value::as_array)
        .is_some_and(|a| !a.is_empty())
    {
        d.notes
            .push("oversized_electrodes (capacitance gain hints): not mapped".into());
    }
    if doc.pointer("/registration/fiducials").is_some() {
        d.notes.push("fiducials (April tags): not mapped".into());
    }
}

/// Leaves out the rows and columns with no electrode at the array's edges (a board's grid is
/// often padded), moving the lattice's origin with them.
fn trim(pins: PinRows, lattice: Lattice) -> (PinRows, Lattice) {
    let cols = pins.iter().map(Vec::len).max().unwrap_or(0);
    let has = |r: usize, c: usize| pins.get(r).and_then(|row| row.get(c)).copied().flatten().is_some();
    let used_rows: Vec<usize> = (0..pins.len()).filter(|&r| (0..cols).any(|c| has(r, c))).collect();
    let used_cols: Vec<usize> = (0..cols).filter(|&c| (0..pins.len()).any(|r| has(r, c))).collect();
    let (Some(&r0), Some(&r1), Some(&c0), Some(&c1)) =
        (used_rows.first(), used_rows.last(), used_cols.first(), used_cols.last())
    else {
        return (pins, lattice);
    };
    let trimmed = (r0..=r1)
        .map(|r| (c0..=c1).map(|c| pins[r].get(c).copied().flatten()).collect())
        .collect();
    let origin = lattice.board([c0 as f64, r0 as f64]);
    (trimmed, Lattice { origin, ..lattice })
}

/// The merged pin array (rows of optional pins) and where it lies; grids that are not on its
/// lattice are noted.
fn grid_pins(layout: &Value, file: &str, notes: &mut Vec<String>) -> Result<(PinRows, Lattice), ImportError> {
    if let Some(grid) = layout.get("grid") {
        let lattice = Lattice {
            origin: [0.0, 0.0],
            pitch: 1.0,
        };
        return Ok((pin_rows(grid, "layout.grid", file)?, lattice));
    }
    let grids = layout
        .get("grids")
        .and_then(Value::as_array)
        .ok_or_else(|| ImportError::Malformed {
            path: file.into(),
            at: "layout".into(),
            reason: "has neither `grid` nor `grids`".into(),
        })?;
    let mut read = Vec::new();
    for (k, g) in grids.iter().enumerate() {
        let at = format!("layout.grids[{k}]");
        let pitch = grid_pitch(g, &at, file)?;
        let origin = grid_origin(g, &at, file)?;
        let pins = pin_rows(g.get("pins").unwrap_or(&Value::Null), &format!("{at}.pins"), file)?;
        read.push(Grid { pitch, origin, pins });
    }
    let (chosen, lattice) = choose_lattice(&read, notes);
    let placed: Vec<(usize, usize, PinRows)> = chosen
        .iter()
        .map(|&(k, dx, dy)| (dy, dx, read[k].pins.clone()))
        .collect();
    Ok((merge(&placed, file)?, lattice))
}

/// One grid as read.
struct Grid {
    pitch: f64,
    origin: [f64; 2],
    pins: PinRows,
}

impl Grid {
    fn electrodes(&self) -> usize {
        self.pins.iter().flatten().filter(|p| p.is_some()).count()
    }
}

/// The grids imported, as (index, column and row offset in pitches), and their lattice: the
/// pitch with the most electrodes, the grid with the most of them as the reference, and every
/// grid of that pitch whose origin is on the reference's lattice. The rest are noted.
fn choose_lattice(grids: &[Grid], notes: &mut Vec<String>) -> (Vec<(usize, usize, usize)>, Lattice) {
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0);
    let total = |p: f64| {
        grids
            .iter()
            .filter(|g| same(g.pitch, p))
            .map(Grid::electrodes)
            .sum::<usize>()
    };
    let pitch = grids.iter().map(|g| g.pitch).max_by_key(|&p| total(p)).unwrap_or(1.0);
    let reference = (0..grids.len())
        .filter(|&k| same(grids[k].pitch, pitch))
        .max_by_key(|&k| grids[k].electrodes());
    let Some(reference) = reference else {
        return (
            Vec::new(),
            Lattice {
                origin: [0.0, 0.0],
                pitch,
            },
        );
    };
    let base = grids[reference].origin;
    let mut on = Vec::new();
    for (k, g) in grids.iter().enumerate() {
        let steps = [(g.origin[0] - base[0]) / pitch, (g.origin[1] - base[1]) / pitch];
        let whole = steps.iter().all(|s| (s - s.round()).abs() < 1e-6);
        match (same(g.pitch, pitch), whole) {
            (true, true) => on.push((k, steps[0].round() as i64, steps[1].round() as i64)),
            (false, _) => notes.push(format!(
                "layout.grids[{k}] ({} electrodes, pitch {}): not mapped: a profile is one square lattice, and layout.grids[{reference}]'s pitch {pitch} has the most electrodes",
                g.electrodes(),
                g.pitch
            )),
            (true, false) => notes.push(format!(
                "layout.grids[{k}] ({} electrodes): not mapped: its origin {:?} is off layout.grids[{reference}]'s lattice (pitch {pitch} from {base:?})",
                g.electrodes(),
                g.origin
            )),
        }
    }
    let (min_x, min_y) = (
        on.iter().map(|o| o.1).min().unwrap_or(0),
        on.iter().map(|o| o.2).min().unwrap_or(0),
    );
    let lattice = Lattice {
        origin: [base[0] + min_x as f64 * pitch, base[1] + min_y as f64 * pitch],
        pitch,
    };
    let placed = on
        .into_iter()
        .map(|(k, x, y)| (k, (x - min_x) as usize, (y - min_y) as usize))
        .collect();
    (placed, lattice)
}

/// A grid's `pitch` (a number, or its first element): finite and positive; 1 when absent.
fn grid_pitch(g: &Value, at: &str, file: &str) -> Result<f64, ImportError> {
    let Some(v) = g.get("pitch") else {
        return Ok(1.0);
    };
    let p = v.as_f64().or_else(|| v.as_array()?.first()?.as_f64());
    p.filter(|p| p.is_finite() && *p > 0.0)
        .ok_or_else(|| ImportError::Malformed {
            path: file.into(),
            at: format!("{at}.pitch"),
            reason: format!(
                "{}: a pitch is a positive number",
                crate::profile::shown(&v.to_string())
            ),
        })
}

/// A grid's `origin` [x, y] in board units: two finite numbers ([0, 0] when absent).
fn grid_origin(g: &Value, at: &str, file: &str) -> Result<[f64; 2], ImportError> {
    let Some(v) = g.get("origin") else {
        return Ok([0.0, 0.0]);
    };
    let o: Vec<f64> = v
        .as_array()
        .map(|o| o.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default();
    match o[..] {
        [x, y] if x.is_finite() && y.is_finite() && x.abs() < 1e9 && y.abs() < 1e9 => Ok([x, y]),
        _ => Err(ImportError::Malformed {
            path: file.into(),
            at: format!("{at}.origin"),
            reason: format!("{}: an origin is a point [x, y]", crate::profile::shown(&v.to_string())),
        }),
    }
}

/// The grids' pins in one array; refused when it is too large or two grids claim one cell.
fn merge(placed: &[(usize, usize, PinRows)], file: &str) -> Result<PinRows, ImportError> {
    let rows = placed.iter().map(|(dy, _, p)| dy + p.len()).max().unwrap_or(0);
    let cols = placed
        .iter()
        .map(|(_, dx, p)| dx + p.iter().map(Vec::len).max().unwrap_or(0))
        .max()
        .unwrap_or(0);
    let side = crate::profile::validate::MAX_SIDE;
    if rows > side || cols > side {
        return Err(ImportError::NotMapped {
            path: file.into(),
            reason: format!("the grids span {rows}x{cols}, more than {side}x{side}"),
        });
    }
    let mut merged: PinRows = vec![vec![None; cols]; rows];
    let mut owner = vec![vec![None; cols]; rows];
    for (k, (dy, dx, p)) in placed.iter().enumerate() {
        for (r, row) in p.iter().enumerate() {
            for (c, pin) in row.iter().enumerate().filter(|(_, pin)| pin.is_some()) {
                let (y, x) = (dy + r, dx + c);
                if let Some(j) = owner[y][x] {
                    return Err(ImportError::NotMapped {
                        path: file.into(),
                        reason: format!(
                            "layout.grids[{j}] and layout.grids[{k}] both have an electrode at grid cell ({y}, {x})"
                        ),
                    });
                }
                owner[y][x] = Some(k);
                merged[y][x] = *pin;
            }
        }
    }
    Ok(merged)
}

fn pin_rows(v: &Value, at: &str, file: &str) -> Result<PinRows, ImportError> {
    let bad = |reason: String| ImportError::Malformed {
        path: file.into(),
        at: at.into(),
        reason,
    };
    let rows = v.as_array().ok_or_else(|| bad("must be an array of rows".into()))?;
    rows.iter()
        .enumerate()
        .map(|(r, row)| {
            let cells = row.as_array().ok_or_else(|| bad(format!("row {r} is not an array")))?;
            cells
                .iter()
                .enumerate()
                .map(|(c, pin)| match pin {
                    Value::Null => Ok(None),
                    p if p.as_i64() == Some(-1) => Ok(None),
                    p => p
                        .as_u64()
                        .filter(|&n| n < 4096)
                        .map(|n| Some(n as usize))
                        .ok_or_else(|| {
                            bad(format!(
                                "[{r}][{c}] = {p}: a pin is a number 0..4095, or null or -1 for no electrode"
                            ))
                        }),
                })
                .collect()
        })
        .collect()
}

/// Reservoir peripherals; other classes are noted.
fn reservoirs(layout: &Value, lattice: Lattice, d: &mut Draft, file: &str) -> Result<(), ImportError> {
    let Some(list) = layout.get("peripherals").and_then(Value::as_array) else {
        return Ok(());
    };
    for (k, p) in list.iter().enumerate() {
        let class = p.get("class").and_then(Value::as_str).unwrap_or("?");
        let id = p
            .get("id")
            .map_or(k.to_string(), |v| v.to_string().trim_matches('"').to_string());
        if class != "reservoir" {
            d.notes
                .push(format!("peripheral {k} ({class} {id}): only reservoirs are mapped"));
            continue;
        }
        let origin: Vec<f64> = p
            .get("origin")
            .and_then(Value::as_array)
            .map(|o| o.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default();
        let [bx, by] = origin[..] else {
            return Err(ImportError::Malformed {
                path: file.into(),
                at: format!("layout.peripherals[{k}].origin"),
                reason: "a reservoir needs an origin [x, y]".into(),
            });
        };
        let pins: Vec<usize> = p
            .get("electrodes")
            .and_then(Value::as_array)
            .map(|e| {
                e.iter()
                    .filter_map(|e| e.get("pin")?.as_u64())
                    .map(|n| n as usize)
                    .collect()
            })
            .unwrap_or_default();
        let [x, y] = lattice.cells([bx, by]);
        match nearest_edge_electrode(d, x, y) {
            Some(port) => d.reservoirs.push((format!("R{id}"), String::new(), port, pins, false)),
            None => d.notes.push(format!(
                "reservoir {id} at ({bx}, {by}) is not beside an edge electrode of the imported grid: not mapped"
            )),
        }
    }
    Ok(())
}

/// The edge electrode (on the array's edge or beside a cell with no electrode, as a profile's
/// port must be) whose centre, half a cell in from its corner, is nearest (x, y) in cells, if
/// within one and a half pitches.
fn nearest_edge_electrode(d: &Draft, x: f64, y: f64) -> Option<Coord> {
    let beside_missing = |c: &Coord| {
        [(0, 1), (2, 1), (1, 0), (1, 2)].iter().any(|&(dr, dc)| {
            let (r, k) = ((c.row + dr).checked_sub(1), (c.col + dc).checked_sub(1));
            r.zip(k).is_some_and(|(r, k)| d.missing.contains(&Coord::new(r, k)))
        })
    };
    let edge = |c: &Coord| c.row == 0 || c.col == 0 || c.row + 1 == d.rows || c.col + 1 == d.cols || beside_missing(c);
    (0..d.rows)
        .flat_map(|r| (0..d.cols).map(move |c| Coord::new(r, c)))
        .filter(|c| edge(c) && !d.missing.contains(c))
        .map(|c| {
            let (cx, cy) = (c.col as f64 + 0.5, c.row as f64 + 0.5);
            (((cx - x).powi(2) + (cy - y).powi(2)).sqrt(), c)
        })
        .filter(|(dist, _)| *dist <= 1.5)
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c)| c)
}

/// Camera corners from the control points, when there are four or more and a resolution.
fn camera(
    doc: &Value,
    d: &Draft,
    lattice: Lattice,
    resolution: Option<[u32; 2]>,
    file: &str,
) -> Result<Option<Camera>, ImportError> {
    let Some(points) = doc.pointer("/registration/control_points").and_then(Value::as_array) else {
        return Ok(None);
    };
    let pair = |v: &Value, key: &str| -> Option<[f64; 2]> {
        let a = v.get(key)?.as_array()?;
        Some([a.first()?.as_f64()?, a.get(1)?.as_f64()?])
    };
    let pairs: Vec<([f64; 2], [f64; 2])> = points
        .iter()
        .filter_map(|p| Some((pair(p, "grid")?, pair(p, "image")?)))
        .collect();
    if pairs.len() < 4 {
        return Err(ImportError::Malformed {
            path: file.into(),
            at: "registration.control_points".into(),
            reason: format!("{} usable points; a homography needs 4", pairs.len()),
        });
    }
    let Some(h) = homography(&pairs) else {
        return Err(ImportError::Malformed {
            path: file.into(),
            at: "registration.control_points".into(),
            reason: "the points are degenerate (three or more on a line)".into(),
        });
    };
    let Some(resolution) = resolution else {
        return Ok(None);
    };
    // The array's outer edge: cell (0, 0)'s corner to the far corner of the last cell.
    let (w, hgt) = (d.cols as f64, d.rows as f64);
    let corners = [[0.0, 0.0], [w, 0.0], [w, hgt], [0.0, hgt]].map(|p| apply(&h, lattice.board(p)));
    Ok(Some(Camera {
        device: "/dev/video0".into(),
        resolution,
        corners,
        threshold: None,
    }))
}

/// The homography mapping each `(from, to)` pair, by least squares on its 8 unknowns (h33 = 1).
fn homography(pairs: &[([f64; 2], [f64; 2])]) -> Option<[f64; 9]> {
    let mut ata = [[0.0f64; 8]; 8];
    let mut atb = [0.0f64; 8];
    for &([x, y], [u, v]) in pairs {
        for (row, rhs) in [
            ([x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y], u),
            ([0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y], v),
        ] {
            for i in 0..8 {
                atb[i] += row[i] * rhs;
                for j in 0..8 {
                    ata[i][j] += row[i] * row[j];
                }
            }
        }
    }
    let h = solve(ata, atb)?;
    Some([h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0])
}

/// Gaussian elimination with partial pivoting; `None` for a singular system.
fn solve(mut a: [[f64; 8]; 8], mut b: [f64; 8]) -> Option<[f64; 8]> {
    for col in 0..8 {
        let pivot = (col..8).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-9 {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        let (top, rest) = a.split_at_mut(col + 1);
        let pivot_row = top[col];
        for (k, row) in rest.iter_mut().enumerate() {
            let f = row[col] / pivot_row[col];
            for (x, p) in row.iter_mut().zip(pivot_row).skip(col) {
                *x -= f * p;
            }
            b[col + 1 + k] -= f * b[col];
        }
    }
    let mut x = [0.0; 8];
    for r in (0..8).rev() {
        let s: f64 = (r + 1..8).map(|c| a[r][c] * x[c]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

fn apply(h: &[f64; 9], [x, y]: [f64; 2]) -> [f64; 2] {
    let w = h[6] * x + h[7] * y + h[8];
    [(h[0] * x + h[1] * y + h[2]) / w, (h[3] * x + h[4] * y + h[5]) / w]
}
