//! Where on the chip an assay puts things: free cells for a droplet (clear of every other
//! droplet and its destination under the static rule, off the modules others hold), parking
//! spots, a merge's approach, a split's axis and a mixer's loop.

use crate::chip::{Coord, Dir, DropletId, Grid, Rect, rules};

/// How far a candidate site is for the droplet going there (None: it cannot get there now).
pub type Rank<'a> = &'a dyn Fn(Coord) -> Option<u32>;
use crate::profile::{ModuleKind, Profile};

/// A droplet as the site finder sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seen {
    /// The engine's id.
    pub id: DropletId,
    /// Where it is.
    pub pos: Coord,
    /// Where it is routed, if anywhere.
    pub dest: Option<Coord>,
}

/// The chip's fixed geometry for placing droplets.
#[derive(Debug, Clone)]
pub struct Sites {
    grid: Grid,
    fixed: Vec<bool>,
    ports: Vec<Coord>,
    modules: Vec<Rect>,
    kinds: Vec<ModuleKind>,
    parks: Vec<Coord>,
}

impl Sites {
    /// The sites of `profile`'s chip.
    pub fn new(profile: &Profile) -> Self {
        let grid = profile.grid();
        let fixed = profile.fixed_blocked();
        let ports: Vec<Coord> = (0..profile.reservoirs.len()).filter_map(|i| profile.port(i)).collect();
        let modules = profile.module_rects();
        let storage: Vec<Rect> = profile
            .modules_of(ModuleKind::Storage)
            .into_iter()
            .map(|(_, r)| r)
            .collect();
        let mut parks: Vec<Coord> = grid
            .coords()
            .filter(|&c| grid.is_electrode(c) && !fixed[grid.index(c)])
            .filter(|&c| ports.iter().all(|p| p.chebyshev(c) > 1))
            .filter(|&c| storage.iter().any(|s| s.contains(c)) || modules.iter().all(|m| !m.contains(c)))
            .collect();
        let edge = |c: Coord| {
            c.row
                .min(c.col)
                .min(grid.rows() - 1 - c.row)
                .min(grid.cols() - 1 - c.col)
        };
        let by_module = |c: Coord| {
            modules
                .iter()
                .any(|m| !storage.contains(m) && m.cells().any(|x| x.chebyshev(c) <= 1))
        };
        parks.sort_by_key(|&c| (!storage.iter().any(|s| s.contains(c)), by_module(c), edge(c), c));
        Self {
            grid,
            fixed,
            ports,
            modules,
            kinds: profile.modules.iter().map(|m| m.kind).collect(),
            parks,
        }
    }

    /// The electrode grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Whether `c` is an electrode routing may use at all.
    pub fn usable(&self, c: Coord) -> bool {
        self.grid.is_electrode(c) && !self.fixed[self.grid.index(c)]
    }

    /// Whether droplet `me` (and `also`, a partner that does not count) may be put at `c`:
    /// usable, clear of every other droplet and destination, outside `held` modules.
    pub fn free_for(&self, c: Coord, me: &[DropletId], droplets: &[Seen], held: &[Rect]) -> bool {
        self.usable(c)
            && droplets
                .iter()
                .filter(|d| !me.contains(&d.id))
                .all(|d| rules::static_ok(c, d.pos) && d.dest.is_none_or(|g| rules::static_ok(c, g)))
            && held.iter().all(|m| !m.contains(c))
    }

    /// The nearest free parking spot for droplet `me` at `from` (not next to a port, off every
    /// module but storage), if any.
    pub fn park(&self, me: DropletId, rank: Rank, droplets: &[Seen], held: &[Rect]) -> Option<Coord> {
        self.park_away(me, rank, droplets, held, &[])
    }

    /// [`Sites::park`] away from `clear` (a spot more than one electrode from each), spots off
    /// the modules' borders first, then the nearest.
    pub fn park_away(
        &self,
        me: DropletId,
        rank: Rank,
        droplets: &[Seen],
        held: &[Rect],
        clear: &[Coord],
    ) -> Option<Coord> {
        let by_module = |c: Coord| {
            self.modules
                .iter()
                .zip(&self.kinds)
                .any(|(m, k)| *k != ModuleKind::Storage && m.cells().any(|x| x.chebyshev(c) <= 1))
        };
        self.parks
            .iter()
            .copied()
            .filter(|&c| self.free_for(c, &[me], droplets, held) && clear.iter().all(|x| x.chebyshev(c) > 1))
            .filter_map(|c| rank(c).map(|r| (by_module(c), self.ports.iter().any(|p| p.chebyshev(c) <= 2), r, c)))
            .min()
            .map(|(_, _, _, c)| c)
    }

    /// The nearest free cell of `module` for droplet `me` at `from` that `ok` accepts.
    pub fn in_module(
        &self,
        module: Rect,
        me: DropletId,
        rank: Rank,
        droplets: &[Seen],
        held: &[Rect],
        ok: impl Fn(Coord) -> bool,
    ) -> Option<Coord> {
        module
            .cells()
            .filter(|&c| self.free_for(c, &[me], droplets, held) && ok(c))
            .filter_map(|c| rank(c).map(|r| (r, c)))
            .min()
            .map(|(_, c)| c)
    }

    /// Whether `c` lies outside every module but storage (where a droplet may be left idle).
    pub fn off_modules(&self, c: Coord) -> bool {
        self.modules
            .iter()
            .zip(&self.kinds)
            .all(|(m, k)| *k == ModuleKind::Storage || !m.contains(c))
    }

    /// Whether `c` is a reservoir port or next to one.
    pub fn near_port(&self, c: Coord) -> bool {
        self.ports.iter().any(|p| p.chebyshev(c) <= 1)
    }

    /// For a merge of `mover` into `anchor`: the cell two electrodes from the anchor in a
    /// straight line where the mover waits, and the electrode between them where they meet;
    /// the one nearest the mover, a meeting electrode in `doubt` counting against it. Both must be usable and clear of every other droplet.
    pub fn approach(
        &self,
        mover: Seen,
        anchor: Seen,
        rank: Rank,
        doubt: &dyn Fn(Coord) -> u32,
        droplets: &[Seen],
        held: &[Rect],
    ) -> Option<(Coord, Coord)> {
        let pair = [mover.id, anchor.id];
        Dir::ALL
            .into_iter()
            .filter_map(|d| {
                let mid = anchor.pos.step(d)?;
                let wait = mid.step(d)?;
                Some((wait, mid))
            })
            .filter(|&(wait, mid)| {
                self.free_for(wait, &pair, droplets, held)
                    && self.free_for(mid, &pair, droplets, held)
                    && self.off_modules(mid)
                    && !self.ports.contains(&mid)
            })
            .filter_map(|(wait, mid)| rank(wait).map(|r| (r + doubt(mid), self.near_port(wait), wait, mid)))
            .min()
            .map(|(_, _, wait, mid)| (wait, mid))
    }

    /// The two opposite neighbours of `c` to pull a droplet there apart onto, both usable and
    /// clear of every other droplet (horizontal first).
    pub fn split_axis(&self, me: DropletId, c: Coord, droplets: &[Seen], held: &[Rect]) -> Option<(Coord, Coord)> {
        [(Dir::W, Dir::E), (Dir::N, Dir::S)].into_iter().find_map(|(a, b)| {
            let (x, y) = (c.step(a)?, c.step(b)?);
            let ok = |h: Coord| self.free_for(h, &[me], droplets, held) && !self.ports.contains(&h);
            (ok(x) && ok(y)).then_some((x, y))
        })
    }

    /// The nearest cell to `from` where droplet `me` could be split, among `cells`.
    pub fn split_site(
        &self,
        me: DropletId,
        rank: Rank,
        cells: impl Iterator<Item = Coord>,
        droplets: &[Seen],
        held: &[Rect],
    ) -> Option<Coord> {
        cells
            .filter(|&c| self.free_for(c, &[me], droplets, held) && self.split_axis(me, c, droplets, held).is_some())
            .filter_map(|c| rank(c).map(|r| (r, self.near_port(c), c)))
            .min()
            .map(|(_, _, c)| c)
    }

    /// Steps from `from` to every cell around the fixed obstacles and `avoid`, as a rank.
    pub fn reach(&self, from: Coord, avoid: &[bool]) -> Vec<u32> {
        let mask: Vec<bool> = self.fixed.iter().zip(avoid).map(|(f, a)| *f || *a).collect();
        crate::chip::paths::bfs_distances(&self.grid, &mask, from)
    }

    /// Every usable electrode, row-major.
    pub fn all_cells(&self) -> impl Iterator<Item = Coord> + '_ {
        self.grid.coords().filter(|&c| self.usable(c))
    }

    /// The module rectangles in profile order.
    pub fn modules(&self) -> &[Rect] {
        &self.modules
    }
}

/// The loop a droplet is shuttled round in a mixer: the rectangle's border clockwise from its
/// top-left, or back and forth along a one-electrode-wide module.
pub fn mixer_loop(m: Rect) -> Vec<Coord> {
    let o = m.origin;
    if m.rows == 1 || m.cols == 1 {
        let line: Vec<Coord> = m.cells().collect();
        let back = line.iter().rev().skip(1).take(line.len().saturating_sub(2)).copied();
        return line.iter().copied().chain(back).collect();
    }
    let (r1, c1) = (o.row + m.rows - 1, o.col + m.cols - 1);
    let mut cells = Vec::new();
    cells.extend((o.col..=c1).map(|c| Coord::new(o.row, c)));
    cells.extend((o.row + 1..=r1).map(|r| Coord::new(r, c1)));
    cells.extend((o.col..c1).rev().map(|c| Coord::new(r1, c)));
    cells.extend((o.row + 1..r1).rev().map(|r| Coord::new(r, o.col)));
    cells
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mixer_loop_steps_one_electrode_at_a_time_and_closes() {
        for (rows, cols) in [(2, 2), (2, 3), (3, 3), (1, 4), (3, 1), (1, 2)] {
            let lp = mixer_loop(Rect {
                origin: Coord::new(1, 1),
                rows,
                cols,
            });
            assert!(lp.len() >= 2, "{rows}x{cols}");
            for k in 0..lp.len() {
                let (a, b) = (lp[k], lp[(k + 1) % lp.len()]);
                assert_eq!(a.manhattan(b), 1, "{rows}x{cols}: {a} -> {b}");
            }
        }
    }
}
