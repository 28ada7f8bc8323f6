//! What the engine reports: the events of its log (typed, shown through `Display`, stored
//! and read back with serde) and the session's running statistics, counted from those events
//! the same way by the engine and by a replay.

use crate::chip::{Coord, DropletId};
use crate::interlock::Refusal;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::fmt;

/// Completed tasks whose cycles [`Stats`] keeps (a fixed window: the statistics cost the same
/// however long the run).
pub const RECENT_TASKS: usize = 256;

/// Something that happened, for the event log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Event {
    /// A droplet was seen for the first time.
    Appeared {
        /// Its id.
        id: DropletId,
        /// Where.
        at: Coord,
    },
    /// A tracked droplet is no longer seen.
    Lost {
        /// Its id.
        id: DropletId,
        /// Where it was last.
        at: Coord,
    },
    /// A droplet reached its destination.
    Arrived {
        /// Its id.
        id: DropletId,
        /// Cycles the task took.
        cycles: u64,
        /// Failed moves on the way.
        failed: u64,
    },
    /// A move did not happen.
    MoveFailed {
        /// The droplet.
        id: DropletId,
        /// Where it stayed.
        at: Coord,
        /// Where it was pulled.
        toward: Coord,
    },
    /// A routed droplet has waited [`crate::profile::RoutingSpec::stall_cycles`] cycles without
    /// a move.
    Stalled {
        /// The droplet.
        id: DropletId,
        /// Where it waits.
        at: Coord,
        /// Cycles waited.
        cycles: u64,
        /// Why, as far as the engine can tell.
        reason: StallReason,
    },
    /// The engine gave up a droplet's task; the droplet stays where it is, idle.
    Abandoned {
        /// The droplet.
        id: DropletId,
        /// The destination given up.
        dest: Coord,
        /// Why.
        reason: StallReason,
    },
    /// Two droplets were merged on purpose (a planned merge).
    Merged {
        /// The droplet that goes on (the merged one).
        kept: DropletId,
        /// The droplet absorbed into it.
        absorbed: DropletId,
        /// Where the merged droplet is.
        at: Coord,
    },
    /// A droplet was split on purpose into two (a planned split).
    Split {
        /// The droplet split (it keeps its id for one half).
        from: DropletId,
        /// The id of the other half.
        into: DropletId,
        /// Where the other half is.
        at: Coord,
    },
    /// A droplet was drawn into a reservoir on purpose (waste, output).
    Drained {
        /// The droplet.
        id: DropletId,
        /// The reservoir's port.
        port: Coord,
    },
    /// The interlock refused a frame.
    Refused(Refusal),
    /// An assay cycle's plan held back some of its electrodes, which the interlock would have
    /// refused, and ran the rest.
    HeldBack(Refusal),
    /// Anything else worth a log line.
    Note(String),
    /// A line of the assay's own log (a step started, done or failed), kept with the cycles.
    Assay(String),
}

/// Why a routed droplet waits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "StallReasonRecord")]
pub enum StallReason {
    /// An idle droplet sits on or next to its destination.
    DestinationHeld {
        /// The destination.
        dest: Coord,
        /// The idle droplet.
        by: DropletId,
        /// Where that droplet is.
        at: Coord,
    },
    /// The router's plan has it wait for other droplets to pass.
    WaitingAsPlanned {
        /// Cycles waited.
        cycles: u64,
    },
    /// The router found no move the fluidic rules allow.
    NoSafeMove {
        /// Cycles waited.
        cycles: u64,
    },
    /// A reason recorded as text by an earlier version of dmfb (read back from a store).
    Recorded(String),
}

/// A stored stall reason: typed, or the text earlier versions wrote.
#[derive(Deserialize)]
#[serde(untagged)]
enum StallReasonRecord {
    Typed(TypedStallReason),
    Text(String),
}

/// The typed forms of [`StallReason`], as serde writes them.
#[derive(Deserialize)]
enum TypedStallReason {
    DestinationHeld { dest: Coord, by: DropletId, at: Coord },
    WaitingAsPlanned { cycles: u64 },
    NoSafeMove { cycles: u64 },
    Recorded(String),
}

impl From<StallReasonRecord> for StallReason {
    fn from(r: StallReasonRecord) -> Self {
        match r {
            StallReasonRecord::Text(t) => StallReason::Recorded(t),
            StallReasonRecord::Typed(TypedStallReason::DestinationHeld { dest, by, at }) => {
                StallReason::DestinationHeld { dest, by, at }
            }
            StallReasonRecord::Typed(TypedStallReason::WaitingAsPlanned { cycles }) => {
                StallReason::WaitingAsPlanned { cycles }
            }
            StallReasonRecord::Typed(TypedStallReason::NoSafeMove { cycles }) => StallReason::NoSafeMove { cycles },
            StallReasonRecord::Typed(TypedStallReason::Recorded(t)) => StallReason::Recorded(t),
        }
    }
}

impl fmt::Display for StallReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StallReason::DestinationHeld { dest, by, at } => {
                write!(f, "its destination {dest} is held by idle droplet #{by} at {at}")
            }
            StallReason::WaitingAsPlanned { cycles } => {
                write!(f, "waiting as planned for {cycles} cycles for other droplets to pass")
            }
            StallReason::NoSafeMove { cycles } => write!(f, "no safe move for {cycles} cycles"),
            StallReason::Recorded(text) => f.write_str(text),
        }
    }
}

impl fmt::Display for Event {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Event::Appeared { id, at } => write!(f, "droplet #{id} appeared at {at}"),
            Event::Lost { id, at } => write!(f, "droplet #{id} lost (last seen at {at})"),
            Event::Arrived { id, cycles, failed } => {
                write!(f, "droplet #{id} arrived in {cycles} cycles ({failed} failed moves)")
            }
            Event::MoveFailed { id, at, toward } => write!(f, "droplet #{id} did not move {at} -> {toward}"),
            Event::Stalled { id, at, cycles, reason } => {
                write!(f, "droplet #{id} stalled at {at} for {cycles} cycles: {reason}")
            }
            Event::Abandoned { id, dest, reason } => write!(f, "droplet #{id} gave up its task to {dest}: {reason}"),
            Event::Merged { kept, absorbed, at } => write!(f, "droplet #{absorbed} merged into #{kept} at {at}"),
            Event::Split { from, into, at } => write!(f, "droplet #{from} split: new droplet #{into} at {at}"),
            Event::Drained { id, port } => write!(f, "droplet #{id} drawn into the reservoir at {port}"),
            Event::Refused(r) => write!(f, "interlock refused: {r}"),
            Event::HeldBack(r) => write!(f, "interlock refused: plan held back a cycle: {r}"),
            Event::Note(n) | Event::Assay(n) => f.write_str(n),
        }
    }
}

impl Event {
    /// The event's kind, as the store names it (`Arrived`, `Stalled`, …).
    pub fn kind(&self) -> &'static str {
        match self {
            Event::Appeared { .. } => "Appeared",
            Event::Lost { .. } => "Lost",
            Event::Arrived { .. } => "Arrived",
            Event::MoveFailed { .. } => "MoveFailed",
            Event::Stalled { .. } => "Stalled",
            Event::Abandoned { .. } => "Abandoned",
            Event::Merged { .. } => "Merged",
            Event::Split { .. } => "Split",
            Event::Drained { .. } => "Drained",
            Event::Refused(_) => "Refused",
            Event::HeldBack(_) => "HeldBack",
            Event::Note(_) => "Note",
            Event::Assay(_) => "Assay",
        }
    }
}

/// Running statistics of the session.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Stats {
    /// Cycles run (frames applied).
    pub cycles: u64,
    /// Moves attempted.
    pub moves: u64,
    /// Moves that failed.
    pub failed_moves: u64,
    /// Tasks completed.
    pub tasks_completed: u64,
    /// Cycles of the last [`RECENT_TASKS`] completed tasks, oldest first.
    pub recent_task_cycles: VecDeque<u64>,
    /// Frames refused by the interlock.
    pub refusals: u64,
    /// Times a routed droplet was reported stalled.
    pub stalls: u64,
    /// Tasks the engine gave up.
    pub abandoned: u64,
}

impl Stats {
    /// Counts what `e` changes: a completed task (its cycles into the window), a stall report
    /// at the first `stall_cycles`, a task given up.
    pub fn count(&mut self, e: &Event, stall_cycles: u64) {
        match e {
            Event::Arrived { cycles, .. } => {
                self.tasks_completed += 1;
                if self.recent_task_cycles.len() >= RECENT_TASKS {
                    self.recent_task_cycles.pop_front();
                }
                self.recent_task_cycles.push_back(*cycles);
            }
            Event::Stalled { cycles, .. } => self.stalls += u64::from(*cycles == stall_cycles.max(1)),
            Event::Abandoned { .. } => self.abandoned += 1,
            _ => {}
        }
    }
}
