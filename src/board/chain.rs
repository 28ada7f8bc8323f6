//! Where every relay sits in the 74HC595 chain: the profile's electrode, reservoir and rail
//! bit maps resolved into one table, and frames turned into the bit vector to shift.

use crate::chip::{Coord, Frame, Grid};
use crate::profile::{BitOrder, Profile};

/// The resolved bit map of one chain (bit b = register b/8, output Q(b%8), register 0 nearest
/// the Pi).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChainMap {
    /// Outputs in the chain (registers × 8).
    pub bits: usize,
    /// Shift order.
    pub order: BitOrder,
    grid: Grid,
    electrode: Vec<Option<usize>>,
    reservoir: Vec<Vec<usize>>,
    rail: Vec<Option<usize>>,
}

impl ChainMap {
    /// The map of a validated profile (explicit maps, else row-major electrodes then reservoirs).
    pub fn from_profile(p: &Profile) -> Self {
        let w = p.wiring_or_default();
        let grid = p.grid();
        let bits = w.registers * 8;
        let mut electrode = vec![None; grid.len()];
        let mut used = vec![false; bits];
        let mut next = 0usize;
        if w.electrode_bits.is_empty() {
            for c in grid.coords().filter(|c| grid.is_electrode(*c)) {
                electrode[grid.index(c)] = Some(next);
                used[next.min(bits - 1)] = true;
                next += 1;
            }
        } else {
            for e in &w.electrode_bits {
                let c = Coord::new(e[0], e[1]);
                if grid.in_bounds(c) && e[2] < bits {
                    electrode[grid.index(c)] = Some(e[2]);
                    used[e[2]] = true;
                    next = next.max(e[2] + 1);
                }
            }
        }
        for list in w.reservoir_bits.values() {
            for &b in list {
                if b < bits {
                    used[b] = true;
                }
            }
        }
        let mut reservoir = Vec::with_capacity(p.reservoirs.len());
        for r in &p.reservoirs {
            match w.reservoir_bits.get(&r.id) {
                Some(list) => reservoir.push(list.clone()),
                None => {
                    let mut list = Vec::new();
                    for _ in 0..r.relays {
                        if let Some(b) = (next..bits).find(|b| !used[*b]) {
                            used[b] = true;
                            list.push(b);
                        }
                    }
                    reservoir.push(list);
                }
            }
        }
        let mut rail = vec![None; grid.len()];
        for e in &w.rail_bits {
            let c = Coord::new(e[0], e[1]);
            if grid.in_bounds(c) {
                rail[grid.index(c)] = Some(e[2]);
            }
        }
        Self {
            bits,
            order: w.bit_order,
            grid,
            electrode,
            reservoir,
            rail,
        }
    }

    /// The chain bit of electrode `c`.
    pub fn electrode_bit(&self, c: Coord) -> Option<usize> {
        if self.grid.in_bounds(c) {
            self.electrode[self.grid.index(c)]
        } else {
            None
        }
    }

    /// The chain bits of reservoir `i`.
    pub fn reservoir_bits(&self, i: usize) -> &[usize] {
        self.reservoir.get(i).map_or(&[], |v| v.as_slice())
    }

    /// The rail relay bit of electrode `c`, if it has one.
    pub fn rail_bit(&self, c: Coord) -> Option<usize> {
        if self.grid.in_bounds(c) {
            self.rail[self.grid.index(c)]
        } else {
            None
        }
    }

    /// The relay states for `frame`, with the rail relays of `on_rail` electrodes closed.
    pub fn bits_for(&self, frame: &Frame, on_rail: &[Coord]) -> Vec<bool> {
        let mut v = vec![false; self.bits];
        for b in frame.electrodes.iter().filter_map(|c| self.electrode_bit(*c)) {
            v[b] = true;
        }
        for &r in &frame.reservoirs {
            for &b in self.reservoir_bits(r) {
                v[b] = true;
            }
        }
        for b in on_rail.iter().filter_map(|c| self.rail_bit(*c)) {
            v[b] = true;
        }
        v
    }

    /// Decodes relay states back into the frame they drive (for tests and self-checks).
    pub fn decode(&self, states: &[bool]) -> Frame {
        let electrodes = self
            .grid
            .coords()
            .filter(|c| self.electrode_bit(*c).is_some_and(|b| states[b]))
            .collect();
        let reservoirs = (0..self.reservoir.len())
            .filter(|r| self.reservoir[*r].iter().any(|b| states[*b]))
            .collect();
        Frame { electrodes, reservoirs }
    }

    /// Packs relay states into the bytes to send (each byte MSB first on the wire). With
    /// `msb-first` the highest chain bit leaves first, so after `bits` clocks bit b rests in
    /// register b/8 at output Q(b%8); `lsb-first` sends bit 0 first, for chains wired the other
    /// way round.
    pub fn pack(&self, states: &[bool]) -> Vec<u8> {
        let stream: Vec<bool> = match self.order {
            BitOrder::MsbFirst => states.iter().rev().copied().collect(),
            BitOrder::LsbFirst => states.to_vec(),
        };
        stream
            .chunks(8)
            .map(|ch| ch.iter().fold(0u8, |acc, b| (acc << 1) | u8::from(*b)))
            .collect()
    }
}
