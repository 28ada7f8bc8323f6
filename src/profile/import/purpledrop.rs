//! PurpleDrop board definitions (JSON). `layout.grid` is a 2-D array of pin numbers (`null` for
//! no electrode), or `layout.grids` a list of `{origin, pitch, pins}`; several grids are merged
//! when they share a pitch and sit on its lattice, else refused. Peripherals of class
//! `reservoir` become reservoirs whose port is the grid electrode nearest the peripheral's
//! origin (grid units, electrode centres at whole numbers); `registration.control_points`
//! (grid → image) give the camera corners through a fitted homography.

use super::{Draft, ImportError};
use crate::chip::Coord;
use crate::profile::Camera;
use serde_json::Value;

/// Rows of optional pin numbers (`None`: no electrode there).
type PinRows = Vec<Vec<Option<usize>>>;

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
    let (pins, pitch) = grid_pins(layout, file)?;
    let mut d = Draft {
        rows: pins.len(),
        cols: pins.iter().map(Vec::len).max().unwrap_or(0),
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
    reservoirs(layout, pitch, &mut d, file)?;
    if doc
        .get("oversized_electrodes")
        .and_then(Value::as_array)
        .is_some_and(|a| !a.is_empty())
    {
        d.notes
            .push("oversized_electrodes (capacitance gain hints): not mapped".into());
    }
    d.camera = camera(&doc, &d, resolution, file)?;
    if d.camera.is_none() && doc.pointer("/registration/control_points").is_some() {
        d.notes
            .push("registration control points found: give --resolution WxH to write [camera] corners".into());
    }
    if doc.pointer("/registration/fiducials").is_some() {
        d.notes.push("fiducials (April tags): not mapped".into());
    }
    Ok(d)
}

/// The merged pin array (rows of optional pins) and the grid pitch.
fn grid_pins(layout: &Value, file: &str) -> Result<(PinRows, f64), ImportError> {
    if let Some(grid) = layout.get("grid") {
        return Ok((pin_rows(grid, "layout.grid", file)?, 1.0));
    }
    let grids = layout
        .get("grids")
        .and_then(Value::as_array)
        .ok_or_else(|| ImportError::Malformed {
            path: file.into(),
            at: "layout".into(),
            reason: "has neither `grid` nor `grids`".into(),
        })?;
    let mut placed = Vec::new();
    let mut pitch: Option<f64> = None;
    for (k, g) in grids.iter().enumerate() {
        let at = format!("layout.grids[{k}]");
        let p = grid_pitch(g, &at, file)?;
        if pitch.is_some_and(|q| (q - p).abs() > 1e-9) {
            return Err(ImportError::NotMapped {
                path: file.into(),
                reason: format!("{at} has pitch {p}, another grid {}", pitch.unwrap_or(p)),
            });
        }
        pitch = Some(p);
        let (dx, dy) = grid_offset(g, p, &at, file)?;
        placed.push((
            dy,
            dx,
            pin_rows(g.get("pins").unwrap_or(&Value::Null), &format!("{at}.pins"), file)?,
        ));
    }
    Ok((merge(&placed, file)?, pitch.unwrap_or(1.0)))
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

/// A grid's `origin` in whole pitches (column, row) from the array's corner: on the pitch's
/// lattice, not negative, and inside the largest array a profile holds.
fn grid_offset(g: &Value, pitch: f64, at: &str, file: &str) -> Result<(usize, usize), ImportError> {
    let origin: Vec<f64> = g
        .get("origin")
        .and_then(Value::as_array)
        .map(|o| o.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_else(|| vec![0.0, 0.0]);
    let side = crate::profile::validate::MAX_SIDE as f64;
    let steps = |v: f64| {
        let s = v / pitch;
        ((s - s.round()).abs() < 1e-6 && (0.0..side).contains(&s.round())).then_some(s.round() as usize)
    };
    match (
        origin.first().copied().and_then(steps),
        origin.get(1).copied().and_then(steps),
    ) {
        (Some(dx), Some(dy)) if origin.len() == 2 => Ok((dx, dy)),
        _ => Err(ImportError::NotMapped {
            path: file.into(),
            reason: format!(
                "{at}'s origin {origin:?} is not a point [x, y] on the pitch's lattice within {side}x{side} pitches"
            ),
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
                    p => p
                        .as_u64()
                        .filter(|&n| n < 4096)
                        .map(|n| Some(n as usize))
                        .ok_or_else(|| bad(format!("[{r}][{c}] = {p}: a pin is a number 0..4095 or null"))),
                })
                .collect()
        })
        .collect()
}

/// Reservoir peripherals; other classes are noted.
fn reservoirs(layout: &Value, pitch: f64, d: &mut Draft, file: &str) -> Result<(), ImportError> {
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
            .map(|o| o.iter().filter_map(Value::as_f64).map(|v| v / pitch).collect())
            .unwrap_or_default();
        let [x, y] = origin[..] else {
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
        match nearest_edge_electrode(d, x, y) {
            Some(port) => d.reservoirs.push((format!("R{id}"), String::new(), port, pins, false)),
            None => d.notes.push(format!(
                "reservoir {id} at ({x}, {y}) is not beside an edge electrode of the grid: not mapped"
            )),
        }
    }
    Ok(())
}

/// The edge electrode whose centre is nearest (x, y), if within one and a half pitches.
fn nearest_edge_electrode(d: &Draft, x: f64, y: f64) -> Option<Coord> {
    let edge = |c: &Coord| c.row == 0 || c.col == 0 || c.row + 1 == d.rows || c.col + 1 == d.cols;
    (0..d.rows)
        .flat_map(|r| (0..d.cols).map(move |c| Coord::new(r, c)))
        .filter(|c| edge(c) && !d.missing.contains(c))
        .map(|c| (((c.col as f64 - x).powi(2) + (c.row as f64 - y).powi(2)).sqrt(), c))
        .filter(|(dist, _)| *dist <= 1.5)
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c)| c)
}

/// Camera corners from the control points, when there are four or more and a resolution.
fn camera(doc: &Value, d: &Draft, resolution: Option<[u32; 2]>, file: &str) -> Result<Option<Camera>, ImportError> {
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
    let (w, hgt) = (d.cols as f64 - 0.5, d.rows as f64 - 0.5);
    let corners = [[-0.5, -0.5], [w, -0.5], [w, hgt], [-0.5, hgt]].map(|p| apply(&h, p));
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
