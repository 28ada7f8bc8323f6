//! `dmfb train`: runs PPO with a progress bar, evaluates and checkpoints periodically, and
//! exports the ONNX model with its sidecar at the end.

use super::TrainError;
use super::config::{PpoConfig, TrainSpec};
use super::export::{HeldOutScore, Sidecar, channel_names, export_onnx, write_sidecar};
use super::held_out::EvalPoint;
use super::ppo::Trainer;
use super::run_files::{RunFiles, append_curve, append_leg, read_legs, report_eval};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::Path;

/// Held-out tasks per evaluation on the curve.
pub const EVAL_TASKS: usize = 200;

/// Held-out tasks of the final score written into the sidecar.
pub const FINAL_EVAL_TASKS: usize = 1000;

/// Trains per `spec` with PPO settings `cfg`, writing the model to `out` (and its sidecar, curve and checkpoint beside
/// it); resumes from the checkpoint when `resume` is set and one exists, and otherwise starts
/// the convolutions from `warm_start` when given.
pub fn train(
    spec: TrainSpec,
    cfg: PpoConfig,
    out: &Path,
    (resume, warm_start): (bool, Option<&Path>),
    command: &str,
) -> Result<EvalPoint, TrainError> {
    let files = RunFiles::beside(out);
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(TrainError::io(dir))?;
    }
    let mut trainer = Trainer::new(spec.clone(), cfg);
    let mut resumed_at = Vec::new();
    if resume && files.checkpoint.exists() {
        let done = trainer.resume(&files.checkpoint)?;
        eprintln!("resumed from {} at {done} steps", files.checkpoint.display());
        // Read before training: a damaged record fails here, not at the export hours later.
        resumed_at = read_legs(&files.legs)?;
        if done < spec.steps {
            append_leg(&files.legs, done).map_err(TrainError::io(&files.legs))?;
            resumed_at.push(done);
        }
    } else {
        // The warm start first: a bad checkpoint must leave the earlier run's files as they were.
        if let Some(ckpt) = warm_start {
            trainer.warm_start_convolutions(ckpt)?;
            eprintln!("convolutions started from {}", ckpt.display());
        }
        for stale in [&files.curve, &files.legs].into_iter().filter(|p| p.exists()) {
            std::fs::remove_file(stale).map_err(TrainError::io(stale))?;
        }
    }
    let bar = ProgressBar::new(spec.steps);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} steps {per_sec} eta {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(trainer.steps_done);
    let mut next_eval = trainer.steps_done + spec.eval_every;
    let started = std::time::Instant::now();
    let mut last = EvalPoint {
        steps: trainer.steps_done,
        success: 0.0,
        path_ratio: f64::NAN,
        mean_reward: f64::NAN,
        wall_s: 0.0,
    };
    while trainer.steps_done < spec.steps {
        trainer.iterate();
        bar.set_position(trainer.steps_done);
        if trainer.steps_done >= next_eval || trainer.steps_done >= spec.steps {
            next_eval += spec.eval_every;
            last = score(&mut trainer, started, true);
            append_curve(&files.curve, &last).map_err(TrainError::io(&files.curve))?;
            trainer.checkpoint(&files.checkpoint)?;
            let line = format!(
                "success {:.1}% path x{:.3} reward {:.2}",
                last.success * 100.0,
                last.path_ratio,
                last.mean_reward
            );
            report_eval(&bar, trainer.steps_done, spec.steps, "steps", last.wall_s, line);
        }
    }
    bar.finish();
    if last.path_ratio.is_nan() && last.success == 0.0 {
        // Nothing was trained in this call (e.g. `--resume` with `--steps` already reached, to
        // export a run stopped early): score the loaded weights.
        last = score(&mut trainer, started, false);
    }
    export(&trainer, &files, &last, (command, resumed_at))?;
    Ok(last)
}

/// Exports the trainer's network and writes its sidecar: the run's last curve point `last`, the
/// final score on [`FINAL_EVAL_TASKS`] held-out tasks, and how it was run (its last command and
/// the steps it was resumed at).
fn export(
    trainer: &Trainer,
    files: &RunFiles,
    last: &EvalPoint,
    (command, resumed_at): (&str, Vec<u64>),
) -> Result<(), TrainError> {
    let spec = &trainer.spec;
    export_onnx(trainer.model(), spec.channels, spec.size, &files.onnx)?;
    eprintln!("scoring on {FINAL_EVAL_TASKS} held-out tasks");
    let (success, path_ratio) = trainer.evaluate(FINAL_EVAL_TASKS);
    eprintln!(
        "held out: greedy success {:.1}% of {FINAL_EVAL_TASKS} tasks, path length x{path_ratio:.3} of shortest",
        success * 100.0
    );
    let sidecar = Sidecar {
        input_shape: [1, spec.channels, spec.size, spec.size],
        channels: channel_names(spec.channels),
        board_size: spec.size,
        outputs: vec!["action logits [1,4] (N, S, E, W)".into(), "value [1,1]".into()],
        steps: trainer.steps_done,
        imitation_steps: Some(trainer.imitation_steps_done()),
        success: last.success,
        path_ratio_vs_static: last.path_ratio,
        held_out: Some(HeldOutScore {
            tasks: FINAL_EVAL_TASKS,
            success,
            path_ratio,
        }),
        command: command.to_string(),
        resumed_at,
    };
    write_sidecar(&files.sidecar, &sidecar)
}

/// The greedy score of the trainer's network now, with the mean episode reward since the last
/// score when `with_reward`.
fn score(trainer: &mut Trainer, started: std::time::Instant, with_reward: bool) -> EvalPoint {
    let (success, path_ratio) = trainer.evaluate(EVAL_TASKS);
    EvalPoint {
        steps: trainer.steps_done,
        success,
        path_ratio,
        mean_reward: if with_reward {
            trainer.take_mean_reward()
        } else {
            f64::NAN
        },
        wall_s: started.elapsed().as_secs_f64(),
    }
}
