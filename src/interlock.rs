//! The fluidic interlock: every frame passes here before it can reach a board. It refuses, with
//! a reason, any frame that leaves the array, touches a module or a missing electrode, exceeds
//! the profile's limits, pulls a droplet two ways, pulls two droplets with one electrode, or whose
//! predicted motion breaks the static or dynamic fluidic rule.

use crate::chip::rules;
use crate::chip::{Coord, Frame, Grid};
use crate::profile::Profile;

/// Why the interlock refused a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error, serde::Serialize, serde::Deserialize)]
pub enum Refusal {
    /// An electrode outside the array.
    #[error("electrode {0} is outside the array")]
    OutOfArray(Coord),
    /// An electrode the layout does not have.
    #[error("electrode {0} is missing from this chip")]
    Missing(Coord),
    /// An electrode inside a module in use.
    #[error("electrode {0} belongs to a module in use")]
    InModule(Coord),
    /// Too many electrodes energised at once.
    #[error("{count} electrodes energised, the profile allows {max} (drive.max_energised)")]
    TooMany {
        /// Electrodes in the frame.
        count: usize,
        /// The profile's limit.
        max: usize,
    },
    /// A droplet has two energised electrodes around it and would be split or stretched.
    #[error("droplet at {droplet} would be pulled by both {a} and {b}")]
    TwoPulls {
        /// The droplet's electrode.
        droplet: Coord,
        /// One pulling electrode.
        a: Coord,
        /// The other.
        b: Coord,
    },
    /// One energised electrode next to two droplets would merge them.
    #[error("electrode {electrode} would pull both droplets at {a} and {b}")]
    SharedPull {
        /// The electrode.
        electrode: Coord,
        /// One droplet.
        a: Coord,
        /// The other.
        b: Coord,
    },
    /// The predicted positions break the static rule.
    #[error("droplets would end adjacent at {a} and {b} (static rule)")]
    Static {
        /// One droplet's next position.
        a: Coord,
        /// The other's.
        b: Coord,
    },
    /// A droplet would move next to another droplet's current position.
    #[error("droplet moving to {next} would touch the droplet at {other} (dynamic rule)")]
    Dynamic {
        /// The mover's next position.
        next: Coord,
        /// The other droplet's current position.
        other: Coord,
    },
    /// A reservoir index the profile does not have.
    #[error("reservoir #{0} does not exist on this chip")]
    NoReservoir(usize),
    /// Dispensing onto a port that is occupied or too close to a droplet.
    #[error("cannot dispense onto {0}: a droplet is on or next to it")]
    PortBusy(Coord),
    /// A reservoir relay energised without its port while a droplet sits on the port: it would
    /// draw the droplet in, and no plan asked for that.
    #[error("reservoir #{reservoir} would draw in the droplet on its port {port}")]
    UnplannedDrain {
        /// The reservoir.
        reservoir: usize,
        /// Its port.
        port: Coord,
    },
    /// Dispensing from a reservoir that only takes droplets in.
    #[error("reservoir #{0} is a sink: it has nothing to dispense")]
    Sink(usize),
    /// Dispensing from a reservoir that has drawn a droplet in this run (waste or output):
    /// what it would dispense is no longer its reagent.
    #[error(
        "reservoir #{0} has taken a droplet in (waste or output) this run: it would dispense that, not its reagent"
    )]
    TookIn(usize),
    /// A reservoir port that a routed droplet is heading for (a droplet dispensed there would
    /// block it for good).
    #[error("reservoir port {port} is droplet #{droplet}'s destination or next to it")]
    PortReserved {
        /// The port.
        port: Coord,
        /// The droplet routed there.
        droplet: crate::chip::DropletId,
    },
}

/// The exceptions to the fluidic rules that an assay's plan asks for in one frame: exactly these
/// droplets may merge, split or be drawn into a reservoir; every other droplet keeps the rules.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Allowance {
    /// Pairs of droplets (by position) that this frame brings together on purpose, pulled onto
    /// the one electrode between them.
    pub merges: Vec<(Coord, Coord)>,
    /// Droplets (by position) that this frame pulls apart by energising two opposite neighbours.
    pub splits: Vec<Coord>,
    /// Reservoirs (by index) that this frame lets draw in the droplet on their port.
    pub drains: Vec<usize>,
}

impl Allowance {
    fn merge_pair(&self, a: Coord, b: Coord) -> bool {
        self.merges.iter().any(|&(x, y)| (x, y) == (a, b) || (y, x) == (a, b))
    }
}

/// A frame that passed the interlock, with the droplet positions it is expected to produce.
/// Only the interlock can make one, so a board can only ever be given checked frames.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedFrame {
    frame: Frame,
    pulls: Vec<Option<Coord>>,
}

impl CheckedFrame {
    /// The frame to energise.
    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// Per droplet (in the order given to the check), the electrode it is pulled onto, if any.
    pub fn pulls(&self) -> &[Option<Coord>] {
        &self.pulls
    }

    /// The all-off frame, which is always safe.
    pub fn all_off() -> Self {
        Self {
            frame: Frame::empty(),
            pulls: Vec::new(),
        }
    }
}

/// The interlock for one chip profile.
#[derive(Debug, Clone)]
pub struct Interlock {
    grid: Grid,
    ports: Vec<Coord>,
    max_energised: usize,
}

impl Interlock {
    /// The interlock for `profile`'s chip and limits.
    pub fn new(profile: &Profile) -> Self {
        Self {
            grid: profile.grid(),
            ports: (0..profile.reservoirs.len()).filter_map(|i| profile.port(i)).collect(),
            max_energised: profile.drive.max_energised,
        }
    }

    /// Checks `frame` against the droplets at `droplets` and the `blocked` electrodes (modules
    /// in use, row-major). Returns the checked frame or the first reason to refuse it.
    pub fn check(&self, frame: &Frame, droplets: &[Coord], blocked: &[bool]) -> Result<CheckedFrame, Refusal> {
        self.check_with(frame, droplets, blocked, &Allowance::default())
    }

    /// [`Interlock::check`] with the planned exceptions of `allow`: only the merges, splits and
    /// drains it names are let through; everything else is checked as always.
    pub fn check_with(
        &self,
        frame: &Frame,
        droplets: &[Coord],
        blocked: &[bool],
        allow: &Allowance,
    ) -> Result<CheckedFrame, Refusal> {
        let mut electrodes = frame.electrodes.clone();
        electrodes.sort();
        electrodes.dedup();
        let mut reservoirs = frame.reservoirs.clone();
        reservoirs.sort();
        reservoirs.dedup();
        self.check_electrodes(&electrodes, blocked)?;
        let (pulls, next) = pulls_of(&electrodes, droplets, allow)?;
        check_shared(&electrodes, droplets, allow)?;
        check_rules(droplets, &next, allow)?;
        self.check_reservoirs(&reservoirs, &electrodes, droplets, &next, allow)?;
        Ok(CheckedFrame {
            frame: Frame { electrodes, reservoirs },
            pulls,
        })
    }

    fn check_electrodes(&self, electrodes: &[Coord], blocked: &[bool]) -> Result<(), Refusal> {
        for &e in electrodes {
            if !self.grid.in_bounds(e) {
                return Err(Refusal::OutOfArray(e));
            }
            if !self.grid.is_electrode(e) {
                return Err(Refusal::Missing(e));
            }
            if blocked.get(self.grid.index(e)).copied().unwrap_or(false) {
                return Err(Refusal::InModule(e));
            }
        }
        if self.max_energised > 0 && electrodes.len() > self.max_energised {
            return Err(Refusal::TooMany {
                count: electrodes.len(),
                max: self.max_energised,
            });
        }
        Ok(())
    }

    fn check_reservoirs(
        &self,
        reservoirs: &[usize],
        electrodes: &[Coord],
        droplets: &[Coord],
        next: &[Vec<Coord>],
        allow: &Allowance,
    ) -> Result<(), Refusal> {
        for &r in reservoirs {
            let port = *self.ports.get(r).ok_or(Refusal::NoReservoir(r))?;
            if electrodes.contains(&port) {
                let clear = droplets
                    .iter()
                    .chain(next.iter().flatten())
                    .all(|d| rules::static_ok(*d, port));
                if !clear {
                    return Err(Refusal::PortBusy(port));
                }
            } else if droplets.contains(&port) && !allow.drains.contains(&r) {
                return Err(Refusal::UnplannedDrain { reservoir: r, port });
            }
        }
        Ok(())
    }
}

/// Each droplet: at most one energised electrode in its closed neighbourhood, or exactly two
/// opposite neighbours for a planned split. Returns the pull per droplet and its next positions.
#[allow(clippy::type_complexity)]
fn pulls_of(
    electrodes: &[Coord],
    droplets: &[Coord],
    allow: &Allowance,
) -> Result<(Vec<Option<Coord>>, Vec<Vec<Coord>>), Refusal> {
    let mut pulls = Vec::with_capacity(droplets.len());
    let mut next = Vec::with_capacity(droplets.len());
    for &d in droplets {
        let near: Vec<Coord> = electrodes.iter().copied().filter(|e| e.manhattan(d) <= 1).collect();
        match near.as_slice() {
            [] => {
                pulls.push(None);
                next.push(vec![d]);
            }
            [e] => {
                let pull = Some(*e).filter(|e| *e != d);
                pulls.push(pull);
                next.push(vec![pull.unwrap_or(d)]);
            }
            [a, b] if allow.splits.contains(&d) && opposite(d, *a, *b) => {
                pulls.push(Some(*a));
                next.push(vec![*a, *b]);
            }
            [a, b, ..] => {
                return Err(Refusal::TwoPulls {
                    droplet: d,
                    a: *a,
                    b: *b,
                });
            }
        }
    }
    Ok((pulls, next))
}

/// Whether `a` and `b` are the two neighbours of `d` on opposite sides.
fn opposite(d: Coord, a: Coord, b: Coord) -> bool {
    a.manhattan(d) == 1 && b.manhattan(d) == 1 && a.row + b.row == 2 * d.row && a.col + b.col == 2 * d.col
}

/// Each energised electrode: near at most one droplet, or strictly between the two droplets of
/// a planned merge.
fn check_shared(electrodes: &[Coord], droplets: &[Coord], allow: &Allowance) -> Result<(), Refusal> {
    for &e in electrodes {
        let near: Vec<Coord> = droplets.iter().copied().filter(|d| d.manhattan(e) <= 1).collect();
        match near.as_slice() {
            [] | [_] => {}
            [a, b] if allow.merge_pair(*a, *b) && a.manhattan(e) == 1 && b.manhattan(e) == 1 => {}
            [a, b, ..] => {
                return Err(Refusal::SharedPull {
                    electrode: e,
                    a: *a,
                    b: *b,
                });
            }
        }
    }
    Ok(())
}

/// The static and dynamic rules between every two droplets' next positions (both halves of a
/// split), except between the two droplets of a planned merge.
fn check_rules(droplets: &[Coord], next: &[Vec<Coord>], allow: &Allowance) -> Result<(), Refusal> {
    for i in 0..next.len() {
        for j in 0..next.len() {
            if i == j || allow.merge_pair(droplets[i], droplets[j]) {
                continue;
            }
            for &a in &next[i] {
                if j > i
                    && let Some(&b) = next[j].iter().find(|b| !rules::static_ok(a, **b))
                {
                    return Err(Refusal::Static { a, b });
                }
                if !rules::dynamic_ok(a, droplets[j]) {
                    return Err(Refusal::Dynamic {
                        next: a,
                        other: droplets[j],
                    });
                }
            }
        }
    }
    Ok(())
}
