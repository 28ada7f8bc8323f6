//! The routers by kind: one enum names every router, says which model family it needs and
//! whether it learns, and builds it. Nothing else matches on a router's name.

use super::planners::{CostRouter, HealthSource, StaticRouter};
use super::spacetime::SpaceTimeRouter;
use super::{RouteError, Router, online, rl, twin};
use std::fmt;
use std::path::{Path, PathBuf};

/// Every router the console and the headless commands can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum RouterKind {
    /// The paper's baseline: a fixed shortest path around modules on the healthy chip.
    Static,
    /// Minimum expected cycles on the health estimate, replanned every cycle.
    Adaptive,
    /// The same on the simulator's true health (simulation only).
    Oracle,
    /// An ONNX policy with the revisit guard.
    Rl,
    /// The bare policy: its best legal move, no guard.
    RlRaw,
    /// `rl` that keeps learning on the chip with PPO.
    RlOnline,
    /// The 4-channel policy that sees the health estimate.
    RlHealth,
    /// `rl-health` fine-tuned on a digital twin of the chip.
    RlTwin,
    /// Prioritized space-time planning of all routed droplets at once (the multi-droplet
    /// baseline) on the health estimate's expected cycles.
    SpaceTime,
    /// Multi-agent policies trained on games of several droplets (`dmfb train --agents`).
    Marl,
}

/// The two families of shipped policies (`models/FAMILY-NxN.onnx`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ModelFamily {
    /// 3-channel policies (`--model`).
    Rl,
    /// 4-channel policies that see the health estimate (`--health-model`).
    RlHealth,
    /// Multi-agent teams: a manifest naming 5- or 6-channel policies (`--team-model`).
    Marl,
}

impl ModelFamily {
    /// The file-name prefix of the family's shipped models.
    pub fn prefix(self) -> &'static str {
        match self {
            ModelFamily::Rl => "rl",
            ModelFamily::RlHealth => "rl-health",
            ModelFamily::Marl => "marl",
        }
    }

    /// The command-line flag that names a model of this family in `sim` and `eval`.
    pub fn flag(self) -> &'static str {
        match self {
            ModelFamily::Rl => "--model",
            ModelFamily::RlHealth => "--health-model",
            ModelFamily::Marl => "--team-model",
        }
    }
}

impl RouterKind {
    /// Every kind, in the order the console cycles through them.
    pub const ALL: [RouterKind; 10] = [
        RouterKind::Static,
        RouterKind::Adaptive,
        RouterKind::Oracle,
        RouterKind::Rl,
        RouterKind::RlRaw,
        RouterKind::RlOnline,
        RouterKind::RlHealth,
        RouterKind::RlTwin,
        RouterKind::SpaceTime,
        RouterKind::Marl,
    ];

    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            RouterKind::Static => "static",
            RouterKind::Adaptive => "adaptive",
            RouterKind::Oracle => "oracle",
            RouterKind::Rl => "rl",
            RouterKind::RlRaw => "rl-raw",
            RouterKind::RlOnline => "rl-online",
            RouterKind::RlHealth => "rl-health",
            RouterKind::RlTwin => "rl-twin",
            RouterKind::SpaceTime => "space-time",
            RouterKind::Marl => "marl",
        }
    }

    /// The policy family the router runs, if it runs one.
    pub fn model_family(self) -> Option<ModelFamily> {
        match self {
            RouterKind::Static | RouterKind::Adaptive | RouterKind::Oracle | RouterKind::SpaceTime => None,
            RouterKind::Rl | RouterKind::RlRaw | RouterKind::RlOnline => Some(ModelFamily::Rl),
            RouterKind::RlHealth | RouterKind::RlTwin => Some(ModelFamily::RlHealth),
            RouterKind::Marl => Some(ModelFamily::Marl),
        }
    }

    /// Whether the router keeps learning while it routes.
    pub fn learns(self) -> bool {
        matches!(self, RouterKind::RlOnline | RouterKind::RlTwin)
    }

    /// The next kind in [`RouterKind::ALL`], wrapping round.
    pub fn next(self) -> Self {
        let k = Self::ALL.iter().position(|x| *x == self).unwrap_or(0);
        Self::ALL[(k + 1) % Self::ALL.len()]
    }

    /// Builds the router for a `rows`×`cols` chip, loading its policy from `model` or the
    /// smallest shipped model that fits; with `lockstep`, a learning router waits for each
    /// update it asks for (reproducible headless runs), else it learns without stalling a cycle.
    pub fn build(
        self,
        model: Option<&Path>,
        rows: usize,
        cols: usize,
        lockstep: bool,
    ) -> Result<Box<dyn Router>, RouteError> {
        let Some(family) = self.model_family() else {
            return Ok(match self {
                RouterKind::Static => Box::new(StaticRouter::default()),
                RouterKind::Oracle => Box::new(CostRouter::new(HealthSource::Truth)),
                RouterKind::SpaceTime => Box::new(SpaceTimeRouter::default()),
                _ => Box::new(CostRouter::new(HealthSource::Estimate)),
            });
        };
        if family == ModelFamily::Marl {
            return Ok(Box::new(super::marl::build(model, rows, cols)?));
        }
        let path = match model {
            Some(p) => p.to_path_buf(),
            None => default_model(family, rows, cols)?,
        };
        let policy = load_fitting(&path, rows, cols, family)?;
        Ok(match self {
            RouterKind::RlOnline => Box::new(online::OnlineRlRouter::new(policy, lockstep)?),
            RouterKind::RlTwin => Box::new(twin::TwinRouter::new(policy, lockstep)?),
            RouterKind::RlRaw => Box::new(rl::RlRouter::raw(policy)),
            _ => Box::new(rl::RlRouter::new(policy)),
        })
    }
}

impl fmt::Display for RouterKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What a user should hear about the policy at `path` for `family` when it is loaded: a policy
/// whose logits never differ. A file of the wrong family is refused.
pub fn model_warnings(path: &Path, family: ModelFamily) -> Result<Vec<String>, RouteError> {
    if family == ModelFamily::Marl {
        return Ok(Vec::new());
    }
    let policy = rl::Policy::load(path)?;
    check_family(&policy, path, family)?;
    Ok(policy
        .ignores_its_input()
        .then(|| {
            format!(
                "{}: its action logits are equal whatever the chip shows: it cannot choose a move, so its droplets wander (expect many times the shortest path)",
                path.display()
            )
        })
        .into_iter()
        .collect())
}

/// A `rl-health` policy sees wear (4 channels); a 3-channel one would run blind to it.
fn check_family(policy: &rl::Policy, path: &Path, family: ModelFamily) -> Result<(), RouteError> {
    if family == ModelFamily::RlHealth && policy.shape.channels != 4 {
        return Err(RouteError::Model {
            path: path.display().to_string(),
            reason: format!(
                "has {} input channels; rl-health and rl-twin take 4-channel policies (droplet, destination, blocked, wear): a 3-channel one is for rl (--model)",
                policy.shape.channels
            ),
        });
    }
    Ok(())
}

/// Loads the policy at `path` and checks that it serves a `rows`×`cols` chip as `family`.
fn load_fitting(path: &Path, rows: usize, cols: usize, family: ModelFamily) -> Result<rl::Policy, RouteError> {
    let policy = rl::Policy::load(path)?;
    check_family(&policy, path, family)?;
    if policy.shape.channels > 4 {
        return Err(RouteError::Model {
            path: path.display().to_string(),
            reason: format!(
                "has {} input channels, a team policy (run it with --router marl --team-model MANIFEST); rl takes 3, rl-health 4",
                policy.shape.channels
            ),
        });
    }
    if policy.shape.height < rows || policy.shape.width < cols {
        return Err(RouteError::Model {
            path: path.display().to_string(),
            reason: format!(
                "serves chips up to {}x{}, this chip is {rows}x{cols}",
                policy.shape.height, policy.shape.width
            ),
        });
    }
    Ok(policy)
}

/// Where the learned routers look for their default models: `$DMFB_MODELS`, else `models/`
/// in the working directory, else the `models/` of the source tree the binary was built from.
pub fn models_dir() -> PathBuf {
    if let Ok(d) = std::env::var("DMFB_MODELS") {
        return d.into();
    }
    let local = PathBuf::from("models");
    if local.is_dir() {
        local
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("models")
    }
}

/// The smallest shipped model of `family` that serves a `rows`×`cols` chip.
pub fn default_model(family: ModelFamily, rows: usize, cols: usize) -> Result<PathBuf, RouteError> {
    let side = rows.max(cols);
    let dir = models_dir();
    let prefix = family.prefix();
    for size in [10, 20, 30, 35] {
        let p = dir.join(format!("{prefix}-{size}x{size}.onnx"));
        if size >= side && p.exists() {
            return Ok(p);
        }
    }
    Err(RouteError::Unavailable {
        router: prefix.to_string(),
        reason: format!(
            "no {prefix} model for a {rows}x{cols} chip in {} (train one with dmfb train, or pass {})",
            dir.display(),
            family.flag()
        ),
    })
}
