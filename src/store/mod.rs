//! The bench's memory: one SQLite file (WAL mode) that keeps each chip's wear (actuation counts
//! and the health posterior), its voltage settings, its runs and every cycle of every run, so a
//! chip reopened tomorrow is the chip it was today.
//!
//! One console writes a store at a time (an exclusive lock on the file, released by the OS
//! however the process ends); every cycle is one transaction, so a crash loses at most the cycle
//! in flight.

mod chip;
mod journal;
mod read;
mod replay;
mod schema;
mod session;

pub use chip::{ChipAge, ChipSpec, OpenedChip, ProfileChange, WornElectrode};
pub use journal::{RunInfo, StoreJournal};
pub use read::{CSV_HEADER, CycleRow, ExportFormat, RunSummary, cycles, export, runs};
pub use replay::{Replay, ReplayCursor};
pub use session::{StoreChoice, StoreSession, attach};

use rusqlite::{Connection, ErrorCode, OpenFlags};
use std::fs::File;
use std::path::{Path, PathBuf};

/// Why the store cannot be used. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// Another console holds the store.
    #[error(
        "store {path}: in use by another console (locked); close it, or pass --store with another file or --no-store"
    )]
    Locked {
        /// The file.
        path: PathBuf,
    },
    /// The file may not be written.
    #[error("store {path}: read-only; make it writable, or pass --store with another file or --no-store")]
    ReadOnly {
        /// The file.
        path: PathBuf,
    },
    /// The disk (or the store's size limit) is full.
    #[error("store {path}: full (no space left); free space, or pass --store with another file")]
    Full {
        /// The file.
        path: PathBuf,
    },
    /// The file is not a SQLite database, or a damaged one.
    #[error("store {path}: not a dmfb store or damaged ({detail}); move it aside, or pass --store with another file")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What SQLite said.
        detail: String,
    },
    /// A newer dmfb wrote the file.
    #[error("store {path}: schema version {found} is newer than this dmfb's {supported}; use a newer dmfb")]
    TooNew {
        /// The file.
        path: PathBuf,
        /// The file's version.
        found: u32,
        /// This build's.
        supported: u32,
    },
    /// The file or its folder could not be opened or made.
    #[error("store {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// The chip's profile changed since the store last saw it.
    #[error(
        "chip '{chip}' was last used with another profile (hash {old} → {new}; {changed}); pass --keep-wear to keep its wear, or --new-chip to start it fresh"
    )]
    ProfileChanged {
        /// The chip id.
        chip: String,
        /// Hash kept in the store.
        old: String,
        /// Hash of the profile now.
        new: String,
        /// The keys that changed since the chip's last run, with their old and new values.
        changed: String,
    },
    /// The chip's grid changed, so its wear cannot be kept.
    #[error(
        "chip '{chip}' has a {old} grid in the store but the profile has {new}; pass --new-chip (its wear cannot carry over)"
    )]
    GridChanged {
        /// The chip id.
        chip: String,
        /// Grid kept in the store, ROWSxCOLS.
        old: String,
        /// Grid of the profile now.
        new: String,
    },
    /// No such run.
    #[error("store {path}: no run {run} (dmfb runs lists them)")]
    NoRun {
        /// The file.
        path: PathBuf,
        /// The run asked for.
        run: i64,
    },
    /// The store's data could not be read back (a damaged row).
    #[error("store {path}: {detail}")]
    Data {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// A profile kept in the store fails the checks a profile file gets.
    #[error(transparent)]
    Profile(#[from] crate::profile::ProfileError),
    /// Any other SQLite failure.
    #[error("store {path}: {source}")]
    Sql {
        /// The file.
        path: PathBuf,
        /// What SQLite said.
        source: rusqlite::Error,
    },
}

/// Whether SQLite said a table or column the schema has is not there.
fn missing_schema(e: &rusqlite::Error) -> bool {
    let said = e.to_string();
    said.starts_with("no such table") || said.starts_with("no such column")
}

impl StoreError {
    /// The error for SQLite's `e` on `path`, by its kind.
    pub(crate) fn sql(path: &Path, e: rusqlite::Error) -> Self {
        let path = path.to_path_buf();
        match e.sqlite_error_code() {
            Some(ErrorCode::DatabaseBusy | ErrorCode::DatabaseLocked) => StoreError::Locked { path },
            Some(ErrorCode::ReadOnly | ErrorCode::CannotOpen) if path.exists() => StoreError::ReadOnly { path },
            Some(ErrorCode::DiskFull) => StoreError::Full { path },
            Some(ErrorCode::NotADatabase | ErrorCode::DatabaseCorrupt) => StoreError::Corrupt {
                path,
                detail: e.to_string(),
            },
            // A dmfb schema with a table or column gone: damaged, not a bug of the query.
            _ if missing_schema(&e) => StoreError::Corrupt {
                path,
                detail: e.to_string(),
            },
            _ => StoreError::Sql { path, source: e },
        }
    }
}

/// An open store, locked for this process.
pub struct Store {
    conn: Connection,
    path: PathBuf,
    _lock: File,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Store({})", self.path.display())
    }
}

/// Where the store lives when `--store` is not given: `dmfb/bench.sqlite` in the user's data
/// directory (`$XDG_DATA_HOME`, else `~/.local/share` on Linux).
pub fn default_path() -> PathBuf {
    dirs::data_dir()
        .unwrap_or_else(|| PathBuf::from("."))
        .join("dmfb")
        .join("bench.sqlite")
}

impl Store {
    /// Opens (or creates) the store at `path`, takes its lock and brings its tables up to date.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let lock = lock(path)?;
        let flags = OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_CREATE | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let sql = |e| StoreError::sql(path, e);
        let mut conn = Connection::open_with_flags(path, flags).map_err(sql)?;
        let found = schema::version(&conn).map_err(sql)?;
        if schema::foreign(&conn, found).map_err(sql)? {
            return Err(StoreError::Corrupt {
                path: path.into(),
                detail: "a SQLite database of another program; dmfb leaves it untouched".into(),
            });
        }
        let mode: String = conn
            .query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))
            .map_err(sql)?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(StoreError::Data {
                path: path.into(),
                detail: format!("cannot use WAL mode (journal_mode is '{mode}')"),
            });
        }
        conn.execute_batch("PRAGMA synchronous = NORMAL; PRAGMA foreign_keys = ON;")
            .map_err(sql)?;
        if found > schema::LATEST {
            return Err(StoreError::TooNew {
                path: path.into(),
                found,
                supported: schema::LATEST,
            });
        }
        schema::migrate(&mut conn, found).map_err(sql)?;
        Ok(Store {
            conn,
            path: path.into(),
            _lock: lock,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Caps the file at `pages` pages of SQLite (4 KiB each): writes beyond it fail as a full
    /// disk would. For tests of a full store, and for a bench that must not fill its card.
    pub fn limit_pages(&self, pages: u64) -> Result<(), StoreError> {
        self.conn
            .query_row(&format!("PRAGMA max_page_count = {pages}"), [], |_| Ok(()))
            .map_err(|e| StoreError::sql(&self.path, e))
    }
}

/// Makes the folder, refuses a read-only file, and takes the exclusive lock (an advisory lock
/// of the file itself, apart from SQLite's own).
fn lock(path: &Path) -> Result<File, StoreError> {
    let io = |source| StoreError::Io {
        path: path.into(),
        source,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    if let Ok(meta) = std::fs::metadata(path) {
        if meta.is_dir() {
            return Err(io(std::io::Error::other("is a folder, not a file")));
        }
        if meta.permissions().readonly() {
            return Err(StoreError::ReadOnly { path: path.into() });
        }
    }
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::PermissionDenied | std::io::ErrorKind::ReadOnlyFilesystem => {
                StoreError::ReadOnly { path: path.into() }
            }
            _ => io(e),
        })?;
    // A console that has just closed may still hold the lock for a moment (a child process
    // between fork and exec shares the descriptor), so a held lock is tried for half a second.
    for _ in 0..LOCK_TRIES {
        match file.try_lock() {
            Ok(()) => return Ok(file),
            Err(std::fs::TryLockError::WouldBlock) => std::thread::sleep(LOCK_WAIT),
            Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
        }
    }
    Err(StoreError::Locked { path: path.into() })
}

/// How often and how long apart a held store lock is tried.
const LOCK_TRIES: u32 = 10;
const LOCK_WAIT: std::time::Duration = std::time::Duration::from_millis(50);

/// Milliseconds since 1970, for the store's timestamps.
fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// Hex SHA-256 of `bytes`, short enough to read (16 hex digits).
pub fn short_hash(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    let digest = Sha256::digest(bytes);
    digest.iter().take(8).map(|b| format!("{b:02x}")).collect()
}
