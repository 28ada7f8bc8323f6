//! Routers: one trait, several planners (`static`, `adaptive`, `oracle`) that propose one move
//! per droplet per cycle, coordinated so the joint move keeps the fluidic rules.

mod learner;
pub mod online;
pub mod paths;
mod planners;
pub mod rl;
pub mod twin;

use crate::chip::{Coord, DropletId, Grid, rules};
use crate::health::HealthEstimate;
use crate::profile::MoveModel;
pub use planners::{CostRouter, HealthSource, StaticRouter};

/// Errors a router reports instead of a move.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RouteError {
    /// The router name is not known.
    #[error("unknown router '{0}' (known: {known})", known = ROUTER_NAMES.join(", "))]
    Unknown(String),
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
}

/// Names accepted by [`make_router`].
pub const ROUTER_NAMES: &[&str] = &[
    "static",
    "adaptive",
    "oracle",
    "rl",
    "rl-raw",
    "rl-online",
    "rl-health",
    "rl-twin",
];

/// Where `rl` and `rl-health` look for their default models: `$DMFB_MODELS`, else `models/`
/// in the working directory, else the `models/` of the source tree the binary was built from.
pub fn models_dir() -> std::path::PathBuf {
    if let Ok(d) = std::env::var("DMFB_MODELS") {
        return d.into();
    }
    let local = std::path::PathBuf::from("models");
    if local.is_dir() {
        local
    } else {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models")
    }
}

/// The smallest shipped model of `kind` (`rl` or `rl-health`) that serves a `rows`×`cols` chip.
pub fn default_model(kind: &str, rows: usize, cols: usize) -> Result<std::path::PathBuf, RouteError> {
    let side = rows.max(cols);
    let dir = models_dir();
    for size in [10, 20, 30, 35] {
        let p = dir.join(format!("{kind}-{size}x{size}.onnx"));
        if size >= side && p.exists() {
            return Ok(p);
        }
    }
    Err(RouteError::Unavailable {
        router: kind.to_string(),
        reason: format!(
            "no {kind} model for a {rows}x{cols} chip in {} (train one with dmfb train, or pass --model)",
            dir.display()
        ),
    })
}

/// Builds any router, loading a policy for `rl`/`rl-raw`/`rl-online`/`rl-health`/`rl-twin` from `model` or the
/// default; `rl-online` and `rl-twin` learn in the background without stalling a cycle.
pub fn make_router_for(
    name: &str,
    model: Option<&std::path::Path>,
    rows: usize,
    cols: usize,
) -> Result<Box<dyn Router>, RouteError> {
    make_router_with(name, model, rows, cols, false)
}

/// As [`make_router_for`]; with `lockstep`, `rl-online` and `rl-twin` wait for each update they ask for,
/// so a headless run is reproducible.
pub fn make_router_with(
    name: &str,
    model: Option<&std::path::Path>,
    rows: usize,
    cols: usize,
    lockstep: bool,
) -> Result<Box<dyn Router>, RouteError> {
    match name {
        "rl" | "rl-raw" | "rl-online" | "rl-health" | "rl-twin" => {
            let kind = if matches!(name, "rl-health" | "rl-twin") {
                "rl-health"
            } else {
                "rl"
            };
            let path = match model {
                Some(p) => p.to_path_buf(),
                None => default_model(kind, rows, cols)?,
            };
            let policy = rl::Policy::load(&path)?;
            if policy.shape.height < rows || policy.shape.width < cols {
                return Err(RouteError::Model {
                    path: path.display().to_string(),
                    reason: format!(
                        "serves chips up to {}x{}, this chip is {rows}x{cols}",
                        policy.shape.height, policy.shape.width
                    ),
                });
            }
            if name == "rl-online" {
                if policy.shape.channels != 3 {
                    return Err(RouteError::Model {
                        path: path.display().to_string(),
                        reason: format!(
                            "rl-online routes a 3-channel policy, this one has {}",
                            policy.shape.channels
                        ),
                    });
                }
                return Ok(Box::new(online::OnlineRlRouter::new(policy, lockstep)?));
            }
            if name == "rl-twin" {
                return Ok(Box::new(twin::TwinRouter::new(policy, lockstep)?));
            }
            if name == "rl-raw" {
                return Ok(Box::new(rl::RlRouter::raw(policy)));
            }
            Ok(Box::new(rl::RlRouter::new(policy)))
        }
        other => make_router(other),
    }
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
    /// The router's name as given on the command line.
    fn name(&self) -> &str;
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
    fn learning(&self) -> Option<online::LearningStats> {
        None
    }
    /// Turns online learning on or off; a router that does not learn says why not.
    fn set_learning(&mut self, on: bool) -> Result<(), String> {
        let _ = on;
        Err(format!(
            "router '{}' does not learn online (choose rl-online or rl-twin)",
            self.name()
        ))
    }
}

/// Builds a router by name.
pub fn make_router(name: &str) -> Result<Box<dyn Router>, RouteError> {
    match name {
        "static" => Ok(Box::new(StaticRouter::default())),
        "adaptive" => Ok(Box::new(CostRouter::new(HealthSource::Estimate))),
        "oracle" => Ok(Box::new(CostRouter::new(HealthSource::Truth))),
        "rl" | "rl-raw" | "rl-online" | "rl-health" | "rl-twin" => Err(RouteError::Unavailable {
            router: name.to_string(),
            reason: "it needs a model: use make_router_for".into(),
        }),
        other => Err(RouteError::Unknown(other.to_string())),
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
