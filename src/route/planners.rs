//! The classical routers: `static` (the paper's baseline: a shortest path on the healthy chip,
//! fixed per task) and the expected-cost planners `adaptive` (health estimate) and `oracle`
//! (simulator truth), replanned every cycle.

use super::{DropletView, RouteError, RouteView, Router, RouterKind, coordinate};
use crate::chip::paths::{cost_to_go, shortest_path};
use crate::chip::{Coord, DropletId};
use std::collections::HashMap;

/// The paper's baseline: a BFS shortest path around modules, ignoring health, computed once per
/// task and followed even when a move fails (the failed move is simply repeated).
#[derive(Debug, Default)]
pub struct StaticRouter {
    paths: HashMap<DropletId, (Coord, Vec<Coord>)>,
}

impl Router for StaticRouter {
    fn kind(&self) -> RouterKind {
        RouterKind::Static
    }

    fn decide(&mut self, view: &RouteView) -> Result<Vec<Option<Coord>>, RouteError> {
        self.paths.retain(|id, _| view.droplets.iter().any(|d| d.id == *id));
        let mut candidates = Vec::with_capacity(view.droplets.len());
        for d in view.droplets {
            candidates.push(self.next_step(view, d).into_iter().collect());
        }
        Ok(coordinate(view.droplets, &candidates))
    }
}

impl StaticRouter {
    fn next_step(&mut self, view: &RouteView, d: &DropletView) -> Option<Coord> {
        let dest = d.dest?;
        if d.pos == dest {
            self.paths.remove(&d.id);
            return None;
        }
        let fresh = match self.paths.get(&d.id) {
            Some((goal, path)) => *goal != dest || !path.contains(&d.pos),
            None => true,
        };
        if fresh {
            let path = shortest_path(view.grid, view.blocked, d.pos, dest)?;
            self.paths.insert(d.id, (dest, path));
        }
        let (_, path) = self.paths.get(&d.id)?;
        let k = path.iter().position(|c| *c == d.pos)?;
        path.get(k + 1).copied()
    }
}

/// Where a cost router reads electrode health from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HealthSource {
    /// The posterior mean learned from outcomes (`adaptive`).
    Estimate,
    /// The simulator's true health (`oracle`, simulation only).
    Truth,
}

/// Lowest health a planner assumes, so a dead electrode costs a large but finite 1/d.
pub(super) const MIN_HEALTH: f64 = 1e-3;
/// Extra expected cycles for passing next to another droplet (it may block the way).
const CROWD_PENALTY: f64 = 4.0;
/// Extra expected cycles `adaptive` charges for crossing a suspect electrode (one that failed
/// more often than chance explains): enough to choose a route of the same length that avoids
/// it over the small differences the counts make, far less than the two steps any detour on a
/// grid costs, so a longer detour is still decided by the expected cycles alone.
pub(super) const SUSPECT_PREMIUM: f64 = 0.5;

/// Minimum expected cycles Σ 1/d̂ to the destination (plus `SUSPECT_PREMIUM` per suspect electrode), replanned every cycle.
#[derive(Debug)]
pub struct CostRouter {
    source: HealthSource,
}

impl CostRouter {
    /// A cost router reading health from `source`.
    pub fn new(source: HealthSource) -> Self {
        Self { source }
    }
}

impl Router for CostRouter {
    fn kind(&self) -> RouterKind {
        match self.source {
            HealthSource::Estimate => RouterKind::Adaptive,
            HealthSource::Truth => RouterKind::Oracle,
        }
    }

    fn needs_truth(&self) -> bool {
        self.source == HealthSource::Truth
    }

    fn decide(&mut self, view: &RouteView) -> Result<Vec<Option<Coord>>, RouteError> {
        let premium: Vec<f64> = (0..view.grid.len())
            .map(|i| match self.source {
                HealthSource::Estimate if view.health.suspect(i) => SUSPECT_PREMIUM,
                _ => 0.0,
            })
            .collect();
        let health: Vec<f64> = match (self.source, view.truth) {
            (HealthSource::Estimate, _) => (0..view.grid.len()).map(|i| view.health.mean(i)).collect(),
            (HealthSource::Truth, Some(t)) => t.to_vec(),
            (HealthSource::Truth, None) => {
                return Err(RouteError::Unavailable {
                    router: RouterKind::Oracle.to_string(),
                    reason: "it reads the simulator's true health; the backend is not a simulator".into(),
                });
            }
        };
        let mut candidates = Vec::with_capacity(view.droplets.len());
        for d in view.droplets {
            let Some(dest) = d.dest.filter(|g| *g != d.pos) else {
                candidates.push(Vec::new());
                continue;
            };
            let others: Vec<Coord> = view.droplets.iter().filter(|o| o.id != d.id).map(|o| o.pos).collect();
            let step = |a: usize, b: usize| {
                let (ca, cb) = (view.grid.coord(a), view.grid.coord(b));
                let g = view.governing(ca, cb);
                let h = health[g].max(MIN_HEALTH);
                let crowd = if others.iter().any(|o| o.chebyshev(cb) <= 1) {
                    CROWD_PENALTY
                } else {
                    0.0
                };
                1.0 / h + premium[g] + crowd
            };
            let ctg = cost_to_go(view.grid, view.blocked, dest, step);
            let here = view.grid.index(d.pos);
            let mut ranked: Vec<(f64, Coord)> = view
                .grid
                .neighbours(d.pos)
                .filter(|(_, n)| ctg[view.grid.index(*n)] < ctg[here])
                .map(|(_, n)| (step(here, view.grid.index(n)) + ctg[view.grid.index(n)], n))
                .collect();
            ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
            candidates.push(ranked.into_iter().map(|(_, n)| n).collect());
        }
        Ok(coordinate(view.droplets, &candidates))
    }
}
