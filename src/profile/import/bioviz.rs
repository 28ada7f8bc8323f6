//! BioViz `.bio` files (the BioGram grammar): sections `grid`, `blockages`, `dispensers`,
//! `sinks`, `detectors`, `pin assignments`, `fluids` … each closed by `end`; positions are
//! `(x,y)`. The chip is the union of the grid blocks (cells of their bounding box outside every
//! block are missing); x is the column and y the row, counted from the smallest in the grid.
//! Sections that describe an assay run (routes, nets, mixers, actuations, droplets,
//! annotations) are skipped and said so.

use super::{Draft, ImportError};
use crate::chip::Coord;
use crate::profile::ModuleKind;
use std::collections::BTreeMap;

/// One section's lines with their line numbers.
type Section = Vec<(usize, String)>;

pub(super) fn parse(text: &str, file: &str) -> Result<Draft, ImportError> {
    let sections = split(text, file)?;
    let (chip, mut d) = Chip::read(&sections, file)?;
    reservoirs(&chip, &sections, &mut d)?;
    modules(&chip, &sections, &mut d)?;
    for (n, l) in lines(&sections, "pin assignments") {
        let at = chip.at(n, l, "a pin assignment")?;
        let pin = l
            .rsplit(')')
            .next()
            .and_then(|p| p.trim().parse::<usize>().ok())
            .ok_or_else(|| chip.bad(n, format!("a pin assignment ends with a pin number: `{l}`")))?;
        d.pins.push((at, pin));
    }
    for name in sections.keys().filter(|k| !KNOWN.contains(&k.as_str())) {
        d.notes.push(format!(
            "section `{name}` describes an assay run, not the chip: skipped"
        ));
    }
    d.notes
        .push("x is read as the column and y as the row, both from the grid's smallest".into());
    Ok(d)
}

/// The lines of section `name` (none when the file has no such section).
fn lines<'a>(sections: &'a BTreeMap<String, Section>, name: &str) -> impl Iterator<Item = (usize, &'a str)> {
    sections.get(name).into_iter().flatten().map(|(n, l)| (*n, l.as_str()))
}

/// The chip the `grid` section draws: its frame and missing cells, for placing the rest.
struct Chip<'a> {
    file: &'a str,
    frame: Frame,
    missing: Vec<Coord>,
}

impl<'a> Chip<'a> {
    /// The grid (the union of the grid blocks) and the draft holding it.
    fn read(sections: &BTreeMap<String, Section>, file: &'a str) -> Result<(Self, Draft), ImportError> {
        let mut chip = Chip {
            file,
            frame: Frame::of(&[]),
            missing: Vec::new(),
        };
        let blocks = sections
            .get("grid")
            .ok_or_else(|| chip.bad(1, "no `grid` section: not a BioViz chip".into()))?;
        let rects: Vec<[(i64, i64); 2]> = blocks
            .iter()
            .map(|(n, l)| rect_of(l).ok_or_else(|| chip.bad(*n, format!("a grid block is two positions, got `{l}`"))))
            .collect::<Result<_, _>>()?;
        let frame = Frame::of(&rects);
        let side = crate::profile::validate::MAX_SIDE;
        if frame.rows() > side || frame.cols() > side {
            return Err(ImportError::NotMapped {
                path: file.into(),
                reason: format!(
                    "the grid spans {}x{} cells, more than {side}x{side}",
                    frame.rows(),
                    frame.cols()
                ),
            });
        }
        chip.missing = frame
            .cells()
            .filter(|c| !rects.iter().any(|r| frame.inside(r, *c)))
            .collect();
        chip.frame = frame;
        let d = Draft {
            rows: chip.frame.rows(),
            cols: chip.frame.cols(),
            missing: chip.missing.clone(),
            ..Draft::default()
        };
        Ok((chip, d))
    }

    fn bad(&self, line: usize, reason: String) -> ImportError {
        ImportError::Malformed {
            path: self.file.into(),
            at: format!("line {line}"),
            reason,
        }
    }

    /// The electrode at BioViz position (x, y) of line `n`.
    fn cell(&self, n: usize, (x, y): (i64, i64)) -> Result<Coord, ImportError> {
        self.frame
            .coord(x, y)
            .filter(|c| !self.missing.contains(c))
            .ok_or_else(|| self.bad(n, format!("({x},{y}) is not an electrode of the grid")))
    }

    /// The electrode at the first position of line `n`, which states `what`.
    fn at(&self, n: usize, line: &str, what: &str) -> Result<Coord, ImportError> {
        let pos = first_position(line).ok_or_else(|| self.bad(n, format!("{what} needs a position: `{line}`")))?;
        self.cell(n, pos)
    }
}

/// Dispensers (with their fluid's name) and sinks as reservoirs.
fn reservoirs(chip: &Chip, sections: &BTreeMap<String, Section>, d: &mut Draft) -> Result<(), ImportError> {
    let fluids: BTreeMap<i64, String> = lines(sections, "fluids")
        .filter_map(|(_, l)| {
            let mut w = l.split_whitespace();
            Some((w.next()?.parse().ok()?, w.next()?.to_string()))
        })
        .collect();
    for (k, (n, l)) in lines(sections, "dispensers").enumerate() {
        let at = chip.at(n, l, "a dispenser")?;
        let fluid = l.split('(').next().and_then(|f| f.trim().parse::<i64>().ok());
        let reagent = fluid.and_then(|f| fluids.get(&f).cloned()).unwrap_or_default();
        d.reservoirs
            .push((format!("D{}", k + 1), reagent, at, Vec::new(), false));
    }
    for (k, (n, l)) in lines(sections, "sinks").enumerate() {
        let at = chip.at(n, l, "a sink")?;
        d.reservoirs
            .push((format!("S{}", k + 1), String::new(), at, Vec::new(), true));
    }
    Ok(())
}

/// Detectors as 1×1 detector modules, permanent blockages as obstacles (timed ones noted).
fn modules(chip: &Chip, sections: &BTreeMap<String, Section>, d: &mut Draft) -> Result<(), ImportError> {
    for (k, (n, l)) in lines(sections, "detectors").enumerate() {
        let at = chip.at(n, l, "a detector")?;
        d.modules
            .push((format!("detector {}", k + 1), ModuleKind::Detector, at, [1, 1]));
    }
    for (n, l) in lines(sections, "blockages") {
        let r = rect_of(l).ok_or_else(|| chip.bad(n, format!("a blockage is two positions, got `{l}`")))?;
        if !permanent(l) {
            d.notes.push(format!(
                "line {n}: blockage `{l}` holds only for a time: not mapped (profiles have no timed blockages)"
            ));
            continue;
        }
        let (a, b) = (chip.cell(n, r[0])?, chip.cell(n, r[1])?);
        let origin = Coord::new(a.row.min(b.row), a.col.min(b.col));
        let size = [a.row.abs_diff(b.row) + 1, a.col.abs_diff(b.col) + 1];
        d.modules.push((
            format!("blockage {}", d.modules.len() + 1),
            ModuleKind::Obstacle,
            origin,
            size,
        ));
    }
    Ok(())
}

/// The sections a profile takes something from.
const KNOWN: [&str; 7] = [
    "grid",
    "blockages",
    "dispensers",
    "sinks",
    "detectors",
    "pin assignments",
    "fluids",
];

/// The file's sections by keyword, comments removed.
fn split(text: &str, file: &str) -> Result<BTreeMap<String, Section>, ImportError> {
    let mut sections: BTreeMap<String, Section> = BTreeMap::new();
    let mut open: Option<(String, usize)> = None;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        match &open {
            None => {
                open = Some((line.to_lowercase(), i + 1));
                sections.entry(line.to_lowercase()).or_default();
            }
            Some(_) if line == "end" => open = None,
            Some((name, _)) => sections
                .entry(name.clone())
                .or_default()
                .push((i + 1, line.to_string())),
        }
    }
    match open {
        Some((name, line)) => Err(ImportError::Malformed {
            path: file.into(),
            at: format!("line {line}"),
            reason: format!("section `{name}` has no `end`"),
        }),
        None => Ok(sections),
    }
}

/// Every `(x,y)` of a line, in order.
fn positions(line: &str) -> Vec<(i64, i64)> {
    line.split('(')
        .skip(1)
        .filter_map(|p| {
            let inner = p.split(')').next()?;
            let (x, y) = inner.split_once(',')?;
            Some((x.trim().parse().ok()?, y.trim().parse().ok()?))
        })
        .collect()
}

fn first_position(line: &str) -> Option<(i64, i64)> {
    positions(line).first().copied()
}

fn rect_of(line: &str) -> Option<[(i64, i64); 2]> {
    match positions(line).as_slice() {
        [a, b, ..] => Some([*a, *b]),
        _ => None,
    }
}

/// Whether a blockage holds for the whole run: no timing, or `(0,*)` / `(*,*)`.
fn permanent(line: &str) -> bool {
    let timing: Vec<&str> = line.split('(').skip(3).collect();
    match timing.first() {
        None => true,
        Some(t) => {
            let t = t.split(')').next().unwrap_or("").replace(' ', "");
            t == "0,*" || t == "*,*"
        }
    }
}

/// The bounding box of the grid blocks.
struct Frame {
    x0: i64,
    y0: i64,
    x1: i64,
    y1: i64,
}

impl Frame {
    fn of(rects: &[[(i64, i64); 2]]) -> Self {
        let xs = rects.iter().flat_map(|r| [r[0].0, r[1].0]);
        let ys = rects.iter().flat_map(|r| [r[0].1, r[1].1]);
        Frame {
            x0: xs.clone().min().unwrap_or(0),
            x1: xs.max().unwrap_or(0),
            y0: ys.clone().min().unwrap_or(0),
            y1: ys.max().unwrap_or(0),
        }
    }

    fn rows(&self) -> usize {
        usize::try_from(self.y1.saturating_sub(self.y0)).map_or(usize::MAX, |n| n.saturating_add(1))
    }

    fn cols(&self) -> usize {
        usize::try_from(self.x1.saturating_sub(self.x0)).map_or(usize::MAX, |n| n.saturating_add(1))
    }

    fn cells(&self) -> impl Iterator<Item = Coord> + '_ {
        (0..self.rows()).flat_map(move |r| (0..self.cols()).map(move |c| Coord::new(r, c)))
    }

    fn coord(&self, x: i64, y: i64) -> Option<Coord> {
        ((self.x0..=self.x1).contains(&x) && (self.y0..=self.y1).contains(&y))
            .then(|| Coord::new((y - self.y0) as usize, (x - self.x0) as usize))
    }

    fn inside(&self, r: &[(i64, i64); 2], c: Coord) -> bool {
        let (x, y) = (c.col as i64 + self.x0, c.row as i64 + self.y0);
        (r[0].0.min(r[1].0)..=r[0].0.max(r[1].0)).contains(&x) && (r[0].1.min(r[1].1)..=r[0].1.max(r[1].1)).contains(&y)
    }
}
