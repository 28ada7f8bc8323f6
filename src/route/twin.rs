//! The `rl-twin` router: `rl-health` with digital-twin fine-tuning. It routes as `rl-health`
//! does (the health estimate in the 4th channel, revisit guard included); whenever the estimate
//! has moved since the last round, and at least [`TWIN_GAP_CYCLES`] cycles after it, a
//! background thread fine-tunes the policy on a simulator of this chip whose electrodes succeed
//! with the estimated health: random tasks and modules on the chip's own array, DAgger imitation
//! of the least-expected-cycles teacher (the recipe that trained `rl-health`), then an ONNX
//! export that the router swaps in at the start of a cycle without waiting. In lockstep mode
//! (`dmfb eval`) the router waits for each round, so results do not depend on timing.

use super::learner::{Learner, Reply, export_or_discard, export_policy, learner_checkpoint};
use super::rl::{Policy, RlRouter};
use super::{LearningStats, RouteError, RouteView, Router, RouterKind};
use crate::chip::{Coord, Grid};
use crate::rl::config::{PpoConfig, TrainSpec};
use crate::rl::env::{RoutingEnv, WearMode};
use crate::rl::ppo::Trainer;
use crate::sim::stream_seed;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender};

/// Fewest routing cycles between two fine-tuning rounds.
pub const TWIN_GAP_CYCLES: u64 = 250;
/// A round starts only once some electrode's estimated health moved by this much since the
/// last one (so a healthy chip is never fine-tuned for nothing).
pub const TWIN_MIN_CHANGE: f64 = 0.05;
/// Twin environments stepped together in a round.
pub const TWIN_ENVS: usize = 8;
/// Steps per twin environment in a round (8 × 64 = 512 imitation steps a round).
pub const TWIN_STEPS: usize = 64;
/// Learning rate of the rounds: a third of training's imitation rate, since a trained policy
/// is being adjusted (at 1e-3 its distance to the teacher jumped up and down from round to
/// round; tests/it/twin.rs measures it).
pub const TWIN_LR: f64 = 3e-4;

/// One fine-tuning job: the chip's array and its health estimate now.
struct Job {
    grid: Grid,
    health: Vec<f64>,
}

/// What a round gives back.
struct Round {
    policy: Policy,
    steps: u64,
    episodes: u64,
    mean_reward: f64,
}

/// The router.
pub struct TwinRouter {
    inner: RlRouter,
    cycles_since: u64,
    /// The estimate the last round was given (all healthy before the first).
    last_sent: Vec<f64>,
    learner: Learner<Job, Round>,
}

impl std::fmt::Debug for TwinRouter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "TwinRouter({:?}, {:?})", self.inner, self.learner.stats)
    }
}

impl TwinRouter {
    /// A router over a 4-channel `policy`, fine-tuning from the burn checkpoint beside its file;
    /// `lockstep` waits for each round.
    pub fn new(policy: Policy, lockstep: bool) -> Result<Self, RouteError> {
        let bad = |reason: String| RouteError::Model {
            path: policy.path.display().to_string(),
            reason,
        };
        if policy.shape.channels != 4 {
            return Err(bad(format!(
                "rl-twin fine-tunes a 4-channel (health) policy, this one has {}",
                policy.shape.channels
            )));
        }
        let ckpt = learner_checkpoint(&policy, RouterKind::RlTwin)?;
        let (model, size) = (policy.path.clone(), policy.shape.height);
        let learner = Learner::spawn(RouterKind::RlTwin, lockstep, move |jobs, back| {
            learn(model, ckpt, size, jobs, back)
        })?;
        Ok(Self {
            inner: RlRouter::named(policy, RouterKind::RlTwin),
            cycles_since: 0,
            last_sent: Vec::new(),
            learner,
        })
    }

    /// Takes in a finished round, waiting for it in lockstep mode.
    fn swap_in(&mut self) -> Result<(), RouteError> {
        if let Some(round) = self.learner.take()? {
            self.inner.set_policy(round.policy);
            let stats = &mut self.learner.stats;
            stats.transitions += round.steps;
            stats.episodes += round.episodes;
            stats.recent_reward = round.mean_reward;
        }
        Ok(())
    }

    /// Starts a round when the estimate moved enough and the gap since the last has passed.
    fn maybe_send(&mut self, view: &RouteView) {
        let cells = view.grid.len();
        if self.last_sent.len() != cells {
            self.last_sent = vec![1.0; cells];
        }
        if !self.learner.ready() || self.cycles_since < TWIN_GAP_CYCLES {
            return;
        }
        let health: Vec<f64> = (0..cells).map(|i| view.health.mean(i)).collect();
        let moved = health
            .iter()
            .zip(&self.last_sent)
            .any(|(h, l)| (h - l).abs() > TWIN_MIN_CHANGE);
        if !moved {
            return;
        }
        let job = Job {
            grid: view.grid.clone(),
            health: health.clone(),
        };
        if self.learner.send(job) {
            self.last_sent = health;
            self.cycles_since = 0;
        }
    }
}

impl Router for TwinRouter {
    fn kind(&self) -> RouterKind {
        RouterKind::RlTwin
    }

    fn decide(&mut self, view: &RouteView) -> Result<Vec<Option<Coord>>, RouteError> {
        self.swap_in()?;
        if self.learner.enabled() {
            self.cycles_since += 1;
            self.maybe_send(view);
            // In lockstep the round just asked for is taken in before this cycle's decision.
            self.swap_in()?;
        }
        self.inner.decide(view)
    }

    fn learning(&self) -> Option<LearningStats> {
        Some(self.learner.stats)
    }

    fn set_learning(&mut self, on: bool) -> Result<(), RouteError> {
        self.learner.set_enabled(on);
        Ok(())
    }
}

/// A fine-tuning run on [`TWIN_ENVS`] digital twins of the chip `grid` (its missing electrodes
/// fixed, moves succeeding with `health`) for a `size`×`size` 4-channel policy: imitation only,
/// [`TWIN_STEPS`] per twin a round at [`TWIN_LR`]. Fresh weights: load a checkpoint to fine-tune.
pub fn twin_trainer(grid: &Grid, health: &[f64], size: usize) -> Trainer {
    let spec = TrainSpec {
        size,
        channels: 4,
        wear: WearMode::Twin,
        steps: u64::MAX,
        seed: 1,
        eval_every: u64::MAX,
        imitate_steps: u64::MAX,
        min_chip: size,
        modules: true,
        hidden: 0,
    };
    let cfg = PpoConfig {
        envs: TWIN_ENVS,
        n_steps: TWIN_STEPS,
        imitate_lr: TWIN_LR,
        ..PpoConfig::default()
    };
    let fixed = grid.missing_mask().to_vec();
    let envs = (0..TWIN_ENVS)
        .map(|k| RoutingEnv::twin(grid.clone(), fixed.clone(), health, size, 4, stream_seed(11, k as u64)))
        .collect();
    Trainer::with_envs(spec, cfg, envs)
}

/// The twin thread: on each job, one round of imitation on twins of the chip under the job's
/// health, continuing from the previous round (the first from the checkpoint); exported and
/// reloaded through tract. Runs until the router is dropped.
fn learn(model: PathBuf, ckpt: PathBuf, size: usize, jobs: Receiver<Job>, back: Sender<Reply<Round>>) {
    let file = std::env::temp_dir().join(format!("dmfb-twin-{}-{:p}.onnx", std::process::id(), &model));
    let mut trainer: Option<(Grid, Trainer)> = None;
    for job in jobs {
        if trainer.as_ref().is_none_or(|(g, _)| *g != job.grid) {
            let mut t = twin_trainer(&job.grid, &job.health, size);
            if let Err(e) = t.resume(&ckpt) {
                let _ = back.send(Err(e.into()));
                return;
            }
            t.steps_done = 0;
            trainer = Some((job.grid.clone(), t));
        }
        let Some((_, t)) = trainer.as_mut() else { return };
        t.set_health(&job.health);
        let (before, weights) = (t.steps_done, t.model().clone());
        t.iterate();
        let (episodes, mean_reward) = t.take_episodes();
        let result =
            export_or_discard(t, weights, |net| export_policy(net, 4, size, &file, &model)).map(|policy| Round {
                policy,
                steps: t.steps_done - before,
                episodes,
                mean_reward,
            });
        if back.send(result).is_err() {
            return;
        }
    }
}
