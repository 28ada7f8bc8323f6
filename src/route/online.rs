//! The `rl-online` router, the paper's way of adapting to wear: the `rl` policy routes, every
//! move it makes on the chip becomes a PPO transition (the paper's rewards, computed from where
//! the droplet really is next cycle), and a background thread runs PPO updates from the model's
//! burn checkpoint and hands back a new tract policy, which the router swaps in at the start of
//! a cycle without waiting for it. In lockstep mode (used by `dmfb eval`, for reproducible
//! tables) the router waits for each update it has asked for, so results do not depend on timing.
//! It acts as `rl` does, revisit guard included.

pub use super::learner::checkpoint_for;
use super::learner::{Learner, Reply, export_or_discard, export_policy, learner_checkpoint};
use super::rl::{Policy, RevisitGuard, encode_droplet, legal_by_logit};
use super::{DropletView, LearningStats, RouteError, RouteView, Router, RouterKind, coordinate};
use crate::chip::paths::bfs_distances;
use crate::chip::{Coord, Dir, DropletId};
use crate::rl::config::{PpoConfig, TrainSpec};
use crate::rl::env::{REWARD_ARRIVE, REWARD_CLOSER, REWARD_FARTHER, REWARD_SAME};
use crate::rl::ppo::Trainer;
use crate::rl::rollout::{Rollout, Trajectory};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender};

/// Transitions per PPO update.
pub const ONLINE_BATCH: usize = 256;
/// Learning rate of the online updates. Lower than the paper's 2.5e-4: with burn's Adam, 16
/// minibatch steps at 2.5e-4 moved a trained policy's logits by several units.
pub const ONLINE_LR: f64 = 5e-5;
/// Passes over each batch (fewer than offline training: the chip's transitions are few and
/// correlated, and each pass costs a cycle's worth of compute per transition).
pub const ONLINE_EPOCHS: usize = 2;
/// An update stops its epochs once the policy moved this far (mean KL), so a few hundred
/// transitions from one chip cannot undo what training learned.
pub const ONLINE_TARGET_KL: f32 = 0.01;

/// A decision waiting for its outcome next cycle.
#[derive(Debug, Clone)]
struct Pending {
    obs: Vec<f32>,
    logps: [f32; 4],
    action: usize,
    value: f32,
    dest: Coord,
    dist_before: u32,
}

/// A finished transition of one droplet.
#[derive(Debug, Clone)]
struct Transition {
    obs: Vec<f32>,
    action: usize,
    logp: f32,
    value: f32,
    reward: f32,
    done: bool,
}

/// The router.
pub struct OnlineRlRouter {
    policy: Policy,
    pending: BTreeMap<DropletId, Pending>,
    trajectories: BTreeMap<DropletId, Vec<Transition>>,
    recorded: usize,
    learner: Learner<Rollout, Policy>,
    /// Open episodes: the destination and the reward so far.
    episode_reward: BTreeMap<DropletId, (Coord, f64)>,
    recent: Vec<f64>,
    guard: RevisitGuard,
}

impl std::fmt::Debug for OnlineRlRouter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "OnlineRlRouter({:?}, {:?})", self.policy, self.learner.stats)
    }
}

impl OnlineRlRouter {
    /// A router over `policy`, learning from the checkpoint beside its file; `lockstep` waits
    /// for each update.
    pub fn new(policy: Policy, lockstep: bool) -> Result<Self, RouteError> {
        if policy.shape.channels != 3 {
            return Err(RouteError::Model {
                path: policy.path.display().to_string(),
                reason: format!(
                    "rl-online routes a 3-channel policy, this one has {}",
                    policy.shape.channels
                ),
            });
        }
        let ckpt = learner_checkpoint(&policy, RouterKind::RlOnline)?;
        let shape = policy.shape;
        let model = policy.path.clone();
        let learner = Learner::spawn(RouterKind::RlOnline, lockstep, move |batches, back| {
            learn(model, ckpt, shape.channels, shape.height, batches, back)
        })?;
        Ok(Self {
            policy,
            pending: BTreeMap::new(),
            trajectories: BTreeMap::new(),
            recorded: 0,
            learner,
            episode_reward: BTreeMap::new(),
            recent: Vec::new(),
            guard: RevisitGuard::default(),
        })
    }

    /// What the learner has done.
    pub fn stats(&self) -> LearningStats {
        self.learner.stats
    }

    /// Takes in a finished update, waiting for it in lockstep mode.
    fn swap_in(&mut self) -> Result<(), RouteError> {
        if let Some(policy) = self.learner.take()? {
            self.policy = policy;
        }
        Ok(())
    }

    /// Ends the episodes of droplets that left the chip or were given another destination
    /// without arriving (an abandoned task): their reward so far joins the episode statistics.
    fn end_vanished_episodes(&mut self, view: &RouteView) {
        let gone: Vec<DropletId> = self
            .episode_reward
            .iter()
            .filter(|(id, (dest, _))| !view.droplets.iter().any(|d| d.id == **id && d.dest == Some(*dest)))
            .map(|(id, _)| *id)
            .collect();
        for id in gone {
            let total = self.episode_reward.remove(&id).map_or(0.0, |(_, t)| t);
            self.finish_episode(total);
        }
    }

    fn finish_episode(&mut self, total: f64) {
        self.recent.push(total);
        if self.recent.len() > 20 {
            self.recent.remove(0);
        }
        self.learner.stats.episodes += 1;
        self.learner.stats.recent_reward = self.recent.iter().sum::<f64>() / self.recent.len() as f64;
    }

    /// Turns each pending decision into a transition, from where the droplet is now.
    fn close_pending(&mut self, view: &RouteView) {
        let pending = std::mem::take(&mut self.pending);
        for (id, p) in pending {
            let now = view.droplets.iter().find(|d| d.id == id);
            let (reward, done) = match now {
                Some(d) if d.pos == p.dest => (REWARD_ARRIVE, true),
                Some(d) if d.dest == Some(p.dest) => {
                    let dist = bfs_distances(view.grid, view.blocked, p.dest);
                    let after = dist[view.grid.index(d.pos)];
                    let r = match after.cmp(&p.dist_before) {
                        std::cmp::Ordering::Less => REWARD_CLOSER,
                        std::cmp::Ordering::Equal => REWARD_SAME,
                        std::cmp::Ordering::Greater => REWARD_FARTHER,
                    };
                    (r, false)
                }
                // The droplet left the chip or was given another destination: the episode ends.
                _ => (REWARD_SAME, true),
            };
            let (_, total) = self.episode_reward.entry(id).or_insert((p.dest, 0.0));
            *total += f64::from(reward);
            if done {
                let t = self.episode_reward.remove(&id).map_or(0.0, |(_, t)| t);
                self.finish_episode(t);
            }
            self.trajectories.entry(id).or_default().push(Transition {
                obs: p.obs,
                action: p.action,
                logp: p.logps[p.action],
                value: p.value,
                reward,
                done,
            });
            self.recorded += 1;
            self.learner.stats.transitions += 1;
        }
    }

    /// Sends the recorded transitions (GAE per droplet, bootstrapped from the value of its new
    /// pending decision) to the learner.
    fn flush(&mut self) {
        let cfg = PpoConfig::default();
        let mut batch = Rollout::default();
        for (id, steps) in std::mem::take(&mut self.trajectories) {
            let mut t = Trajectory {
                bootstrap: self.pending.get(&id).map_or(0.0, |p| p.value),
                ..Trajectory::default()
            };
            for s in steps {
                t.obs.extend_from_slice(&s.obs);
                t.actions.push(s.action);
                t.logps.push(s.logp);
                t.values.push(s.value);
                t.rewards.push(s.reward);
                t.dones.push(s.done);
            }
            batch.append(&t, cfg.gamma, cfg.lambda);
        }
        self.recorded = 0;
        self.learner.send(batch);
    }

    fn rank(&self, view: &RouteView, d: &DropletView) -> Result<(Vec<Coord>, Option<Pending>), RouteError> {
        let Some(dest) = d.dest.filter(|g| *g != d.pos) else {
            return Ok((Vec::new(), None));
        };
        let grid = view.grid;
        let mut obs = vec![0.0; self.policy.shape.len()];
        encode_droplet(&self.policy, RouterKind::RlOnline, view, d, dest, None, &mut obs)?;
        let (logits, value) = self.policy.evaluate(&obs)?;
        let ranked = legal_by_logit(view, d.pos, &logits);
        let dist = bfs_distances(grid, view.blocked, dest);
        // Log-softmax over all four logits, as the trainer's policy.
        let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let z = logits.iter().map(|l| (l - max).exp()).sum::<f32>().ln() + max;
        let mut logps = [0f32; 4];
        for (k, l) in logits.iter().take(4).enumerate() {
            logps[k] = l - z;
        }
        let pending = Pending {
            obs,
            logps,
            action: 0,
            value,
            dest,
            dist_before: dist[grid.index(d.pos)],
        };
        Ok((ranked, Some(pending)))
    }
}

impl Router for OnlineRlRouter {
    fn kind(&self) -> RouterKind {
        RouterKind::RlOnline
    }

    fn decide(&mut self, view: &RouteView) -> Result<Vec<Option<Coord>>, RouteError> {
        self.swap_in()?;
        self.end_vanished_episodes(view);
        self.guard.observe(view.droplets);
        let mut candidates = Vec::with_capacity(view.droplets.len());
        let mut decisions = Vec::with_capacity(view.droplets.len());
        for d in view.droplets {
            let (c, p) = self.rank(view, d)?;
            candidates.push(self.guard.order(d.id, c));
            decisions.push(p);
        }
        let moves = coordinate(view.droplets, &candidates);
        if self.learner.enabled() {
            for ((d, m), p) in view.droplets.iter().zip(&moves).zip(decisions) {
                let (Some(to), Some(mut p)) = (m, p) else { continue };
                let Some(dir) = Dir::ALL.iter().position(|dir| d.pos.step(*dir) == Some(*to)) else {
                    continue;
                };
                p.action = dir;
                self.pending.insert(d.id, p);
            }
            if self.recorded >= ONLINE_BATCH && self.learner.ready() {
                self.flush();
            } else if self.learner.busy() && self.recorded >= 4 * ONLINE_BATCH {
                // The learner is behind (background mode): keep the freshest transitions only.
                self.trajectories.clear();
                self.recorded = 0;
            }
        }
        Ok(moves)
    }

    fn outcome(&mut self, view: &RouteView) {
        if self.learner.enabled() {
            self.close_pending(view);
        } else {
            self.pending.clear();
        }
    }

    fn learning(&self) -> Option<LearningStats> {
        Some(self.learner.stats)
    }

    fn set_learning(&mut self, on: bool) -> Result<(), RouteError> {
        self.learner.set_enabled(on);
        if !on {
            self.pending.clear();
            self.trajectories.clear();
            self.recorded = 0;
        }
        Ok(())
    }
}

/// The learner thread: PPO from the checkpoint on each batch, exported and reloaded through
/// tract; runs until the router is dropped.
fn learn(
    model: PathBuf,
    ckpt: PathBuf,
    channels: usize,
    size: usize,
    batches: Receiver<Rollout>,
    back: Sender<Reply<Policy>>,
) {
    let spec = TrainSpec {
        size,
        channels,
        wear: crate::rl::env::WearMode::Healthy,
        steps: 0,
        seed: 1,
        eval_every: u64::MAX,
        imitate_steps: 0,
        min_chip: size,
        modules: true,
        hidden: 0,
    };
    let cfg = PpoConfig {
        envs: 1,
        batch: 64,
        epochs: ONLINE_EPOCHS,
        lr: ONLINE_LR,
        target_kl: Some(ONLINE_TARGET_KL),
        ..PpoConfig::default()
    };
    let mut trainer = Trainer::new(spec, cfg);
    if let Err(e) = trainer.resume(&ckpt) {
        let _ = back.send(Err(e.into()));
        return;
    }
    let file = std::env::temp_dir().join(format!("dmfb-online-{}-{:p}.onnx", std::process::id(), &trainer));
    for batch in batches {
        let before = trainer.model().clone();
        trainer.learn(&batch);
        let result = export_or_discard(&mut trainer, before, |net| {
            export_policy(net, channels, size, &file, &model)
        });
        if back.send(result).is_err() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::env::WearMode;
    use std::sync::mpsc::channel;

    /// A batch of `n` transitions on a 5×5 chip whose advantages are `adv`.
    fn batch(n: usize, adv: f32) -> Rollout {
        let mut obs = vec![0f32; n * 3 * 25];
        for k in 0..n {
            obs[k * 75 + k % 25] = 1.0;
            obs[k * 75 + 25 + (k + 7) % 25] = 1.0;
        }
        Rollout {
            obs,
            actions: (0..n).map(|k| k % 4).collect(),
            logps: vec![-1.386; n],
            adv: vec![adv; n],
            ret: vec![0.5; n],
            targets: Vec::new(),
        }
    }

    #[test]
    fn a_failed_update_is_discarded_and_the_next_learns_from_the_weights_before_it() {
        let dir = std::env::temp_dir().join(format!("dmfb-online-discard-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let model = dir.join("m.onnx");
        let ckpt = checkpoint_for(&model);
        let spec = TrainSpec {
            size: 5,
            channels: 3,
            wear: WearMode::Healthy,
            steps: 0,
            seed: 1,
            eval_every: u64::MAX,
            imitate_steps: 0,
            min_chip: 5,
            modules: true,
            hidden: 0,
        };
        Trainer::new(spec, PpoConfig::default())
            .checkpoint(&ckpt)
            .expect("checkpoint");
        let (jobs, job_rx) = channel();
        let (reply_tx, replies) = channel();
        let (m, c) = (model.clone(), ckpt.clone());
        let worker = std::thread::spawn(move || learn(m, c, 3, 5, job_rx, reply_tx));
        jobs.send(batch(64, f32::NAN)).expect("send");
        let first = replies.recv().expect("reply");
        assert!(
            matches!(&first, Err(super::super::learner::LearnError::Discarded(_))),
            "NaN advantages poison the weights: {first:?}"
        );
        jobs.send(batch(64, 1.0)).expect("send");
        let second = replies
            .recv()
            .expect("reply")
            .expect("a finite update after the discarded one");
        let logits = second.logits(&batch(1, 0.0).obs).expect("logits");
        assert!(logits.iter().all(|l| l.is_finite()), "{logits:?}");
        drop(jobs);
        worker.join().expect("learner thread");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
