//! Whether a multi-droplet game can be solved at all: a breadth-first search over the droplets'
//! joint positions on a healthy chip, every joint move held to both fluidic rules, a droplet
//! that reaches its destination staying there (as the engine leaves an arrived droplet). It is
//! the yardstick for "completion on the games that have a solution" and the `space-time`
//! planner's fallback when prioritized planning cannot plan every droplet: exhaustive, so it is
//! only run in those cases, and it gives up past a bound on the states it visits.

use super::paths::{UNREACHABLE, bfs_distances};
use super::rules::{dynamic_ok, static_ok};
use super::{Coord, Grid};

/// What the exhaustive search found for one game.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solvability {
    /// Every droplet can arrive; the fewest cycles until the last one does (healthy moves).
    Solvable(u32),
    /// No sequence of legal joint moves brings every droplet to its destination.
    Unsolvable,
    /// The search reached its bound on visited states before deciding.
    Unknown,
}

/// The search's bound on visited joint states by default (a few seconds' work).
pub const DEFAULT_STATE_LIMIT: usize = 4_000_000;

/// The most droplets the search takes (the joint state must index a bitset).
pub const MAX_DROPLETS: usize = 3;

/// The largest joint state space searched (a 256 MiB bitset: three droplets on 40×40).
const MAX_SPACE: usize = 1 << 31;

/// Searches the joint moves of droplets from `starts` to `dests` (same order) around `blocked`
/// electrodes, visiting at most `limit` joint states.
pub fn solvability(grid: &Grid, blocked: &[bool], starts: &[Coord], dests: &[Coord], limit: usize) -> Solvability {
    match joint_plan(grid, blocked, starts, dests, limit) {
        Ok(plan) => Solvability::Solvable((plan.len() - 1) as u32),
        Err(s) => s,
    }
}

/// The shortest joint plan: the droplets' positions from `starts` (first) to `dests` (last),
/// one joint move apart; or why there is none (unsolvable, or undecided within `limit` states).
/// A* over joint positions: the heuristic, the longest of the droplets' own distances home, is
/// consistent, so the first time a state is expanded its cycles are the fewest.
pub fn joint_plan(
    grid: &Grid,
    blocked: &[bool],
    starts: &[Coord],
    dests: &[Coord],
    limit: usize,
) -> Result<Vec<Vec<Coord>>, Solvability> {
    let n = starts.len();
    let cells = grid.len();
    let Some(space) = cells
        .checked_pow(n as u32)
        .filter(|&k| n <= MAX_DROPLETS && n == dests.len() && k <= MAX_SPACE)
    else {
        return Err(Solvability::Unknown);
    };
    let search = Search {
        grid,
        passable: (0..cells)
            .map(|i| grid.is_electrode(grid.coord(i)) && !blocked[i])
            .collect(),
        dests: dests.iter().map(|&d| grid.index(d)).collect(),
    };
    let home: Vec<Vec<u32>> = dests.iter().map(|&d| bfs_distances(grid, blocked, d)).collect();
    let codec = Codec { cells, n };
    let h = |p: &[usize]| p.iter().zip(&home).map(|(&i, d)| d[i]).max().unwrap_or(0);
    let start: Vec<usize> = starts.iter().map(|&s| grid.index(s)).collect();
    if h(&start) == UNREACHABLE {
        return Err(Solvability::Unsolvable);
    }
    let mut closed = vec![0u64; space.div_ceil(64)];
    // Every state pushed, with the node it came from and its cycles; open lists by f = g + h.
    let mut nodes: Vec<(usize, u32, u32)> = vec![(codec.encode(&start), u32::MAX, 0)];
    let mut open: Vec<Vec<u32>> = vec![Vec::new(); h(&start) as usize + 1];
    open[h(&start) as usize].push(0);
    let mut f = h(&start) as usize;
    let mut expanded = 0;
    while f < open.len() {
        let Some(at) = open[f].pop() else {
            f += 1;
            continue;
        };
        let (key, _, g) = nodes[at as usize];
        if closed[key / 64] & (1 << (key % 64)) != 0 {
            continue;
        }
        closed[key / 64] |= 1 << (key % 64);
        let now = codec.decode(key);
        if now == search.dests {
            return Ok(unwind(&nodes, at, &codec, grid));
        }
        expanded += 1;
        if expanded > limit || nodes.len() > 8 * limit {
            return Err(Solvability::Unknown);
        }
        let mut next = now.clone();
        search.successors(&now, &mut next, 0, &mut |p| {
            let k = codec.encode(p);
            let hp = h(p);
            if hp != UNREACHABLE && closed[k / 64] & (1 << (k % 64)) == 0 {
                let fp = (g + 1 + hp) as usize;
                if open.len() <= fp {
                    open.resize(fp + 1, Vec::new());
                }
                open[fp].push(nodes.len() as u32);
                nodes.push((k, at, g + 1));
            }
        });
    }
    Err(Solvability::Unsolvable)
}

/// Joint positions as one index into `cells^n`.
struct Codec {
    cells: usize,
    n: usize,
}

impl Codec {
    fn encode(&self, p: &[usize]) -> usize {
        p.iter().rev().fold(0, |k, &i| k * self.cells + i)
    }

    fn decode(&self, mut k: usize) -> Vec<usize> {
        (0..self.n)
            .map(|_| {
                let i = k % self.cells;
                k /= self.cells;
                i
            })
            .collect()
    }
}

/// The joint positions from the start to node `at`.
fn unwind(nodes: &[(usize, u32, u32)], mut at: u32, codec: &Codec, grid: &Grid) -> Vec<Vec<Coord>> {
    let mut plan = Vec::new();
    while at != u32::MAX {
        let (key, parent, _) = nodes[at as usize];
        plan.push(codec.decode(key).into_iter().map(|i| grid.coord(i)).collect());
        at = parent;
    }
    plan.reverse();
    plan
}

/// The chip as the search sees it.
struct Search<'a> {
    grid: &'a Grid,
    passable: Vec<bool>,
    dests: Vec<usize>,
}

impl Search<'_> {
    /// Calls `emit` with every legal joint move from `now`, choosing droplet `i` onwards.
    fn successors(&self, now: &[usize], next: &mut Vec<usize>, i: usize, emit: &mut impl FnMut(&[usize])) {
        if i == now.len() {
            emit(next);
            return;
        }
        for c in self.options(now[i], self.dests[i]) {
            next[i] = c;
            if self.legal(now, next, i) {
                self.successors(now, next, i + 1, emit);
            }
        }
    }

    /// Droplet at `at` may stay or step to a passable neighbour; an arrived one only stays.
    fn options(&self, at: usize, dest: usize) -> impl Iterator<Item = usize> + '_ {
        let moves = (at != dest).then(|| {
            self.grid
                .neighbours(self.grid.coord(at))
                .map(|(_, n)| self.grid.index(n))
                .filter(|&j| self.passable[j])
        });
        std::iter::once(at).chain(moves.into_iter().flatten())
    }

    /// Whether droplet `i`'s choice keeps the static rule with the droplets chosen before it and
    /// the dynamic rule with every droplet's position now (and theirs with its own).
    fn legal(&self, now: &[usize], next: &[usize], i: usize) -> bool {
        let c = |k: usize| self.grid.coord(k);
        (0..now.len()).filter(|&j| j != i).all(|j| {
            dynamic_ok(c(next[i]), c(now[j]))
                && (j > i || (static_ok(c(next[i]), c(next[j])) && dynamic_ok(c(next[j]), c(now[i]))))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(r: usize, c: usize) -> Coord {
        Coord::new(r, c)
    }

    #[test]
    fn one_droplet_needs_its_shortest_path() {
        let grid = Grid::new(5, 5);
        let blocked = vec![false; 25];
        let s = solvability(&grid, &blocked, &[at(0, 0)], &[at(4, 4)], 1000);
        assert_eq!(s, Solvability::Solvable(8));
    }

    #[test]
    fn two_droplets_swapping_ends_of_a_corridor_cannot() {
        // A 3-wide chip with a 1-wide middle row open: droplets at both ends must swap.
        let grid = Grid::new(3, 9);
        let mut blocked = vec![false; 27];
        for col in 2..7 {
            blocked[grid.index(at(0, col))] = true;
            blocked[grid.index(at(2, col))] = true;
        }
        let (a, b) = (at(1, 0), at(1, 8));
        assert_eq!(
            solvability(&grid, &blocked, &[a, b], &[b, a], 100_000),
            Solvability::Unsolvable
        );
        // With room to pass each other they can.
        let open = vec![false; 45];
        let s = solvability(
            &Grid::new(5, 9),
            &open,
            &[at(2, 0), at(2, 8)],
            &[at(2, 8), at(2, 0)],
            1_000_000,
        );
        assert!(matches!(s, Solvability::Solvable(_)), "{s:?}");
    }

    #[test]
    fn an_arrived_droplet_in_the_only_gap_walls_the_other_in() {
        // A wall down column 4 with one gap at (2,4), droplet 0's destination; droplet 1 must
        // pass the gap first.
        let grid = Grid::new(5, 9);
        let mut blocked = vec![false; 45];
        for row in [0, 1, 3, 4] {
            blocked[grid.index(at(row, 4))] = true;
        }
        let (gap, far) = (at(2, 4), at(2, 8));
        let s = solvability(&grid, &blocked, &[at(2, 0), at(0, 2)], &[gap, far], 1_000_000);
        assert_eq!(s, Solvability::Solvable(8));
        // Once droplet 0 stands in the gap, droplet 1 can never get through.
        let s = solvability(&grid, &blocked, &[gap, at(0, 2)], &[gap, far], 1_000_000);
        assert_eq!(s, Solvability::Unsolvable);
    }

    #[test]
    fn a_joint_plan_moves_every_droplet_legally_to_its_destination() {
        let grid = Grid::new(5, 9);
        let blocked = vec![false; 45];
        let (starts, dests) = ([at(2, 0), at(2, 8)], [at(2, 8), at(2, 0)]);
        let plan = joint_plan(&grid, &blocked, &starts, &dests, 1_000_000).expect("plan");
        assert_eq!(
            (plan[0].as_slice(), plan[plan.len() - 1].as_slice()),
            (&starts[..], &dests[..])
        );
        for w in plan.windows(2) {
            assert!(super::super::rules::check_joint(&w[0], &w[1]).is_ok(), "{w:?}");
            assert!(w[0].iter().zip(&w[1]).all(|(a, b)| a.manhattan(*b) <= 1), "{w:?}");
        }
    }

    #[test]
    fn a_bound_on_states_gives_unknown() {
        let grid = Grid::new(10, 10);
        let blocked = vec![false; 100];
        let s = solvability(&grid, &blocked, &[at(0, 0), at(9, 9)], &[at(9, 9), at(0, 0)], 10);
        assert_eq!(s, Solvability::Unknown);
    }
}
