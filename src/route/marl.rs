//! The `marl` router: multi-agent policies (a team manifest's ONNX files, one per agent or one
//! shared) run by tract. Each cycle the routed droplets, in id order, are the team's agents
//! 0, 1, …; the team chosen is the smallest loaded one with room for them all (else the largest,
//! agents reused in turn). Each droplet's team observation sees the other droplets and their
//! destinations. When its policy ranks staying above every legal move the droplet waits, up to
//! [`MAX_POLICY_HOLDS`] cycles in a row and [`MAX_TASK_HOLDS`] in a task, and never all of them
//! at once; else its legal moves are tried best first, with the revisit guard of `rl`. The joint
//! move is coordinated so it keeps the fluidic rules.

use super::rl::{Policy, RevisitGuard, legal_by_logit};
use super::spacetime::SpaceTimeRouter;
use super::{DropletView, RouteError, RouteView, Router, RouterKind, coordinate};
use crate::chip::{Coord, DropletId, Grid};
use crate::health::HealthEstimate;
use crate::profile::MoveModel;
use crate::rl::encode::{ObsShape, TeamInput, encode_team};
use crate::rl::team::env::{STAY, TeamTeacher};
use crate::rl::team::manifest::TeamManifest;
use crate::rl::team::train::Scheme;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One loaded team.
#[derive(Debug, Clone)]
pub struct Team {
    /// Agents it was trained for.
    pub agents: usize,
    /// How its agents share policies.
    pub scheme: Scheme,
    /// Its policies (one per agent, or one shared).
    pub policies: Vec<Policy>,
    /// The manifest it came from.
    pub path: PathBuf,
}

fn bad(path: &Path, reason: impl std::fmt::Display) -> RouteError {
    RouteError::Model {
        path: path.display().to_string(),
        reason: reason.to_string(),
    }
}

impl Team {
    /// Loads the team of the manifest at `path` and checks that it serves a `rows`×`cols` chip.
    pub fn load(path: &Path, rows: usize, cols: usize) -> Result<Self, RouteError> {
        let m = TeamManifest::load(path, RouterKind::Marl.name()).map_err(|e| RouteError::Model {
            path: path.display().to_string(),
            reason: match e {
                crate::rl::TrainError::Manifest { reason, .. } => reason,
                crate::rl::TrainError::Io { source, .. } => source.to_string(),
                other => other.to_string(),
            },
        })?;
        let mut policies = Vec::with_capacity(m.policies.len());
        for p in m.policy_paths(path) {
            let policy = Policy::load(&p)?;
            let s = policy.shape;
            if s.channels != 5 && s.channels != 6 {
                return Err(bad(
                    &p,
                    format!("has {} input channels; a team policy has 5 or 6", s.channels),
                ));
            }
            if s.height < rows || s.width < cols {
                return Err(bad(
                    &p,
                    format!(
                        "serves chips up to {}x{}, this chip is {rows}x{cols}",
                        s.height, s.width
                    ),
                ));
            }
            policies.push(policy);
        }
        if policies.windows(2).any(|w| w[0].shape != w[1].shape) {
            return Err(bad(path, "its policies take different observation shapes"));
        }
        Ok(Self {
            agents: m.agents,
            scheme: m.scheme,
            policies,
            path: path.to_path_buf(),
        })
    }

    fn shape(&self) -> ObsShape {
        self.policies[0].shape
    }

    /// The policy the `k`-th routed droplet acts with.
    fn policy_for(&self, k: usize) -> &Policy {
        &self.policies[self.scheme.policy_of(k % self.agents)]
    }
}

/// Cycles in a row a droplet may hold on its policy's word before its legal moves are tried
/// regardless.
pub const MAX_POLICY_HOLDS: u32 = 3;
/// Cycles in all a droplet may hold on its policy's word during one task; after that it routes
/// as `rl` does (so two policies that wait for each other cannot keep a task open for good).
pub const MAX_TASK_HOLDS: u32 = 6;

/// A droplet waits on its policy's word only with another routed droplet this close (Chebyshev
/// distance in electrodes): waiting lets another pass, and far from every other it only loses
/// cycles.
pub const YIELD_RANGE: usize = 3;

/// A droplet's holds on its policy's word: its task's destination, holds in a row, holds in all.
type Holds = (Coord, u32, u32);

/// The router over one or more teams.
#[derive(Debug)]
pub struct MarlRouter {
    teams: Vec<Team>,
    guard: RevisitGuard,
    obs: Vec<f32>,
    holds: BTreeMap<DropletId, Holds>,
}

/// Whether a team policy ranks staying above every legal move.
fn prefers_staying(view: &RouteView, pos: Coord, logits: &[f32]) -> bool {
    let stay = logits.get(STAY).copied().unwrap_or(f32::NEG_INFINITY);
    legal_by_logit(view, pos, logits)
        .first()
        .and_then(|t| pos.dir_to(*t))
        .is_none_or(|d| logits[d.index()] <= stay)
}

impl MarlRouter {
    /// A router over `teams` (at least one).
    pub fn new(mut teams: Vec<Team>) -> Result<Self, RouteError> {
        if teams.is_empty() {
            return Err(RouteError::Unavailable {
                router: RouterKind::Marl.to_string(),
                reason: "no team model given".into(),
            });
        }
        teams.sort_by_key(|t| t.agents);
        Ok(Self {
            obs: Vec::new(),
            holds: BTreeMap::new(),
            teams,
            guard: RevisitGuard::default(),
        })
    }

    /// The teams loaded, fewest agents first.
    pub fn teams(&self) -> &[Team] {
        &self.teams
    }

    /// The team for `routed` droplets at once.
    fn team_for(&self, routed: usize) -> &Team {
        self.teams
            .iter()
            .find(|t| t.agents >= routed)
            .unwrap_or_else(|| &self.teams[self.teams.len() - 1])
    }
}

/// Whether the droplet is being routed somewhere it is not yet.
fn routed(d: &DropletView) -> bool {
    d.dest.is_some_and(|g| g != d.pos)
}

impl Router for MarlRouter {
    fn kind(&self) -> RouterKind {
        RouterKind::Marl
    }

    fn decide(&mut self, view: &RouteView) -> Result<Vec<Option<Coord>>, RouteError> {
        self.guard.observe(view.droplets);
        let mut order: Vec<usize> = (0..view.droplets.len())
            .filter(|&i| routed(&view.droplets[i]))
            .collect();
        order.sort_by_key(|&i| view.droplets[i].id);
        let team = self.team_for(order.len()).clone();
        let shape = team.shape();
        if view.grid.rows() > shape.height || view.grid.cols() > shape.width {
            return Err(bad(
                &team.path,
                format!("serves chips up to {}x{}", shape.height, shape.width),
            ));
        }
        let positions: Vec<Coord> = view.droplets.iter().map(|d| d.pos).collect();
        let dests: Vec<Option<Coord>> = view.droplets.iter().map(|d| d.dest.filter(|_| routed(d))).collect();
        let health: Vec<f64> = (0..view.grid.len()).map(|i| view.health.mean(i)).collect();
        self.obs.resize(shape.len(), 0.0);
        let mut candidates = vec![Vec::new(); view.droplets.len()];
        let mut staying = 0;
        for (k, &i) in order.iter().enumerate() {
            let input = TeamInput {
                grid: view.grid,
                blocked: view.blocked,
                droplets: &positions,
                dests: &dests,
                me: i,
                health: Some(&health),
            };
            encode_team(&input, shape, &mut self.obs);
            let logits = team.policy_for(k).logits(&self.obs)?;
            let d = &view.droplets[i];
            let dest = d.dest.unwrap_or(d.pos);
            let held = self.holds.entry(d.id).or_insert((dest, 0, 0));
            if held.0 != dest {
                *held = (dest, 0, 0);
            }
            // A droplet may wait while another moves; when all would, the last one in id order
            // moves (so a team cannot wait for each other for good).
            let all_would_stay = staying == k && k + 1 == order.len();
            // Waiting is for letting another droplet pass: only near one.
            let near = view
                .droplets
                .iter()
                .any(|o| o.id != d.id && routed(o) && o.pos.chebyshev(d.pos) <= YIELD_RANGE);
            let may_hold = near && held.1 < MAX_POLICY_HOLDS && held.2 < MAX_TASK_HOLDS;
            if prefers_staying(view, d.pos, &logits) && may_hold && !all_would_stay {
                held.1 += 1;
                held.2 += 1;
                staying += 1;
                continue;
            }
            held.1 = 0;
            let ranked = legal_by_logit(view, d.pos, &logits);
            candidates[i] = self.guard.order(d.id, ranked);
        }
        self.holds
            .retain(|id, _| view.droplets.iter().any(|d| d.id == *id && routed(d)));
        Ok(coordinate(view.droplets, &candidates))
    }
}

/// Every shipped team manifest (`models/marl-NxN-K.json`) of the smallest size that serves a
/// `rows`×`cols` chip.
pub fn default_teams(rows: usize, cols: usize) -> Result<Vec<PathBuf>, RouteError> {
    let side = rows.max(cols);
    let dir = super::models_dir();
    for size in [10, 20, 30, 35] {
        if size < side {
            continue;
        }
        let found: Vec<PathBuf> = (1..=8)
            .map(|k| dir.join(format!("marl-{size}x{size}-{k}.json")))
            .filter(|p| p.exists())
            .collect();
        if !found.is_empty() {
            return Ok(found);
        }
    }
    Err(RouteError::Unavailable {
        router: RouterKind::Marl.to_string(),
        reason: format!(
            "no team model for a {rows}x{cols} chip in {} (train one with dmfb train --agents, or pass --team-model)",
            dir.display()
        ),
    })
}

/// The `marl` router over the team at `manifest`, or over every shipped team that fits.
pub fn build(manifest: Option<&Path>, rows: usize, cols: usize) -> Result<MarlRouter, RouteError> {
    let paths = match manifest {
        Some(p) => vec![p.to_path_buf()],
        None => default_teams(rows, cols)?,
    };
    let teams = paths
        .iter()
        .map(|p| Team::load(p, rows, cols))
        .collect::<Result<Vec<_>, _>>()?;
    MarlRouter::new(teams)
}

/// The space-time planner as a team's teacher (`dmfb train --agents N --imitate-steps S`): its
/// moves on a healthy estimate label the states the team visits.
#[derive(Debug)]
pub struct PlannerTeacher {
    planner: SpaceTimeRouter,
    health: HealthEstimate,
}

impl PlannerTeacher {
    /// A teacher for chips of `cells` electrodes.
    pub fn new(cells: usize) -> Self {
        Self {
            planner: SpaceTimeRouter::default(),
            health: HealthEstimate::new(cells),
        }
    }
}

impl TeamTeacher for PlannerTeacher {
    fn moves(
        &mut self,
        grid: &Grid,
        blocked: &[bool],
        droplets: &[Coord],
        dests: &[Option<Coord>],
    ) -> Vec<Option<Coord>> {
        if self.health.counts().len() != grid.len() {
            self.health = HealthEstimate::new(grid.len());
        }
        let views: Vec<DropletView> = droplets
            .iter()
            .zip(dests)
            .enumerate()
            .map(|(k, (&pos, &dest))| DropletView {
                id: k as DropletId,
                pos,
                dest,
            })
            .collect();
        let view = RouteView {
            grid,
            blocked,
            droplets: &views,
            health: &self.health,
            truth: None,
            move_model: MoveModel::Source,
        };
        self.planner
            .decide(&view)
            .unwrap_or_else(|_| vec![None; droplets.len()])
    }

    fn reset(&mut self) {
        self.planner = SpaceTimeRouter::default();
    }
}
