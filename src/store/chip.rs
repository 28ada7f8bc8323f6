//! Chips in the store: found by id, checked against the profile they were last used with, and
//! their wear read back; a chip's age for the operator.

use super::{Store, StoreError, now_ms, short_hash};
use crate::chip::Coord;
use crate::health::{ElectrodeState, HYPOTHESES, HealthEstimate};
use crate::profile::Profile;
use rusqlite::{OptionalExtension, params};
use serde::Serialize;

/// Which chip a session is on.
#[derive(Debug, Clone)]
pub struct ChipSpec<'a> {
    /// The chip's id (`--chip`, else the profile's serial, else backend and profile name).
    pub id: String,
    /// Its profile now.
    pub profile: &'a Profile,
}

impl<'a> ChipSpec<'a> {
    /// The chip `explicit` names, else the profile's serial, else `BACKEND:PROFILE-NAME`.
    pub fn new(explicit: Option<&str>, backend: &str, profile: &'a Profile) -> Self {
        let id = explicit
            .map(str::to_string)
            .or_else(|| profile.serial.clone())
            .unwrap_or_else(|| format!("{backend}:{}", profile.name));
        ChipSpec { id, profile }
    }
}

/// What to do when a chip's profile changed since the store last saw it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum ProfileChange {
    /// Stop with [`StoreError::ProfileChanged`] so the operator chooses.
    #[default]
    Refuse,
    /// Keep the wear (the same physical chip, its profile edited).
    KeepWear,
    /// Retire the old record and start the chip fresh (a new chip under the same id), changed
    /// profile or not.
    NewChip,
}

/// One of a chip's most worn electrodes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WornElectrode {
    /// The electrode.
    pub at: Coord,
    /// Times energised.
    pub count: u64,
    /// Moves observed from it that failed.
    pub failed: u64,
    /// Posterior mean of its move success rate.
    pub health: f64,
}

/// How old a chip is.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChipAge {
    /// Cycles run on it over all runs.
    pub cycles: u64,
    /// Runs recorded.
    pub runs: u64,
    /// Its least healthy electrodes (at most five), worst first.
    pub worst: Vec<WornElectrode>,
}

/// A chip opened in the store.
#[derive(Debug, Clone)]
pub struct OpenedChip {
    /// Its row in the store.
    pub(crate) key: i64,
    /// Its id.
    pub id: String,
    /// Whether the store had it before this session.
    pub known: bool,
    /// The wear kept for it: each electrode's counts and posterior.
    pub wear: Vec<(usize, ElectrodeState)>,
    /// Drive voltages set on it that are still in force, Vpp by electrode.
    pub voltages: Vec<(usize, f64)>,
    /// Its age.
    pub age: ChipAge,
    /// A line for the operator when the profile changed and the wear was kept anyway.
    pub warning: Option<String>,
}

/// The hash of a profile's content: everything but its source path and its free-text
/// description, which do not change the chip.
pub fn profile_hash(profile: &Profile) -> String {
    let mut p = profile.clone();
    p.description.clear();
    short_hash(&serde_json::to_vec(&p).unwrap_or_default())
}

/// Tasks of a chip's life kept for the console's chart (the most recent).
pub const TASK_HISTORY: usize = 5000;

impl Store {
    /// Cycles each finished routing task took on `chip`, oldest first, over every run the store
    /// kept (the last `TASK_HISTORY`): the console's "cycles per task over the chip's life".
    pub fn task_history(&self, chip: &OpenedChip) -> Result<Vec<u64>, StoreError> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT json_extract(e.value, '$.Arrived.cycles')
                 FROM runs r JOIN cycles c ON c.run = r.id, json_each(c.events) e
                 WHERE r.chip = ?1 AND c.events LIKE '%Arrived%'
                   AND json_extract(e.value, '$.Arrived.cycles') IS NOT NULL
                 ORDER BY c.run DESC, c.seq DESC, e.key DESC LIMIT ?2",
            )
            .map_err(|e| StoreError::sql(&self.path, e))?;
        let mut cycles: Vec<u64> = stmt
            .query_map(params![chip.key, TASK_HISTORY as i64], |r| r.get::<_, i64>(0))
            .and_then(|rows| rows.map(|r| r.map(|v| v.max(0) as u64)).collect())
            .map_err(|e| StoreError::sql(&self.path, e))?;
        cycles.reverse();
        Ok(cycles)
    }

    /// Finds `spec`'s chip (or records it as new) and reads back its wear; a changed profile
    /// is handled as `on_change` says, and [`ProfileChange::NewChip`] always starts afresh.
    pub fn open_chip(&mut self, spec: &ChipSpec<'_>, on_change: ProfileChange) -> Result<OpenedChip, StoreError> {
        let hash = profile_hash(spec.profile);
        let grid = format!("{}x{}", spec.profile.grid.rows, spec.profile.grid.cols);
        let mut warning = None;
        let key = match self.active_chip(&spec.id)? {
            Some((key, _, _)) if on_change == ProfileChange::NewChip => {
                self.retire(key)?;
                None
            }
            Some((key, old_hash, _)) if old_hash == hash => Some(key),
            Some((_, _, old_grid)) if old_grid != grid => return Err(grid_changed(spec, old_grid, grid)),
            Some((key, old_hash, _)) => match on_change {
                ProfileChange::Refuse => {
                    let changed = self.changed_keys(key, spec.profile)?;
                    return Err(profile_changed(spec, old_hash, hash, changed));
                }
                ProfileChange::KeepWear | ProfileChange::NewChip => {
                    self.rehash(key, &hash)?;
                    warning = Some(format!(
                        "chip '{}': profile changed (hash {old_hash} → {hash}); its wear was kept",
                        spec.id
                    ));
                    Some(key)
                }
            },
            None => None,
        };
        let known = key.is_some();
        let key = match key {
            Some(k) => k,
            None => self.insert_chip(spec, &hash)?,
        };
        let wear = self.wear(key, spec.profile.grid.rows * spec.profile.grid.cols)?;
        let age = self.age(key, spec.profile, &wear)?;
        let voltages = self.voltages(key, spec.profile.grid().len())?;
        Ok(OpenedChip {
            key,
            id: spec.id.clone(),
            known,
            wear,
            voltages,
            age,
            warning,
        })
    }

    fn active_chip(&self, id: &str) -> Result<Option<(i64, String, String)>, StoreError> {
        self.conn
            .query_row(
                "SELECT key, profile_hash, rows || 'x' || cols FROM chips WHERE id = ?1 AND retired_ms IS NULL",
                [id],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
            )
            .optional()
            .map_err(|e| StoreError::sql(&self.path, e))
    }

    /// What changed between the profile of chip `key`'s last run and `now`, in one line.
    fn changed_keys(&self, key: i64, now: &Profile) -> Result<String, StoreError> {
        let last: Option<String> = self
            .conn
            .query_row(
                "SELECT profile FROM runs WHERE chip = ?1 ORDER BY id DESC LIMIT 1",
                [key],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| StoreError::sql(&self.path, e))?;
        let old = last.and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
        let (Some(old), Ok(new)) = (old, serde_json::to_value(now)) else {
            return Ok("the store keeps no earlier profile of this chip to compare".into());
        };
        let diff = profile_diff(&old, &new);
        if diff.is_empty() {
            return Ok("no key differs from the chip's last run".into());
        }
        let more = diff.len().saturating_sub(CHANGED_SHOWN);
        let mut text = format!("changed: {}", diff[..diff.len().min(CHANGED_SHOWN)].join(", "));
        if more > 0 {
            text.push_str(&format!(" and {more} more"));
        }
        Ok(text)
    }

    fn rehash(&self, key: i64, hash: &str) -> Result<(), StoreError> {
        self.conn
            .execute("UPDATE chips SET profile_hash = ?1 WHERE key = ?2", params![hash, key])
            .map(drop)
            .map_err(|e| StoreError::sql(&self.path, e))
    }

    fn retire(&self, key: i64) -> Result<(), StoreError> {
        self.conn
            .execute(
                "UPDATE chips SET retired_ms = ?1 WHERE key = ?2",
                params![now_ms(), key],
            )
            .map(drop)
            .map_err(|e| StoreError::sql(&self.path, e))
    }

    fn insert_chip(&self, spec: &ChipSpec<'_>, hash: &str) -> Result<i64, StoreError> {
        let p = spec.profile;
        self.conn
            .execute(
                "INSERT INTO chips (id, profile_name, profile_hash, rows, cols, created_ms) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                params![spec.id, p.name, hash, p.grid.rows as i64, p.grid.cols as i64, now_ms()],
            )
            .map_err(|e| StoreError::sql(&self.path, e))?;
        Ok(self.conn.last_insert_rowid())
    }

    /// Every electrode row kept for chip `key` (those never energised nor observed have none).
    fn wear(&self, key: i64, cells: usize) -> Result<Vec<(usize, ElectrodeState)>, StoreError> {
        read_states(&self.conn, &self.path, ("electrodes", "chip"), key, cells)
    }

    fn voltages(&self, key: i64, cells: usize) -> Result<Vec<(usize, f64)>, StoreError> {
        let sql = |e| StoreError::sql(&self.path, e);
        let mut stmt = self
            .conn
            .prepare("SELECT idx, vpp FROM voltages WHERE chip = ?1 ORDER BY idx")
            .map_err(sql)?;
        let rows = stmt
            .query_map([key], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, f64>(1)?)))
            .map_err(sql)?;
        let mut out = Vec::new();
        for row in rows {
            let (idx, vpp) = row.map_err(sql)?;
            let at = format!("table voltages, chip {key}, electrode {idx}");
            let idx = checked_index(&self.path, &at, idx, cells)?;
            out.push((idx, checked_vpp(&self.path, &at, vpp)?));
        }
        Ok(out)
    }

    fn age(&self, key: i64, profile: &Profile, wear: &[(usize, ElectrodeState)]) -> Result<ChipAge, StoreError> {
        let (cycles, runs): (i64, i64) = self
            .conn
            .query_row(
                "SELECT c.cycles, (SELECT COUNT(*) FROM runs WHERE chip = c.key) FROM chips c WHERE c.key = ?1",
                [key],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .map_err(|e| StoreError::sql(&self.path, e))?;
        let grid = profile.grid();
        let mut health = HealthEstimate::new(grid.len());
        for (i, s) in wear {
            // Rows were checked by `wear`; a posterior that still fails to restore is skipped.
            let _ = health.restore(*i, s);
        }
        let mut worst: Vec<WornElectrode> = wear
            .iter()
            .map(|(i, s)| WornElectrode {
                at: grid.coord(*i),
                count: s.count,
                failed: s.failed,
                health: health.mean(*i),
            })
            .collect();
        worst.sort_by(|a, b| a.health.total_cmp(&b.health).then(b.count.cmp(&a.count)));
        worst.truncate(5);
        Ok(ChipAge {
            cycles: cycles.max(0) as u64,
            runs: runs.max(0) as u64,
            worst,
        })
    }
}

fn profile_changed(spec: &ChipSpec<'_>, old: String, new: String, changed: String) -> StoreError {
    StoreError::ProfileChanged {
        chip: spec.id.clone(),
        old,
        new,
        changed,
    }
}

/// Most changed keys named before "and N more".
const CHANGED_SHOWN: usize = 8;

/// The keys whose values differ between two profiles as JSON (the free-text description
/// and the source path left out), as `key old → new`, dotted and indexed.
pub fn profile_diff(old: &serde_json::Value, new: &serde_json::Value) -> Vec<String> {
    let mut out = Vec::new();
    diff_into("", old, new, &mut out);
    out
}

fn diff_into(at: &str, old: &serde_json::Value, new: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    let join = |k: &str| {
        if at.is_empty() {
            k.to_string()
        } else {
            format!("{at}.{k}")
        }
    };
    match (old, new) {
        (Value::Object(a), Value::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys.into_iter().filter(|k| at.is_empty() || !k.is_empty()) {
                if at.is_empty() && (k == "description" || k == "source") {
                    continue;
                }
                let none = Value::Null;
                diff_into(&join(k), a.get(k).unwrap_or(&none), b.get(k).unwrap_or(&none), out);
            }
        }
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => {
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                diff_into(&format!("{at}[{i}]"), x, y, out);
            }
        }
        (a, b) if a != b => out.push(format!("{at} {} → {}", short(a), short(b))),
        _ => {}
    }
}

/// A value in at most 40 characters.
fn short(v: &serde_json::Value) -> String {
    let text = if v.is_null() {
        "(none)".to_string()
    } else {
        v.to_string()
    };
    if text.chars().count() <= 40 {
        text
    } else {
        format!("{}…", text.chars().take(39).collect::<String>())
    }
}

fn grid_changed(spec: &ChipSpec<'_>, old: String, new: String) -> StoreError {
    StoreError::GridChanged {
        chip: spec.id.clone(),
        old,
        new,
    }
}

/// The electrode states `sql` selects for `key` (`idx, count, observed, failed, posterior`), checked
/// against a chip of `cells` electrodes: the chip's wear now, or a run's wear at its start.
pub(crate) fn read_states(
    conn: &rusqlite::Connection,
    path: &std::path::Path,
    (table, key_col): (&str, &str),
    key: i64,
    cells: usize,
) -> Result<Vec<(usize, ElectrodeState)>, StoreError> {
    let fail = |e| StoreError::sql(path, e);
    let sql = format!("SELECT idx, count, observed, failed, posterior FROM {table} WHERE {key_col} = ?1 ORDER BY idx");
    let mut stmt = conn.prepare(&sql).map_err(fail)?;
    let rows = stmt
        .query_map([key], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                [r.get::<_, i64>(1)?, r.get::<_, i64>(2)?, r.get::<_, i64>(3)?],
                r.get::<_, Vec<u8>>(4)?,
            ))
        })
        .map_err(fail)?;
    let mut out = Vec::new();
    for row in rows {
        let (idx, counts, blob) = row.map_err(|e| wrong_type(path, &format!("table {table}, {key_col} {key}"), e))?;
        let at = format!("table {table}, {key_col} {key}, electrode {idx}");
        let idx = checked_index(path, &at, idx, cells)?;
        let [count, observed, failed] = checked_counts(path, &at, counts)?;
        let log_w = decode_posterior(&blob)
            .filter(|w| w.iter().all(|x| x.is_finite()))
            .ok_or_else(|| bad_row(path, &at, "posterior", format!("must be {HYPOTHESES} finite numbers")))?;
        let state = ElectrodeState {
            count,
            observed,
            failed,
            log_w,
        };
        out.push((idx, state));
    }
    Ok(out)
}

/// A stored value of the wrong SQL type is a damaged row (named by `at`); other failures are
/// SQLite's.
pub(crate) fn wrong_type(path: &std::path::Path, at: &str, e: rusqlite::Error) -> StoreError {
    match e {
        rusqlite::Error::InvalidColumnType(_, name, kind) => {
            bad_row(path, at, &name, format!("holds {kind}, not the type dmfb wrote"))
        }
        e => StoreError::sql(path, e),
    }
}

/// A damaged stored row: the table, the row and the field named.
fn bad_row(path: &std::path::Path, at: &str, field: &str, what: String) -> StoreError {
    StoreError::Data {
        path: path.into(),
        detail: format!("{at}: field {field} {what}"),
    }
}

/// A stored electrode index, checked to be on the chip of `cells` electrodes.
pub(crate) fn checked_index(path: &std::path::Path, at: &str, idx: i64, cells: usize) -> Result<usize, StoreError> {
    usize::try_from(idx)
        .ok()
        .filter(|&i| i < cells)
        .ok_or_else(|| bad_row(path, at, "idx", format!("is {idx}, off the chip of {cells} electrodes")))
}

/// Stored actuation count, observed and failed moves: none negative, failed at most observed.
fn checked_counts(
    path: &std::path::Path,
    at: &str,
    [count, observed, failed]: [i64; 3],
) -> Result<[u64; 3], StoreError> {
    for (field, v) in [("count", count), ("observed", observed), ("failed", failed)] {
        if v < 0 {
            return Err(bad_row(path, at, field, format!("is {v}, a negative count")));
        }
    }
    if failed > observed {
        return Err(bad_row(
            path,
            at,
            "failed",
            format!("is {failed}, more than the {observed} observed"),
        ));
    }
    Ok([count as u64, observed as u64, failed as u64])
}

/// A stored drive voltage: finite, positive and under the profiles' ceiling.
pub(crate) fn checked_vpp(path: &std::path::Path, at: &str, vpp: f64) -> Result<f64, StoreError> {
    let max = crate::profile::MAX_VPP;
    if vpp.is_finite() && vpp > 0.0 && vpp <= max {
        Ok(vpp)
    } else {
        Err(bad_row(
            path,
            at,
            "vpp",
            format!("is {vpp}, not a drive between 0 and {max} Vpp"),
        ))
    }
}

/// The posterior as little-endian f64s.
pub(crate) fn encode_posterior(log_w: &[f64]) -> Vec<u8> {
    log_w.iter().flat_map(|w| w.to_le_bytes()).collect()
}

fn decode_posterior(blob: &[u8]) -> Option<Vec<f64>> {
    if blob.len() != HYPOTHESES * 8 {
        return None;
    }
    let w: Vec<f64> = blob
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
        .collect();
    w.iter().all(|x| !x.is_nan()).then_some(w)
}
