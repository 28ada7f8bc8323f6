//! Why a headless run could not be run or finished, and the bounds on its counts.

use crate::chip::Coord;
use crate::engine::{EngineError, RequestError};
use crate::route::{RouteError, RouterKind};

/// Errors from a headless run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The router could not be built.
    #[error(transparent)]
    Route(#[from] RouteError),
    /// The bench store could not be opened.
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    /// The engine failed.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The simulator refused a placement.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// The lowered electrode cannot take that voltage.
    #[error("--lower: {0}")]
    Lower(RequestError),
    /// The engine refused a task's route.
    #[error(transparent)]
    Request(#[from] RequestError),
    /// The degrading fraction is not a fraction.
    #[error("--degrade-frac '{0}' must be between 0 and 1")]
    DegradeFrac(f64),
    /// A count that must be positive is zero.
    #[error("--tasks, --seeds and --buckets must be at least 1")]
    ZeroCount,
    /// A count out of range.
    #[error("{flag} '{value}' must be between 1 and {max}")]
    Count {
        /// The flag.
        flag: &'static str,
        /// Its value.
        value: usize,
        /// The most allowed.
        max: usize,
    },
    /// The same router twice in `--routers`.
    #[error("--routers names '{0}' twice")]
    DuplicateRouter(RouterKind),
    /// The chip has no two free electrodes side by side.
    #[error("{0}: no routing task exists on this chip (no two free electrodes side by side)")]
    NoTask(String),
    /// The chip has no room for a game of that many droplets.
    #[error("{0}: no room for a game of {1} droplets (starts and destinations more than one electrode apart)")]
    NoGame(String, usize),
    /// The engine did not see the droplet the run placed.
    #[error("the placed droplet at {0} was not seen")]
    NotSeen(Coord),
    /// A router's run panicked.
    #[error("the run of router '{0}' panicked")]
    Panicked(RouterKind),
}

/// Most tasks of one run.
pub const MAX_TASKS: usize = 10_000_000;

/// An error unless `1 <= value <= max`.
pub fn check_count(flag: &'static str, value: usize, max: usize) -> Result<(), RunError> {
    if (1..=max).contains(&value) {
        Ok(())
    } else {
        Err(RunError::Count { flag, value, max })
    }
}
