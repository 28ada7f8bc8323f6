//! Reading a store back: the runs it holds, and a run's cycle log exported for a notebook (CSV,
//! one row per cycle and droplet move; or JSON lines, one object per cycle).

use super::{Store, StoreError, schema};
use crate::engine::Event;
use rusqlite::{Connection, OpenFlags, OptionalExtension};
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// One run, as `dmfb runs` lists it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Its id.
    pub id: i64,
    /// The chip's id.
    pub chip: String,
    /// The command that ran.
    pub command: String,
    /// The router.
    pub router: Option<String>,
    /// The policy model and its hash.
    pub model: Option<String>,
    /// The hash of the model file.
    pub model_hash: Option<String>,
    /// The protocol.
    pub protocol: Option<String>,
    /// The seed.
    pub seed: Option<i64>,
    /// Start, ms since 1970.
    pub started_ms: i64,
    /// Start as `YYYY-MM-DD HH:MM` UTC.
    pub started: String,
    /// End, ms since 1970; none when the run was interrupted (killed, power lost).
    pub ended_ms: Option<i64>,
    /// Frames sent.
    pub cycles: i64,
    /// How it ended: `completed`, `failed` or `aborted` for an assay; none otherwise.
    pub outcome: Option<String>,
    /// Every router it used, in order (the operator may switch in the console).
    pub routers: Vec<String>,
}

/// A droplet in the log: id, row, col, destination `[row, col]` (none when idle), cycles on
/// its task.
pub type LoggedDroplet = (u64, usize, usize, Option<[usize; 2]>, u64);

/// One logged cycle, its JSON columns parsed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CycleRow {
    /// Row number in the run (1 = first).
    pub seq: i64,
    /// The engine's cycle number.
    pub cycle: i64,
    /// Electrodes energised, `[row, col]`.
    pub electrodes: Vec<[usize; 2]>,
    /// Reservoir relays energised.
    pub reservoirs: Vec<usize>,
    /// Droplets after the cycle: id, row, col, destination `[row, col]` (none when idle),
    /// cycles on its task.
    pub droplets: Vec<LoggedDroplet>,
    /// Moves, `[id, from_row, from_col, to_row, to_col, moved]`.
    pub moves: Vec<(u64, usize, usize, usize, usize, bool)>,
    /// The interlock's refusal, if the frame was refused.
    pub refused: Option<String>,
    /// The cycle's events, as stored (exports write them as they are).
    pub events: Vec<serde_json::Value>,
    /// Drive voltages the operator set since the row before, so in force for this cycle:
    /// `[row, col, vpp]`.
    pub voltages: Vec<(usize, usize, f64)>,
}

impl CycleRow {
    /// The cycle's events read back as the engine's type; one stored by an earlier version in
    /// a form today's type does not take (a refusal as text) comes back as a note of its text.
    pub fn typed_events(&self) -> Vec<Event> {
        self.events.iter().map(stored_event).collect()
    }
}

/// One stored event as an [`Event`].
fn stored_event(v: &serde_json::Value) -> Event {
    serde_json::from_value(v.clone()).unwrap_or_else(|_| match v.get("Refused").and_then(|r| r.as_str()) {
        Some(text) => Event::Note(format!("interlock refused: {text}")),
        None => Event::Note(v.to_string()),
    })
}

/// One JSON line of an export: the run's id beside the cycle's columns.
#[derive(Serialize)]
struct JsonlRow<'a> {
    run: i64,
    #[serde(flatten)]
    row: &'a CycleRow,
}

/// How to export a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportFormat {
    /// CSV, one row per cycle and droplet move.
    Csv,
    /// JSON lines, one object per cycle.
    Jsonl,
}

/// The CSV header of an export (README: "Exporting a run").
pub const CSV_HEADER: &str =
    "run,seq,cycle,electrodes_on,droplet,from_row,from_col,to_row,to_col,moved,refused,voltages_set,assay";

impl Store {
    /// Opens a store to read, without its lock (a console may be writing it).
    pub fn open_read(path: &Path) -> Result<Connection, StoreError> {
        if !path.exists() {
            return Err(StoreError::Io {
                path: path.into(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        let flags = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let conn = Connection::open_with_flags(path, flags).map_err(|e| StoreError::sql(path, e))?;
        let found = schema::version(&conn).map_err(|e| StoreError::sql(path, e))?;
        if schema::foreign(&conn, found).map_err(|e| StoreError::sql(path, e))? {
            return Err(not_a_store(path, found));
        }
        if found > schema::LATEST {
            return Err(StoreError::TooNew {
                path: path.into(),
                found,
                supported: schema::LATEST,
            });
        }
        if found == 0 {
            return Err(not_a_store(path, found));
        }
        if found < schema::LATEST {
            // An older store is brought up to date once (as any writer would), then read.
            drop(conn);
            drop(Store::open(path)?);
            return Self::open_read(path);
        }
        Ok(conn)
    }
}

fn not_a_store(path: &Path, found: u32) -> StoreError {
    StoreError::Corrupt {
        path: path.into(),
        detail: format!("schema version {found}, not a store this dmfb can read"),
    }
}

/// Every run in the store, oldest first.
pub fn runs(conn: &Connection, path: &Path) -> Result<Vec<RunSummary>, StoreError> {
    let sql = |e| StoreError::sql(path, e);
    let mut stmt = conn
        .prepare(
            "SELECT r.id, c.id, r.command, r.router, r.model, r.model_hash, r.protocol, r.seed, r.started_ms, r.ended_ms, r.cycles,
                    r.outcome, r.routers, strftime('%Y-%m-%d %H:%M', r.started_ms / 1000, 'unixepoch')
             FROM runs r JOIN chips c ON c.key = r.chip ORDER BY r.id",
        )
        .map_err(sql)?;
    let rows = stmt
        .query_map([], |r| {
            Ok(RunSummary {
                id: r.get(0)?,
                chip: r.get(1)?,
                command: r.get(2)?,
                router: r.get(3)?,
                model: r.get(4)?,
                model_hash: r.get(5)?,
                protocol: r.get(6)?,
                seed: r.get(7)?,
                started_ms: r.get(8)?,
                ended_ms: r.get(9)?,
                cycles: r.get(10)?,
                outcome: r.get(11)?,
                started: r.get::<_, Option<String>>(13)?.unwrap_or_default(),
                routers: r
                    .get::<_, Option<String>>(12)?
                    .map(|t| t.split(',').filter(|k| !k.is_empty()).map(str::to_string).collect())
                    .unwrap_or_default(),
            })
        })
        .map_err(sql)?;
    rows.collect::<Result<_, _>>().map_err(sql)
}

/// Every logged cycle of run `run`, in order; an error when there is no such run.
pub fn cycles(conn: &Connection, path: &Path, run: i64) -> Result<Vec<CycleRow>, StoreError> {
    let sql = |e| StoreError::sql(path, e);
    let exists: Option<i64> = conn
        .query_row("SELECT id FROM runs WHERE id = ?1", [run], |r| r.get(0))
        .optional()
        .map_err(sql)?;
    if exists.is_none() {
        return Err(StoreError::NoRun { path: path.into(), run });
    }
    let mut stmt = conn
        .prepare("SELECT seq, cycle, electrodes, reservoirs, droplets, moves, refused, events FROM cycles WHERE run = ?1 ORDER BY seq")
        .map_err(sql)?;
    let raw = stmt
        .query_map([run], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                r.get::<_, i64>(1)?,
                [r.get::<_, String>(2)?, r.get(3)?, r.get(4)?, r.get(5)?, r.get(7)?],
                r.get::<_, Option<String>>(6)?,
            ))
        })
        .map_err(sql)?;
    let mut out = Vec::new();
    for row in raw {
        let (seq, cycle, cols, refused) = row.map_err(sql)?;
        out.push(parse_row(path, seq, cycle, &cols, refused)?);
    }
    attach_voltages(conn, path, run, &mut out)?;
    Ok(out)
}

/// Gives each row the drive voltages set since the row before it (a change after the last
/// row drove no cycle and is left out).
fn attach_voltages(conn: &Connection, path: &Path, run: i64, rows: &mut [CycleRow]) -> Result<(), StoreError> {
    let sql = |e| StoreError::sql(path, e);
    let cols: i64 = conn
        .query_row(
            "SELECT c.cols FROM runs r JOIN chips c ON c.key = r.chip WHERE r.id = ?1",
            [run],
            |r| r.get(0),
        )
        .map_err(sql)?;
    let cols = cols.max(1) as usize;
    let mut stmt = conn
        .prepare("SELECT after_seq, idx, vpp FROM voltage_log WHERE run = ?1 ORDER BY rowid")
        .map_err(sql)?;
    let changes = stmt
        .query_map([run], |r| {
            Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?, r.get::<_, f64>(2)?))
        })
        .map_err(sql)?;
    for change in changes {
        let (after, idx, vpp) = change.map_err(sql)?;
        let idx = idx.max(0) as usize;
        if let Some(row) = rows.iter_mut().find(|r| r.seq > after) {
            row.voltages.push((idx / cols, idx % cols, vpp));
        }
    }
    Ok(())
}

fn parse_row(
    path: &Path,
    seq: i64,
    cycle: i64,
    cols: &[String; 5],
    refused: Option<String>,
) -> Result<CycleRow, StoreError> {
    let bad = |e: serde_json::Error| StoreError::Data {
        path: path.into(),
        detail: format!("cycle row {seq}: {e}"),
    };
    Ok(CycleRow {
        seq,
        cycle,
        electrodes: serde_json::from_str(&cols[0]).map_err(bad)?,
        reservoirs: serde_json::from_str(&cols[1]).map_err(bad)?,
        droplets: serde_json::from_str(&cols[2]).map_err(bad)?,
        moves: serde_json::from_str(&cols[3]).map_err(bad)?,
        refused,
        events: serde_json::from_str(&cols[4]).map_err(bad)?,
        voltages: Vec::new(),
    })
}

/// Writes run `run`'s cycles to `out` as `format`.
pub fn export(rows: &[CycleRow], run: i64, format: ExportFormat, out: &mut dyn Write) -> std::io::Result<()> {
    match format {
        ExportFormat::Jsonl => {
            for row in rows {
                let line = serde_json::to_string(&JsonlRow { run, row }).map_err(std::io::Error::other)?;
                writeln!(out, "{line}")?;
            }
        }
        ExportFormat::Csv => {
            writeln!(out, "{CSV_HEADER}")?;
            for row in rows {
                csv_rows(row, run, out)?;
            }
        }
    }
    Ok(())
}

fn csv_rows(row: &CycleRow, run: i64, out: &mut dyn Write) -> std::io::Result<()> {
    let on: Vec<String> = row.electrodes.iter().map(|[r, c]| format!("{r}:{c}")).collect();
    let head = format!("{run},{},{},{}", row.seq, row.cycle, on.join(" "));
    let refused = row.refused.as_deref().map(csv_quote).unwrap_or_default();
    let set: Vec<String> = row.voltages.iter().map(|(r, c, v)| format!("{r}:{c}={v}")).collect();
    let assay: Vec<String> = row
        .typed_events()
        .into_iter()
        .filter(|e| e.kind() == "Assay")
        .map(|e| e.to_string())
        .collect();
    let assay = if assay.is_empty() {
        String::new()
    } else {
        csv_quote(&assay.join("; "))
    };
    let tail = format!("{refused},{},{assay}", set.join(" "));
    if row.moves.is_empty() {
        return writeln!(out, "{head},,,,,,,{tail}");
    }
    for (id, fr, fc, tr, tc, moved) in &row.moves {
        writeln!(out, "{head},{id},{fr},{fc},{tr},{tc},{},{tail}", u8::from(*moved))?;
    }
    Ok(())
}

/// A CSV field, quoted with doubled quotes.
fn csv_quote(s: &str) -> String {
    format!("\"{}\"", s.replace('"', "\"\""))
}
