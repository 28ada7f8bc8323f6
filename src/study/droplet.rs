//! The droplet study: a droplet shuttled between an electrode and a neighbour, through the
//! engine and its interlock, recording every move the studied electrode governs with the
//! electrode's count at that moment.

use super::StudyError;
use crate::chip::{Coord, Frame};
use crate::engine::{Engine, EngineError};
use crate::profile::MoveModel;
use serde::Serialize;

/// Why the shuttle could not run.
#[derive(Debug, thiserror::Error)]
pub enum ShuttleError {
    /// The engine failed (the board is left all-off).
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The chip has no droplet to shuttle where the study needs one.
    #[error("the study needs one droplet on {electrode} or next to it; the chip has {found} droplets")]
    NoDroplet {
        /// The studied electrode.
        electrode: Coord,
        /// Droplets seen.
        found: usize,
    },
    /// The interlock refused a shuttle frame.
    #[error("the interlock refused the shuttle: {0}")]
    Refused(String),
    /// The fit failed.
    #[error(transparent)]
    Fit(#[from] StudyError),
}

/// One observed move the studied electrode governed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Observation {
    /// The studied electrode's actuation count before the move.
    pub count: u64,
    /// Whether the droplet moved.
    pub moved: bool,
}

/// Shuttles the droplet that sits on `electrode` or on `partner` between the two until
/// `observations` moves governed by `electrode` have been seen (or `max_cycles` cycles ran).
pub fn shuttle(
    engine: &mut Engine,
    electrode: Coord,
    partner: Coord,
    observations: usize,
    max_cycles: u64,
) -> Result<Vec<Observation>, ShuttleError> {
    let i = engine.grid().index(electrode);
    let model = engine.profile().simulator.move_model;
    let mut out = Vec::with_capacity(observations);
    let mut cycles = 0;
    while out.len() < observations && cycles < max_cycles {
        let here = match engine.droplets() {
            [d] if d.pos == electrode || d.pos == partner => d.pos,
            ds => {
                return Err(ShuttleError::NoDroplet {
                    electrode,
                    found: ds.len(),
                });
            }
        };
        let target = if here == electrode { partner } else { electrode };
        let count = engine.health().count(i);
        let report = engine.actuate(Frame::of([target]))?;
        cycles += 1;
        if let Some(r) = report.refused {
            return Err(ShuttleError::Refused(r.to_string()));
        }
        let governed = match model {
            MoveModel::Source => here == electrode,
            MoveModel::Target => target == electrode,
        };
        if let (true, Some(m)) = (governed, report.moves.first()) {
            out.push(Observation { count, moved: m.moved });
        }
    }
    engine.all_off()?;
    Ok(out)
}
