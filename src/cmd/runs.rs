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
    }
    for r in &runs {
        println!("{}", line(r));
    }
    Ok(())
}

/// One run as a line: id, chip, command, router, cycles, and whether it ended.
/// The text a store holds is printed escaped: a damaged or hostile file cannot send the terminal
/// its escape sequences.
fn line(r: &RunSummary) -> String {
    use crate::profile::shown;
    let ended = if r.ended_ms.is_some() { "ended" } else { "interrupted" };
    let seed = r.seed.map(|s| format!(" seed {s}")).unwrap_or_default();
    let protocol = r
        .protocol
        .as_deref()
        .map(|p| format!(" protocol {}", shown(p)))
        .unwrap_or_default();
    format!(
        "{:>5}  {}  {} {}{seed}{protocol}  {} cycles  {ended}",
        r.id,
        shown(&r.chip),
        shown(&r.command),
        shown(r.router.as_deref().unwrap_or("-")),
        r.cycles
    )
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
