//! What the engine hands a store after every cycle ([`Journal`]), and how a store's failure
//! reaches it ([`JournalError`]). The engine writes the journal after the board was sent the
//! frame and before the cycle returns, so a crash loses at most the cycle in flight.

use super::{CycleReport, Event, TrackedDroplet};
use crate::chip::Coord;
use crate::health::ElectrodeState;
use serde::Serialize;

/// One move's outcome, as the sensor verified it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct MoveOutcome {
    /// The droplet.
    pub id: crate::chip::DropletId,
    /// Where it was.
    pub from: Coord,
    /// Where it was pulled.
    pub toward: Coord,
    /// Whether it got there.
    pub moved: bool,
}

/// Everything one cycle did, for the journal.
#[derive(Debug)]
pub struct CycleRecord<'a> {
    /// The cycle's number on this engine (1 = its first frame; a refusal keeps the number of the
    /// last frame sent).
    pub cycle: u64,
    /// The cycle's report (frame, refusal, arrivals, merges, splits, drains).
    pub report: &'a CycleReport,
    /// Where every droplet is after it.
    pub droplets: &'a [TrackedDroplet],
    /// The events it logged.
    pub events: &'a [Event],
    /// The electrodes whose state changed (energised or observed), with that state.
    pub electrodes: Vec<(usize, ElectrodeState)>,
}

/// Why the journal could not keep a cycle: the engine then turns everything off and stops.
#[derive(Debug, thiserror::Error)]
#[error("the store could not record cycle {cycle}: {source}")]
pub struct JournalError {
    /// The cycle.
    pub cycle: u64,
    /// What the store said.
    #[source]
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

/// Where the engine records its cycles (the bench store); one call per cycle, in order.
pub trait Journal: Send {
    /// Keeps one cycle, durably, before the engine goes on.
    fn record(&mut self, cycle: &CycleRecord<'_>) -> Result<(), JournalError>;
    /// Whether it can keep the next cycle (asked before the board is sent a frame).
    fn ready(&self) -> Result<(), JournalError>;
    /// Keeps a drive voltage the operator set.
    fn voltage(&mut self, electrode: usize, vpp: f64) -> Result<(), JournalError>;
    /// Keeps that the run switched to router `kind`.
    fn router(&mut self, kind: &str) -> Result<(), JournalError>;
    /// Keeps how the run's assay ended.
    fn outcome(&mut self, outcome: RunOutcome) -> Result<(), JournalError>;
}

/// How a run's assay ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunOutcome {
    /// Every step done.
    Completed,
    /// A step failed.
    Failed,
    /// The operator aborted it.
    Aborted,
}

impl RunOutcome {
    /// The word the store keeps.
    pub fn name(self) -> &'static str {
        match self {
            RunOutcome::Completed => "completed",
            RunOutcome::Failed => "failed",
            RunOutcome::Aborted => "aborted",
        }
    }
}
