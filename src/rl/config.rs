//! The learning side's settings: PPO's hyper-parameters (the paper's stable-baselines defaults:
//! 8 environments, clip 0.2, γ 0.99, GAE λ 0.95, lr 2.5e-4, entropy 0.01), how gradients are
//! clipped, how an imitation label shares out between equally good moves, and what a run trains.

use super::env::WearMode;
use super::policy::ACTIONS;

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
