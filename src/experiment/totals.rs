//! The figures every headless run ends with, tasks and games alike.

use crate::engine::Engine;
use crate::route::RouterKind;
use serde::Serialize;

/// Counts and means of one run of one router.
#[derive(Debug, Clone, Serialize)]
pub struct RunTotals {
    /// The router.
    pub router: String,
    /// Tasks (or games) run.
    pub tasks: usize,
    /// Tasks whose droplets all arrived within the cap.
    pub completed: usize,
    /// Cycles over all tasks (abandoned tasks count their cap).
    pub cycles_total: u64,
    /// `cycles_total / tasks`.
    pub mean_cycles: f64,
    /// Moves that failed.
    pub failed_moves: u64,
    /// Joint moves that broke a fluidic rule on the simulated chip (must be 0).
    pub violations: u64,
    /// Frames the interlock refused.
    pub refusals: u64,
    /// Mean lower bound of a task's cycles on the healthy chip (its longest shortest path).
    pub mean_shortest_path: f64,
    /// Cycles of each task, in order.
    #[serde(skip)]
    pub per_task: Vec<u64>,
    /// Whether each task completed.
    #[serde(skip)]
    pub per_task_completed: Vec<bool>,
}

/// What a learning router (`rl-online`, `rl-twin`) did during a run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Learning {
    /// The updates it swapped in (`None` for a router that does not learn).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learning_updates: Option<u64>,
    /// The updates it discarded because they failed (only when some were).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learning_discarded: Option<u64>,
}

impl RunTotals {
    /// Nothing run yet of `tasks` tasks for `router`.
    pub fn empty(router: RouterKind, tasks: usize) -> Self {
        Self {
            router: router.to_string(),
            tasks,
            completed: 0,
            cycles_total: 0,
            mean_cycles: 0.0,
            failed_moves: 0,
            violations: 0,
            refusals: 0,
            mean_shortest_path: 0.0,
            per_task: Vec::with_capacity(tasks.min(100_000)),
            per_task_completed: Vec::with_capacity(tasks.min(100_000)),
        }
    }

    /// Records one task's cycles and whether it completed.
    pub fn record(&mut self, cycles: u64, completed: bool) {
        self.per_task.push(cycles);
        self.per_task_completed.push(completed);
        self.cycles_total += cycles;
        self.completed += usize::from(completed);
    }

    /// Fills in the totals from the engine once every task has run; `shortest_total` is the
    /// sum of their lower bounds. Returns what the router learned.
    pub fn finish(&mut self, engine: &Engine, shortest_total: u64) -> Learning {
        let n = self.tasks.max(1) as f64;
        self.failed_moves = engine.stats().failed_moves;
        self.refusals = engine.stats().refusals;
        self.mean_cycles = self.cycles_total as f64 / n;
        self.mean_shortest_path = shortest_total as f64 / n;
        Learning {
            learning_updates: engine.learning().map(|l| l.updates),
            learning_discarded: engine.learning().map(|l| l.discarded).filter(|&d| d > 0),
        }
    }
}
