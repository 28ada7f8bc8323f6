//! `dmfb train`: imitation warm start and PPO, exported as ONNX with its sidecar, curve and
//! checkpoint.

use super::CmdError;
use crate::rl::env::WearMode;
use crate::rl::ppo::{GradClip, PpoConfig, TrainSpec};
use clap::Args;
use std::path::PathBuf;

/// `dmfb train`.
#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    /// Model input side (serves chips up to this size).
    #[arg(long)]
    size: usize,
    /// Environment steps.
    #[arg(long, allow_negative_numbers = true, default_value_t = 300_000)]
    steps: u64,
    /// Output model, e.g. models/rl-10x10.onnx (sidecar, curve and checkpoint beside it).
    #[arg(long)]
    out: PathBuf,
    /// Observation channels: 3 (rl) or 4 with the health channel (rl-health).
    #[arg(long, allow_negative_numbers = true, default_value_t = 3)]
    channels: usize,
    /// Wear while training.
    #[arg(long, value_enum, default_value_t = WearMode::Healthy)]
    wear: WearMode,
    /// Seed of the tasks, the wear and the initial weights (a seed fixes the run).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    seed: u64,
    /// Evaluate and checkpoint every this many steps.
    #[arg(long, allow_negative_numbers = true, default_value_t = 20_000)]
    eval_every: u64,
    /// Continue from the checkpoint beside --out.
    #[arg(long)]
    resume: bool,
    /// Learning rate of PPO (the paper's default 2.5e-4).
    #[arg(long, allow_negative_numbers = true, default_value_t = 2.5e-4)]
    lr: f64,
    /// Imitate the expected-cost teacher (shortest paths; with 4 channels, around worn
    /// electrodes) for the first this many steps, then PPO (0: PPO from the start).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0)]
    imitate_steps: u64,
    /// Learning rate while imitating.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1e-3)]
    imitate_lr: f64,
    /// Stop each PPO rollout's epochs once the policy's mean KL passes this (stable-baselines'
    /// target_kl); default: all epochs.
    #[arg(long)]
    target_kl: Option<f32>,
    /// Smallest chip side trained on (half the environments run smaller chips, padded), so
    /// the model serves smaller chips too; default: --size only.
    #[arg(long)]
    min_chip: Option<usize>,
    /// Train (and evaluate) on tasks without concurrent modules: the problem of the authors'
    /// DMFB-Env and of `scripts/sb3_reference.py --no-modules`.
    #[arg(long)]
    no_modules: bool,
    /// How gradients are clipped to norm 0.5: per parameter tensor, or by their global norm
    /// (stable-baselines3's `max_grad_norm`).
    #[arg(long, value_enum, default_value_t = GradClip::PerTensor)]
    grad_clip: GradClip,
}

impl TrainArgs {
    /// The run's specification, after checking the sizes.
    fn spec(&self) -> Result<TrainSpec, CmdError> {
        let bad = |flag: &'static str, value: usize, reason: String| CmdError::BadArg {
            flag,
            value: value.to_string(),
            reason,
        };
        if !(5..=64).contains(&self.size) {
            return Err(bad("--size", self.size, "must be between 5 and 64".into()));
        }
        if self.channels != 3 && self.channels != 4 {
            return Err(bad("--channels", self.channels, "must be 3 or 4".into()));
        }
        let min_chip = self.min_chip.unwrap_or(self.size);
        if !(3..=self.size).contains(&min_chip) {
            return Err(bad(
                "--min-chip",
                min_chip,
                format!("must be between 3 and --size ({})", self.size),
            ));
        }
        Ok(TrainSpec {
            size: self.size,
            channels: self.channels,
            wear: self.wear,
            steps: self.steps,
            seed: self.seed,
            eval_every: self.eval_every.max(1),
            imitate_steps: self.imitate_steps,
            min_chip,
            modules: !self.no_modules,
        })
    }
}

/// Runs `dmfb train`.
pub fn run(args: TrainArgs) -> Result<(), CmdError> {
    let spec = args.spec()?;
    let command: Vec<String> = std::iter::once("dmfb".to_string())
        .chain(std::env::args().skip(1))
        .collect();
    let cfg = PpoConfig {
        lr: args.lr,
        imitate_lr: args.imitate_lr,
        target_kl: args.target_kl,
        grad_clip: args.grad_clip,
        ..Default::default()
    };
    let last = crate::rl::train::train(spec, cfg, &args.out, args.resume, &command.join(" "))?;
    println!(
        "{}: {} steps, greedy success {:.1}%, path length x{:.3} of shortest",
        args.out.display(),
        last.steps,
        last.success * 100.0,
        last.path_ratio
    );
    Ok(())
}
