//! Random routing tasks as in the paper: a start, a destination and a few concurrent 2×2/3×3
//! modules that are off limits while the task runs.

use crate::chip::paths::{UNREACHABLE, bfs_distances, bfs_distances_into};
use crate::chip::{Coord, Dir, Grid, Rect};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// One routing task: move a droplet from `start` to `dest` while `modules` are busy.
#[derive(Debug, Clone, PartialEq)]
pub struct RoutingTask {
    /// Where the droplet starts.
    pub start: Coord,
    /// Where it must go.
    pub dest: Coord,
    /// Concurrent modules (off limits for this task).
    pub modules: Vec<Rect>,
}

impl RoutingTask {
    /// A task to draw into ([`TaskGenerator::next_task_into`]): both ends at (0, 0), no modules.
    pub fn placeholder() -> Self {
        Self {
            start: Coord::new(0, 0),
            dest: Coord::new(0, 0),
            modules: Vec::new(),
        }
    }
}

/// Seeded generator of routing tasks for one chip.
#[derive(Debug, Clone)]
pub struct TaskGenerator {
    grid: Grid,
    fixed: Vec<bool>,
    rng: Pcg64Mcg,
    /// Largest share of the array that concurrent modules may cover.
    pub module_share: f64,
    scratch: Scratch,
}

/// The buffers a draw reuses, so drawing a task allocates nothing once they have grown.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// Fixed blocks and the last draw's modules.
    blocked: Vec<bool>,
    /// The free electrodes left (row-major indices).
    free: Vec<usize>,
    dist: Vec<u32>,
    queue: Vec<usize>,
}

impl TaskGenerator {
    /// Whether `grid` has a routing task at all: two free electrodes side by side (without one,
    /// drawing a task would never end).
    pub fn has_task(grid: &Grid, fixed: &[bool]) -> bool {
        let free = |c: Coord| grid.is_electrode(c) && !fixed[grid.index(c)];
        grid.coords().filter(|c| free(*c)).any(|c| {
            [Dir::S, Dir::E]
                .into_iter()
                .filter_map(|d| c.step(d))
                .any(|n| grid.in_bounds(n) && free(n))
        })
    }

    /// A generator for `grid`, where `fixed` marks electrodes that are always off limits.
    pub fn new(grid: Grid, fixed: Vec<bool>, seed: u64) -> Self {
        Self {
            grid,
            fixed,
            rng: Pcg64Mcg::seed_from_u64(seed),
            module_share: 0.2,
            scratch: Scratch::default(),
        }
    }

    /// Draws concurrent modules: 2×2 or 3×3 blocks, not overlapping, covering at most
    /// `module_share` of the array, at most one module per 25 electrodes.
    pub fn draw_modules(&mut self) -> Vec<Rect> {
        let mut modules = Vec::new();
        self.draw_modules_into(&mut modules);
        modules
    }

    /// [`TaskGenerator::draw_modules`] into `modules` (cleared first).
    pub fn draw_modules_into(&mut self, modules: &mut Vec<Rect>) {
        modules.clear();
        let (rows, cols) = (self.grid.rows(), self.grid.cols());
        let budget = (self.module_share * self.grid.len() as f64) as usize;
        let wanted = self.rng.random_range(0..=(self.grid.len() / 25).max(1));
        let mut covered = 0;
        for _ in 0..wanted * 4 {
            if modules.len() >= wanted {
                break;
            }
            let side = if self.rng.random_bool(0.5) { 2 } else { 3 };
            if side > rows || side > cols || covered + side * side > budget {
                continue;
            }
            let origin = Coord::new(
                self.rng.random_range(0..=rows - side),
                self.rng.random_range(0..=cols - side),
            );
            let m = Rect {
                origin,
                rows: side,
                cols: side,
            };
            let clash = m.cells().any(|c| {
                let i = self.grid.index(c);
                self.fixed[i] || !self.grid.is_electrode(c) || modules.iter().any(|o| o.contains(c))
            });
            if !clash {
                covered += side * side;
                modules.push(m);
            }
        }
    }

    /// Draws a task: modules, then a start and a reachable destination outside them.
    pub fn next_task(&mut self) -> RoutingTask {
        let mut task = RoutingTask::placeholder();
        self.next_task_into(&mut task);
        task
    }

    /// [`TaskGenerator::next_task`] into `task`, reusing its module list: the same draws, and no
    /// allocation once the buffers have grown (what an RL environment calls every episode).
    pub fn next_task_into(&mut self, task: &mut RoutingTask) {
        loop {
            self.draw_modules_into(&mut task.modules);
            self.mark_free(&task.modules);
            let free = &self.scratch.free;
            if free.len() < 2 {
                continue;
            }
            let start = free[self.rng.random_range(0..free.len())];
            let s = &mut self.scratch;
            bfs_distances_into(
                &self.grid,
                &s.blocked,
                self.grid.coord(start),
                &mut s.dist,
                &mut s.queue,
            );
            let dist = &s.dist;
            let reachable = |i: &&usize| **i != start && dist[**i] != UNREACHABLE;
            let count = s.free.iter().filter(reachable).count();
            if count == 0 {
                continue;
            }
            let k = self.rng.random_range(0..count);
            if let Some(dest) = s.free.iter().filter(reachable).nth(k) {
                (task.start, task.dest) = (self.grid.coord(start), self.grid.coord(*dest));
                return;
            }
        }
    }

    /// Cells off limits in the last draw: the fixed blocks and the modules of the last task.
    pub fn blocked(&self) -> &[bool] {
        &self.scratch.blocked
    }

    /// Marks the fixed blocks and `modules` in the scratch mask and lists the free electrodes.
    fn mark_free(&mut self, modules: &[Rect]) {
        let (grid, s) = (&self.grid, &mut self.scratch);
        s.blocked.clear();
        s.blocked.extend_from_slice(&self.fixed);
        for c in modules.iter().flat_map(Rect::cells) {
            s.blocked[grid.index(c)] = true;
        }
        s.free.clear();
        let (blocked, missing) = (&s.blocked, grid.missing_mask());
        s.free.extend((0..grid.len()).filter(|&i| !missing[i] && !blocked[i]));
    }
}

/// A multi-droplet routing game: every droplet's start and destination, and the modules.
#[derive(Debug, Clone, PartialEq)]
pub struct RoutingGame {
    /// Where each droplet starts (pairwise more than one electrode apart).
    pub starts: Vec<Coord>,
    /// Where each must go (pairwise more than one electrode apart, each reachable).
    pub dests: Vec<Coord>,
    /// Module areas blocked for the game.
    pub modules: Vec<Rect>,
}

impl TaskGenerator {
    /// A seeded game for `agents` droplets: modules as for a task, then starts and destinations
    /// drawn from the free electrodes so that no two starts and no two destinations break the
    /// static rule and every destination is reachable from its start; `None` when the chip has
    /// no room for that many after 50 tries.
    pub fn next_game(&mut self, agents: usize) -> Option<RoutingGame> {
        for _ in 0..50 {
            let modules = self.draw_modules();
            let (blocked, free) = self.free_cells(&modules);
            if let Some((starts, dests)) = self.draw_pairs(&free, &blocked, agents) {
                return Some(RoutingGame { starts, dests, modules });
            }
        }
        None
    }

    /// The cells `modules` and the fixed blocks cover, and the free electrodes left.
    fn free_cells(&mut self, modules: &[Rect]) -> (Vec<bool>, Vec<Coord>) {
        self.mark_free(modules);
        let free = self.scratch.free.iter().map(|&i| self.grid.coord(i)).collect();
        (self.scratch.blocked.clone(), free)
    }

    fn draw_pairs(&mut self, free: &[Coord], blocked: &[bool], agents: usize) -> Option<(Vec<Coord>, Vec<Coord>)> {
        let apart = |cs: &[Coord], c: Coord| cs.iter().all(|o| o.chebyshev(c) > 1);
        let (mut starts, mut dests) = (Vec::new(), Vec::new());
        for _ in 0..agents * 40 {
            if starts.len() == agents || free.len() < 2 {
                break;
            }
            let s = free[self.rng.random_range(0..free.len())];
            let d = free[self.rng.random_range(0..free.len())];
            let reachable = bfs_distances(&self.grid, blocked, d)[self.grid.index(s)] != UNREACHABLE;
            if s != d && reachable && apart(&starts, s) && apart(&dests, d) {
                starts.push(s);
                dests.push(d);
            }
        }
        (starts.len() == agents).then_some((starts, dests))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tasks_are_reproducible_and_avoid_modules() {
        let grid = Grid::new(10, 10);
        let mut a = TaskGenerator::new(grid.clone(), vec![false; 100], 42);
        let mut b = TaskGenerator::new(grid, vec![false; 100], 42);
        for _ in 0..200 {
            let t = a.next_task();
            assert_eq!(t, b.next_task());
            assert_ne!(t.start, t.dest);
            let covered: usize = t.modules.iter().map(|m| m.rows * m.cols).sum();
            assert!(covered <= 20);
            assert!(t.modules.iter().all(|m| !m.contains(t.start) && !m.contains(t.dest)));
        }
    }

    #[test]
    fn games_keep_their_droplets_apart_and_off_the_modules() {
        let grid = Grid::new(10, 10);
        let mut g = TaskGenerator::new(grid, vec![false; 100], 7);
        for _ in 0..200 {
            let game = g.next_game(3).expect("a 10x10 chip has room for 3");
            for set in [&game.starts, &game.dests] {
                for (a, x) in set.iter().enumerate() {
                    assert!(set[a + 1..].iter().all(|y| x.chebyshev(*y) > 1), "{game:?}");
                    assert!(game.modules.iter().all(|m| !m.contains(*x)));
                }
            }
        }
        assert!(
            TaskGenerator::new(Grid::new(2, 2), vec![false; 4], 1)
                .next_game(3)
                .is_none()
        );
    }
}
