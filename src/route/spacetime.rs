//! The `space-time` router: prioritized planning in space and time, the classical multi-droplet
//! baseline. Every cycle the routed droplets are planned one after another (a droplet that could
//! not be planned last cycle first, then the farthest first); each plan is an A* search over
//! (electrode, cycle) with moves costing the expected cycles 1/d̂ of the health estimate (plus
//! the suspect premium) and waits one cycle, around the reservations of the droplets planned
//! before it: each of their cells with its fluidic neighbourhood, in the cycle before, at and
//! after they stand there (the static and dynamic rules), and every idle droplet's
//! neighbourhood for good. A droplet that cannot be planned holds and goes first next cycle.
//! The first step of each plan is taken; the shared coordinator checks the joint move once more.

use super::planners::{MIN_HEALTH, SUSPECT_PREMIUM};
use super::{DropletView, RouteError, RouteView, Router, RouterKind, coordinate};
use crate::chip::paths::cost_to_go;
use crate::chip::{Coord, DropletId, Grid};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Prioritized space-time planning (see the module text).
#[derive(Debug, Default)]
pub struct SpaceTimeRouter {
    /// The routed droplets in planning order: by id as they come, a droplet that could not be
    /// planned moved to the front (and kept there).
    priority: Vec<DropletId>,
}

/// Forbidden (cycle, electrode) pairs for the droplet being planned, up to a horizon.
#[derive(Clone)]
struct Reservations {
    cells: usize,
    horizon: usize,
    forbidden: Vec<bool>,
}

impl Reservations {
    fn new(cells: usize, horizon: usize) -> Self {
        Self {
            cells,
            horizon,
            forbidden: vec![false; cells * (horizon + 1)],
        }
    }

    fn is_forbidden(&self, t: usize, i: usize) -> bool {
        self.forbidden[t.min(self.horizon) * self.cells + i]
    }

    /// Forbids `c`'s 3×3 neighbourhood at cycle `t`.
    fn around(&mut self, grid: &Grid, c: Coord, t: usize) {
        if t > self.horizon {
            return;
        }
        for r in c.row.saturating_sub(1)..=(c.row + 1).min(grid.rows() - 1) {
            for col in c.col.saturating_sub(1)..=(c.col + 1).min(grid.cols() - 1) {
                self.forbidden[t * self.cells + grid.index(Coord::new(r, col))] = true;
            }
        }
    }

    /// Reserves a droplet that stands at `path[t]` in cycle t and at its last cell afterwards.
    fn path(&mut self, grid: &Grid, path: &[Coord]) {
        let at = |t: usize| path[t.min(path.len() - 1)];
        for t in 0..=self.horizon {
            self.around(grid, at(t), t);
            self.around(grid, at(t + 1), t);
            if t > 0 {
                self.around(grid, at(t - 1), t);
            }
        }
    }

    /// The first cycle from which `i` stays free to the horizon.
    fn free_from(&self, i: usize) -> usize {
        (0..=self.horizon)
            .rev()
            .find(|&t| self.is_forbidden(t, i))
            .map_or(0, |t| t + 1)
    }
}

#[derive(PartialEq)]
struct Open {
    f: f64,
    g: f64,
    t: usize,
    i: usize,
}
impl Eq for Open {}
impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| self.g.total_cmp(&other.g))
            .then_with(|| other.i.cmp(&self.i))
    }
}
impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// What one droplet's search needs.
struct Search<'a> {
    view: &'a RouteView<'a>,
    step_cost: &'a [f64],
    reserved: &'a Reservations,
}

impl Search<'_> {
    /// The cheapest plan of `d` from its cell at cycle 0 to its destination, where it must then
    /// be free to stay; `None` when there is none within the horizon.
    fn plan(&self, d: &DropletView, dest: Coord) -> Option<Vec<Coord>> {
        let grid = self.view.grid;
        let (cells, horizon) = (grid.len(), self.reserved.horizon);
        let (start, goal) = (grid.index(d.pos), grid.index(dest));
        let passable = |i: usize| i == goal || !self.view.blocked[i];
        let cost = |a: usize, b: usize| self.step_cost[self.view.governing(grid.coord(a), grid.coord(b))];
        let h = cost_to_go(grid, self.view.blocked, dest, cost);
        if !h[start].is_finite() {
            return None;
        }
        let settle = self.reserved.free_from(goal);
        let mut best = vec![f64::INFINITY; cells * (horizon + 1)];
        let mut parent = vec![usize::MAX; cells * (horizon + 1)];
        let mut open = BinaryHeap::new();
        best[start] = 0.0;
        open.push(Open {
            f: h[start],
            g: 0.0,
            t: 0,
            i: start,
        });
        while let Some(Open { g, t, i, .. }) = open.pop() {
            if g > best[t * cells + i] {
                continue;
            }
            if i == goal && t >= settle {
                return Some(self.unwind(&parent, t, i));
            }
            if t == horizon {
                continue;
            }
            let moves = grid.neighbours(grid.coord(i)).map(|(_, n)| grid.index(n));
            for (j, c) in moves.map(|j| (j, cost(i, j))).chain([(i, 1.0)]) {
                if !passable(j) || self.reserved.is_forbidden(t + 1, j) {
                    continue;
                }
                let (k, g2) = ((t + 1) * cells + j, g + c);
                if g2 < best[k] {
                    best[k] = g2;
                    parent[k] = t * cells + i;
                    open.push(Open {
                        f: g2 + h[j],
                        g: g2,
                        t: t + 1,
                        i: j,
                    });
                }
            }
        }
        None
    }

    fn unwind(&self, parent: &[usize], t: usize, i: usize) -> Vec<Coord> {
        let grid = self.view.grid;
        let cells = grid.len();
        let mut path = vec![grid.coord(i)];
        let mut k = t * cells + i;
        while parent[k] != usize::MAX {
            k = parent[k];
            path.push(grid.coord(k % cells));
        }
        path.reverse();
        path
    }
}

impl SpaceTimeRouter {
    /// The routed droplets' indices in planning order, after bringing the priority list up to
    /// date (droplets no longer routed leave it, new ones join at the end by id).
    fn order(&mut self, view: &RouteView) -> Vec<usize> {
        let routed = |d: &DropletView| d.dest.is_some_and(|g| g != d.pos);
        self.priority
            .retain(|id| view.droplets.iter().any(|d| d.id == *id && routed(d)));
        let mut new: Vec<DropletId> = view
            .droplets
            .iter()
            .filter(|d| routed(d) && !self.priority.contains(&d.id))
            .map(|d| d.id)
            .collect();
        new.sort();
        self.priority.extend(new);
        self.priority
            .iter()
            .filter_map(|id| view.droplets.iter().position(|d| d.id == *id))
            .collect()
    }

    /// Moves the droplets that could not be planned to the front, keeping their order.
    fn promote(&mut self, failed: &[DropletId]) {
        self.priority.retain(|id| !failed.contains(id));
        self.priority.splice(0..0, failed.iter().copied());
    }
}

impl Router for SpaceTimeRouter {
    fn kind(&self) -> RouterKind {
        RouterKind::SpaceTime
    }

    fn decide(&mut self, view: &RouteView) -> Result<Vec<Option<Coord>>, RouteError> {
        let grid = view.grid;
        let step_cost: Vec<f64> = (0..grid.len())
            .map(|i| {
                let premium = if view.health.suspect(i) { SUSPECT_PREMIUM } else { 0.0 };
                1.0 / view.health.mean(i).max(MIN_HEALTH) + premium
            })
            .collect();
        let routed = |d: &DropletView| d.dest.filter(|g| *g != d.pos);
        let horizon = 3 * (grid.rows() + grid.cols()) + 4 * view.droplets.len();
        let mut reserved = Reservations::new(grid.len(), horizon);
        for d in view.droplets.iter().filter(|d| routed(d).is_none()) {
            reserved.path(grid, &[d.pos]);
        }
        let mut plans: Vec<Option<Coord>> = vec![None; view.droplets.len()];
        let mut failed = Vec::new();
        let order = self.order(view);
        for (n, &k) in order.iter().enumerate() {
            let d = &view.droplets[k];
            let Some(dest) = routed(d) else { continue };
            let mut mine = reserved.clone();
            for o in order[n + 1..].iter().map(|&j| &view.droplets[j]) {
                mine.around(grid, o.pos, 0);
                mine.around(grid, o.pos, 1);
            }
            let search = Search {
                view,
                step_cost: &step_cost,
                reserved: &mine,
            };
            match search.plan(d, dest) {
                Some(path) => {
                    plans[k] = path.get(1).copied().filter(|&c| c != d.pos);
                    reserved.path(grid, &path);
                }
                None => {
                    failed.push(d.id);
                    reserved.path(grid, &[d.pos]);
                }
            }
        }
        self.promote(&failed);
        let candidates: Vec<Vec<Coord>> = plans.iter().map(|p| p.iter().copied().collect()).collect();
        Ok(coordinate(view.droplets, &candidates))
    }
}
