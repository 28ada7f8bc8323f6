//! Puddle architecture files (JSON, or YAML). `board` is a list of rows of cells: a pin number,
//! a string naming an electrode without a pin (`"a"`), or a hole (`" "`, `"_"`, `null`); rows
//! may be shorter than the widest (holes beyond). `peripherals` are keyed by `"y, x"` (row,
//! column), or a list of entries each with its `location: {y, x}`: `Input` and `Output` become
//! source and sink reservoirs at that electrode, `Heater` a heater module on it; other types and
//! the `pi` section (the high-voltage driver's pins and PWM) are reported, not mapped. A file
//! that opens with `{` is read as JSON, else (Puddle's arches are often YAML flow mappings with
//! bare keys) as YAML, whose integer map keys are taken as their text.

use super::{Draft, ImportError};
use crate::chip::Coord;
use crate::profile::ModuleKind;
use serde_json::Value;

/// One cell of a Puddle board.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cell {
    /// An electrode driven by this pin.
    Pin(usize),
    /// An electrode without a pin number.
    Electrode,
    /// No electrode.
    Hole,
}

pub(super) fn parse(text: &str, file: &str) -> Result<Draft, ImportError> {
    let doc = document(text, file)?;
    let cells = board(&doc, file)?;
    let mut d = Draft {
        rows: cells.len(),
        cols: cells.iter().map(Vec::len).max().unwrap_or(0),
        ..Draft::default()
    };
    let side = crate::profile::validate::MAX_SIDE;
    if d.rows == 0 || d.cols == 0 || d.rows > side || d.cols > side {
        return Err(ImportError::NotMapped {
            path: file.into(),
            reason: format!(
                "the board is {}x{}; a profile holds 1x1 to {side}x{side}",
                d.rows, d.cols
            ),
        });
    }
    for (r, row) in cells.iter().enumerate() {
        for c in 0..d.cols {
            let at = Coord::new(r, c);
            match row.get(c).copied().unwrap_or(Cell::Hole) {
                Cell::Pin(pin) => d.pins.push((at, pin)),
                Cell::Electrode => {}
                Cell::Hole => d.missing.push(at),
            }
        }
    }
    peripherals(&doc, &mut d, file)?;
    if doc.get("pi").is_some() {
        d.notes
            .push("pi (the high-voltage driver's pins, frequency and polarity): not mapped".into());
    }
    Ok(d)
}

/// The character a JSON file's top-level object opens with (written as an escape so that the
/// source's braces stay balanced for line-counting tools).
const JSON_OBJECT: char = '\u{7b}';

/// Deepest nesting of flow collections (`[`, `{`) a YAML file may have; a board is a few deep.
pub const MAX_DEPTH: usize = 64;

/// The line where YAML's flow collections first nest deeper than [`MAX_DEPTH`] (quoted text
/// and comments skipped), found in one pass before the YAML parser, which is slow on deep
/// nesting, sees the file.
fn too_deep(text: &str) -> Option<usize> {
    let (mut depth, mut line, mut quote, mut comment) = (0usize, 1, None, false);
    let mut prev = ' ';
    for c in text.chars() {
        match (c, quote) {
            ('\n', _) => {
                line += 1;
                comment = false;
            }
            _ if comment => {}
            (q, Some(open)) if q == open => quote = None,
            (_, Some(_)) => {}
            ('"' | '\'', None) => quote = Some(c),
            ('#', None) if prev.is_whitespace() => comment = true,
            ('[' | '{', None) => {
                depth += 1;
                if depth > MAX_DEPTH {
                    return Some(line);
                }
            }
            (']' | '}', None) => depth = depth.saturating_sub(1),
            _ => {}
        }
        prev = c;
    }
    None
}

/// The file as a JSON value: JSON when it starts with [`JSON_OBJECT`], else YAML.
fn document(text: &str, file: &str) -> Result<Value, ImportError> {
    let bad = |at: String, reason: String| ImportError::Malformed {
        path: file.into(),
        at,
        reason,
    };
    let yaml = || -> Result<Value, ImportError> {
        if let Some(line) = too_deep(text) {
            return Err(bad(
                format!("line {line}"),
                format!("nested more than {MAX_DEPTH} deep: not an architecture file"),
            ));
        }
        let v: serde_norway::Value = serde_norway::from_str(text).map_err(|e| {
            let at = e.location().map_or("YAML".into(), |l| format!("line {}", l.line()));
            bad(at, e.to_string())
        })?;
        Ok(json_of(v))
    };
    let doc: Value = if text.trim_start().starts_with(JSON_OBJECT) {
        // Not JSON may still be YAML in flow style (`location: {y: 2, x: 7}`); when neither
        // reads it, JSON's message names the place.
        match serde_json::from_str(text) {
            Ok(v) => v,
            Err(json) => yaml().map_err(|_| bad(format!("line {}", json.line()), json.to_string()))?,
        }
    } else {
        yaml()?
    };
    if doc.get("board").is_none() {
        return Err(bad("board".into(), "missing: not a Puddle architecture file".into()));
    }
    Ok(doc)
}

/// A YAML value as JSON: map keys that are numbers or booleans become their text, tags are
/// dropped.
fn json_of(v: serde_norway::Value) -> Value {
    use serde_norway::Value as Y;
    match v {
        Y::Null => Value::Null,
        Y::Bool(b) => Value::Bool(b),
        Y::Number(n) => n
            .as_u64()
            .map(Value::from)
            .or_else(|| n.as_i64().map(Value::from))
            .or_else(|| n.as_f64().and_then(serde_json::Number::from_f64).map(Value::Number))
            .unwrap_or(Value::Null),
        Y::String(s) => Value::String(s),
        Y::Sequence(items) => Value::Array(items.into_iter().map(json_of).collect()),
        Y::Mapping(map) => Value::Object(
            map.into_iter()
                .map(|(k, v)| {
                    let key = match k {
                        Y::String(s) => s,
                        Y::Number(n) => n.to_string(),
                        Y::Bool(b) => b.to_string(),
                        other => serde_norway::to_string(&other).unwrap_or_default().trim().to_string(),
                    };
                    (key, json_of(v))
                })
                .collect(),
        ),
        Y::Tagged(t) => json_of(t.value),
    }
}

/// The board's rows of cells.
fn board(doc: &Value, file: &str) -> Result<Vec<Vec<Cell>>, ImportError> {
    let bad = |at: String, reason: &str| ImportError::Malformed {
        path: file.into(),
        at,
        reason: reason.into(),
    };
    let rows = doc
        .get("board")
        .and_then(Value::as_array)
        .ok_or_else(|| bad("board".into(), "must be a list of rows"))?;
    rows.iter()
        .enumerate()
        .map(|(r, row)| {
            let row = row
                .as_array()
                .ok_or_else(|| bad(format!("board[{r}]"), "must be a list of cells"))?;
            row.iter()
                .enumerate()
                .map(|(c, v)| {
                    cell(v).ok_or_else(|| bad(format!("board[{r}][{c}]"), "must be a pin number, a name or a hole"))
                })
                .collect()
        })
        .collect()
}

/// A cell's meaning, `None` when it is neither a whole number, a string nor null.
fn cell(v: &Value) -> Option<Cell> {
    match v {
        Value::Null => Some(Cell::Hole),
        Value::Number(n) => n.as_u64().map(|p| Cell::Pin(p as usize)),
        Value::String(s) if s.trim().is_empty() || s.trim() == "_" => Some(Cell::Hole),
        Value::String(_) => Some(Cell::Electrode),
        _ => None,
    }
}

/// Inputs, outputs and heaters, keyed by `"y, x"` or listed with their `location`; other
/// peripherals are noted.
fn peripherals(doc: &Value, d: &mut Draft, file: &str) -> Result<(), ImportError> {
    let entries: Vec<(String, Coord, &Value)> = match doc.get("peripherals") {
        Some(Value::Object(map)) => map
            .iter()
            .map(|(key, p)| Ok((format!("\"{key}\""), location(key, d, file)?, p)))
            .collect::<Result<_, ImportError>>()?,
        Some(Value::Array(list)) => list
            .iter()
            .enumerate()
            .map(|(k, p)| Ok((format!("[{k}]"), listed_location(k, p, d, file)?, p)))
            .collect::<Result<_, ImportError>>()?,
        _ => return Ok(()),
    };
    for (label, at, p) in entries {
        peripheral(&label, at, p, d);
    }
    Ok(())
}

/// One peripheral at electrode `at` (`label` names it in the notes).
fn peripheral(label: &str, at: Coord, p: &Value, d: &mut Draft) {
    let kind = p.get("type").and_then(Value::as_str).unwrap_or("?");
    let name = p.get("name").and_then(Value::as_str);
    let id = name.map_or_else(|| format!("{kind}-{}-{}", at.row, at.col), str::to_string);
    match kind {
        "Input" | "Output" => {
            let reagent = if kind == "Input" {
                name.unwrap_or("").to_string()
            } else {
                String::new()
            };
            d.reservoirs.push((id, reagent, at, Vec::new(), kind == "Output"));
        }
        "Heater" => d.modules.push((id, ModuleKind::Heater, at, [1, 1])),
        other => d.notes.push(format!("peripheral {label} of type {other}: not mapped")),
    }
    if p.get("pwm_channel").is_some() || p.get("spi_channel").is_some() {
        d.notes.push(format!(
            "peripheral {label}: its PWM/SPI channels are not mapped (dmfb drives electrodes and reservoirs through chain bits only)"
        ));
    }
}

/// A listed peripheral's `location: {y, x}` as an electrode of the board.
fn listed_location(k: usize, p: &Value, d: &Draft, file: &str) -> Result<Coord, ImportError> {
    let bad = |reason: String| ImportError::Malformed {
        path: file.into(),
        at: format!("peripherals[{k}].location"),
        reason,
    };
    let coord = |axis: &str| p.pointer(&format!("/location/{axis}")).and_then(Value::as_u64);
    let (Some(y), Some(x)) = (coord("y"), coord("x")) else {
        return Err(bad("must be {y: ROW, x: COLUMN}".into()));
    };
    let at = Coord::new(y as usize, x as usize);
    if at.row >= d.rows || at.col >= d.cols || d.missing.contains(&at) {
        return Err(bad(format!("(y {y}, x {x}) is not an electrode of the board")));
    }
    Ok(at)
}

/// A peripheral key `"y, x"` as an electrode of the board.
fn location(key: &str, d: &Draft, file: &str) -> Result<Coord, ImportError> {
    let bad = |reason: String| ImportError::Malformed {
        path: file.into(),
        at: format!("peripherals.\"{key}\""),
        reason,
    };
    let parts: Vec<Option<usize>> = key.split(',').map(|p| p.trim().parse().ok()).collect();
    let [Some(y), Some(x)] = parts[..] else {
        return Err(bad("the key must be \"y, x\" (row, column)".into()));
    };
    let at = Coord::new(y, x);
    if y >= d.rows || x >= d.cols || d.missing.contains(&at) {
        return Err(bad(format!("({y}, {x}) is not an electrode of the board")));
    }
    Ok(at)
}
