//! The `space-time` router: prioritized planning in space and time, the classical multi-droplet
//! baseline. Every cycle the routed droplets are planned one after another (a droplet that could
//! not be planned last cycle first, then the farthest first); each plan is an A* search over
//! (electrode, cycle) with moves costing the expected cycles 1/d̂ of the health estimate (plus
//! the suspect premium) and waits one cycle, around the reservations of the droplets planned
//! before it: each of their cells with its fluidic neighbourhood, in the cycle before, at and
//! after they stand there (the static and dynamic rules), and every idle droplet's
//! neighbourhood for good. A droplet enters its destination only once it can stay there (the
//! engine ends its task on arrival). When a droplet cannot be planned, the other planning orders
//! are tried in the same cycle (all of them for up to four routed droplets) and the first in
//! which the fewest fail is kept; when none plans them all and at most three are routed, an
//! exhaustive search over their joint positions (`chip::joint`) finds a shortest plan of them
//! together, followed while they keep to it. A droplet that still cannot be planned holds and
//! goes first next cycle.
//! The first step of each plan is taken; the shared coordinator checks the joint move once more.

use super::planners::{MIN_HEALTH, SUSPECT_PREMIUM};
use super::{DropletView, RouteError, RouteView, Router, RouterKind, coordinate};
use crate::chip::joint::joint_plan;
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
    /// The joint plan being followed after prioritized planning failed: the droplets it moves
    /// and their positions, one joint move apart, from where they stand now.
    joint: Option<(Vec<DropletId>, Vec<Vec<Coord>>)>,
    /// The droplets this cycle's plans have wait (planned, not failed).
    waits: Vec<DropletId>,
}

/// States the joint search may visit per cycle when prioritized planning fails (every state of
/// three droplets on 10×10; a bound elsewhere).
const JOINT_STATE_LIMIT: usize = 1_000_000;

/// The electrodes of `c`'s 3×3 neighbourhood on the grid (the static rule's keep-out).
fn keep_out(grid: &Grid, c: Coord) -> impl Iterator<Item = usize> + '_ {
    let rows = c.row.saturating_sub(1)..=(c.row + 1).min(grid.rows() - 1);
    rows.flat_map(move |r| {
        (c.col.saturating_sub(1)..=(c.col + 1).min(grid.cols() - 1)).map(move |col| grid.index(Coord::new(r, col)))
    })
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
        for i in keep_out(grid, c) {
            self.forbidden[t * self.cells + i] = true;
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
                // Reaching the destination ends the task (the engine leaves an arrived droplet
                // where it is), so it is entered only once it stays free.
                let early = j == goal && t + 1 < settle;
                if early || !passable(j) || self.reserved.is_forbidden(t + 1, j) {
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

/// One cycle's plans for every droplet in one planning order.
struct Round {
    /// Each droplet's next cell (`None`: stay).
    plans: Vec<Option<Coord>>,
    /// The droplets that could not be planned, in planning order.
    failed: Vec<DropletId>,
}

/// Up to this many routed droplets every planning order is tried when one cannot be planned.
const PERMUTE_UP_TO: usize = 4;

/// Rearranges `v` into the next lexicographic permutation; false after the last.
fn next_permutation(v: &mut [usize]) -> bool {
    let Some(i) = (1..v.len()).rev().find(|&i| v[i - 1] < v[i]) else {
        return false;
    };
    let j = (i..v.len()).rev().find(|&j| v[j] > v[i - 1]).unwrap_or(i);
    v.swap(i - 1, j);
    v[i..].reverse();
    true
}

impl SpaceTimeRouter {
    /// Plans the droplets of `order` (indices into the view's droplets) one after another.
    fn plan_round(view: &RouteView, step_cost: &[f64], order: &[usize]) -> Round {
        let grid = view.grid;
        let routed = |d: &DropletView| d.dest.filter(|g| *g != d.pos);
        let horizon = 3 * (grid.rows() + grid.cols()) + 4 * view.droplets.len();
        let mut reserved = Reservations::new(grid.len(), horizon);
        for d in view.droplets.iter().filter(|d| routed(d).is_none()) {
            reserved.path(grid, &[d.pos]);
        }
        let mut round = Round {
            plans: vec![None; view.droplets.len()],
            failed: Vec::new(),
        };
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
                step_cost,
                reserved: &mine,
            };
            match search.plan(d, dest) {
                Some(path) => {
                    round.plans[k] = path.get(1).copied().filter(|&c| c != d.pos);
                    reserved.path(grid, &path);
                }
                None => {
                    round.failed.push(d.id);
                    reserved.path(grid, &[d.pos]);
                }
            }
        }
        round
    }

    /// The next moves of a joint plan being followed; else the round of the kept order or, when a
    /// droplet cannot be planned in it and few enough are routed, of the first order
    /// (lexicographic by position in the kept one) in which the fewest fail, the order used kept
    /// for the next cycle; and when a droplet still fails, a joint plan's first moves if any.
    fn best_round(&mut self, view: &RouteView, step_cost: &[f64]) -> Round {
        let order = self.order(view);
        if let Some(plans) = self.follow_joint(view, &order) {
            return Round {
                plans,
                failed: Vec::new(),
            };
        }
        let mut best = (Self::plan_round(view, step_cost, &order), order.clone());
        if !best.0.failed.is_empty() && order.len() <= PERMUTE_UP_TO {
            let mut perm: Vec<usize> = (0..order.len()).collect();
            while !best.0.failed.is_empty() && next_permutation(&mut perm) {
                let alt: Vec<usize> = perm.iter().map(|&p| order[p]).collect();
                let round = Self::plan_round(view, step_cost, &alt);
                if round.failed.len() < best.0.failed.len() {
                    best = (round, alt);
                }
            }
        }
        let (mut round, used) = best;
        self.priority = used.iter().map(|&k| view.droplets[k].id).collect();
        if !round.failed.is_empty()
            && let Some(moves) = self.start_joint(view, &used)
        {
            round = Round {
                plans: moves,
                failed: Vec::new(),
            };
        }
        self.promote(&round.failed);
        round
    }

    /// The next moves of the joint plan being followed, while the same droplets are routed and
    /// stand where it has them (a failed move leaves them where they were) and it has a move left.
    fn follow_joint(&mut self, view: &RouteView, routed: &[usize]) -> Option<Vec<Option<Coord>>> {
        let ids: Vec<DropletId> = routed.iter().map(|&k| view.droplets[k].id).collect();
        let now: Vec<Coord> = routed.iter().map(|&k| view.droplets[k].pos).collect();
        let (held, mut plan) = self.joint.take()?;
        let at = plan.iter().position(|p| *p == now).filter(|_| held == ids)?;
        plan.drain(..at);
        (plan.len() > 1).then(|| self.take_joint(view, routed, ids, plan))
    }

    /// When no planning order plans every droplet: a shortest plan of all the routed droplets
    /// (`routed`, indices into the view) together, from the exhaustive joint search around the
    /// idle droplets (`chip::joint`), and its first moves; `None` where there is none (or the
    /// search reached its bound).
    fn start_joint(&mut self, view: &RouteView, routed: &[usize]) -> Option<Vec<Option<Coord>>> {
        let ids: Vec<DropletId> = routed.iter().map(|&k| view.droplets[k].id).collect();
        let now: Vec<Coord> = routed.iter().map(|&k| view.droplets[k].pos).collect();
        let dests: Vec<Coord> = routed.iter().filter_map(|&k| view.droplets[k].dest).collect();
        let plan = joint_plan(view.grid, &self.idle_blocked(view), &now, &dests, JOINT_STATE_LIMIT).ok()?;
        (plan.len() > 1).then(|| self.take_joint(view, routed, ids, plan))
    }

    /// Keeps `plan` (its first entry where the droplets stand) and returns its next moves.
    fn take_joint(
        &mut self,
        view: &RouteView,
        routed: &[usize],
        ids: Vec<DropletId>,
        plan: Vec<Vec<Coord>>,
    ) -> Vec<Option<Coord>> {
        let mut moves = vec![None; view.droplets.len()];
        for (j, &k) in routed.iter().enumerate() {
            moves[k] = Some(plan[1][j]).filter(|&c| c != view.droplets[k].pos);
        }
        self.joint = Some((ids, plan));
        moves
    }

    /// The blocked electrodes with every idle droplet's 3×3 neighbourhood added.
    fn idle_blocked(&self, view: &RouteView) -> Vec<bool> {
        let grid = view.grid;
        let mut blocked = view.blocked.to_vec();
        for d in view.droplets.iter().filter(|d| d.dest.is_none_or(|g| g == d.pos)) {
            for i in keep_out(grid, d.pos) {
                blocked[i] = true;
            }
        }
        blocked
    }
}

impl Router for SpaceTimeRouter {
    fn kind(&self) -> RouterKind {
        RouterKind::SpaceTime
    }

    fn decide(&mut self, view: &RouteView) -> Result<Vec<Option<Coord>>, RouteError> {
        let step_cost: Vec<f64> = (0..view.grid.len())
            .map(|i| {
                let premium = if view.health.suspect(i) { SUSPECT_PREMIUM } else { 0.0 };
                1.0 / view.health.mean(i).max(MIN_HEALTH) + premium
            })
            .collect();
        let round = self.best_round(view, &step_cost);
        self.waits = view
            .droplets
            .iter()
            .zip(&round.plans)
            .filter(|(d, p)| p.is_none() && d.dest.is_some_and(|g| g != d.pos) && !round.failed.contains(&d.id))
            .map(|(d, _)| d.id)
            .collect();
        let candidates: Vec<Vec<Coord>> = round.plans.iter().map(|p| p.iter().copied().collect()).collect();
        Ok(coordinate(view.droplets, &candidates))
    }

    fn planned_waits(&self) -> &[DropletId] {
        &self.waits
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::health::HealthEstimate;
    use crate::profile::MoveModel;
    use rand::{Rng, SeedableRng};

    #[test]
    fn a_plan_reaches_its_destination_only_at_its_end() {
        // Random chips, random move costs and random reservations: a plan may wait and detour,
        // but it never steps onto its destination before it can stay there (the engine ends a
        // task on arrival, so passing over the destination would end it there).
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(5);
        let grid = Grid::new(6, 6);
        let health = HealthEstimate::new(grid.len());
        for _ in 0..3000 {
            let blocked: Vec<bool> = (0..36).map(|_| rng.random_bool(0.15)).collect();
            let (start, dest) = (rng.random_range(0..36), rng.random_range(0..36));
            if start == dest || blocked[start] || blocked[dest] {
                continue;
            }
            let mut reserved = Reservations::new(36, 20);
            for f in reserved.forbidden.iter_mut() {
                *f = rng.random_bool(0.08);
            }
            let step_cost: Vec<f64> = (0..36).map(|_| rng.random_range(1.0..3.0)).collect();
            let droplet = DropletView {
                id: 1,
                pos: grid.coord(start),
                dest: Some(grid.coord(dest)),
            };
            let view = RouteView {
                grid: &grid,
                blocked: &blocked,
                droplets: std::slice::from_ref(&droplet),
                health: &health,
                truth: None,
                move_model: MoveModel::Source,
            };
            let search = Search {
                view: &view,
                step_cost: &step_cost,
                reserved: &reserved,
            };
            if let Some(path) = search.plan(&droplet, grid.coord(dest)) {
                let first = path.iter().position(|&c| c == grid.coord(dest));
                assert_eq!(first, Some(path.len() - 1), "{path:?}");
            }
        }
    }

    #[test]
    fn permutations_come_in_lexicographic_order_and_end() {
        let mut v = vec![0, 1, 2];
        let mut seen = vec![v.clone()];
        while next_permutation(&mut v) {
            seen.push(v.clone());
        }
        assert_eq!(seen, [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]]);
    }
}
