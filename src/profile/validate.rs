//! Range and consistency checks on a parsed profile; every error names the key and the value.

use super::{Lowering, Profile, ProfileError, Wiring};
use crate::chip::Coord;

/// Largest array a profile may describe, per side.
pub const MAX_SIDE: usize = 64;
/// Most relays one reservoir drives (PurpleDrop's open-top inputs have seven electrodes).
pub const MAX_RESERVOIR_RELAYS: usize = 8;

/// Highest drive voltage any profile may set, Vpp (a safety ceiling for the relays).
pub const MAX_VPP: f64 = 400.0;

struct Checker<'a> {
    file: &'a str,
}

impl Checker<'_> {
    fn fail(&self, key: impl Into<String>, value: impl ToString, reason: impl Into<String>) -> ProfileError {
        ProfileError::Invalid {
            file: self.file.to_string(),
            key: key.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

fn show(c: [usize; 2]) -> String {
    format!("[{}, {}]", c[0], c[1])
}

/// Checks every range and cross-reference in `p`; `file` names the profile in the error.
pub fn validate(p: &Profile, file: &str) -> Result<(), ProfileError> {
    let ck = Checker { file };
    if p.name.trim().is_empty() {
        return Err(ck.fail("name", &p.name, "must not be empty"));
    }
    let hidden = |c: char| c.is_control() || super::is_bidi_control(c);
    if p.name.chars().any(hidden) || p.description.chars().any(|c| hidden(c) && c != '\n') {
        let key = if p.name.chars().any(hidden) {
            "name"
        } else {
            "description"
        };
        return Err(ck.fail(
            key,
            "(text with control characters)",
            "must not contain control characters or escapes",
        ));
    }
    if let Some(serial) = &p.serial {
        let ok =
            (1..=64).contains(&serial.chars().count()) && !serial.chars().any(|c| c.is_control() || c.is_whitespace());
        if !ok {
            return Err(ck.fail(
                "serial",
                serial,
                "must be 1 to 64 characters without spaces or control characters",
            ));
        }
    }
    let (rows, cols) = (p.grid.rows, p.grid.cols);
    if !(2..=MAX_SIDE).contains(&rows) {
        return Err(ck.fail("grid.rows", rows, format!("must be between 2 and {MAX_SIDE}")));
    }
    if !(2..=MAX_SIDE).contains(&cols) {
        return Err(ck.fail("grid.cols", cols, format!("must be between 2 and {MAX_SIDE}")));
    }
    let in_bounds = |c: [usize; 2]| c[0] < rows && c[1] < cols;
    for (i, m) in p.grid.missing.iter().enumerate() {
        if !in_bounds(*m) {
            return Err(ck.fail(
                format!("grid.missing[{i}]"),
                show(*m),
                format!("outside the {rows}x{cols} array"),
            ));
        }
        if p.grid.missing[..i].contains(m) {
            return Err(ck.fail(format!("grid.missing[{i}]"), show(*m), "listed twice"));
        }
    }
    let grid = p.grid();
    if !grid.coords().any(|c| grid.is_electrode(c)) {
        return Err(ck.fail(
            "grid.missing",
            format!("{} entries", p.grid.missing.len()),
            "leaves no electrode",
        ));
    }
    check_reservoirs(p, &ck, &grid)?;
    check_modules(p, &ck)?;
    check_drive(p, &ck)?;
    check_wiring(p, &ck, &grid)?;
    check_camera(p, &ck)?;
    check_simulator(p, &ck)?;
    if !(1..=10_000).contains(&p.routing.stall_cycles) {
        return Err(ck.fail(
            "routing.stall_cycles",
            p.routing.stall_cycles,
            "must be between 1 and 10000",
        ));
    }
    Ok(())
}

fn check_reservoirs(p: &Profile, ck: &Checker, grid: &crate::chip::Grid) -> Result<(), ProfileError> {
    let (rows, cols) = (p.grid.rows, p.grid.cols);
    for (i, r) in p.reservoirs.iter().enumerate() {
        for (key, text) in [("id", &r.id), ("reagent", &r.reagent)] {
            if text.chars().any(|c| c.is_control() || super::is_bidi_control(c)) {
                return Err(ck.fail(
                    format!("reservoirs[{i}].{key}"),
                    super::shown(text),
                    "must not contain control characters or escapes",
                ));
            }
        }
        if r.id.trim().is_empty() {
            return Err(ck.fail(format!("reservoirs[{i}].id"), &r.id, "must not be empty"));
        }
        if p.reservoirs[..i].iter().any(|o| o.id.eq_ignore_ascii_case(&r.id)) {
            return Err(ck.fail(format!("reservoirs[{i}].id"), &r.id, "used by another reservoir"));
        }
        let port = Coord::new(r.port[0], r.port[1]);
        if !grid.in_bounds(port) {
            return Err(ck.fail(
                format!("reservoirs[{i}].port"),
                show(r.port),
                format!("outside the {rows}x{cols} array"),
            ));
        }
        if !grid.is_electrode(port) {
            return Err(ck.fail(format!("reservoirs[{i}].port"), show(r.port), "is a missing electrode"));
        }
        let on_edge = port.row == 0 || port.col == 0 || port.row == rows - 1 || port.col == cols - 1;
        let beside_hole = crate::chip::Dir::ALL
            .into_iter()
            .filter_map(|d| port.step(d))
            .any(|n| grid.in_bounds(n) && !grid.is_electrode(n));
        if !on_edge && !beside_hole {
            return Err(ck.fail(
                format!("reservoirs[{i}].port"),
                show(r.port),
                "must be an electrode on the array's edge or beside a missing electrode",
            ));
        }
        if let Some(j) = p.reservoirs[..i].iter().position(|o| o.port == r.port) {
            let other = &p.reservoirs[j].id;
            return Err(ck.fail(
                format!("reservoirs[{i}].port"),
                show(r.port),
                format!("is also reservoir {other}'s port"),
            ));
        }
        if !(1..=MAX_RESERVOIR_RELAYS).contains(&r.relays) {
            return Err(ck.fail(
                format!("reservoirs[{i}].relays"),
                r.relays,
                format!("must be between 1 and {MAX_RESERVOIR_RELAYS}"),
            ));
        }
    }
    Ok(())
}

fn check_modules(p: &Profile, ck: &Checker) -> Result<(), ProfileError> {
    let (rows, cols) = (p.grid.rows, p.grid.cols);
    for (i, m) in p.modules.iter().enumerate() {
        if m.name.chars().any(|c| c.is_control() || super::is_bidi_control(c)) {
            return Err(ck.fail(
                format!("modules[{i}].name"),
                super::shown(&m.name),
                "must not contain control characters or escapes",
            ));
        }
        if m.size[0] == 0 || m.size[1] == 0 {
            return Err(ck.fail(format!("modules[{i}].size"), show(m.size), "must be at least [1, 1]"));
        }
        if m.origin[0] + m.size[0] > rows || m.origin[1] + m.size[1] > cols {
            return Err(ck.fail(
                format!("modules[{i}]"),
                format!("origin {} size {}", show(m.origin), show(m.size)),
                format!("extends outside the {rows}x{cols} array"),
            ));
        }
    }
    for (i, m) in p.modules.iter().enumerate() {
        if m.kind == super::ModuleKind::Mixer && m.size[0] * m.size[1] < 2 {
            return Err(ck.fail(
                format!("modules[{i}].size"),
                show(m.size),
                "a mixer needs at least two electrodes to shuttle a droplet between",
            ));
        }
    }
    let rects = p.module_rects();
    for (i, m) in rects.iter().enumerate() {
        if let Some(j) = rects[..i].iter().position(|o| m.cells().any(|c| o.contains(c))) {
            return Err(ck.fail(
                format!("modules[{i}]"),
                &p.modules[i].name,
                format!("overlaps module '{}'", p.modules[j].name),
            ));
        }
    }
    for (i, r) in p.reservoirs.iter().enumerate() {
        let port = Coord::new(r.port[0], r.port[1]);
        if let Some(j) = rects.iter().position(|m| m.contains(port)) {
            return Err(ck.fail(
                format!("reservoirs[{i}].port"),
                show(r.port),
                format!("lies inside module '{}'", p.modules[j].name),
            ));
        }
    }
    Ok(())
}

fn check_drive(p: &Profile, ck: &Checker) -> Result<(), ProfileError> {
    let d = &p.drive;
    let finite_pos = |v: f64| v.is_finite() && v > 0.0;
    if !finite_pos(d.vpp) || d.vpp > MAX_VPP {
        return Err(ck.fail("drive.vpp", d.vpp, format!("must be above 0 and at most {MAX_VPP} Vpp")));
    }
    if !finite_pos(d.vpp_max) || d.vpp_max > MAX_VPP {
        return Err(ck.fail(
            "drive.vpp_max",
            d.vpp_max,
            format!("must be above 0 and at most {MAX_VPP} Vpp"),
        ));
    }
    if !finite_pos(d.vpp_min) || d.vpp_min > d.vpp {
        return Err(ck.fail(
            "drive.vpp_min",
            d.vpp_min,
            format!("must be above 0 and at most drive.vpp ({})", d.vpp),
        ));
    }
    if d.vpp > d.vpp_max {
        return Err(ck.fail("drive.vpp", d.vpp, format!("exceeds drive.vpp_max ({})", d.vpp_max)));
    }
    if !finite_pos(d.frequency_hz) || d.frequency_hz > 100_000.0 {
        return Err(ck.fail(
            "drive.frequency_hz",
            d.frequency_hz,
            "must be above 0 and at most 100000 Hz",
        ));
    }
    if !(1..=60_000).contains(&d.cycle_ms) {
        return Err(ck.fail("drive.cycle_ms", d.cycle_ms, "must be between 1 and 60000 ms"));
    }
    if let Lowering::Rail { rail_vpp } = d.lowering
        && !(rail_vpp.is_finite() && rail_vpp >= d.vpp_min && rail_vpp < d.vpp)
    {
        return Err(ck.fail(
            "drive.lowering.rail_vpp",
            rail_vpp,
            format!(
                "must be at least drive.vpp_min ({}) and below drive.vpp ({})",
                d.vpp_min, d.vpp
            ),
        ));
    }
    let cells = p.grid.rows * p.grid.cols;
    if d.max_energised > cells {
        return Err(ck.fail(
            "drive.max_energised",
            d.max_energised,
            format!("exceeds the {cells} electrodes of the array"),
        ));
    }
    Ok(())
}

/// Which output of the chain drives what, as the wiring is checked: a bit claimed twice or
/// beyond the chain is an error naming the key.
struct BitOwners<'a> {
    ck: &'a Checker<'a>,
    registers: usize,
    owner: Vec<Option<String>>,
}

impl BitOwners<'_> {
    fn capacity(&self) -> usize {
        self.owner.len()
    }

    fn claim(&mut self, key: String, bit: usize, what: String) -> Result<(), ProfileError> {
        let capacity = self.capacity();
        if bit >= capacity {
            let reason = format!("beyond the {capacity} outputs of {} registers", self.registers);
            return Err(self.ck.fail(key, bit, reason));
        }
        if let Some(prev) = &self.owner[bit] {
            return Err(self.ck.fail(key, bit, format!("already drives {prev}")));
        }
        self.owner[bit] = Some(what);
        Ok(())
    }

    /// The first free bit at or after `from` (the capacity when none is free).
    fn free_from(&self, from: usize) -> usize {
        (from..self.capacity())
            .find(|b| self.owner[*b].is_none())
            .unwrap_or(self.capacity())
    }
}

fn triple(e: &[usize; 3]) -> String {
    format!("[{}, {}, {}]", e[0], e[1], e[2])
}

fn check_wiring(p: &Profile, ck: &Checker, grid: &crate::chip::Grid) -> Result<(), ProfileError> {
    let Some(w) = &p.wiring else { return Ok(()) };
    if !(1..=64).contains(&w.registers) {
        return Err(ck.fail("wiring.registers", w.registers, "must be between 1 and 64"));
    }
    let mut bits = BitOwners {
        ck,
        registers: w.registers,
        owner: vec![None; w.registers * 8],
    };
    let next_bit = check_electrode_bits(w, &mut bits, grid)?;
    check_reservoir_bits(p, w, &mut bits, next_bit)?;
    check_rail_bits(p, w, &mut bits, grid)?;
    super::pins::check_interface(&w.interface, |key, value, reason| ck.fail(key, value, reason))
}

/// Claims the electrodes' bits (row-major from 0 by default); returns the bit after the last.
fn check_electrode_bits(w: &Wiring, bits: &mut BitOwners, grid: &crate::chip::Grid) -> Result<usize, ProfileError> {
    let mut next_bit = 0usize;
    if w.electrode_bits.is_empty() {
        for c in grid.coords().filter(|c| grid.is_electrode(*c)) {
            bits.claim("wiring (row-major default)".into(), next_bit, format!("electrode {c}"))?;
            next_bit += 1;
        }
        return Ok(next_bit);
    }
    let mut seen = vec![false; grid.len()];
    for (i, e) in w.electrode_bits.iter().enumerate() {
        let c = Coord::new(e[0], e[1]);
        let key = format!("wiring.electrode_bits[{i}]");
        if !grid.is_electrode(c) {
            return Err(bits.ck.fail(key, triple(e), "names no electrode of the array"));
        }
        if std::mem::replace(&mut seen[grid.index(c)], true) {
            return Err(bits.ck.fail(key, triple(e), "electrode mapped twice"));
        }
        bits.claim(key, e[2], format!("electrode {c}"))?;
        next_bit = next_bit.max(e[2] + 1);
    }
    if let Some(c) = grid.coords().find(|c| grid.is_electrode(*c) && !seen[grid.index(*c)]) {
        return Err(bits.ck.fail(
            "wiring.electrode_bits",
            format!("{} entries", w.electrode_bits.len()),
            format!("electrode {c} has no bit"),
        ));
    }
    Ok(next_bit)
}

/// Claims the reservoirs' relay bits (by default the free bits after the electrodes).
fn check_reservoir_bits(p: &Profile, w: &Wiring, bits: &mut BitOwners, next_bit: usize) -> Result<(), ProfileError> {
    if let Some(id) = w.reservoir_bits.keys().find(|id| p.reservoir_index(id).is_none()) {
        return Err(bits.ck.fail(
            format!("wiring.reservoir_bits.{id}"),
            id,
            "names no reservoir of the profile",
        ));
    }
    for r in &p.reservoirs {
        let Some(given) = w.reservoir_bits.get(&r.id) else {
            for _ in 0..r.relays {
                let b = bits.free_from(next_bit);
                let key = format!("wiring (default bit for reservoir {})", r.id);
                bits.claim(key, b, format!("reservoir {}", r.id))?;
            }
            continue;
        };
        let key = format!("wiring.reservoir_bits.{}", r.id);
        if given.len() != r.relays {
            return Err(bits
                .ck
                .fail(key, format!("{given:?}"), format!("reservoir has {} relays", r.relays)));
        }
        for &b in given {
            bits.claim(key.clone(), b, format!("reservoir {}", r.id))?;
        }
    }
    Ok(())
}

/// Claims the low-voltage rail bank's bits (only with `drive.lowering = 'rail'`).
fn check_rail_bits(
    p: &Profile,
    w: &Wiring,
    bits: &mut BitOwners,
    grid: &crate::chip::Grid,
) -> Result<(), ProfileError> {
    for (i, e) in w.rail_bits.iter().enumerate() {
        let c = Coord::new(e[0], e[1]);
        let key = format!("wiring.rail_bits[{i}]");
        if !matches!(p.drive.lowering, Lowering::Rail { .. }) {
            return Err(bits.ck.fail(key, triple(e), "drive.lowering is not 'rail'"));
        }
        if !grid.is_electrode(c) {
            return Err(bits.ck.fail(key, triple(e), "names no electrode of the array"));
        }
        bits.claim(key, e[2], format!("rail relay of {c}"))?;
    }
    Ok(())
}

fn check_camera(p: &Profile, ck: &Checker) -> Result<(), ProfileError> {
    let Some(cam) = &p.camera else { return Ok(()) };
    let [w, h] = cam.resolution;
    if w == 0 || h == 0 || w > 8192 || h > 8192 {
        return Err(ck.fail(
            "camera.resolution",
            format!("[{w}, {h}]"),
            "each side must be between 1 and 8192 pixels",
        ));
    }
    for (i, c) in cam.corners.iter().enumerate() {
        if !(c[0].is_finite() && c[1].is_finite() && c[0] >= 0.0 && c[1] >= 0.0 && c[0] <= w as f64 && c[1] <= h as f64)
        {
            return Err(ck.fail(
                format!("camera.corners[{i}]"),
                format!("[{}, {}]", c[0], c[1]),
                format!("outside the {w}x{h} image"),
            ));
        }
    }
    if let Some(t) = cam.threshold
        && !(t.is_finite() && super::Camera::THRESHOLD_RANGE.contains(&t))
    {
        return Err(ck.fail("camera.threshold", t, "must be a score between 0.05 and 20"));
    }
    // Shoelace area: the four corners must span a real quadrilateral.
    let k = &cam.corners;
    let area: f64 = (0..4)
        .map(|i| k[i][0] * k[(i + 1) % 4][1] - k[(i + 1) % 4][0] * k[i][1])
        .sum::<f64>()
        / 2.0;
    if area.abs() < 100.0 {
        return Err(ck.fail(
            "camera.corners",
            format!("{:?}", cam.corners),
            "the four corners enclose (almost) no area",
        ));
    }
    if !convex_clockwise(&cam.corners) {
        return Err(ck.fail(
            "camera.corners",
            format!("{:?}", cam.corners),
            "must go top-left, top-right, bottom-right, bottom-left round a convex quadrilateral (not a bow-tie, mirrored or three in a line)",
        ));
    }
    Ok(())
}

/// Whether TL, TR, BR, BL (image coordinates, y down) go round a convex quadrilateral clockwise,
/// every turn by more than a pixel's worth: a bow-tie, a reversed order or three corners in a
/// line is refused. The one corner check of profiles and of the camera's registration.
pub fn convex_clockwise(c: &[[f64; 2]; 4]) -> bool {
    (0..4).all(|i| {
        let (a, b, d) = (c[i], c[(i + 1) % 4], c[(i + 2) % 4]);
        let cross = (b[0] - a[0]) * (d[1] - b[1]) - (b[1] - a[1]) * (d[0] - b[0]);
        cross.is_finite() && cross > 1.0
    })
}

fn check_simulator(p: &Profile, ck: &Checker) -> Result<(), ProfileError> {
    let s = &p.simulator;
    let [lo, hi] = s.tau_range;
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= 1.0) {
        return Err(ck.fail(
            "simulator.tau_range",
            format!("[{lo}, {hi}]"),
            "needs 0 < low <= high <= 1",
        ));
    }
    let [clo, chi] = s.c_range;
    if !(clo.is_finite() && chi.is_finite() && clo > 0.0 && clo <= chi) {
        return Err(ck.fail("simulator.c_range", format!("[{clo}, {chi}]"), "needs 0 < low <= high"));
    }
    if s.actuations_per_step == 0 {
        return Err(ck.fail("simulator.actuations_per_step", 0, "must be at least 1"));
    }
    if !(0.0..=1.0).contains(&s.degrade_frac) {
        return Err(ck.fail("simulator.degrade_frac", s.degrade_frac, "must be between 0 and 1"));
    }
    if let Some(v) = s.full_force_vpp.filter(|v| !(v.is_finite() && *v > 0.0)) {
        return Err(ck.fail("simulator.full_force_vpp", v, "must be a positive number of Vpp"));
    }
    Ok(())
}
