//! ONNX export of a trained policy (burn-onnx) and its JSON sidecar: input shape, channels,
//! board size, training steps, score against shortest paths, and the exact command.

use super::TrainError;
use super::policy::PolicyNet;
use burn::prelude::*;
use burn_onnx::export::OnnxExporter;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The sidecar written next to every model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sidecar {
    /// `[1, C, H, W]`.
    pub input_shape: [usize; 4],
    /// Channel meanings, in order.
    pub channels: Vec<String>,
    /// Largest chip side the model serves.
    pub board_size: usize,
    /// Outputs, in order.
    pub outputs: Vec<String>,
    /// Environment steps trained.
    pub steps: u64,
    /// Of those, the steps spent imitating the teacher (the rest are PPO); absent in sidecars
    /// written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imitation_steps: Option<u64>,
    /// Share of 200 held-out healthy tasks completed greedily (the last point of the curve).
    pub success: f64,
    /// Mean policy path length / shortest path over the completed tasks (the score against
    /// `static`, which takes the shortest path on a healthy chip).
    pub path_ratio_vs_static: f64,
    /// The final score on more held-out tasks (absent in older sidecars).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out: Option<HeldOutScore>,
    /// The command that trained it (the last leg's, for a resumed run).
    pub command: String,
    /// Steps at which the run was resumed from its checkpoint (`--resume`), in order; empty for
    /// a run in one go. A resume reloads the weights only (Adam's moments and the task stream
    /// start afresh), so such a run reproduces by stopping at each of these (`--steps N`) and
    /// resuming from there, not by the command alone.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub resumed_at: Vec<u64>,
}

impl Sidecar {
    /// The training run's seed, as its command gave it (`--seed`, else the default 1): the
    /// held-out tasks are drawn from it.
    pub fn seed(&self) -> u64 {
        seed_in_command(&self.command)
    }

    /// Whether the run trained (and was scored) on tasks without concurrent modules.
    pub fn without_modules(&self) -> bool {
        self.command.split_whitespace().any(|w| w == "--no-modules")
    }
}

/// The seed a `dmfb train` command line gave (`--seed S`), else the default 1.
pub fn seed_in_command(command: &str) -> u64 {
    let words: Vec<&str> = command.split_whitespace().collect();
    words
        .iter()
        .position(|w| *w == "--seed")
        .and_then(|i| words.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
}

/// The bare network's greedy score on held-out healthy tasks, taken once at export.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeldOutScore {
    /// Tasks scored.
    pub tasks: usize,
    /// Share completed.
    pub success: f64,
    /// Mean policy path length / shortest path over the completed ones.
    pub path_ratio: f64,
}

/// Channel names for a `channels`-channel observation.
pub fn channel_names(channels: usize) -> Vec<String> {
    let mut v = vec!["droplet".to_string(), "destination".to_string(), "blocked".to_string()];
    if channels > 3 {
        v.push("wear (1 - estimated health)".to_string());
    }
    v
}

/// Exports `model` (validation copy) for a `[1, channels, size, size]` input.
pub fn export_onnx(model: &PolicyNet, channels: usize, size: usize, path: &Path) -> Result<(), TrainError> {
    export_onnx_batch(model, 1, channels, size, path)
}

/// Exports `model` for a `[batch, channels, size, size]` input (several droplets in one call).
pub fn export_onnx_batch(
    model: &PolicyNet,
    batch: usize,
    channels: usize,
    size: usize,
    path: &Path,
) -> Result<(), TrainError> {
    let device = Device::flex();
    let model = model.valid().to_device(&device);
    let sample = Tensor::<4>::zeros([batch, channels, size, size], &device);
    let onnx = OnnxExporter::new()
        .export(&model, sample, |m: &PolicyNet, x: Tensor<4>| m.forward(x))
        .map_err(|e| TrainError::Export(e.to_string()))?;
    crate::files::write_via(path, |tmp| {
        onnx.save(tmp).map_err(|e| std::io::Error::other(e.to_string()))
    })
    .map_err(|e| TrainError::WriteModel {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// Writes the sidecar JSON.
pub fn write_sidecar(path: &Path, s: &Sidecar) -> Result<(), TrainError> {
    let text = serde_json::to_string_pretty(s)?;
    crate::files::write_via(path, |tmp| std::fs::write(tmp, text + "\n")).map_err(TrainError::io(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sidecar(command: &str) -> Sidecar {
        Sidecar {
            input_shape: [1, 3, 5, 5],
            channels: channel_names(3),
            board_size: 5,
            outputs: Vec::new(),
            steps: 0,
            imitation_steps: None,
            success: 0.0,
            path_ratio_vs_static: 1.0,
            held_out: None,
            command: command.into(),
            resumed_at: Vec::new(),
        }
    }

    #[test]
    fn the_seed_and_the_module_setting_are_read_from_the_training_command() {
        let s = sidecar("dmfb train --size 5 --no-modules --seed 7 --out models/x.onnx");
        assert_eq!((s.seed(), s.without_modules()), (7, true));
        let s = sidecar("dmfb train --size 5 --out models/x.onnx");
        assert_eq!((s.seed(), s.without_modules()), (1, false));
        // A seed that is not a number leaves the default, as `dmfb train` would have refused it.
        assert_eq!(seed_in_command("dmfb train --seed x"), 1);
    }
}
