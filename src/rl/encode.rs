//! The one observation encoder: a C×H×W image of the chip with channels for the droplet, its
//! destination and blocked electrodes (modules, missing electrodes, other droplets' keep-out),
//! and optionally the health estimate (1 − d̂). Cells beyond a smaller chip are padded as blocked.

use crate::chip::{Coord, Grid};

/// Channel of the routed droplet.
pub const CH_DROPLET: usize = 0;
/// Channel of its destination.
pub const CH_DEST: usize = 1;
/// Channel of blocked electrodes.
pub const CH_BLOCKED: usize = 2;
/// Channel of wear (1 − estimated health), present in 4-channel observations.
pub const CH_WEAR: usize = 3;

/// Shape of an encoded observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObsShape {
    /// Channels: 3, or 4 with the health channel.
    pub channels: usize,
    /// Rows of the image (≥ the chip's rows).
    pub height: usize,
    /// Columns of the image (≥ the chip's columns).
    pub width: usize,
}

impl ObsShape {
    /// Floats in one observation.
    pub fn len(&self) -> usize {
        self.channels * self.height * self.width
    }

    /// Whether the shape holds no cells.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Offset of cell (`ch`, `c`) in the flat CHW buffer.
    pub fn at(&self, ch: usize, c: Coord) -> usize {
        (ch * self.height + c.row) * self.width + c.col
    }
}

/// What one droplet's observation is made of.
#[derive(Debug, Clone, Copy)]
pub struct ObsInput<'a> {
    /// The chip.
    pub grid: &'a Grid,
    /// Electrodes off limits (modules, missing), row-major over the chip.
    pub blocked: &'a [bool],
    /// The droplet being routed.
    pub droplet: Coord,
    /// Its destination.
    pub dest: Coord,
    /// Other droplets: their 3×3 keep-out is marked blocked.
    pub others: &'a [Coord],
    /// Estimated health per electrode (used when the shape has 4 channels).
    pub health: Option<&'a [f64]>,
}

/// Writes the observation of `input` into `out` (length `shape.len()`), overwriting it.
pub fn encode(input: &ObsInput, shape: ObsShape, out: &mut [f32]) {
    out.fill(0.0);
    encode_static(input, shape, out);
    out[shape.at(CH_DROPLET, input.droplet)] = 1.0;
}

/// Writes every channel except the droplet's (destination, blocked, padding, keep-out, wear).
/// An environment that keeps its buffer between steps calls this once per episode and then
/// only moves the droplet's cell with [`move_droplet`].
pub fn encode_static(input: &ObsInput, shape: ObsShape, out: &mut [f32]) {
    let g = input.grid;
    encode_blocked(g, input.blocked, shape, out);
    for o in input.others {
        for r in o.row.saturating_sub(1)..=o.row + 1 {
            for c in o.col.saturating_sub(1)..=o.col + 1 {
                if r < shape.height && c < shape.width {
                    out[shape.at(CH_BLOCKED, Coord::new(r, c))] = 1.0;
                }
            }
        }
    }
    out[shape.at(CH_DEST, input.dest)] = 1.0;
    if shape.channels > CH_WEAR {
        for cell in g.coords() {
            let h = input.health.map_or(1.0, |h| h[g.index(cell)]);
            out[shape.at(CH_WEAR, cell)] = (1.0 - h).clamp(0.0, 1.0) as f32;
        }
    }
}

/// Writes the blocked channel alone: `blocked` electrodes, missing ones and the padding beyond
/// the chip (what an environment keeps as its empty-chip observation).
pub fn encode_blocked(g: &Grid, blocked: &[bool], shape: ObsShape, out: &mut [f32]) {
    for r in 0..shape.height {
        for c in 0..shape.width {
            let cell = Coord::new(r, c);
            let off = if g.in_bounds(cell) {
                blocked[g.index(cell)] || !g.is_electrode(cell)
            } else {
                true
            };
            out[shape.at(CH_BLOCKED, cell)] = f32::from(u8::from(off));
        }
    }
}

/// Channel of the other droplets' cells in a team observation.
pub const CH_OTHERS: usize = 3;
/// Channel of the other routed droplets' destinations in a team observation.
pub const CH_OTHER_DESTS: usize = 4;
/// Channel of wear in a 6-channel team observation.
pub const CH_TEAM_WEAR: usize = 5;
/// Channels of a team observation without wear (droplet, destination, blocked, others,
/// others' destinations).
pub const TEAM_CHANNELS: usize = 5;

/// What one droplet of a team sees: every droplet's cell and destination (`None` for an idle or
/// arrived droplet) and which of them it is.
#[derive(Debug, Clone, Copy)]
pub struct TeamInput<'a> {
    /// The chip.
    pub grid: &'a Grid,
    /// Electrodes off limits (modules, missing), row-major over the chip.
    pub blocked: &'a [bool],
    /// Every droplet on the chip.
    pub droplets: &'a [Coord],
    /// Each droplet's destination while it is routed.
    pub dests: &'a [Option<Coord>],
    /// Index of the observing droplet in `droplets`.
    pub me: usize,
    /// Estimated health per electrode (used when the shape has 6 channels).
    pub health: Option<&'a [f64]>,
}

/// Writes droplet `input.me`'s team observation into `out`: the first three channels exactly as
/// [`encode`] writes them for a droplet with the others' keep-out blocked (so a single-droplet
/// policy's weights carry over), then the other droplets' cells, their destinations and, with 6
/// channels, the wear.
pub fn encode_team(input: &TeamInput, shape: ObsShape, out: &mut [f32]) {
    let me = input.me;
    let others: Vec<Coord> = (0..input.droplets.len())
        .filter(|&j| j != me)
        .map(|j| input.droplets[j])
        .collect();
    let single = ObsInput {
        grid: input.grid,
        blocked: input.blocked,
        droplet: input.droplets[me],
        dest: input.dests[me].unwrap_or(input.droplets[me]),
        others: &others,
        health: None,
    };
    let three = ObsShape { channels: 3, ..shape };
    encode(&single, three, &mut out[..three.len()]);
    out[three.len()..].fill(0.0);
    for j in (0..input.droplets.len()).filter(|&j| j != me) {
        out[shape.at(CH_OTHERS, input.droplets[j])] = 1.0;
        if let Some(d) = input.dests[j] {
            out[shape.at(CH_OTHER_DESTS, d)] = 1.0;
        }
    }
    if shape.channels > CH_TEAM_WEAR {
        let g = input.grid;
        for cell in g.coords() {
            let h = input.health.map_or(1.0, |h| h[g.index(cell)]);
            out[shape.at(CH_TEAM_WEAR, cell)] = (1.0 - h).clamp(0.0, 1.0) as f32;
        }
    }
}

/// Moves the droplet's mark from `from` to `to` in an encoded observation.
pub fn move_droplet(shape: ObsShape, out: &mut [f32], from: Coord, to: Coord) {
    out[shape.at(CH_DROPLET, from)] = 0.0;
    out[shape.at(CH_DROPLET, to)] = 1.0;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_small_chip_is_padded_with_blocked_cells() {
        let grid = Grid::new(3, 3);
        let blocked = vec![false; 9];
        let input = ObsInput {
            grid: &grid,
            blocked: &blocked,
            droplet: Coord::new(0, 0),
            dest: Coord::new(2, 2),
            others: &[],
            health: None,
        };
        let shape = ObsShape {
            channels: 3,
            height: 5,
            width: 5,
        };
        let mut out = vec![0.0; shape.len()];
        encode(&input, shape, &mut out);
        assert_eq!(out[shape.at(CH_DROPLET, Coord::new(0, 0))], 1.0);
        assert_eq!(out[shape.at(CH_DEST, Coord::new(2, 2))], 1.0);
        assert_eq!(out[shape.at(CH_BLOCKED, Coord::new(1, 1))], 0.0);
        assert_eq!(out[shape.at(CH_BLOCKED, Coord::new(3, 0))], 1.0);
        assert_eq!(out[shape.at(CH_BLOCKED, Coord::new(0, 4))], 1.0);
        assert_eq!(out.iter().filter(|v| **v == 1.0).count(), 2 + 16);
    }

    #[test]
    fn a_team_observation_starts_with_the_single_droplet_one_and_marks_the_others() {
        let grid = Grid::new(6, 6);
        let blocked = vec![false; 36];
        let droplets = [Coord::new(0, 0), Coord::new(3, 3), Coord::new(5, 0)];
        let dests = [Some(Coord::new(5, 5)), Some(Coord::new(0, 5)), None];
        let shape = ObsShape {
            channels: TEAM_CHANNELS,
            height: 8,
            width: 8,
        };
        let mut team = vec![0.0; shape.len()];
        let input = TeamInput {
            grid: &grid,
            blocked: &blocked,
            droplets: &droplets,
            dests: &dests,
            me: 0,
            health: None,
        };
        encode_team(&input, shape, &mut team);
        let three = ObsShape { channels: 3, ..shape };
        let mut single = vec![0.0; three.len()];
        let others = [droplets[1], droplets[2]];
        let one = ObsInput {
            grid: &grid,
            blocked: &blocked,
            droplet: droplets[0],
            dest: Coord::new(5, 5),
            others: &others,
            health: None,
        };
        encode(&one, three, &mut single);
        assert_eq!(&team[..three.len()], single.as_slice());
        let marked = |ch: usize| -> Vec<Coord> {
            (0..8)
                .flat_map(|r| (0..8).map(move |c| Coord::new(r, c)))
                .filter(|c| team[shape.at(ch, *c)] == 1.0)
                .collect()
        };
        assert_eq!(marked(CH_OTHERS), vec![Coord::new(3, 3), Coord::new(5, 0)]);
        // The idle droplet has no destination to show.
        assert_eq!(marked(CH_OTHER_DESTS), vec![Coord::new(0, 5)]);
    }
}
