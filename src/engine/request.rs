//! Operator requests the engine refuses before anything reaches the board: a destination off
//! the array or inside a module, an unknown droplet, a drive voltage the bench cannot give.

use crate::board::BoardError;
use crate::chip::{Coord, DropletId};
use crate::profile::{Drive, Lowering, Profile};

/// Why the engine refused a request; nothing was energised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RequestError {
    /// A destination that is not an electrode.
    #[error("destination {0} is not an electrode of this chip")]
    NotAnElectrode(Coord),
    /// Routing without a sensor: the engine cannot see where droplets are.
    #[error("open loop: no sensor sees the droplets, so routing is refused (manual frames and voltages work)")]
    OpenLoop,
    /// A destination inside a module.
    #[error("destination {0} lies inside a module")]
    InsideModule(Coord),
    /// A droplet the engine does not track.
    #[error("no droplet #{0}")]
    NoDroplet(DropletId),
    /// An electrode that is not on this chip.
    #[error("electrode {0} is not on this chip")]
    OffChip(Coord),
    /// The bench has no way to lower a voltage.
    #[error("this bench cannot lower an electrode's voltage (drive.lowering = 'none')")]
    NoLowering,
    /// A rail bench gives the nominal drive or the rail, nothing between.
    #[error("'{vpp}' Vpp: this bench switches electrodes between {nominal} and the {rail} Vpp rail only")]
    OffRail {
        /// The asked voltage.
        vpp: f64,
        /// The nominal drive.
        nominal: f64,
        /// The rail's voltage.
        rail: f64,
    },
    /// A duty-cycle bench gives voltages between the profile's minimum and the nominal drive.
    #[error("'{vpp}' Vpp is outside the allowed {min}..{max} Vpp")]
    OutOfRange {
        /// The asked voltage.
        vpp: f64,
        /// The lowest allowed.
        min: f64,
        /// The highest allowed (the nominal drive).
        max: f64,
    },
    /// A rail bench lowers only the electrodes wired to a rail relay.
    #[error(
        "electrode {0} has no rail relay in the profile's wiring (wiring.rail_bits lists the electrodes this bench can lower)"
    )]
    NoRailRelay(Coord),
    /// The board refused the setting.
    #[error(transparent)]
    Board(#[from] BoardError),
    /// The store could not keep the setting (the store's message).
    #[error("{0}")]
    Journal(String),
}

/// Checks that the bench described by `profile` can drive electrode `c` at `vpp`: the
/// drive's lowering allows the voltage, and on a rail bench the wiring has `c`'s rail relay
/// (the simulator holds to the same wiring, so what a session does can be done on the bench).
pub(super) fn check_voltage(profile: &Profile, c: Coord, vpp: f64) -> Result<(), RequestError> {
    let drive = &profile.drive;
    if (vpp - drive.vpp).abs() < 1e-9 {
        return Ok(());
    }
    check_level(drive, vpp)?;
    let wired = || {
        profile
            .wiring_or_default()
            .rail_bits
            .iter()
            .any(|e| (e[0], e[1]) == (c.row, c.col))
    };
    match drive.lowering {
        Lowering::Rail { .. } if !wired() => Err(RequestError::NoRailRelay(c)),
        _ => Ok(()),
    }
}

/// Checks that the bench described by `drive` can give `vpp` at all.
fn check_level(drive: &Drive, vpp: f64) -> Result<(), RequestError> {
    match drive.lowering {
        Lowering::None => Err(RequestError::NoLowering),
        Lowering::Rail { rail_vpp } if (vpp - rail_vpp).abs() > 1e-9 => Err(RequestError::OffRail {
            vpp,
            nominal: drive.vpp,
            rail: rail_vpp,
        }),
        Lowering::DutyCycle if !(vpp.is_finite() && vpp >= drive.vpp_min && vpp <= drive.vpp) => {
            Err(RequestError::OutOfRange {
                vpp,
                min: drive.vpp_min,
                max: drive.vpp,
            })
        }
        _ => Ok(()),
    }
}
