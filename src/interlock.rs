//! The fluidic interlock: every frame passes here before it can reach a board. It refuses, with
//! a reason, any frame that leaves the array, touches a module or a missing electrode, exceeds
//! the profile's limits, pulls a droplet two ways, pulls two droplets with one electrode, or whose
//! predicted motion breaks the static or dynamic fluidic rule.

use crate::chip::rules::{self, RuleBreak};
use crate::chip::{Coord, Frame, Grid};
use crate::profile::Profile;

/// Why the interlock refused a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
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
        let mut electrodes = frame.electrodes.clone();
        electrodes.sort();
        electrodes.dedup();
        let mut reservoirs = frame.reservoirs.clone();
        reservoirs.sort();
        reservoirs.dedup();
        for &e in &electrodes {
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
        // Each droplet: at most one energised electrode in its closed neighbourhood.
        let mut pulls = Vec::with_capacity(droplets.len());
        let mut next = Vec::with_capacity(droplets.len());
        for &d in droplets {
            let mut near = electrodes.iter().copied().filter(|e| e.manhattan(d) <= 1);
            let first = near.next();
            if let (Some(a), Some(b)) = (first, near.next()) {
                return Err(Refusal::TwoPulls { droplet: d, a, b });
            }
            let pull = first.filter(|e| *e != d);
            pulls.push(pull);
            next.push(pull.unwrap_or(d));
        }
        // Each energised electrode: near at most one droplet.
        for &e in &electrodes {
            let mut near = droplets.iter().copied().filter(|d| d.manhattan(e) <= 1);
            if let (Some(a), Some(b)) = (near.next(), near.next()) {
                return Err(Refusal::SharedPull { electrode: e, a, b });
            }
        }
        match rules::check_joint(droplets, &next) {
            Ok(()) => {}
            Err(RuleBreak::Static(i, j)) => return Err(Refusal::Static { a: next[i], b: next[j] }),
            Err(RuleBreak::Dynamic(i, j)) => {
                return Err(Refusal::Dynamic {
                    next: next[i],
                    other: droplets[j],
                });
            }
        }
        for &r in &reservoirs {
            let port = *self.ports.get(r).ok_or(Refusal::NoReservoir(r))?;
            if electrodes.contains(&port) {
                let clear = droplets.iter().chain(next.iter()).all(|d| rules::static_ok(*d, port));
                if !clear {
                    return Err(Refusal::PortBusy(port));
                }
            }
        }
        Ok(CheckedFrame {
            frame: Frame { electrodes, reservoirs },
            pulls,
        })
    }
}
