//! Grid path search shared by the routers, the task generator and the RL reward: breadth-first
//! distances around blocked cells and Dijkstra cost-to-go on per-electrode move costs.

use crate::chip::{Coord, Grid};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Distance value of a cell that cannot be reached.
pub const UNREACHABLE: u32 = u32::MAX;

/// Steps from every cell to `goal` moving N/S/E/W over electrodes not marked in `blocked`.
pub fn bfs_distances(grid: &Grid, blocked: &[bool], goal: Coord) -> Vec<u32> {
    let mut dist = Vec::new();
    bfs_distances_into(grid, blocked, goal, &mut dist, &mut Vec::new());
    dist
}

/// [`bfs_distances`] written into `dist` (resized to the grid) with `queue` as the work list of
/// electrode indices: no allocation once both have grown to the grid, for callers that search
/// every episode.
pub fn bfs_distances_into(grid: &Grid, blocked: &[bool], goal: Coord, dist: &mut Vec<u32>, queue: &mut Vec<usize>) {
    dist.clear();
    dist.resize(grid.len(), UNREACHABLE);
    queue.clear();
    if !grid.is_electrode(goal) {
        return;
    }
    let (rows, cols, missing) = (grid.rows(), grid.cols(), grid.missing_mask());
    dist[grid.index(goal)] = 0;
    queue.push(grid.index(goal));
    let mut head = 0;
    while let Some(&i) = queue.get(head) {
        head += 1;
        let (r, c, next) = (i / cols, i % cols, dist[i] + 1);
        let mut visit = |j: usize| {
            if dist[j] == UNREACHABLE && !blocked[j] && !missing[j] {
                dist[j] = next;
                queue.push(j);
            }
        };
        if r > 0 {
            visit(i - cols);
        }
        if r + 1 < rows {
            visit(i + cols);
        }
        if c + 1 < cols {
            visit(i + 1);
        }
        if c > 0 {
            visit(i - 1);
        }
    }
}

#[derive(PartialEq)]
struct Entry(f64, usize);
impl Eq for Entry {}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0).then_with(|| other.1.cmp(&self.1))
    }
}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Expected cycles from every cell to `goal`, where leaving cell `a` for neighbour `b` costs
/// `cost(a, b)` (e.g. 1/d̂ of the governing electrode). Blocked cells are never entered;
/// unreachable cells get `f64::INFINITY`.
pub fn cost_to_go(grid: &Grid, blocked: &[bool], goal: Coord, cost: impl Fn(usize, usize) -> f64) -> Vec<f64> {
    let mut best = vec![f64::INFINITY; grid.len()];
    if !grid.is_electrode(goal) {
        return best;
    }
    let g = grid.index(goal);
    best[g] = 0.0;
    let mut heap = BinaryHeap::with_capacity(grid.len());
    heap.push(Entry(0.0, g));
    while let Some(Entry(d, i)) = heap.pop() {
        if d > best[i] {
            continue;
        }
        // Relax predecessors: a neighbour `p` reaches `i` at cost(p, i).
        for (_, p) in grid.neighbours(grid.coord(i)) {
            let pi = grid.index(p);
            if blocked[pi] {
                continue;
            }
            let nd = d + cost(pi, i);
            if nd < best[pi] {
                best[pi] = nd;
                heap.push(Entry(nd, pi));
            }
        }
    }
    best
}

/// A shortest path (by BFS steps) from `start` to `goal` around blocked cells, both ends
/// included; ties are broken in the fixed direction order N, S, E, W. `None` if unreachable.
pub fn shortest_path(grid: &Grid, blocked: &[bool], start: Coord, goal: Coord) -> Option<Vec<Coord>> {
    let dist = bfs_distances(grid, blocked, goal);
    if dist[grid.index(start)] == UNREACHABLE {
        return None;
    }
    let mut path = vec![start];
    let mut c = start;
    while c != goal {
        let here = dist[grid.index(c)];
        let (_, n) = grid.neighbours(c).find(|(_, n)| dist[grid.index(*n)] == here - 1)?;
        path.push(n);
        c = n;
    }
    Some(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_go_around_blocked_cells() {
        let grid = Grid::new(3, 3);
        let mut blocked = vec![false; 9];
        blocked[grid.index(Coord::new(1, 1))] = true;
        blocked[grid.index(Coord::new(0, 1))] = true;
        let p = shortest_path(&grid, &blocked, Coord::new(0, 0), Coord::new(0, 2)).unwrap_or_default();
        assert_eq!(p.len(), 7);
        let ctg = cost_to_go(&grid, &blocked, Coord::new(0, 2), |_, _| 1.0);
        assert_eq!(ctg[0], 6.0);
        assert!(ctg[grid.index(Coord::new(1, 1))].is_infinite());
    }
}
