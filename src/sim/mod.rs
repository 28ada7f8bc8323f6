//! The simulated chip: per-electrode degradation, droplet transitions, dispensing and voltage.

pub mod degradation;
pub mod tasks;

use crate::chip::{Coord, DropletId, Frame, Grid, rules};
use crate::profile::{MoveModel, Profile, SimulatorSpec};
use degradation::Wear;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// Errors from direct manipulation of the simulated chip.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The electrode is outside the array or missing.
    #[error("electrode {0} is not on the array")]
    NotAnElectrode(Coord),
    /// Placing a droplet there would break the static fluidic rule.
    #[error("a droplet at {0} would touch another droplet")]
    TooClose(Coord),
}

/// A droplet on the simulated chip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimDroplet {
    /// Its identifier.
    pub id: DropletId,
    /// Where it is.
    pub pos: Coord,
}

/// What one applied frame did on the simulated chip.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Transition {
    /// Droplets that were pulled: (id, from, toward, moved).
    pub pulls: Vec<(DropletId, Coord, Coord, bool)>,
    /// A droplet dispensed this cycle.
    pub dispensed: Option<SimDroplet>,
    /// Droplets split this cycle: (the droplet, the id of its new other half).
    pub splits: Vec<(DropletId, DropletId)>,
    /// Droplets drawn into a reservoir this cycle.
    pub drained: Vec<DropletId>,
    /// Droplets that touched and coalesced this cycle: (the one kept, the one absorbed).
    pub merged: Vec<(DropletId, DropletId)>,
}

/// The simulated DMFB: ground truth for the board and the sensor in simulation.
#[derive(Debug, Clone)]
pub struct Simulator {
    grid: Grid,
    wear: Wear,
    move_model: MoveModel,
    /// (V/Va)² per electrode; 1.0 at nominal drive.
    force: Vec<f64>,
    /// The nominal drive as a share of the full-force drive (ratios are given to the nominal).
    nominal: f64,
    droplets: Vec<SimDroplet>,
    next_id: DropletId,
    ports: Vec<Coord>,
    rng: Pcg64Mcg,
}

/// Whether two droplets touch (share an edge or an electrode): then they coalesce.
fn touching(a: Coord, b: Coord) -> bool {
    a.manhattan(b) <= 1
}

/// Mixes a seed into a distinct stream (so wear, tasks and moves draw independently).
pub fn stream_seed(seed: u64, stream: u64) -> u64 {
    // SplitMix64 finaliser over seed and stream.
    let mut z = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Simulator {
    /// A simulator for `profile`'s chip with its `[simulator]` settings, seeded with `seed`.
    pub fn new(profile: &Profile, seed: u64) -> Self {
        Self::with_spec(profile, &profile.simulator, seed)
    }

    /// A simulator with explicit degradation settings.
    pub fn with_spec(profile: &Profile, spec: &SimulatorSpec, seed: u64) -> Self {
        let grid = profile.grid();
        let wear = Wear::draw(grid.len(), spec, stream_seed(seed, 1));
        let ports = (0..profile.reservoirs.len()).filter_map(|i| profile.port(i)).collect();
        // The profile's nominal drive against the simulated chip's full-force drive.
        let nominal = profile.drive.vpp / spec.full_force();
        Self {
            force: vec![spec.force(profile.drive.vpp); grid.len()],
            nominal,
            grid,
            wear,
            move_model: spec.move_model,
            droplets: Vec::new(),
            next_id: 1,
            ports,
            rng: Pcg64Mcg::seed_from_u64(stream_seed(seed, 2)),
        }
    }

    /// The electrode array.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Droplets on the chip.
    pub fn droplets(&self) -> &[SimDroplet] {
        &self.droplets
    }

    /// True probability that a move governed by electrode `i` succeeds: wear × (V/Va)².
    pub fn health_at(&self, i: usize) -> f64 {
        self.wear.d(i) * self.force[i]
    }

    /// True health of every electrode, row-major.
    pub fn true_health_into(&self, out: &mut Vec<f64>) {
        out.clear();
        out.extend((0..self.grid.len()).map(|i| self.health_at(i)));
    }

    /// Times each electrode has been energised, row-major.
    pub fn counts(&self) -> &[u64] {
        self.wear.counts()
    }

    /// Gives the chip the actuation counts it had when it was last used (from the store); wear
    /// follows the counts. Counts beyond the chip's electrodes are ignored.
    pub fn restore_counts(&mut self, counts: &[u64]) {
        for (i, &n) in counts.iter().enumerate().take(self.grid.len()) {
            self.wear.set_count(i, n);
        }
    }

    /// Whether electrode `i` is one of the degrading electrodes.
    pub fn is_degrading(&self, i: usize) -> bool {
        self.wear.is_degrading(i)
    }

    /// Sets the drive of electrode `c` to `ratio` = V / the nominal drive (force scales by
    /// (V / the full-force drive)²).
    pub fn set_voltage_ratio(&mut self, c: Coord, ratio: f64) {
        if self.grid.is_electrode(c) {
            let i = self.grid.index(c);
            let of_full = ratio * self.nominal;
            self.force[i] = (of_full * of_full).clamp(0.0, 1.0);
        }
    }

    /// Puts a droplet on electrode `c` (simulation only: stands in for an earlier dispense).
    pub fn place(&mut self, c: Coord) -> Result<DropletId, SimError> {
        if !self.grid.is_electrode(c) {
            return Err(SimError::NotAnElectrode(c));
        }
        if !rules::clear_of(c, self.droplets.iter().map(|d| d.pos)) {
            return Err(SimError::TooClose(c));
        }
        let id = self.next_id;
        self.next_id += 1;
        self.droplets.push(SimDroplet { id, pos: c });
        Ok(id)
    }

    /// Takes droplet `id` off the chip (e.g. it reached a waste reservoir or a module took it).
    pub fn remove(&mut self, id: DropletId) -> bool {
        let before = self.droplets.len();
        self.droplets.retain(|d| d.id != id);
        before != self.droplets.len()
    }

    /// Takes every droplet off the chip.
    pub fn clear_droplets(&mut self) {
        self.droplets.clear();
    }

    /// Energises `frame` for one cycle: droplets next to an energised electrode move onto it with
    /// probability equal to the health of the governing electrode; a droplet between two
    /// energised electrodes on opposite sides is split in two (when both pulls hold); a reservoir
    /// relay energised with its port dispenses onto a free port, and without its port draws in
    /// the droplet on it; droplets that end up touching coalesce; energised electrodes wear.
    /// The frame must have passed the interlock.
    pub fn apply(&mut self, frame: &Frame) -> Transition {
        let mut out = Transition::default();
        let mut halves = Vec::new();
        for k in 0..self.droplets.len() {
            let pos = self.droplets[k].pos;
            let mut near = frame.electrodes.iter().copied().filter(|e| e.manhattan(pos) == 1);
            let Some(target) = near.next() else {
                continue;
            };
            let opposite = near.find(|o| o.row + target.row == 2 * pos.row && o.col + target.col == 2 * pos.col);
            let moved = self.pull_succeeds(pos, target);
            let id = self.droplets[k].id;
            out.pulls.push((id, pos, target, moved));
            match opposite {
                Some(other) if self.pull_succeeds(pos, other) => {
                    if moved {
                        self.droplets[k].pos = target;
                        halves.push((id, other));
                    } else {
                        self.droplets[k].pos = other;
                    }
                }
                _ if moved => self.droplets[k].pos = target,
                _ => {}
            }
        }
        for (from, at) in halves {
            let d = self.new_droplet(at);
            out.splits.push((from, d.id));
        }
        self.reservoir_actions(frame, &mut out);
        self.coalesce(frame, &mut out);
        for &e in &frame.electrodes {
            if self.grid.is_electrode(e) {
                self.wear.actuate(self.grid.index(e));
            }
        }
        out
    }

    /// Whether a pull of the droplet at `pos` onto `target` succeeds this cycle (draws from the
    /// move stream only when the governing electrode is not fully healthy).
    fn pull_succeeds(&mut self, pos: Coord, target: Coord) -> bool {
        let governing = match self.move_model {
            MoveModel::Source => pos,
            MoveModel::Target => target,
        };
        let i = self.grid.index(governing);
        let p = self.wear.d(i) * self.force[i];
        p >= 1.0 || self.rng.random::<f64>() < p
    }

    fn new_droplet(&mut self, pos: Coord) -> SimDroplet {
        let d = SimDroplet { id: self.next_id, pos };
        self.next_id += 1;
        self.droplets.push(d);
        d
    }

    /// Reservoir relays: with the port energised, dispense onto a free port; without it, draw
    /// the droplet on the port in.
    fn reservoir_actions(&mut self, frame: &Frame, out: &mut Transition) {
        for r in 0..self.ports.len() {
            if !frame.reservoirs.contains(&r) {
                continue;
            }
            let port = self.ports[r];
            let on_port = self.droplets.iter().position(|d| d.pos == port);
            match (frame.contains(port), on_port) {
                (true, None) => out.dispensed = Some(self.new_droplet(port)),
                (false, Some(k)) => out.drained.push(self.droplets.remove(k).id),
                _ => {}
            }
        }
    }

    /// Droplets that touch become one: the one on an energised electrode (else the older) stays.
    fn coalesce(&mut self, frame: &Frame, out: &mut Transition) {
        while let Some((a, b)) = self.touching_pair() {
            let (da, db) = (self.droplets[a], self.droplets[b]);
            let keep_b = frame.contains(db.pos) && !frame.contains(da.pos);
            let (kept, gone) = if keep_b { (b, a) } else { (a, b) };
            let (kept_id, gone_id) = (self.droplets[kept].id, self.droplets[gone].id);
            self.droplets.remove(gone);
            out.merged.push((kept_id, gone_id));
        }
    }

    fn touching_pair(&self) -> Option<(usize, usize)> {
        let n = self.droplets.len();
        (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .find(|&(i, j)| touching(self.droplets[i].pos, self.droplets[j].pos))
    }
}
