//! `dmfb runs` (the runs a store holds) and `dmfb export RUN` (a run's cycle log as CSV or JSON
//! lines, for a notebook).

use super::CmdError;
use super::args::{JsonArg, to_json};
use crate::files::Output;
use crate::store::{self, ExportFormat, RunSummary, Store, default_path};
use clap::Args;
use std::io::Write;
use std::path::PathBuf;

/// `dmfb runs`.
#[derive(Debug, Clone, Args)]
pub struct RunsArgs {
    /// The store (default: dmfb/bench.sqlite in the user's data directory).
    #[arg(long)]
    store: Option<PathBuf>,
    #[command(flatten)]
    json: JsonArg,
}

/// `dmfb export`.
#[derive(Debug, Clone, Args)]
#[command(group(clap::ArgGroup::new("format").required(true).args(["csv", "jsonl"])))]
pub struct ExportArgs {
    /// The run (its id in `dmfb runs`).
    run: i64,
    /// The store (default: dmfb/bench.sqlite in the user's data directory).
    #[arg(long)]
    store: Option<PathBuf>,
    /// CSV: one row per cycle and droplet move (columns in the README).
    #[arg(long)]
    csv: bool,
    /// JSON lines: one object per cycle.
    #[arg(long)]
    jsonl: bool,
    /// Write to this file instead of stdout.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// `dmfb replay`.
#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// The run (its id in `dmfb runs`).
    run: i64,
    /// The store (default: dmfb/bench.sqlite in the user's data directory).
    #[arg(long)]
    store: Option<PathBuf>,
    /// Play speed, cycles per second (0.25 to 1000; `+`/`-` change it).
    #[arg(long, default_value_t = 10.0)]
    speed: f64,
}

/// Opens the console on a recorded run.
pub fn run_replay(args: ReplayArgs) -> Result<(), CmdError> {
    if !(0.25..=1000.0).contains(&args.speed) {
        return Err(CmdError::BadArg {
            flag: "--speed",
            value: args.speed.to_string(),
            reason: "must be between 0.25 and 1000 cycles per second".into(),
        });
    }
    let path = args.store.unwrap_or_else(default_path);
    let cursor = store::Replay::load(&path, args.run)?.cursor();
    Ok(crate::tui::replay::run_replay(cursor, args.speed)?)
}

/// Lists the runs.
pub fn run_runs(args: RunsArgs) -> Result<(), CmdError> {
    let path = args.store.unwrap_or_else(default_path);
    let runs = if path.exists() {
        store::runs(&Store::open_read(&path)?, &path)?
    } else {
        // No store yet is no runs yet (the console makes the store on its first start).
        Vec::new()
    };
    if args.json.json {
        println!("{}", to_json(&runs)?);
        return Ok(());
    }
    if runs.is_empty() {
        println!("no runs in {}", path.display());
        return Ok(());
    }
    println!("{}", table(&runs));
    Ok(())
}

/// The runs as a table under a header: id, chip, start (UTC), command, every router used,
/// seed, protocol, cycles, and how it ended. The text a store holds is printed escaped: a
/// damaged or hostile file cannot send the terminal its escape sequences.
fn table(runs: &[RunSummary]) -> String {
    use crate::profile::shown;
    let header = [
        "run",
        "chip",
        "started (UTC)",
        "command",
        "routers",
        "seed",
        "protocol",
        "cycles",
        "end",
    ];
    let rows: Vec<[String; 9]> = runs
        .iter()
        .map(|r| {
            let routers = if r.routers.is_empty() {
                r.router.clone().unwrap_or_else(|| "-".into())
            } else {
                r.routers.join("→")
            };
            [
                r.id.to_string(),
                shown(&r.chip),
                r.started.clone(),
                shown(&r.command),
                shown(&routers),
                r.seed.map_or("-".into(), |s| s.to_string()),
                r.protocol.as_deref().map_or("-".into(), shown),
                r.cycles.to_string(),
                end(r).to_string(),
            ]
        })
        .collect();
    let mut widths: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
    for row in &rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let line = |cells: Vec<&str>| {
        let padded: Vec<String> = cells
            .iter()
            .zip(&widths)
            .enumerate()
            .map(|(k, (c, w))| {
                if matches!(k, 0 | 5 | 7) {
                    format!("{c:>w$}")
                } else {
                    format!("{c:<w$}")
                }
            })
            .collect();
        padded.join("  ").trim_end().to_string()
    };
    let mut out = vec![line(header.to_vec())];
    out.extend(rows.iter().map(|r| line(r.iter().map(String::as_str).collect())));
    out.join("\n")
}

/// How a run ended: its assay's outcome, else ended or interrupted (killed, power lost, or
/// still open in a console).
fn end(r: &RunSummary) -> &str {
    match (&r.outcome, r.ended_ms) {
        (Some(o), _) => o,
        (None, Some(_)) => "ended",
        (None, None) => "interrupted",
    }
}

/// Exports one run.
pub fn run_export(args: ExportArgs) -> Result<(), CmdError> {
    let path = args.store.unwrap_or_else(default_path);
    let out = args
        .out
        .as_deref()
        .map(|o| Output::new("--out", o, &[("--store", &path)]))
        .transpose()?;
    let conn = Store::open_read(&path)?;
    let rows = store::cycles(&conn, &path, args.run)?;
    let format = if args.csv {
        ExportFormat::Csv
    } else {
        ExportFormat::Jsonl
    };
    match out {
        Some(out) => Ok(out.write(|w| store::export(&rows, args.run, format, w))?),
        None => {
            let mut w = std::io::BufWriter::new(std::io::stdout().lock());
            match store::export(&rows, args.run, format, &mut w).and_then(|()| w.flush()) {
                // A reader that stopped reading (`| head`) is not an error.
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
                r => r.map_err(|e| CmdError::Write {
                    path: PathBuf::from("-"),
                    reason: e.to_string(),
                }),
            }
        }
    }
}
