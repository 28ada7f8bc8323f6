//! A recorded run played back from its log: the chip's wear at the run's start, then each
//! logged cycle applied in order (actuations, then move outcomes, exactly as the engine learnt
//! them), so the console can show any cycle as it was.

use super::chip::{checked_index, checked_vpp, read_states};
use super::read::{CycleRow, cycles};
use super::{Store, StoreError};
use crate::chip::{Coord, Grid};
use crate::engine::Stats;
use crate::engine::bench_state::BenchState;
use crate::engine::telemetry::{DropletInfo, ModuleView, Snapshot};
use crate::health::{ElectrodeState, HealthEstimate};
use crate::profile::{MoveModel, Profile};
use crate::route::RouterKind;
use clap::ValueEnum;
use rusqlite::Connection;
use std::path::Path;

/// A run loaded for replay.
#[derive(Debug, Clone)]
pub struct Replay {
    /// The run's id.
    pub run: i64,
    /// The profile it ran with.
    pub profile: Profile,
    backend: String,
    router: RouterKind,
    start: Vec<(usize, ElectrodeState)>,
    voltages: Vec<(i64, usize, f64)>,
    /// Its logged cycles, in order.
    pub rows: Vec<CycleRow>,
}

/// The state after some number of rows.
#[derive(Debug, Clone)]
struct State {
    applied: usize,
    health: HealthEstimate,
    voltages: Vec<f64>,
    stats: Stats,
    energised: Vec<Coord>,
}

/// A replay positioned at a row, stepping forward cheaply and back by replaying from the start.
#[derive(Debug, Clone)]
pub struct ReplayCursor {
    replay: Replay,
    state: State,
}

impl Replay {
    /// Loads run `run` of the store at `path` (opened to read: a console may be writing it).
    pub fn load(path: &Path, run: i64) -> Result<Self, StoreError> {
        let conn = Store::open_read(path)?;
        let rows = cycles(&conn, path, run)?;
        let sql = |e| StoreError::sql(path, e);
        let (profile, backend, router): (String, String, Option<String>) = conn
            .query_row("SELECT profile, backend, router FROM runs WHERE id = ?1", [run], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?))
            })
            .map_err(sql)?;
        let data = |detail: String| StoreError::Data {
            path: path.into(),
            detail: format!("run {run}: {detail}"),
        };
        let origin = format!("store {}, table runs, row {run}, field profile", path.display());
        let mut profile: Profile =
            serde_json::from_str(&profile).map_err(|e| data(format!("table runs, field profile: {e}")))?;
        // A stored profile is checked as a profile file is: a grid that cannot be is refused
        // before anything is allocated for it.
        crate::profile::validate(&profile, &origin)?;
        profile.source = origin.into();
        check_rows(path, run, &profile.grid(), &rows)?;
        let router = router
            .as_deref()
            .and_then(|r| RouterKind::from_str(r, true).ok())
            .unwrap_or(RouterKind::Adaptive);
        Ok(Replay {
            run,
            start: read_states(&conn, path, ("run_wear", "run"), run, profile.grid().len())?,
            voltages: voltage_log(&conn, path, run, profile.grid().len())?,
            profile,
            backend,
            router,
            rows,
        })
    }

    /// A cursor at the run's start.
    pub fn cursor(self) -> ReplayCursor {
        let state = self.initial();
        ReplayCursor { replay: self, state }
    }

    fn initial(&self) -> State {
        let grid = self.profile.grid();
        let mut health = HealthEstimate::new(grid.len());
        for (i, s) in &self.start {
            // Rows were checked when read; one that still does not fit is left at the prior.
            let _ = health.restore(*i, s);
        }
        let mut state = State {
            applied: 0,
            health,
            voltages: vec![self.profile.drive.vpp; grid.len()],
            stats: Stats::default(),
            energised: Vec::new(),
        };
        self.apply_voltages(&mut state);
        state
    }

    /// Voltage changes made after `state.applied` rows (setting them twice changes nothing).
    fn apply_voltages(&self, state: &mut State) {
        for &(after, i, vpp) in &self.voltages {
            if after == state.applied as i64 && i < state.voltages.len() {
                state.voltages[i] = vpp;
            }
        }
    }

    /// Applies row `state.applied + 1` to `state`, as the engine did (after the voltage changes
    /// made before it).
    fn apply(&self, grid: &Grid, state: &mut State) {
        self.apply_voltages(state);
        let row = &self.rows[state.applied];
        let cell = |r: usize, c: usize| Coord::new(r, c);
        if row.refused.is_some() {
            state.stats.refusals += 1;
        } else {
            state.stats.cycles += 1;
            state.energised = row.electrodes.iter().map(|&[r, c]| cell(r, c)).collect();
            for &e in state.energised.iter().filter(|&&e| grid.in_bounds(e)) {
                state.health.record_actuation(grid.index(e));
            }
        }
        for &(_, fr, fc, tr, tc, moved) in &row.moves {
            let governing = match self.profile.simulator.move_model {
                MoveModel::Source => cell(fr, fc),
                MoveModel::Target => cell(tr, tc),
            };
            if grid.in_bounds(governing) {
                state.health.record_move(grid.index(governing), moved);
            }
            state.stats.moves += 1;
            state.stats.failed_moves += u64::from(!moved);
        }
        self.count_events(row, &mut state.stats);
        state.applied += 1;
    }

    /// The statistics a row's events change, counted as the engine counts them.
    fn count_events(&self, row: &CycleRow, stats: &mut Stats) {
        for e in row.typed_events() {
            stats.count(&e, self.profile.routing.stall_cycles);
        }
    }
}

impl ReplayCursor {
    /// The replay.
    pub fn replay(&self) -> &Replay {
        &self.replay
    }

    /// Rows applied so far (0 = the run's start).
    pub fn position(&self) -> usize {
        self.state.applied
    }

    /// Rows in the run.
    pub fn len(&self) -> usize {
        self.replay.rows.len()
    }

    /// Whether the run logged no cycle.
    pub fn is_empty(&self) -> bool {
        self.replay.rows.is_empty()
    }

    /// Moves to just after row `k` (clamped to the run).
    pub fn seek(&mut self, k: usize) {
        let k = k.min(self.len());
        if k < self.state.applied {
            self.state = self.replay.initial();
        }
        let grid = self.replay.profile.grid();
        while self.state.applied < k {
            self.replay.apply(&grid, &mut self.state);
        }
    }

    /// The row last applied, if any.
    pub fn row(&self) -> Option<&CycleRow> {
        self.state.applied.checked_sub(1).map(|i| &self.replay.rows[i])
    }

    /// What the console showed after the row last applied (truth, learning and assay panels
    /// are not recorded and stay empty).
    pub fn snapshot(&self) -> Snapshot {
        let r = &self.replay;
        let p = &r.profile;
        let grid = p.grid();
        let s = &self.state;
        let droplets = self.row().map_or_else(Vec::new, |row| {
            row.droplets
                .iter()
                .map(|&(id, row, col, dest, cycles)| DropletInfo {
                    id: id as u32,
                    pos: Coord::new(row, col),
                    dest: dest.map(|[r, c]| Coord::new(r, c)),
                    cycles,
                })
                .collect()
        });
        Snapshot {
            chip: p.name.clone(),
            backend: r.backend.clone(),
            router: r.router,
            size: (grid.rows(), grid.cols()),
            missing: grid.missing_mask().to_vec(),
            blocked: p.fixed_blocked(),
            modules: ModuleView::of_profile(p),
            reservoirs: p
                .reservoirs
                .iter()
                .enumerate()
                .filter_map(|(i, res)| p.port(i).map(|c| (res.id.clone(), res.reagent.clone(), c)))
                .collect(),
            droplets,
            energised: s.energised.clone(),
            voltages: s.voltages.clone(),
            nominal_vpp: p.drive.vpp,
            counts: s.health.counts().to_vec(),
            health: (0..grid.len()).map(|i| s.health.mean(i)).collect(),
            estimate: s.health.clone(),
            failed: (0..grid.len()).map(|i| s.health.observations(i).1).collect(),
            truth: Vec::new(),
            stats: s.stats.clone(),
            running: false,
            state: BenchState::Paused,
            period_ms: 0,
            repeats_left: 0,
            learning: None,
            driver: None,
            camera: None,
        }
    }
}

/// Every electrode, droplet and move of the logged rows lies on `grid`.
fn check_rows(path: &Path, run: i64, grid: &Grid, rows: &[CycleRow]) -> Result<(), StoreError> {
    let on = |r: usize, c: usize| grid.in_bounds(Coord::new(r, c));
    for row in rows {
        let bad = row
            .electrodes
            .iter()
            .find(|[r, c]| !on(*r, *c))
            .map(|[r, c]| ("electrodes", [*r, *c]))
            .or_else(|| {
                row.droplets
                    .iter()
                    .find(|d| !on(d.1, d.2))
                    .map(|d| ("droplets", [d.1, d.2]))
            })
            .or_else(|| {
                row.moves
                    .iter()
                    .find(|m| !on(m.1, m.2) || !on(m.3, m.4))
                    .map(|m| ("moves", if on(m.1, m.2) { [m.3, m.4] } else { [m.1, m.2] }))
            });
        if let Some((field, [r, c])) = bad {
            return Err(StoreError::Data {
                path: path.into(),
                detail: format!(
                    "table cycles, run {run}, row {}, field {field}: ({r},{c}) is off the {}x{} grid",
                    row.seq,
                    grid.rows(),
                    grid.cols()
                ),
            });
        }
    }
    Ok(())
}

/// Run `run`'s voltage changes: (rows before it, electrode, Vpp), in order, each checked.
fn voltage_log(conn: &Connection, path: &Path, run: i64, cells: usize) -> Result<Vec<(i64, usize, f64)>, StoreError> {
    let sql = |e| StoreError::sql(path, e);
    let mut stmt = conn
        .prepare("SELECT rowid, after_seq, idx, vpp FROM voltage_log WHERE run = ?1 ORDER BY rowid")
        .map_err(sql)?;
    let rows = stmt
        .query_map([run], |r| {
            Ok((r.get::<_, i64>(0)?, r.get(1)?, r.get::<_, i64>(2)?, r.get(3)?))
        })
        .map_err(sql)?;
    let mut out = Vec::new();
    for row in rows {
        let (rowid, after, idx, vpp) = row.map_err(sql)?;
        let at = format!("table voltage_log, row {rowid}");
        out.push((
            after,
            checked_index(path, &at, idx, cells)?,
            checked_vpp(path, &at, vpp)?,
        ));
    }
    Ok(out)
}
