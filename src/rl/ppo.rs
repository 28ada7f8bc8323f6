//! PPO training of the routing policy in Rust (burn, flex CPU backend): 8 environments stepped
//! together, clipped surrogate (0.2), γ 0.99, GAE λ 0.95, lr 2.5e-4, entropy 0.01 (the paper's
//! stable-baselines defaults), periodic greedy evaluation against shortest paths, a
//! learning-curve CSV and resumable safetensors checkpoints.

use super::env::{RoutingEnv, WearMode};
use super::policy::{ACTIONS, PolicyNet, greedy_action};
use super::symmetry::Symmetry;
use crate::profile::Profile;
use crate::sim::stream_seed;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::TensorData;
use burn::tensor::activation::{log_softmax, softmax};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::path::Path;
use std::time::{Duration, Instant};

/// PPO hyper-parameters.
#[derive(Debug, Clone)]
pub struct PpoConfig {
    /// Parallel environments.
    pub envs: usize,
    /// Steps per environment per rollout.
    pub n_steps: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Passes over each rollout.
    pub epochs: usize,
    /// Learning rate.
    pub lr: f64,
    /// Discount.
    pub gamma: f32,
    /// GAE λ.
    pub lambda: f32,
    /// Clip range.
    pub clip: f32,
    /// Entropy bonus.
    pub entropy: f32,
    /// Value loss weight.
    pub value_coef: f32,
    /// Learning rate while imitating the teacher.
    pub imitate_lr: f64,
    /// Where the imitation learning rate ends, annealed linearly from `imitate_lr` over the
    /// imitation phase; `None` keeps it constant.
    pub imitate_lr_end: Option<f64>,
    /// Share of imitation steps where the teacher, not the policy, picks the action taken.
    pub teacher_share: f64,
    /// Extra cross-entropy weight on imitation states where the policy's greedy action is not
    /// one of the teacher's (0: every state weighs the same).
    pub hard_weight: f32,
    /// Chance that an imitation episode in which the policy's greedy action was not one of the
    /// teacher's is started over on the same task (0: every episode draws a new task).
    pub replay_share: f64,
    /// How the teacher's label splits between equally good actions.
    pub ties: Ties,
    /// Show each imitation sample turned or mirrored by one of the chip's eight symmetries,
    /// drawn at random, its label turned alike (false: as the environment saw it).
    pub symmetries: bool,
    /// Stop a batch's epochs once the policy's mean KL from the acting policy passes this
    /// (stable-baselines' `target_kl`); `None` runs every epoch.
    pub target_kl: Option<f32>,
    /// How gradients are clipped to norm 0.5 before each step.
    pub grad_clip: GradClip,
}

/// How a step's gradients are clipped to [`MAX_GRAD_NORM`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GradClip {
    /// Each parameter tensor on its own (burn's `GradientClipping::Norm`).
    PerTensor,
    /// All of them by one factor, to a global norm (PyTorch's `clip_grad_norm_`, as
    /// stable-baselines3).
    Global,
}

/// How the imitation label shares out between actions the teacher rates equally good.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Ties {
    /// Evenly among them.
    Uniform,
    /// All on the first of them in N, S, E, W order, so the label is one action every time.
    First,
    /// Shared evenly as in `Uniform`, but the loss is the log of the probability the good
    /// actions get together, so the network may favour any one of them.
    Any,
}

impl Ties {
    /// The label for a teacher distribution.
    pub fn label(self, teacher: [f32; ACTIONS]) -> [f32; ACTIONS] {
        match (self, teacher.iter().position(|&p| p > 0.0)) {
            (Ties::First, Some(k)) => std::array::from_fn(|j| if j == k { 1.0 } else { 0.0 }),
            _ => teacher,
        }
    }
}

/// The imitation loss of a batch of action `logits` against the teacher's `labels` (each row
/// sums to the state's weight): the cross-entropy to the labels, or with [`Ties::Any`] minus the
/// log of the probability the labelled actions get together, times the state's weight.
fn imitation_loss(logits: Tensor<2>, labels: Tensor<2>, ties: Ties) -> Tensor<1> {
    let log_p = log_softmax(logits, 1);
    if ties != Ties::Any {
        return (log_p * labels).sum_dim(1).mean().neg();
    }
    let weight = labels.clone().sum_dim(1);
    let good = log_p.mask_fill(labels.lower_equal_elem(0.0), -1e4);
    let top = good.clone().max_dim(1);
    let log_good = (good - top.clone()).exp().sum_dim(1).log() + top;
    (log_good * weight).mean().neg()
}

/// Whether the greedy choice of `logits` is one the teacher's distribution allows.
fn greedy_agrees(logits: &[f32], teacher: &[f32; ACTIONS]) -> bool {
    teacher.get(greedy_action(logits)).is_some_and(|&p| p > 0.0)
}

/// The gradient norm PPO clips to (stable-baselines' `max_grad_norm`).
pub const MAX_GRAD_NORM: f32 = 0.5;

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            envs: 8,
            n_steps: 128,
            batch: 256,
            epochs: 4,
            lr: 2.5e-4,
            gamma: 0.99,
            lambda: 0.95,
            clip: 0.2,
            entropy: 0.01,
            value_coef: 0.5,
            imitate_lr: 1e-3,
            imitate_lr_end: None,
            teacher_share: 0.5,
            hard_weight: 0.0,
            replay_share: 0.0,
            ties: Ties::Uniform,
            symmetries: false,
            target_kl: None,
            grad_clip: GradClip::PerTensor,
        }
    }
}

/// What to train.
#[derive(Debug, Clone)]
pub struct TrainSpec {
    /// Model input side (chips up to this size are served).
    pub size: usize,
    /// Observation channels: 3, or 4 with the health channel.
    pub channels: usize,
    /// Wear during training.
    pub wear: WearMode,
    /// Environment steps in total.
    pub steps: u64,
    /// Seed.
    pub seed: u64,
    /// Evaluate every this many environment steps.
    pub eval_every: u64,
    /// The first this many environment steps imitate the expected-cost teacher (DAgger:
    /// states come from a mix of the teacher and the policy, labels from the teacher) before PPO.
    pub imitate_steps: u64,
    /// Smallest chip trained on: half the environments run `size`×`size` chips, the others
    /// smaller ones down to this side, padded with blocked cells as the router pads them.
    pub min_chip: usize,
    /// Whether tasks draw concurrent modules (the paper's setting); without, every electrode
    /// of the chip is free, as in the authors' DMFB-Env.
    pub modules: bool,
    /// Units of a fully connected ReLU layer between the last pool and the heads (0: none, the
    /// Table 1 network as shipped).
    pub hidden: usize,
}

impl TrainSpec {
    /// The chip side each of `envs` environments runs.
    pub fn chip_sizes(&self, envs: usize) -> Vec<usize> {
        let min = self.min_chip.clamp(1, self.size);
        let full = envs.div_ceil(2);
        let small = envs - full;
        (0..envs)
            .map(|k| {
                if k < full || min == self.size {
                    self.size
                } else {
                    let j = k - full;
                    min + (self.size - 1 - min) * j / small.saturating_sub(1).max(1)
                }
            })
            .collect()
    }
}

/// One greedy evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalPoint {
    /// Environment steps trained so far.
    pub steps: u64,
    /// Share of held-out healthy tasks completed.
    pub success: f64,
    /// Mean (policy steps / shortest path) over completed tasks.
    pub path_ratio: f64,
    /// Mean episode reward over the last rollouts.
    pub mean_reward: f64,
    /// Wall seconds since this process started the run (a resumed run counts afresh).
    pub wall_s: f64,
}

/// Transitions gathered elsewhere (on a chip, by `rl-online`) with their advantages and returns,
/// ready for PPO updates.
#[derive(Debug, Clone, Default)]
pub struct Rollout {
    /// Observations, flat, `len` × the observation length.
    pub obs: Vec<f32>,
    /// Action taken (index into N, S, E, W).
    pub actions: Vec<usize>,
    /// Log-probability of the action under the policy that acted.
    pub logps: Vec<f32>,
    /// Advantages (GAE).
    pub adv: Vec<f32>,
    /// Value targets.
    pub ret: Vec<f32>,
}

impl Rollout {
    /// Transitions held.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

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
    model: PolicyNet,
    optim: burn::optim::ModuleOptimizer,
    device: Device,
    envs: Vec<RoutingEnv>,
    rng: Pcg64Mcg,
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

pub(crate) fn tensor4(data: Vec<f32>, shape: [usize; 4], device: &Device) -> Tensor<4> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

fn tensor2(data: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

pub(crate) fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap_or_default()
}

/// The largest |log π_new − log π_old| a PPO ratio is computed from (e^20 ≈ 5·10⁸, far past
/// the clip range, finite in f32).
const MAX_LOG_RATIO: f32 = 20.0;

/// Weights and biases of the Table 1 network's six convolutions.
const CONV_TENSORS: usize = 12;

/// Adam without weight decay, clipping each tensor's gradient to norm 0.5 unless `clip` is global
/// (then [`Trainer`] clips before the step).
fn optimiser(clip: GradClip) -> burn::optim::ModuleOptimizer {
    let per_tensor =
        (clip == GradClip::PerTensor).then_some(burn::grad_clipping::GradientClippingConfig::Norm(MAX_GRAD_NORM));
    AdamWConfig::new()
        .with_weight_decay(0.0)
        .with_grad_clipping(per_tensor)
        .init()
}

/// The device training runs on: [`infer_device`] with autodiff.
pub fn train_device() -> Device {
    infer_device().autodiff()
}

/// The device the training model's inference runs on: burn-flex on the CPU, or libtorch's CPU
/// with the `train-tch` feature.
pub fn infer_device() -> Device {
    #[cfg(feature = "train-tch")]
    #[allow(deprecated)] // burn 0.22 marks its libtorch backend deprecated; it is measured here
    return Device::libtorch();
    #[cfg(not(feature = "train-tch"))]
    Device::flex()
}

/// Units of the hidden layer of the network saved in `checkpoint` (0: none).
pub fn checkpoint_hidden_units(checkpoint: &Path) -> Result<usize, super::TrainError> {
    use burn_store::{ModuleStore, SafetensorsStore};
    let mut store = SafetensorsStore::from_file(checkpoint);
    let tensor = store
        .get_tensor("hidden.weight")
        .map_err(|e| super::TrainError::LoadCheckpoint {
            path: checkpoint.to_path_buf(),
            reason: format!("{e:?}"),
        })?;
    Ok(tensor.and_then(|t| t.shape.get(1).copied()).unwrap_or(0))
}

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
        let optim = optimiser(cfg.grad_clip);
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
        self.optim = optimiser(self.cfg.grad_clip);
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

    /// Loads weights from a safetensors checkpoint; returns the steps recorded beside it.
    pub fn resume(&mut self, checkpoint: &Path) -> Result<u64, super::TrainError> {
        use burn_store::{ModuleSnapshot, SafetensorsStore};
        let fail = |reason: String| super::TrainError::LoadCheckpoint {
            path: checkpoint.to_path_buf(),
            reason,
        };
        // The checkpoint's network is the one continued: with or without a hidden layer, and
        // of its width (a run, the online learner and the twins resume whatever was trained).
        let units = checkpoint_hidden_units(checkpoint)?;
        if units != self.model.hidden_units() {
            let (channels, size, actions) = (self.spec.channels, self.spec.size, self.model.actions());
            self.spec.hidden = units;
            self.set_model(PolicyNet::with_layout(channels, size, actions, units, 0, &self.device));
        }
        let mut store = SafetensorsStore::from_file(checkpoint);
        let applied = self.model.load_from(&mut store).map_err(|e| fail(format!("{e:?}")))?;
        // Tensors this network has no place for: a checkpoint of another network, refused.
        if let Some(extra) = applied.unused.first() {
            return Err(fail(format!(
                "holds tensor {extra}, which this network has no place for"
            )));
        }
        let steps_file = checkpoint.with_extension("steps");
        let steps = std::fs::read_to_string(&steps_file)
            .ok()
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or(0);
        self.steps_done = steps;
        Ok(steps)
    }

    /// Starts the network's six convolutions from a single-droplet checkpoint of the same
    /// channels and any chip side (they do not depend on it); the two heads, whose width does,
    /// keep their fresh weights.
    pub fn warm_start_convolutions(&mut self, checkpoint: &Path) -> Result<(), super::TrainError> {
        use burn_store::{ModuleSnapshot, SafetensorsStore};
        let fail = |reason: String| super::TrainError::LoadCheckpoint {
            path: checkpoint.to_path_buf(),
            reason,
        };
        if !checkpoint.is_file() {
            return Err(fail("no such checkpoint file".into()));
        }
        let mut store = SafetensorsStore::from_file(checkpoint)
            .with_regex(r"^c[1-6]\.")
            .allow_partial(true);
        let mut model = self.model.clone();
        let channels = self.spec.channels;
        let applied = model
            .load_from(&mut store)
            .map_err(|e| fail(format!("not the convolutions of a {channels}-channel policy: {e}")))?;
        if !applied.errors.is_empty() || applied.applied.len() != CONV_TENSORS {
            return Err(fail(format!(
                "not the convolutions of a {channels}-channel policy: {} of {CONV_TENSORS} tensors loaded{}",
                applied.applied.len(),
                applied.errors.first().map(|e| format!(" ({e:?})")).unwrap_or_default()
            )));
        }
        self.set_model(model);
        Ok(())
    }

    /// Writes a safetensors checkpoint and the step count beside it, each whole (a run killed
    /// while writing leaves the previous checkpoint to resume from).
    pub fn checkpoint(&self, path: &Path) -> Result<(), super::TrainError> {
        use burn_store::{ModuleSnapshot, SafetensorsStore};
        crate::files::write_via(path, |tmp| {
            let mut store = SafetensorsStore::from_file(tmp).overwrite(true);
            self.model
                .save_into(&mut store)
                .map_err(|e| std::io::Error::other(format!("{e:?}")))
        })
        .map_err(|e| super::TrainError::SaveCheckpoint {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let steps = path.with_extension("steps");
        crate::files::write_via(&steps, |tmp| std::fs::write(tmp, self.steps_done.to_string()))
            .map_err(super::TrainError::io(steps))
    }

    fn obs_batch(&self) -> Vec<f32> {
        self.envs.iter().flat_map(|e| e.observation().iter().copied()).collect()
    }

    /// Samples an action from logits; returns (action, log-probability).
    pub(crate) fn sample(rng: &mut Pcg64Mcg, logits: &[f32]) -> (usize, f32) {
        let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let exps: Vec<f32> = logits.iter().map(|l| (l - max).exp()).collect();
        let total: f32 = exps.iter().sum();
        let mut u = rng.random::<f32>() * total;
        let mut a = logits.len().saturating_sub(1);
        for (k, e) in exps.iter().enumerate() {
            if u < *e {
                a = k;
                break;
            }
            u -= e;
        }
        (a, (exps[a] / total).max(1e-12).ln())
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
        let collected = self.collect(imitate);
        let rollout = start.elapsed();
        let (adv, ret) = self.advantages(&collected);
        self.optimise(imitate, &collected, &adv, &ret);
        self.steps_done += collected.actions.len() as u64;
        IterationTimes {
            rollout,
            update: start.elapsed() - rollout,
        }
    }

    /// Steps every environment `n_steps` times with the current policy (mixing in the
    /// teacher's moves while imitating), recording what GAE and the updates need.
    fn collect(&mut self, imitate: bool) -> Collected {
        let (e, t) = (self.cfg.envs, self.cfg.n_steps);
        let shape = self.envs[0].shape();
        let dims = [e, shape.channels, shape.height, shape.width];
        let mut c = Collected::with_capacity(e * t, shape.len(), imitate);
        let inference = self.model.valid();
        let plain = infer_device();
        for _ in 0..t {
            let batch = self.obs_batch();
            let (logits, value) = inference.forward(tensor4(batch.clone(), dims, &plain));
            let (logits, value) = (to_vec(logits), to_vec(value));
            c.obs.extend_from_slice(&batch);
            for k in 0..e {
                let row = &logits[k * ACTIONS..(k + 1) * ACTIONS];
                let (mut a, lp) = Self::sample(&mut self.rng, row);
                if imitate {
                    let teacher = self.cfg.ties.label(self.envs[k].teacher());
                    if self.rng.random_bool(self.cfg.teacher_share) {
                        a = Self::sample(&mut self.rng, &teacher.map(|p| if p > 0.0 { 0.0 } else { -1e9 })).0;
                    }
                    let agrees = greedy_agrees(row, &teacher);
                    self.erred[k] |= !agrees;
                    let weight = if agrees { 1.0 } else { 1.0 + self.cfg.hard_weight };
                    c.targets.extend(teacher.map(|p| p * weight));
                }
                let s = self.envs[k].step(a);
                self.record_reward(k, s.reward, s.done);
                c.actions.push(a);
                c.logps.push(lp);
                c.values.push(value[k]);
                c.rewards.push(s.reward);
                c.dones.push(s.done);
            }
        }
        let (_, last_v) = inference.forward(tensor4(self.obs_batch(), dims, &plain));
        c.last_values = to_vec(last_v);
        c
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

    /// GAE advantages and returns over each environment's column (index = step * envs + env).
    fn advantages(&self, c: &Collected) -> (Vec<f32>, Vec<f32>) {
        let (e, n) = (self.cfg.envs, c.actions.len());
        let t = n / e.max(1);
        let mut adv = vec![0f32; n];
        let mut ret = vec![0f32; n];
        for (k, &bootstrap) in c.last_values.iter().enumerate().take(e) {
            let mut next_adv = 0f32;
            let mut next_v = bootstrap;
            for s in (0..t).rev() {
                let i = s * e + k;
                let live = if c.dones[i] { 0.0 } else { 1.0 };
                let delta = c.rewards[i] + self.cfg.gamma * next_v * live - c.values[i];
                next_adv = delta + self.cfg.gamma * self.cfg.lambda * live * next_adv;
                adv[i] = next_adv;
                ret[i] = next_adv + c.values[i];
                next_v = c.values[i];
            }
        }
        (adv, ret)
    }

    /// `epochs` shuffled passes of minibatch updates over the rollout; PPO stops early once
    /// the policy's KL passes `target_kl`.
    fn optimise(&mut self, imitate: bool, c: &Collected, adv: &[f32], ret: &[f32]) {
        let shape = self.envs[0].shape();
        let obs_len = shape.len();
        let mut order: Vec<usize> = (0..c.actions.len()).collect();
        for _ in 0..self.cfg.epochs {
            self.shuffle(&mut order);
            for chunk in order.chunks(self.cfg.batch) {
                if imitate {
                    self.imitate(chunk, &c.obs, shape, &c.targets, ret);
                } else {
                    self.update(chunk, &c.obs, obs_len, shape, &c.actions, &c.logps, adv, ret);
                }
            }
            if !imitate
                && self
                    .cfg
                    .target_kl
                    .is_some_and(|limit| self.approx_kl(&c.obs, &c.actions, &c.logps, shape) > limit)
            {
                break;
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn update(
        &mut self,
        idx: &[usize],
        obs: &[f32],
        obs_len: usize,
        shape: super::encode::ObsShape,
        actions: &[usize],
        logps: &[f32],
        adv: &[f32],
        ret: &[f32],
    ) {
        let b = idx.len();
        let d = &self.device;
        let na = self.model.actions();
        let mut o = Vec::with_capacity(b * obs_len);
        let mut onehot = vec![0f32; b * na];
        let (mut old, mut a, mut r) = (Vec::with_capacity(b), Vec::with_capacity(b), Vec::with_capacity(b));
        for (k, &i) in idx.iter().enumerate() {
            o.extend_from_slice(&obs[i * obs_len..(i + 1) * obs_len]);
            onehot[k * na + actions[i]] = 1.0;
            old.push(logps[i]);
            a.push(adv[i]);
            r.push(ret[i]);
        }
        let mean = a.iter().sum::<f32>() / b as f32;
        let std = (a.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / b as f32).sqrt() + 1e-8;
        let a: Vec<f32> = a.iter().map(|x| (x - mean) / std).collect();
        let x = tensor4(o, [b, shape.channels, shape.height, shape.width], d);
        let (logits, value) = self.model.forward_train(x);
        let logp_all = log_softmax(logits.clone(), 1);
        let logp = (logp_all.clone() * tensor2(onehot, [b, na], d)).sum_dim(1);
        // The log-ratio is bounded before exp: a move the behaviour policy had all but ruled
        // out (the revisit guard's pick at log-probability −90) must not overflow f32 into an
        // infinite ratio and NaN weights.
        let ratio = (logp - tensor2(old, [b, 1], d))
            .clamp(-MAX_LOG_RATIO, MAX_LOG_RATIO)
            .exp();
        let adv = tensor2(a, [b, 1], d);
        let s1 = ratio.clone() * adv.clone();
        let s2 = ratio.clamp(1.0 - self.cfg.clip, 1.0 + self.cfg.clip) * adv;
        let policy_loss = s1.min_pair(s2).mean().neg();
        let value_loss = (value - tensor2(r, [b, 1], d)).powf_scalar(2.0).mean();
        let entropy = (softmax(logits, 1) * logp_all).sum_dim(1).mean().neg();
        let loss = policy_loss + value_loss.mul_scalar(self.cfg.value_coef) - entropy.mul_scalar(self.cfg.entropy);
        let grads = self.gradients(loss);
        self.model = self.optim.step(self.cfg.lr, self.model.clone(), grads);
    }

    /// The loss's gradients for the model, clipped globally when so configured (per tensor,
    /// the optimiser clips them).
    fn gradients(&self, loss: Tensor<1>) -> GradientsParams {
        let mut grads = GradientsParams::from_grads(loss.backward(), &self.model);
        if self.cfg.grad_clip == GradClip::Global {
            super::clip::clip_global_norm(&mut grads, &self.model, MAX_GRAD_NORM);
        }
        grads
    }

    /// Shuffles minibatch indices in place (Fisher–Yates on the trainer's seeded RNG).
    fn shuffle(&mut self, order: &mut [usize]) {
        for i in (1..order.len()).rev() {
            let j = self.rng.random_range(0..=i);
            order.swap(i, j);
        }
    }

    /// `epochs` passes of PPO updates over transitions gathered outside the trainer's own
    /// environments (their observations must have the trainer's shape).
    pub fn learn(&mut self, r: &Rollout) {
        let shape = self.obs_shape();
        let n = r.len();
        if n == 0 || r.obs.len() != n * shape.len() {
            return;
        }
        let mut order: Vec<usize> = (0..n).collect();
        for _ in 0..self.cfg.epochs {
            self.shuffle(&mut order);
            for chunk in order.chunks(self.cfg.batch) {
                self.update(chunk, &r.obs, shape.len(), shape, &r.actions, &r.logps, &r.adv, &r.ret);
            }
            if self
                .cfg
                .target_kl
                .is_some_and(|limit| self.approx_kl(&r.obs, &r.actions, &r.logps, shape) > limit)
            {
                break;
            }
        }
        self.steps_done += n as u64;
    }

    /// `epochs` passes of imitation over transitions gathered elsewhere: cross-entropy to
    /// `targets` (one teacher distribution over the network's actions per transition, flat) and
    /// the value loss on `r.ret`.
    pub fn learn_imitation(&mut self, r: &Rollout, targets: &[f32]) {
        let shape = self.obs_shape();
        let n = r.len();
        if n == 0 || r.obs.len() != n * shape.len() || targets.len() != n * self.model.actions() {
            return;
        }
        let mut order: Vec<usize> = (0..n).collect();
        for _ in 0..self.cfg.epochs {
            self.shuffle(&mut order);
            for chunk in order.chunks(self.cfg.batch) {
                self.imitate(chunk, &r.obs, shape, targets, &r.ret);
            }
        }
        self.steps_done += n as u64;
    }

    /// Mean of (old − new) log-probability of the taken actions (approximate KL from the
    /// policy that acted), evaluated in chunks of 256.
    pub fn approx_kl(&self, obs: &[f32], actions: &[usize], logps: &[f32], shape: super::encode::ObsShape) -> f32 {
        let plain = infer_device();
        let m = self.model.valid();
        let len = shape.len();
        let mut total = 0f32;
        for start in (0..actions.len()).step_by(256) {
            let end = (start + 256).min(actions.len());
            let (logits, _) = m.forward(tensor4(
                obs[start * len..end * len].to_vec(),
                [end - start, shape.channels, shape.height, shape.width],
                &plain,
            ));
            let l = to_vec(logits);
            for (k, i) in (start..end).enumerate() {
                let na = l.len() / (end - start);
                let row = &l[k * na..(k + 1) * na];
                let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let z: f32 = row.iter().map(|x| (x - max).exp()).sum();
                total += logps[i] - (row[actions[i]] - max - z.ln());
            }
        }
        total / actions.len().max(1) as f32
    }

    /// One minibatch of imitation: cross-entropy to the teacher's distribution (each row scaled
    /// by its state's weight) plus the value loss on the rollout's returns (so PPO starts from a
    /// fitted critic).
    fn imitate(&mut self, idx: &[usize], obs: &[f32], shape: super::encode::ObsShape, targets: &[f32], ret: &[f32]) {
        let (b, na) = (idx.len(), self.model.actions());
        let (o, t) = self.imitation_batch(idx, obs, shape, targets);
        let d = &self.device;
        let r: Vec<f32> = idx.iter().map(|&i| ret[i]).collect();
        let x = tensor4(o, [b, shape.channels, shape.height, shape.width], d);
        let (logits, value) = self.model.forward_train(x);
        let ce = imitation_loss(logits, tensor2(t, [b, na], d), self.cfg.ties);
        let value_loss = (value - tensor2(r, [b, 1], d)).powf_scalar(2.0).mean();
        let loss = ce + value_loss.mul_scalar(self.cfg.value_coef);
        let grads = self.gradients(loss);
        self.model = self.optim.step(self.imitation_lr(), self.model.clone(), grads);
    }

    /// The observations and teacher labels of transitions `idx` for one imitation minibatch,
    /// each turned by a symmetry drawn at random when `symmetries` is set.
    fn imitation_batch(
        &mut self,
        idx: &[usize],
        obs: &[f32],
        shape: super::encode::ObsShape,
        targets: &[f32],
    ) -> (Vec<f32>, Vec<f32>) {
        let (obs_len, na) = (shape.len(), self.model.actions());
        let (mut o, mut t) = (vec![0f32; idx.len() * obs_len], vec![0f32; idx.len() * na]);
        let rows = o.chunks_exact_mut(obs_len).zip(t.chunks_exact_mut(na));
        for (&i, (dst_o, dst_t)) in idx.iter().zip(rows) {
            let (src_o, src_t) = (&obs[i * obs_len..(i + 1) * obs_len], &targets[i * na..(i + 1) * na]);
            if self.cfg.symmetries {
                let sym = Symmetry::ALL[self.rng.random_range(0..Symmetry::ALL.len())];
                sym.apply(shape, src_o, dst_o);
                sym.turn_label(src_t, dst_t);
            } else {
                dst_o.copy_from_slice(src_o);
                dst_t.copy_from_slice(src_t);
            }
        }
        (o, t)
    }

    /// The imitation learning rate now: `imitate_lr`, or on the line from it to `imitate_lr_end`
    /// by the share of the imitation phase done.
    fn imitation_lr(&self) -> f64 {
        let start = self.cfg.imitate_lr;
        match self.cfg.imitate_lr_end {
            Some(end) if self.spec.imitate_steps > 0 => {
                let done = (self.steps_done as f64 / self.spec.imitate_steps as f64).min(1.0);
                start + (end - start) * done
            }
            _ => start,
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

/// The held-out tasks a network is evaluated on: its input side and channels, and whether the
/// tasks draw modules.
#[derive(Debug, Clone, Copy)]
pub struct Held {
    /// Chip and input side.
    pub size: usize,
    /// Observation channels.
    pub channels: usize,
    /// Whether tasks draw concurrent modules.
    pub modules: bool,
}

impl Held {
    /// The environment that draws training seed `seed`'s held-out tasks, the same for the
    /// trainer's evaluations and for `dmfb score`.
    pub fn env(self, seed: u64) -> RoutingEnv {
        let profile = Profile::minimal(self.size, self.size);
        let stream = stream_seed(seed, 99);
        let mut env = RoutingEnv::new(&profile, self.size, WearMode::Healthy, self.channels, stream);
        if !self.modules {
            env.set_module_share(0.0);
        }
        env
    }
}

/// Runs a network greedily on `tasks` of training seed `seed`'s healthy held-out tasks: (success
/// share, mean policy-steps / shortest-path over the successes).
pub fn evaluate_greedy(model: &PolicyNet, held: Held, tasks: usize, seed: u64) -> (f64, f64) {
    let mut env = held.env(seed);
    let shape = env.shape();
    let plain = infer_device();
    let (mut ok, mut ratio) = (0usize, 0f64);
    for _ in 0..tasks {
        env.reset();
        let shortest = env.distance().max(1);
        let mut steps = 0u32;
        loop {
            let (logits, _) = model.forward(tensor4(
                env.observation().to_vec(),
                [1, shape.channels, shape.height, shape.width],
                &plain,
            ));
            let l = to_vec(logits);
            let a = greedy_action(&l[..ACTIONS]);
            let s = env.step(a);
            steps += 1;
            if s.done {
                if s.arrived {
                    ok += 1;
                    ratio += f64::from(steps) / f64::from(shortest);
                }
                break;
            }
        }
    }
    (
        ok as f64 / tasks as f64,
        if ok > 0 { ratio / ok as f64 } else { f64::NAN },
    )
}

/// One rollout as collected: per transition (index = step * envs + env) the observation, the
/// teacher's distribution (imitation only), the action, its log-probability, the value, the
/// reward and whether the episode ended; and each environment's value after the last step.
struct Collected {
    obs: Vec<f32>,
    targets: Vec<f32>,
    actions: Vec<usize>,
    logps: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    dones: Vec<bool>,
    last_values: Vec<f32>,
}

impl Collected {
    fn with_capacity(n: usize, obs_len: usize, imitate: bool) -> Self {
        Self {
            obs: Vec::with_capacity(n * obs_len),
            targets: Vec::with_capacity(if imitate { n * ACTIONS } else { 0 }),
            actions: Vec::with_capacity(n),
            logps: Vec::with_capacity(n),
            values: Vec::with_capacity(n),
            rewards: Vec::with_capacity(n),
            dones: Vec::with_capacity(n),
            last_values: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trainer(end: Option<f64>) -> Trainer {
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

    #[test]
    fn an_erring_episode_is_replayed_up_to_the_cap_only_with_a_replay_share() {
        let mut t = trainer(None);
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
    fn an_imitation_batch_shows_each_state_in_all_eight_orientations_only_when_asked() {
        let mut t = trainer(None);
        let shape = t.obs_shape();
        let obs = t.envs[0].observation().to_vec();
        let label = t.envs[0].teacher();
        let idx = vec![0; 64];
        let (plain_o, plain_t) = t.imitation_batch(&idx, &obs, shape, &label);
        assert!(plain_o.chunks(obs.len()).all(|row| row == obs.as_slice()));
        assert!(plain_t.chunks(label.len()).all(|row| row == label.as_slice()));
        t.cfg.symmetries = true;
        let (o, l) = t.imitation_batch(&idx, &obs, shape, &label);
        let mut seen = [false; 8];
        for (row, row_label) in o.chunks(obs.len()).zip(l.chunks(label.len())) {
            let k = Symmetry::ALL
                .iter()
                .position(|sym| {
                    let (mut turned, mut turned_label) = (vec![0f32; obs.len()], [0f32; ACTIONS]);
                    sym.apply(shape, &obs, &mut turned);
                    sym.turn_label(&label, &mut turned_label);
                    turned == row && turned_label == row_label
                })
                .expect("a row is the state turned by one symmetry, its label alike");
            seen[k] = true;
        }
        assert_eq!(seen, [true; 8], "64 draws leave out an orientation");
    }

    #[test]
    fn the_imitation_rate_anneals_linearly_over_the_imitation_phase_only_when_asked() {
        let mut t = trainer(Some(1e-5));
        let mut constant = trainer(None);
        for (done, want) in [(0, 1e-3), (500, 5.05e-4), (1000, 1e-5), (3000, 1e-5)] {
            t.steps_done = done;
            constant.steps_done = done;
            assert!((t.imitation_lr() - want).abs() < 1e-12, "{done}: {}", t.imitation_lr());
            assert_eq!(constant.imitation_lr(), 1e-3);
        }
    }

    #[test]
    fn first_ties_put_the_whole_label_on_the_first_good_move_and_uniform_ties_keep_the_teacher() {
        assert_eq!(Ties::First.label([0.5, 0.0, 0.5, 0.0]), [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(Ties::First.label([0.0, 0.0, 0.5, 0.5]), [0.0, 0.0, 1.0, 0.0]);
        assert_eq!(Ties::First.label([0.0, 1.0, 0.0, 0.0]), [0.0, 1.0, 0.0, 0.0]);
        assert_eq!(Ties::Uniform.label([0.0, 0.0, 0.5, 0.5]), [0.0, 0.0, 0.5, 0.5]);
    }

    #[test]
    fn any_ties_cost_nothing_for_a_sure_good_move_where_uniform_ties_cost_the_split() {
        let d = infer_device();
        let logits = || tensor2(vec![20.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [2, 4], &d);
        let labels = || tensor2(vec![0.5, 0.5, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0], [2, 4], &d);
        let loss = |ties| to_vec(imitation_loss(logits(), labels(), ties))[0];
        // Row 1: all on a good move. Row 2 (weight 2): uniform over four, one of them good.
        let any = (0.0 + 2.0 * 4f32.ln()) / 2.0;
        assert!(
            (loss(Ties::Any) - any).abs() < 1e-4,
            "{} against {any}",
            loss(Ties::Any)
        );
        let uniform = (0.5 * 20.0 + 2.0 * 4f32.ln()) / 2.0;
        assert!((loss(Ties::Uniform) - uniform).abs() < 1e-3, "{}", loss(Ties::Uniform));
    }

    #[test]
    fn the_greedy_move_agrees_with_the_teacher_only_when_the_teacher_allows_it() {
        assert!(greedy_agrees(&[0.1, 2.0, 0.3, 0.0], &[0.5, 0.5, 0.0, 0.0]));
        assert!(!greedy_agrees(&[0.1, 2.0, 0.3, 0.0], &[0.5, 0.0, 0.5, 0.0]));
    }

    #[test]
    fn hard_states_weigh_one_plus_the_hard_weight_in_the_imitation_labels() {
        let mut t = trainer(None);
        t.cfg.hard_weight = 4.0;
        let c = t.collect(true);
        let sums: Vec<f32> = c.targets.chunks(ACTIONS).map(|r| r.iter().sum()).collect();
        let hard = sums.iter().filter(|s| (*s - 5.0).abs() < 1e-4).count();
        let easy = sums.iter().filter(|s| (*s - 1.0).abs() < 1e-4).count();
        assert_eq!(hard + easy, sums.len(), "every label sums to 1 or 5: {sums:?}");
        assert!(
            hard > 0 && easy > 0,
            "an untrained policy is right in some states, wrong in others: {hard} hard, {easy} easy"
        );
    }

    #[test]
    fn a_resumed_network_is_the_checkpoints_with_its_hidden_layer() {
        let dir = std::env::temp_dir().join(format!("dmfb-hidden-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("wide.ckpt.safetensors");
        let mut wide = trainer(None);
        wide.spec.hidden = 16;
        wide.model = PolicyNet::with_hidden(3, 5, 16, 9, &wide.device);
        wide.checkpoint(&path).expect("save");
        let mut same = trainer(None);
        same.spec.hidden = 16;
        same.model = PolicyNet::with_hidden(3, 5, 16, 1, &same.device);
        same.resume(&path).expect("the same layout resumes");
        assert_eq!(same.model().hidden_units(), 16);
        assert_eq!(checkpoint_hidden_units(&path).expect("read"), 16);
        // A network of another layout takes the checkpoint's: the same weights, the same logits.
        let obs = vec![0.5f32; 3 * 25];
        let logits = |t: &Trainer| -> Vec<f32> {
            let x = Tensor::<4>::from_data(TensorData::new(obs.clone(), [1, 3, 5, 5]), &t.device);
            t.model().forward(x).0.into_data().try_into_vec().unwrap_or_default()
        };
        for other in [0, 32] {
            let mut t = trainer(None);
            t.model = PolicyNet::with_hidden(3, 5, other, 1, &t.device);
            t.resume(&path).expect("resumes as the checkpoint's layout");
            assert_eq!((t.model().hidden_units(), t.spec.hidden), (16, 16));
            assert_eq!(logits(&t), logits(&wide));
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
