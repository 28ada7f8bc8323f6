//! Routers: one trait, several planners (`static`, `adaptive`, `oracle`) that propose one move
//! per droplet per cycle, coordinated so the joint move keeps the fluidic rules.

mod kind;
mod learner;
pub mod marl;
mod native;
pub mod online;
mod planners;
pub mod rl;
pub mod score;
mod spacetime;
mod suspect;
pub mod symmetry;
pub mod twin;

use crate::chip::{Coord, DropletId, Grid, rules};
use crate::health::HealthEstimate;
use crate::profile::MoveModel;
pub use kind::{ModelFamily, RouterKind, default_model, model_warnings, models_dir};
pub use planners::{CostRouter, HealthSource, StaticRouter};

/// Errors a router reports instead of a move.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RouteError {
    /// A policy model could not be used.
    #[error("model {path}: {reason}")]
    Model {
        /// The model file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// The router needs something the backend does not give (e.g. true health off the simulator).
    #[error("router '{router}' is unavailable: {reason}")]
    Unavailable {
        /// The router.
        router: String,
        /// Why.
        reason: String,
    },
    /// Online learning was asked of a router that does not learn.
    #[error("router '{0}' does not learn online (choose rl-online or rl-twin)")]
    NotLearning(RouterKind),
    /// The background learner failed or stopped; the router keeps its current policy.
    #[error("{router} learner: {reason}")]
    Learner {
        /// The learning router.
        router: RouterKind,
        /// What went wrong.
        reason: String,
    },
}

/// What a learning router's background learning has done, for the console and the reports.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LearningStats {
    /// Whether updates are being made.
    pub enabled: bool,
    /// Updates swapped in (PPO updates, or twin rounds).
    pub updates: u64,
    /// Updates discarded because they failed (weights not finite): learning went on from the
    /// weights before each.
    pub discarded: u64,
    /// Transitions learned from (recorded on the chip, or simulated on the twin).
    pub transitions: u64,
    /// Episodes (tasks) finished while learning (on the chip, or on the twin).
    pub episodes: u64,
    /// Mean reward of recent episodes (the last 20 on the chip, the last round's on the twin).
    pub recent_reward: f64,
}

/// A droplet as routers see it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DropletView {
    /// Its identifier.
    pub id: DropletId,
    /// Where the engine believes it is.
    pub pos: Coord,
    /// Where it has been told to go, if anywhere.
    pub dest: Option<Coord>,
}

/// Everything a router may read in one cycle.
#[derive(Debug, Clone, Copy)]
pub struct RouteView<'a> {
    /// The electrode array.
    pub grid: &'a Grid,
    /// Electrodes off limits this cycle (modules, missing electrodes), row-major.
    pub blocked: &'a [bool],
    /// The droplets on the chip.
    pub droplets: &'a [DropletView],
    /// The health estimate learned from outcomes.
    pub health: &'a HealthEstimate,
    /// The simulator's true health, row-major (simulation only).
    pub truth: Option<&'a [f64]>,
    /// Which electrode governs a move (for weighting costs).
    pub move_model: MoveModel,
}

impl RouteView<'_> {
    /// Index of the electrode whose health governs the move `from` → `to`.
    pub fn governing(&self, from: Coord, to: Coord) -> usize {
        match self.move_model {
            MoveModel::Source => self.grid.index(from),
            MoveModel::Target => self.grid.index(to),
        }
    }
}

/// A droplet router: proposes, per droplet (in `view.droplets` order), the electrode to move
/// onto this cycle, or `None` to hold.
pub trait Router: Send {
    /// Which router this is.
    fn kind(&self) -> RouterKind;
    /// The moves for this cycle. The engine still passes them through the interlock.
    fn decide(&mut self, view: &RouteView) -> Result<Vec<Option<Coord>>, RouteError>;
    /// Whether this router needs the simulator's true health.
    fn needs_truth(&self) -> bool {
        false
    }
    /// Where the droplets are after the cycle's moves (destinations as routed): a learning
    /// router scores its decisions here.
    fn outcome(&mut self, view: &RouteView) {
        let _ = view;
    }
    /// What online learning has done, for a router that learns (`rl-online`, `rl-twin`).
    fn learning(&self) -> Option<LearningStats> {
        None
    }
    /// Turns online learning on or off; a router that does not learn says why not.
    fn set_learning(&mut self, on: bool) -> Result<(), RouteError> {
        let _ = on;
        Err(RouteError::NotLearning(self.kind()))
    }
    /// The droplets the last `decide` held on purpose: a plan that brings each home has it wait
    /// this cycle for others to pass. The engine still reports them stalled every
    /// `stall_cycles`, but gives their tasks up later than a droplet with no safe move.
    fn planned_waits(&self) -> &[DropletId] {
        &[]
    }
}

/// Picks one move per droplet from each droplet's ranked `candidates`, in priority order
/// (lowest id first), so the joint move keeps the static and dynamic rules; a droplet whose
/// candidates all conflict holds. Holding is always safe: every chosen move was checked against
/// the current position of every droplet.
pub fn coordinate(droplets: &[DropletView], candidates: &[Vec<Coord>]) -> Vec<Option<Coord>> {
    let mut order: Vec<usize> = (0..droplets.len()).collect();
    order.sort_by_key(|&i| droplets[i].id);
    let mut next: Vec<Option<Coord>> = vec![None; droplets.len()];
    let mut decided = vec![false; droplets.len()];
    for &i in &order {
        let choice = candidates[i].iter().copied().find(|&cand| {
            (0..droplets.len()).filter(|&j| j != i).all(|j| {
                let now_j = droplets[j].pos;
                let next_j = if decided[j] { next[j].unwrap_or(now_j) } else { now_j };
                rules::static_ok(cand, next_j) && rules::dynamic_ok(cand, now_j)
            })
        });
        next[i] = choice;
        decided[i] = true;
    }
    next
}
