//! PPO training of the routing policy on the trainer's own single-droplet environments (burn,
//! flex CPU backend): 8 environments stepped together, each step's batch of inference, the
//! teacher's moves mixed in while imitating, each environment's [`Trajectory`] turned into one
//! [`Rollout`] for the one update (`rl::update`). Settings live in `rl::config`, checkpoints in
//! `rl::checkpoint`, held-out scoring in `rl::held_out`.

use super::config::{PpoConfig, TrainSpec};
use super::device::{infer_device, tensor4, to_vec, train_device};
use super::env::RoutingEnv;
#[cfg(test)]
use super::env::WearMode;
use super::held_out::{Held, evaluate_greedy};
use super::policy::{ACTIONS, PolicyNet, greedy_agrees};
use super::rollout::{Rollout, Trajectory, sample, sample_teacher};
use crate::profile::Profile;
use crate::sim::stream_seed;
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::time::{Duration, Instant};

/// Wall time of one [`Trainer::iterate`]: stepping the environments with the policy's
/// inference, and the advantages and updates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationTimes {
    /// The rollout: batched inference and environment steps.
    pub rollout: Duration,
    /// Advantages and the epochs of minibatch updates.
    pub update: Duration,
}

/// A training run's state (resumable from a checkpoint).
pub struct Trainer {
    /// Hyper-parameters.
    pub cfg: PpoConfig,
    /// What is trained.
    pub spec: TrainSpec,
    pub(super) model: PolicyNet,
    pub(super) optim: burn::optim::ModuleOptimizer,
    pub(super) device: Device,
    pub(super) envs: Vec<RoutingEnv>,
    pub(super) rng: Pcg64Mcg,
    /// Environment steps done.
    pub steps_done: u64,
    episode_rewards: Vec<f64>,
    running: Vec<f64>,
    /// Per environment: whether the policy's greedy action left the teacher's this episode.
    erred: Vec<bool>,
    /// Per environment: how many times in a row its task has been started over.
    replays: Vec<u8>,
}

/// The most times in a row one task is started over (`PpoConfig::replay_share`).
const MAX_REPLAYS: u8 = 4;

impl Trainer {
    /// A fresh run for `spec` on a `size`×`size` simulated chip.
    pub fn new(spec: TrainSpec, cfg: PpoConfig) -> Self {
        let device = train_device();
        let envs = spec
            .chip_sizes(cfg.envs)
            .into_iter()
            .enumerate()
            .map(|(k, side)| {
                let mut env = RoutingEnv::new(
                    &Profile::minimal(side, side),
                    spec.size,
                    spec.wear,
                    spec.channels,
                    stream_seed(spec.seed, 1000 + k as u64),
                );
                if !spec.modules {
                    env.set_module_share(0.0);
                }
                env
            })
            .collect();
        let model = PolicyNet::with_hidden(
            spec.channels,
            spec.size,
            spec.hidden,
            stream_seed(spec.seed, 5),
            &device,
        );
        let optim = Self::optimiser(cfg.grad_clip);
        Self {
            rng: Pcg64Mcg::seed_from_u64(stream_seed(spec.seed, 7)),
            running: vec![0.0; cfg.envs],
            erred: vec![false; cfg.envs],
            replays: vec![0; cfg.envs],
            cfg,
            spec,
            model,
            optim,
            device,
            envs,
            steps_done: 0,
            episode_rewards: Vec::new(),
        }
    }

    /// A run on `envs` given environments (all of `spec`'s observation shape), e.g. digital
    /// twins of one chip.
    pub fn with_envs(spec: TrainSpec, cfg: PpoConfig, envs: Vec<RoutingEnv>) -> Self {
        let mut t = Self::new(spec, PpoConfig { envs: 1, ..cfg });
        t.cfg.envs = envs.len();
        t.running = vec![0.0; envs.len()];
        t.erred = vec![false; envs.len()];
        t.replays = vec![0; envs.len()];
        t.envs = envs;
        t
    }

    /// A learner without environments of its own: it updates its network on rollouts gathered
    /// elsewhere ([`Trainer::learn`]), as each policy of a team does.
    pub fn learner(spec: TrainSpec, cfg: PpoConfig) -> Self {
        Self::with_envs(spec, cfg, Vec::new())
    }

    /// Replaces the network (a warm start); the optimiser's moments start afresh.
    pub fn set_model(&mut self, model: PolicyNet) {
        self.model = model;
        self.optim = Self::optimiser(self.cfg.grad_clip);
    }

    /// The observation shape the network takes.
    pub fn obs_shape(&self) -> super::encode::ObsShape {
        super::encode::ObsShape {
            channels: self.spec.channels,
            height: self.spec.size,
            width: self.spec.size,
        }
    }

    /// Sets every environment's health map (digital twins: see [`RoutingEnv::set_health`]).
    pub fn set_health(&mut self, health: &[f64]) {
        for e in &mut self.envs {
            e.set_health(health);
        }
        self.running.fill(0.0);
        self.erred.fill(false);
        self.replays.fill(0);
    }

    /// The current network (training device).
    pub fn model(&self) -> &PolicyNet {
        &self.model
    }

    fn obs_batch(&self) -> Vec<f32> {
        self.envs.iter().flat_map(|e| e.observation().iter().copied()).collect()
    }

    /// Whether the run is still in its imitation phase.
    pub fn imitating(&self) -> bool {
        self.steps_done < self.spec.imitate_steps
    }

    /// Of the steps done, those of the imitation phase: whole iterations started before
    /// `imitate_steps` was reached.
    pub fn imitation_steps_done(&self) -> u64 {
        let per = (self.cfg.envs * self.cfg.n_steps).max(1) as u64;
        self.steps_done.min(self.spec.imitate_steps.div_ceil(per) * per)
    }

    /// One rollout of `n_steps` × `envs` transitions and `epochs` passes of updates (PPO, or
    /// cross-entropy to the teacher during the imitation phase); returns where the time went.
    pub fn iterate(&mut self) -> IterationTimes {
        let start = Instant::now();
        let imitate = self.imitating();
        let trajectories = self.collect(imitate);
        let rollout = start.elapsed();
        let batch = Rollout::lockstep(&trajectories, self.cfg.gamma, self.cfg.lambda);
        if imitate {
            self.learn_imitation(&batch);
        } else {
            self.learn(&batch);
        }
        IterationTimes {
            rollout,
            update: start.elapsed() - rollout,
        }
    }

    /// Steps every environment `n_steps` times with the current policy (mixing in the
    /// teacher's moves while imitating), one trajectory per environment, each bootstrapped from
    /// the value of the state it ends in.
    fn collect(&mut self, imitate: bool) -> Vec<Trajectory> {
        let (e, t) = (self.cfg.envs, self.cfg.n_steps);
        let shape = self.envs[0].shape();
        let dims = [e, shape.channels, shape.height, shape.width];
        let mut columns = vec![Trajectory::default(); e];
        let inference = self.model.valid();
        let plain = infer_device();
        for _ in 0..t {
            let batch = self.obs_batch();
            let (logits, value) = inference.forward(tensor4(batch.clone(), dims, &plain));
            let (logits, value) = (to_vec(logits), to_vec(value));
            for (k, obs) in batch.chunks_exact(shape.len()).enumerate() {
                let row = &logits[k * ACTIONS..(k + 1) * ACTIONS];
                let (mut a, lp) = sample(&mut self.rng, row);
                let c = &mut columns[k];
                if imitate {
                    let teacher = self.cfg.ties.label(self.envs[k].teacher());
                    if self.rng.random_bool(self.cfg.teacher_share) {
                        a = sample_teacher(&mut self.rng, &teacher);
                    }
                    let agrees = greedy_agrees(row, &teacher);
                    self.erred[k] |= !agrees;
                    let weight = if agrees { 1.0 } else { 1.0 + self.cfg.hard_weight };
                    c.targets.extend(teacher.map(|p| p * weight));
                }
                let s = self.envs[k].step(a);
                c.obs.extend_from_slice(obs);
                c.actions.push(a);
                c.logps.push(lp);
                c.values.push(value[k]);
                c.rewards.push(s.reward);
                c.dones.push(s.done);
                self.record_reward(k, s.reward, s.done);
            }
        }
        let (_, last_v) = inference.forward(tensor4(self.obs_batch(), dims, &plain));
        for (c, v) in columns.iter_mut().zip(to_vec(last_v)) {
            c.bootstrap = v;
        }
        columns
    }

    /// Adds a step's reward to environment `k`'s episode, closing it when `done`.
    fn record_reward(&mut self, k: usize, reward: f32, done: bool) {
        self.running[k] += f64::from(reward);
        if done {
            self.episode_rewards.push(self.running[k]);
            self.running[k] = 0.0;
            self.next_episode(k);
        }
    }

    /// Starts environment `k`'s next episode: the same task again when the policy erred in it
    /// and the replay share says so (at most [`MAX_REPLAYS`] times in a row), else a new one.
    fn next_episode(&mut self, k: usize) {
        let erred = std::mem::take(&mut self.erred[k]);
        let share = self.cfg.replay_share;
        let again = erred && share > 0.0 && self.replays[k] < MAX_REPLAYS && self.rng.random_bool(share.min(1.0));
        if again {
            self.replays[k] += 1;
            self.envs[k].restart();
        } else {
            self.replays[k] = 0;
            self.envs[k].reset();
        }
    }

    /// Mean reward of episodes finished since the last call.
    pub fn take_mean_reward(&mut self) -> f64 {
        self.take_episodes().1
    }

    /// Episodes finished since the last call, and their mean reward (NaN for none).
    pub fn take_episodes(&mut self) -> (u64, f64) {
        let r = std::mem::take(&mut self.episode_rewards);
        let mean = if r.is_empty() {
            f64::NAN
        } else {
            r.iter().sum::<f64>() / r.len() as f64
        };
        (r.len() as u64, mean)
    }

    /// Greedy evaluation on `tasks` held-out healthy tasks.
    pub fn evaluate(&self, tasks: usize) -> (f64, f64) {
        evaluate_greedy(
            &self.model.valid(),
            Held {
                size: self.spec.size,
                channels: self.spec.channels,
                modules: self.spec.modules,
            },
            tasks,
            self.spec.seed,
        )
    }
}

/// A small trainer for unit tests: 5×5, 3 channels, 1 000 imitation steps, its imitation rate
/// annealed to `end` when given.
#[cfg(test)]
pub(super) fn test_trainer(end: Option<f64>) -> Trainer {
    let spec = TrainSpec {
        size: 5,
        channels: 3,
        wear: WearMode::Healthy,
        steps: 4000,
        seed: 1,
        eval_every: 4000,
        imitate_steps: 1000,
        min_chip: 5,
        modules: false,
        hidden: 0,
    };
    let cfg = PpoConfig {
        imitate_lr: 1e-3,
        imitate_lr_end: end,
        ..PpoConfig::default()
    };
    Trainer::new(spec, cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_erring_episode_is_replayed_up_to_the_cap_only_with_a_replay_share() {
        let mut t = test_trainer(None);
        t.cfg.replay_share = 1.0;
        let start = t.envs[0].observation().to_vec();
        for _ in 0..MAX_REPLAYS {
            t.erred[0] = true;
            t.next_episode(0);
            assert_eq!(t.envs[0].observation(), start.as_slice());
        }
        t.erred[0] = true;
        t.next_episode(0);
        let next = t.envs[0].observation().to_vec();
        assert_ne!(next, start, "a fifth replay in a row");
        t.next_episode(0);
        assert_ne!(t.envs[0].observation(), next.as_slice(), "an episode without an error");
        t.cfg.replay_share = 0.0;
        let now = t.envs[0].observation().to_vec();
        t.erred[0] = true;
        t.next_episode(0);
        assert_ne!(t.envs[0].observation(), now.as_slice(), "replay share 0");
    }

    #[test]
    fn hard_states_weigh_one_plus_the_hard_weight_in_the_imitation_labels() {
        let mut t = test_trainer(None);
        t.cfg.hard_weight = 4.0;
        let targets: Vec<f32> = t.collect(true).into_iter().flat_map(|c| c.targets).collect();
        let sums: Vec<f32> = targets.chunks(ACTIONS).map(|r| r.iter().sum()).collect();
        let hard = sums.iter().filter(|s| (*s - 5.0).abs() < 1e-4).count();
        let easy = sums.iter().filter(|s| (*s - 1.0).abs() < 1e-4).count();
        assert_eq!(hard + easy, sums.len(), "every label sums to 1 or 5: {sums:?}");
        assert!(
            hard > 0 && easy > 0,
            "an untrained policy is right in some states, wrong in others: {hard} hard, {easy} easy"
        );
    }
}
