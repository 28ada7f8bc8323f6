//! What a headless run is given: its counts and seed, the wear, the models of the learned
//! routers, an electrode driven below nominal, the store to record in and a progress callback.

use crate::chip::{Coord, CoordParseError};
use crate::profile::Profile;
use crate::route::{ModelFamily, RouterKind};
use crate::store::{RunInfo, StoreChoice};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The model files of the learned routers; `None` picks the shipped default of the chip's size.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ModelPaths {
    /// ONNX policy for rl, rl-raw and rl-online.
    pub rl: Option<PathBuf>,
    /// ONNX policy for rl-health and rl-twin.
    pub rl_health: Option<PathBuf>,
    /// Team manifest for marl.
    pub marl: Option<PathBuf>,
}

impl ModelPaths {
    /// The model given for `family`, if any.
    pub fn for_family(&self, family: ModelFamily) -> Option<&Path> {
        match family {
            ModelFamily::Rl => self.rl.as_deref(),
            ModelFamily::RlHealth => self.rl_health.as_deref(),
            ModelFamily::Marl => self.marl.as_deref(),
        }
    }

    /// The model given for `kind`'s family, if any.
    pub fn for_router(&self, kind: RouterKind) -> Option<&Path> {
        kind.model_family().and_then(|f| self.for_family(f))
    }
}

/// Told the number of units of work done since it was last told (tasks or games).
#[derive(Clone, Default)]
pub struct Progress(Option<Arc<dyn Fn(u64) + Send + Sync>>);

impl Progress {
    /// Progress reported to `tell`.
    pub fn new(tell: impl Fn(u64) + Send + Sync + 'static) -> Self {
        Self(Some(Arc::new(tell)))
    }

    /// One more unit done.
    pub fn tick(&self) {
        if let Some(tell) = &self.0 {
            tell(1);
        }
    }
}

impl std::fmt::Debug for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() {
            "Progress(told)"
        } else {
            "Progress(none)"
        })
    }
}

/// An electrode driven below nominal: `ROW,COL:VPP`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lowered {
    /// The electrode.
    pub at: Coord,
    /// Its drive, Vpp.
    pub vpp: f64,
}

/// Why a `--lower` text is not `ROW,COL:VPP`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LoweredParseError {
    /// No colon before the voltage.
    #[error("'{0}' is not ROW,COL:VPP")]
    Shape(String),
    /// The electrode part is not a coordinate.
    #[error(transparent)]
    Coord(#[from] CoordParseError),
    /// The voltage is not a number.
    #[error("'{text}': '{vpp}' is not a voltage")]
    Vpp {
        /// The whole text.
        text: String,
        /// The voltage part.
        vpp: String,
    },
}

impl std::str::FromStr for Lowered {
    type Err = LoweredParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (at, vpp) = s.split_once(':').ok_or_else(|| LoweredParseError::Shape(s.into()))?;
        let vpp = vpp.trim().parse().map_err(|_| LoweredParseError::Vpp {
            text: s.into(),
            vpp: vpp.into(),
        })?;
        Ok(Lowered { at: at.parse()?, vpp })
    }
}

/// Settings of one headless run of one router.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Routing tasks (or games) to run, one after another on the same (wearing) chip.
    pub tasks: usize,
    /// Seed of the chip's wear, the tasks and the move outcomes.
    pub seed: u64,
    /// Overrides the profile's fraction of degrading electrodes.
    pub degrade_frac: Option<f64>,
    /// Cycles after which a task is abandoned (counted as incomplete, at this many cycles).
    pub cycle_cap: u64,
    /// Models for the learned routers.
    pub models: ModelPaths,
    /// An electrode driven below nominal (degradation injection).
    pub lowered: Option<Lowered>,
    /// Told of each task done.
    pub progress: Progress,
    /// The store to record the run in, with the run's description.
    pub store: Option<(StoreChoice, RunInfo)>,
}

impl RunSpec {
    /// Defaults for `profile`: cap of 20·(rows + cols) cycles per task.
    pub fn for_profile(profile: &Profile, tasks: usize, seed: u64) -> Self {
        Self {
            tasks,
            seed,
            degrade_frac: None,
            cycle_cap: 20 * (profile.grid.rows + profile.grid.cols) as u64,
            models: ModelPaths::default(),
            lowered: None,
            progress: Progress::default(),
            store: None,
        }
    }
}
