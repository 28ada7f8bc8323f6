//! A run in the store, and the engine's [`Journal`] on it: one transaction per cycle with the
//! cycle's row and the new state of every electrode it touched.

use super::chip::{OpenedChip, encode_posterior};
use super::{Store, StoreError, now_ms, short_hash};
use crate::engine::{CycleRecord, Engine, Event, Journal, JournalError, RunOutcome};
use crate::health::RestoreError;
use crate::profile::Profile;
use rusqlite::{Connection, params};
use serde_json::json;
use std::fs::File;
use std::path::PathBuf;

/// What a run is, as the store lists it.
#[derive(Debug, Clone, Default)]
pub struct RunInfo {
    /// The command (`tui`, `sim`, `assay run`, …).
    pub command: String,
    /// The router's name.
    pub router: Option<String>,
    /// The policy model, if the router has one.
    pub model: Option<PathBuf>,
    /// The protocol, for an assay.
    pub protocol: Option<PathBuf>,
    /// The seed, for a simulated run.
    pub seed: Option<u64>,
}

/// The engine's journal on one run of the store. Once a write fails it refuses every later
/// cycle, so a board never runs on without its record.
pub struct StoreJournal {
    conn: Connection,
    path: PathBuf,
    chip: i64,
    run: i64,
    seq: i64,
    failed: Option<u64>,
    _lock: File,
}

impl Store {
    /// Starts a run on `chip` and gives `engine` the chip's wear and the run's journal.
    pub fn attach(self, chip: &OpenedChip, info: &RunInfo, engine: Engine) -> Result<(Engine, i64), StoreError> {
        let mut engine = engine;
        engine
            .restore_wear(&chip.wear)
            .map_err(|e: RestoreError| StoreError::Data {
                path: self.path.clone(),
                detail: e.to_string(),
            })?;
        let backend = engine.board_name();
        let journal = self.begin_run(chip, info, &backend, engine.profile())?;
        let run = journal.run;
        Ok((engine.with_journal(Box::new(journal)), run))
    }

    /// Records a new run of `chip` on `backend` with `profile`, with the chip's wear at its start,
    /// and returns its journal.
    pub fn begin_run(
        self,
        chip: &OpenedChip,
        info: &RunInfo,
        backend: &str,
        profile: &Profile,
    ) -> Result<StoreJournal, StoreError> {
        let model_hash = info
            .model
            .as_deref()
            .and_then(|m| std::fs::read(m).ok())
            .map(|b| short_hash(&b));
        let text = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
        let sql = |e| StoreError::sql(&self.path, e);
        let profile_json = serde_json::to_string(profile).unwrap_or_default();
        self.conn
            .execute(
                "INSERT INTO runs (chip, command, router, model, model_hash, protocol, seed, backend, profile, started_ms, routers)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?3)",
                params![
                    chip.key,
                    info.command,
                    info.router,
                    text(&info.model),
                    model_hash,
                    text(&info.protocol),
                    info.seed.map(|s| s as i64),
                    backend,
                    profile_json,
                    now_ms()
                ],
            )
            .map_err(sql)?;
        let run = self.conn.last_insert_rowid();
        self.conn
            .execute(
                "INSERT INTO run_wear (run, idx, count, observed, failed, posterior)
                 SELECT ?1, idx, count, observed, failed, posterior FROM electrodes WHERE chip = ?2",
                params![run, chip.key],
            )
            .map_err(sql)?;
        Ok(StoreJournal {
            conn: self.conn,
            path: self.path,
            chip: chip.key,
            run,
            seq: 0,
            failed: None,
            _lock: self._lock,
        })
    }
}

impl StoreJournal {
    /// The run's id.
    pub fn run(&self) -> i64 {
        self.run
    }

    fn write(&mut self, c: &CycleRecord<'_>) -> Result<(), StoreError> {
        let path = self.path.clone();
        let sql = |e| StoreError::sql(&path, e);
        let tx = self.conn.transaction().map_err(sql)?;
        let row = cycle_row(c);
        tx.prepare_cached(
            "INSERT INTO cycles (run, seq, cycle, electrodes, reservoirs, droplets, moves, refused, events)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
        )
        .and_then(|mut s| {
            s.execute(params![
                self.run,
                self.seq + 1,
                c.cycle as i64,
                row[0],
                row[1],
                row[2],
                row[3],
                c.report.refused.as_ref().map(|r| r.to_string()),
                row[4]
            ])
        })
        .map_err(sql)?;
        {
            let mut up = tx
                .prepare_cached(
                    "INSERT INTO electrodes (chip, idx, count, observed, failed, posterior) VALUES (?1, ?2, ?3, ?4, ?5, ?6)
                     ON CONFLICT (chip, idx) DO UPDATE SET count = excluded.count, observed = excluded.observed,
                     failed = excluded.failed, posterior = excluded.posterior",
                )
                .map_err(sql)?;
            for (i, s) in &c.electrodes {
                let blob = encode_posterior(&s.log_w);
                up.execute(params![
                    self.chip,
                    *i as i64,
                    s.count as i64,
                    s.observed as i64,
                    s.failed as i64,
                    blob
                ])
                .map_err(sql)?;
            }
        }
        let sent = i64::from(c.report.refused.is_none());
        tx.prepare_cached("UPDATE runs SET cycles = cycles + ?1 WHERE id = ?2")
            .and_then(|mut s| s.execute(params![sent, self.run]))
            .map_err(sql)?;
        tx.prepare_cached("UPDATE chips SET cycles = cycles + ?1 WHERE key = ?2")
            .and_then(|mut s| s.execute(params![sent, self.chip]))
            .map_err(sql)?;
        tx.commit().map_err(sql)?;
        self.seq += 1;
        Ok(())
    }
}

/// The cycle's JSON columns: electrodes, reservoirs, droplets, moves, events.
fn cycle_row(c: &CycleRecord<'_>) -> [String; 5] {
    let f = &c.report.frame;
    let electrodes: Vec<[usize; 2]> = f.electrodes.iter().map(|e| [e.row, e.col]).collect();
    let droplets: Vec<serde_json::Value> = c
        .droplets
        .iter()
        .map(|d| {
            let dest = d.dest.map(|g| [g.row, g.col]);
            json!([d.id, d.pos.row, d.pos.col, dest, d.task_cycles])
        })
        .collect();
    let moves: Vec<serde_json::Value> = c
        .report
        .moves
        .iter()
        .map(|m| json!([m.id, m.from.row, m.from.col, m.toward.row, m.toward.col, m.moved]))
        .collect();
    let events: Vec<serde_json::Value> = c.events.iter().map(event_json).collect();
    let js = |v: serde_json::Value| v.to_string();
    [
        js(json!(electrodes)),
        js(json!(f.reservoirs)),
        js(json!(droplets)),
        js(json!(moves)),
        js(json!(events)),
    ]
}

/// One event as JSON (its debug text should it ever not encode).
fn event_json(e: &Event) -> serde_json::Value {
    serde_json::to_value(e).unwrap_or_else(|_| json!(format!("{e:?}")))
}

impl Journal for StoreJournal {
    fn record(&mut self, cycle: &CycleRecord<'_>) -> Result<(), JournalError> {
        if let Some(at) = self.failed {
            return Err(refused_after(cycle.cycle, at));
        }
        self.write(cycle).map_err(|e| {
            self.failed = Some(cycle.cycle);
            JournalError {
                cycle: cycle.cycle,
                source: Box::new(e),
            }
        })
    }

    fn ready(&self) -> Result<(), JournalError> {
        match self.failed {
            Some(at) => Err(refused_after(at + 1, at)),
            None => Ok(()),
        }
    }

    fn voltage(&mut self, electrode: usize, vpp: f64) -> Result<(), JournalError> {
        let (chip, run, seq, idx) = (self.chip, self.run, self.seq, electrode as i64);
        let write = |conn: &mut Connection| -> rusqlite::Result<()> {
            let tx = conn.transaction()?;
            tx.execute(
                "INSERT INTO voltages (chip, idx, vpp, run) VALUES (?1, ?2, ?3, ?4)
                 ON CONFLICT (chip, idx) DO UPDATE SET vpp = excluded.vpp, run = excluded.run",
                params![chip, idx, vpp, run],
            )?;
            tx.execute(
                "INSERT INTO voltage_log (run, after_seq, idx, vpp) VALUES (?1, ?2, ?3, ?4)",
                params![run, seq, idx, vpp],
            )?;
            tx.commit()
        };
        write(&mut self.conn).map_err(|e| JournalError {
            cycle: seq as u64,
            source: Box::new(StoreError::sql(&self.path, e)),
        })
    }

    fn router(&mut self, kind: &str) -> Result<(), JournalError> {
        self.update(
            "UPDATE runs SET routers = COALESCE(routers || ',', '') || ?1 WHERE id = ?2",
            kind,
        )
    }

    fn outcome(&mut self, outcome: RunOutcome) -> Result<(), JournalError> {
        self.update("UPDATE runs SET outcome = ?1 WHERE id = ?2", outcome.name())
    }
}

impl StoreJournal {
    /// Runs `sql` with `value` and this run's id.
    fn update(&mut self, sql: &str, value: &str) -> Result<(), JournalError> {
        self.conn
            .execute(sql, params![value, self.run])
            .map(drop)
            .map_err(|e| JournalError {
                cycle: self.seq as u64,
                source: Box::new(StoreError::sql(&self.path, e)),
            })
    }
}

fn refused_after(cycle: u64, at: u64) -> JournalError {
    JournalError {
        cycle,
        source: format!("the store failed at cycle {at}; the board stays off until the console is restarted").into(),
    }
}

impl Drop for StoreJournal {
    fn drop(&mut self) {
        // A run that ends any way but a kill gets its end time; a killed one shows as interrupted.
        let _ = self.conn.execute(
            "UPDATE runs SET ended_ms = ?1 WHERE id = ?2",
            params![now_ms(), self.run],
        );
    }
}
