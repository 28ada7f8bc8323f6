//! The store's tables, as numbered migrations; the file's `user_version` says which it has.

use rusqlite::Connection;

/// Each migration takes the file from version `i` to `i + 1`.
const MIGRATIONS: &[&str] = &[
    // 1: chips, their electrodes' wear, voltages, runs (with the profile and the chip's wear at
    // their start, so a run can be replayed from its log), the voltage changes and the cycle log.
    "CREATE TABLE chips (
        key INTEGER PRIMARY KEY,
        id TEXT NOT NULL,
        profile_name TEXT NOT NULL,
        profile_hash TEXT NOT NULL,
        rows INTEGER NOT NULL,
        cols INTEGER NOT NULL,
        created_ms INTEGER NOT NULL,
        retired_ms INTEGER,
        cycles INTEGER NOT NULL DEFAULT 0
    );
    CREATE UNIQUE INDEX chips_active ON chips(id) WHERE retired_ms IS NULL;
    CREATE TABLE electrodes (
        chip INTEGER NOT NULL REFERENCES chips(key),
        idx INTEGER NOT NULL,
        count INTEGER NOT NULL,
        observed INTEGER NOT NULL,
        failed INTEGER NOT NULL,
        posterior BLOB NOT NULL,
        PRIMARY KEY (chip, idx)
    ) WITHOUT ROWID;
    CREATE TABLE voltages (
        chip INTEGER NOT NULL REFERENCES chips(key),
        idx INTEGER NOT NULL,
        vpp REAL NOT NULL,
        run INTEGER NOT NULL,
        PRIMARY KEY (chip, idx)
    ) WITHOUT ROWID;
    CREATE TABLE runs (
        id INTEGER PRIMARY KEY,
        chip INTEGER NOT NULL REFERENCES chips(key),
        command TEXT NOT NULL,
        router TEXT,
        model TEXT,
        model_hash TEXT,
        protocol TEXT,
        seed INTEGER,
        backend TEXT NOT NULL,
        profile TEXT NOT NULL,
        started_ms INTEGER NOT NULL,
        ended_ms INTEGER,
        cycles INTEGER NOT NULL DEFAULT 0
    );
    CREATE TABLE run_wear (
        run INTEGER NOT NULL REFERENCES runs(id),
        idx INTEGER NOT NULL,
        count INTEGER NOT NULL,
        observed INTEGER NOT NULL,
        failed INTEGER NOT NULL,
        posterior BLOB NOT NULL,
        PRIMARY KEY (run, idx)
    ) WITHOUT ROWID;
    CREATE TABLE voltage_log (
        run INTEGER NOT NULL REFERENCES runs(id),
        after_seq INTEGER NOT NULL,
        idx INTEGER NOT NULL,
        vpp REAL NOT NULL
    );
    CREATE TABLE cycles (
        run INTEGER NOT NULL REFERENCES runs(id),
        seq INTEGER NOT NULL,
        cycle INTEGER NOT NULL,
        electrodes TEXT NOT NULL,
        reservoirs TEXT NOT NULL,
        droplets TEXT NOT NULL,
        moves TEXT NOT NULL,
        refused TEXT,
        events TEXT NOT NULL,
        PRIMARY KEY (run, seq)
    ) WITHOUT ROWID;",
    // 2: how a run ended (completed, failed, aborted; none: it ended without an assay's
    // outcome) and every router it used, in order, comma-separated.
    "ALTER TABLE runs ADD COLUMN outcome TEXT;
    ALTER TABLE runs ADD COLUMN routers TEXT;
    UPDATE runs SET routers = router;",
];

/// `PRAGMA application_id` of a dmfb store: "DMFB" in ASCII.
pub const APPLICATION_ID: i32 = 0x444d_4642;

/// Whether the file at `conn` is someone else's SQLite database: one with tables but no dmfb
/// schema, or another program's application id.
pub fn foreign(conn: &Connection, version: u32) -> rusqlite::Result<bool> {
    let id: i32 = conn.query_row("PRAGMA application_id", [], |r| r.get(0))?;
    if version > 0 {
        return Ok(id != APPLICATION_ID);
    }
    let tables: i64 = conn.query_row("SELECT COUNT(*) FROM sqlite_master", [], |r| r.get(0))?;
    Ok(tables > 0 || (id != 0 && id != APPLICATION_ID))
}

/// The schema version this build writes.
pub const LATEST: u32 = MIGRATIONS.len() as u32;

/// The file's schema version.
pub fn version(conn: &Connection) -> rusqlite::Result<u32> {
    conn.query_row("PRAGMA user_version", [], |r| r.get(0))
}

/// Applies the migrations the file lacks, each in its own transaction.
pub fn migrate(conn: &mut Connection, from: u32) -> rusqlite::Result<()> {
    for (i, sql) in MIGRATIONS.iter().enumerate().skip(from as usize) {
        let tx = conn.transaction()?;
        tx.execute_batch(sql)?;
        tx.pragma_update(None, "application_id", APPLICATION_ID)?;
        tx.pragma_update(None, "user_version", i as u32 + 1)?;
        tx.commit()?;
    }
    Ok(())
}
