//! MicroDrop device files (SVG): the layer labelled `Device` (Inkscape's `inkscape:label`, or
//! its `id`) holds one `<path>`, `<polygon>` or `<rect>` per electrode with its driver channels
//! in `data-channels`. The electrodes of the most common size must be squares on one pitch: each
//! becomes the grid cell its centre falls on (cells no electrode covers are missing), and its
//! one channel becomes its chain bit. Electrodes of other sizes (reservoir pads, odd shapes),
//! channels shared by several electrodes and the `Connections` layer are reported, not mapped.

use super::{Draft, ImportError};
use crate::chip::Coord;
use roxmltree::{Document, Node};

mod geometry;

use geometry::{Affine, Box2, SvgError};

/// An electrode of the file: where it is, what drives it and where it was written.
#[derive(Debug, Clone)]
struct Electrode {
    id: String,
    line: u32,
    bounds: Box2,
    channels: Vec<usize>,
}

/// Sizes within this fraction of each other are one size.
const SAME: f64 = 0.05;

pub(super) fn parse(text: &str, file: &str) -> Result<Draft, ImportError> {
    let opts = roxmltree::ParsingOptions {
        allow_dtd: true,
        nodes_limit: 1 << 20,
        ..roxmltree::ParsingOptions::default()
    };
    let doc = Document::parse_with_options(text, opts).map_err(|e| ImportError::Malformed {
        path: file.into(),
        at: format!("line {}", e.pos().row),
        reason: format!("not well-formed XML (a device file is SVG): {e}"),
    })?;
    let layer = device_layer(&doc, file)?;
    let mut notes = Vec::new();
    let electrodes = electrodes(&doc, layer, file, &mut notes)?;
    let mut d = Lattice::fit(&electrodes, file)?.draft(&electrodes, file, &mut notes)?;
    if doc.descendants().any(|n| is_layer(n, "connections")) {
        notes.push("the Connections layer: not mapped (a profile's neighbours are the grid's)".into());
    }
    d.notes.append(&mut notes);
    Ok(d)
}

/// Whether `n` is a group labelled (or with the id) `name`, ignoring case.
fn is_layer(n: Node, name: &str) -> bool {
    const INKSCAPE: &str = "http://www.inkscape.org/namespaces/inkscape";
    n.has_tag_name("g")
        && [n.attribute((INKSCAPE, "label")), n.attribute("id")]
            .into_iter()
            .flatten()
            .any(|v| v.trim().eq_ignore_ascii_case(name))
}

fn device_layer<'a, 'i>(doc: &'a Document<'i>, file: &str) -> Result<Node<'a, 'i>, ImportError> {
    if !doc.root_element().has_tag_name("svg") {
        return Err(malformed(
            file,
            "line 1",
            "the root element is not <svg>: not a MicroDrop device file",
        ));
    }
    doc.descendants()
        .find(|n| is_layer(*n, "device"))
        .ok_or_else(|| malformed(file, "svg", "no layer labelled `Device`: not a MicroDrop device file"))
}

fn malformed(file: &str, at: &str, reason: &str) -> ImportError {
    ImportError::Malformed {
        path: file.into(),
        at: at.into(),
        reason: reason.into(),
    }
}

/// The layer's electrode shapes in document coordinates (every enclosing transform applied).
fn electrodes(doc: &Document, layer: Node, file: &str, notes: &mut Vec<String>) -> Result<Vec<Electrode>, ImportError> {
    let mut out = Vec::new();
    let mut other = 0usize;
    // Line numbers from one index of the line starts (roxmltree's own lookup rescans the text).
    let starts: Vec<usize> = std::iter::once(0)
        .chain(doc.input_text().match_indices('\n').map(|(i, _)| i + 1))
        .collect();
    let cap = crate::profile::MAX_SIDE * crate::profile::MAX_SIDE;
    for node in layer.descendants().filter(|n| n.is_element() && *n != layer) {
        let line = starts.partition_point(|&s| s <= node.range().start) as u32;
        if out.len() >= cap {
            return Err(ImportError::Malformed {
                path: file.into(),
                at: format!("line {line}"),
                reason: format!("more than {cap} electrode shapes: larger than any chip a profile holds"),
            });
        }
        let id = node.attribute("id").map_or_else(
            || format!("<{}> at line {line}", node.tag_name().name()),
            str::to_string,
        );
        let bad = |e: SvgError| ImportError::Malformed {
            path: file.into(),
            at: format!("line {line} (electrode {id})"),
            reason: e.0,
        };
        let points = match node.tag_name().name() {
            "path" => geometry::path_points(node.attribute("d").unwrap_or("")),
            "polygon" | "polyline" => geometry::point_list(node.attribute("points").unwrap_or("")),
            "rect" => geometry::rect_points(node),
            "g" => continue,
            _ => {
                other += 1;
                continue;
            }
        }
        .map_err(bad)?;
        let transform = Affine::of_ancestors(node).map_err(bad)?;
        let bounds = Box2::around(points.into_iter().map(|p| transform.apply(p)))
            .ok_or_else(|| bad(SvgError("the shape has no points".into())))?;
        let channels = channels(node.attribute("data-channels").unwrap_or("")).map_err(bad)?;
        out.push(Electrode {
            id,
            line,
            bounds,
            channels,
        });
    }
    if other > 0 {
        notes.push(format!(
            "{other} other elements in the Device layer (text, circles, images): not electrodes here"
        ));
    }
    if out.is_empty() {
        return Err(malformed(file, "Device layer", "holds no electrode shapes"));
    }
    Ok(out)
}

/// `data-channels`: channel numbers separated by commas or spaces (none when empty).
fn channels(text: &str) -> Result<Vec<usize>, SvgError> {
    text.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|w| !w.is_empty())
        .map(|w| {
            w.parse::<usize>()
                .ok()
                .filter(|c| *c <= 4095)
                .ok_or_else(|| SvgError(format!("data-channels has `{w}`, not a channel 0..=4095")))
        })
        .collect()
}

/// The square lattice the electrodes of the common size sit on.
#[derive(Debug)]
struct Lattice {
    /// The electrode side (document units).
    side: f64,
    /// Centre-to-centre distance of neighbours.
    pitch: f64,
    /// The first column's and row's centre.
    origin: [f64; 2],
}

impl Lattice {
    fn fit(electrodes: &[Electrode], file: &str) -> Result<Self, ImportError> {
        let not_mapped = |reason: String| ImportError::NotMapped {
            path: file.into(),
            reason,
        };
        let unit = common_size(electrodes);
        let [w, h] = unit;
        if !same(w, h) {
            return Err(not_mapped(format!(
                "the electrodes are {w:.3} x {h:.3} (width x height): not square"
            )));
        }
        let members: Vec<&Electrode> = electrodes.iter().filter(|e| same_size(e.bounds.size(), unit)).collect();
        let xs = centres(members.iter().map(|e| e.bounds.centre()[0]), w);
        let ys = centres(members.iter().map(|e| e.bounds.centre()[1]), w);
        let pitch = match (min_step(&xs), min_step(&ys)) {
            (Some(px), Some(py)) if !same(px, py) => {
                return Err(not_mapped(format!("several pitches: {px:.3} across, {py:.3} down")));
            }
            (Some(p), _) | (None, Some(p)) => p,
            (None, None) => return Err(not_mapped("one electrode: not an array".into())),
        };
        if pitch > 1.5 * w {
            return Err(not_mapped(format!(
                "electrodes {w:.3} wide sit {pitch:.3} apart: no two are neighbours"
            )));
        }
        for (axis, list) in [("column", &xs), ("row", &ys)] {
            if let Some(off) = list.iter().find(|v| !on_lattice(**v - list[0], pitch)) {
                return Err(not_mapped(format!(
                    "several pitches: a {axis} at {off:.3} is off the {pitch:.3} lattice from {:.3}",
                    list[0]
                )));
            }
        }
        Ok(Lattice {
            side: w,
            pitch,
            origin: [xs[0], ys[0]],
        })
    }

    /// The grid cell of a centre.
    fn cell(&self, [x, y]: [f64; 2]) -> Coord {
        let at = |v: f64, o: f64| ((v - o) / self.pitch).round().max(0.0) as usize;
        Coord::new(at(y, self.origin[1]), at(x, self.origin[0]))
    }

    /// The grid, its holes and pins; the electrodes of other sizes as a note.
    fn draft(&self, electrodes: &[Electrode], file: &str, notes: &mut Vec<String>) -> Result<Draft, ImportError> {
        let mut cells: std::collections::BTreeMap<Coord, &Electrode> = Default::default();
        let mut others = Vec::new();
        for e in electrodes {
            if !same_size(e.bounds.size(), [self.side, self.side]) {
                others.push(e.id.as_str());
                continue;
            }
            let at = self.cell(e.bounds.centre());
            if let Some(prev) = cells.insert(at, e) {
                return Err(ImportError::Malformed {
                    path: file.into(),
                    at: format!("line {} (electrode {})", e.line, e.id),
                    reason: format!("overlaps electrode {} on grid cell {at}", prev.id),
                });
            }
        }
        if !others.is_empty() {
            notes.push(format!(
                "{} electrodes of another size or shape (reservoir pads?): not mapped: {}",
                others.len(),
                listed(&others)
            ));
        }
        let rows = cells.keys().map(|c| c.row).max().unwrap_or(0) + 1;
        let cols = cells.keys().map(|c| c.col).max().unwrap_or(0) + 1;
        let side = crate::profile::validate::MAX_SIDE;
        if rows > side || cols > side {
            return Err(ImportError::NotMapped {
                path: file.into(),
                reason: format!("the electrodes span {rows}x{cols} cells; a profile holds up to {side}x{side}"),
            });
        }
        let missing = (0..rows * cols)
            .map(|i| Coord::new(i / cols, i % cols))
            .filter(|c| !cells.contains_key(c))
            .collect();
        Ok(Draft {
            rows,
            cols,
            missing,
            pins: pins(&cells, notes),
            ..Draft::default()
        })
    }
}

/// Each electrode's one channel, leaving out (and noting) electrodes with none or several and
/// channels that drive several electrodes.
fn pins(cells: &std::collections::BTreeMap<Coord, &Electrode>, notes: &mut Vec<String>) -> Vec<(Coord, usize)> {
    let mut users: std::collections::BTreeMap<usize, Vec<&str>> = Default::default();
    for e in cells.values().filter(|e| e.channels.len() == 1) {
        users.entry(e.channels[0]).or_default().push(&e.id);
    }
    let shared: Vec<String> = users
        .iter()
        .filter(|(_, ids)| ids.len() > 1)
        .map(|(ch, ids)| format!("channel {ch} drives {}", ids.join(" and ")))
        .collect();
    if !shared.is_empty() {
        notes.push(format!(
            "a profile gives each electrode its own bit: {}",
            listed(&shared)
        ));
    }
    let several: Vec<&str> = cells
        .values()
        .filter(|e| e.channels.len() > 1)
        .map(|e| e.id.as_str())
        .collect();
    if !several.is_empty() {
        notes.push(format!("electrodes on several channels: {}", listed(&several)));
    }
    cells
        .iter()
        .filter(|(_, e)| e.channels.len() == 1 && users[&e.channels[0]].len() == 1)
        .map(|(at, e)| (*at, e.channels[0]))
        .collect()
}

/// Up to eight items, then how many more.
fn listed<S: AsRef<str>>(items: &[S]) -> String {
    let mut s = items.iter().take(8).map(AsRef::as_ref).collect::<Vec<_>>().join(", ");
    if items.len() > 8 {
        s.push_str(&format!(" and {} more", items.len() - 8));
    }
    s
}

fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= SAME * a.abs().max(b.abs())
}

fn same_size(a: [f64; 2], b: [f64; 2]) -> bool {
    same(a[0], b[0]) && same(a[1], b[1])
}

/// The size most electrodes share (the first such on a tie).
fn common_size(electrodes: &[Electrode]) -> [f64; 2] {
    let sizes: Vec<[f64; 2]> = electrodes.iter().map(|e| e.bounds.size()).collect();
    let count = |s: &[f64; 2]| sizes.iter().filter(|t| same_size(**t, *s)).count();
    let mut best = sizes[0];
    let mut best_n = 0;
    for s in &sizes {
        let n = count(s);
        if n > best_n {
            (best, best_n) = (*s, n);
        }
    }
    best
}

/// The distinct centre positions (those within a quarter of `side` merged), ascending.
fn centres(values: impl Iterator<Item = f64>, side: f64) -> Vec<f64> {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    let mut groups: Vec<Vec<f64>> = Vec::new();
    for x in v {
        match groups.last_mut() {
            Some(g) if x - g[g.len() - 1] <= side / 4.0 => g.push(x),
            _ => groups.push(vec![x]),
        }
    }
    groups.iter().map(|g| g.iter().sum::<f64>() / g.len() as f64).collect()
}

fn min_step(sorted: &[f64]) -> Option<f64> {
    sorted.windows(2).map(|w| w[1] - w[0]).min_by(f64::total_cmp)
}

fn on_lattice(offset: f64, pitch: f64) -> bool {
    let k = offset / pitch;
    (k - k.round()).abs() <= 0.15
}
