//! `dmfb train --agents N`: a team's training run with a progress bar, periodic greedy scores on
//! held-out games into the curve CSV, checkpoints per policy, and at the end every policy
//! exported as ONNX with the team's manifest.

use super::env::{TEAM_ACTIONS, TeamTeacher};
use super::manifest::{TeamFiles, TeamManifest, team_channel_names};
use super::train::{Scheme, TeamTrainer};
use crate::rl::TrainError;
use crate::rl::config::{PpoConfig, TrainSpec};
use crate::rl::device::train_device;
use crate::rl::export::export_onnx;
use crate::rl::held_out::EvalPoint;
use crate::rl::policy::PolicyNet;
use crate::rl::run_files::{append_curve, report_eval};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::Path;

/// Held-out games per evaluation.
pub const EVAL_GAMES: usize = 100;

/// What a team run is asked to do besides its [`TrainSpec`].
#[derive(Clone)]
pub struct TeamRun<'a> {
    /// Droplets per game.
    pub agents: usize,
    /// Policy sharing.
    pub scheme: Scheme,
    /// The manifest to write (policies, curve and checkpoints beside it).
    pub out: &'a Path,
    /// A single-droplet checkpoint of the same size to start every policy from.
    pub warm_start: Option<&'a Path>,
    /// Continue from the checkpoints beside `out`.
    pub resume: bool,
    /// The command line, for the manifest.
    pub command: &'a str,
    /// The router that runs the team, the manifest's kind.
    pub kind: &'a str,
    /// Makes one environment's teacher for the first `spec.imitate_steps` joint steps.
    pub teacher: Option<&'a dyn Fn() -> Box<dyn TeamTeacher>>,
}

/// Trains a team per `spec` and `run`; returns the last greedy score.
pub fn train_team(spec: TrainSpec, cfg: PpoConfig, run: &TeamRun) -> Result<EvalPoint, TrainError> {
    let files = TeamFiles::beside(run.out);
    let mut trainer = TeamTrainer::new(spec.clone(), cfg, run.agents, run.scheme).ok_or(TrainError::NoRoom {
        size: spec.size,
        agents: run.agents,
    })?;
    if let Some(dir) = run.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(TrainError::io(dir))?;
    }
    start(&mut trainer, run, &files)?;
    if let Some(make) = run.teacher {
        trainer.set_teachers(|_| make());
    }
    let bar = ProgressBar::new(spec.steps);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} joint steps {per_sec} eta {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(trainer.steps_done);
    let started = std::time::Instant::now();
    let mut next_eval = trainer.steps_done + spec.eval_every;
    let mut last = None;
    while trainer.steps_done < spec.steps {
        trainer.iterate();
        bar.set_position(trainer.steps_done);
        if trainer.steps_done >= next_eval || trainer.steps_done >= spec.steps {
            next_eval += spec.eval_every;
            let p = score(&mut trainer, started);
            append_curve(&files.curve, &p).map_err(TrainError::io(&files.curve))?;
            save(&mut trainer, &files)?;
            let line = format!(
                "all arrive {:.1}% {} score {:.2}",
                p.success * 100.0,
                makespan_text(p.path_ratio),
                p.mean_reward
            );
            report_eval(&bar, trainer.steps_done, spec.steps, "joint steps", p.wall_s, line);
            last = Some(p);
        }
    }
    bar.finish();
    let last = last.unwrap_or_else(|| score(&mut trainer, started));
    export(&trainer, &files, &last, run)?;
    Ok(last)
}

/// Resumes from the checkpoints, or warm-starts every policy, or starts afresh (dropping an old
/// curve).
fn start(trainer: &mut TeamTrainer, run: &TeamRun, files: &TeamFiles) -> Result<(), TrainError> {
    let scheme = trainer.scheme;
    if run.resume && files.checkpoint(0, scheme).exists() {
        for (p, l) in trainer.learners_mut().iter_mut().enumerate() {
            l.resume(&files.checkpoint(p, scheme))?;
        }
        trainer.steps_done = trainer.learners()[0].steps_done;
        eprintln!(
            "resumed from {} at {} joint steps",
            files.checkpoint(0, scheme).display(),
            trainer.steps_done
        );
        return Ok(());
    }
    if files.curve.exists() {
        std::fs::remove_file(&files.curve).map_err(TrainError::io(&files.curve))?;
    }
    if let Some(ckpt) = run.warm_start {
        let spec = trainer.spec.clone();
        let net = single_droplet_net(ckpt, spec.channels - 2, spec.size)?;
        let map: Vec<usize> = if spec.channels > 5 {
            vec![0, 1, 2, 5]
        } else {
            vec![0, 1, 2]
        };
        for l in trainer.learners_mut() {
            l.set_model(net.clone().widened(spec.channels, &map).with_more_actions(TEAM_ACTIONS));
        }
    }
    Ok(())
}

/// The held-out makespan against the lower bound, or that there is none when no game completed
/// (the ratio is then NaN).
pub fn makespan_text(ratio: f64) -> String {
    if ratio.is_finite() {
        format!("makespan x{ratio:.3} of the lower bound")
    } else {
        "no makespan (no game completed)".into()
    }
}

/// Loads a single-droplet checkpoint of `channels` input channels and side `size`.
fn single_droplet_net(ckpt: &Path, channels: usize, size: usize) -> Result<PolicyNet, TrainError> {
    use burn_store::{ModuleSnapshot, SafetensorsStore};
    let fail = |reason: String| TrainError::LoadCheckpoint {
        path: ckpt.to_path_buf(),
        reason,
    };
    if !ckpt.is_file() {
        return Err(fail("no such checkpoint file".into()));
    }
    let mut net = PolicyNet::new(channels, size, 0, &train_device());
    let mut store = SafetensorsStore::from_file(ckpt);
    net.load_from(&mut store).map_err(|e| {
        fail(format!(
            "not a {channels}-channel {size}x{size} single-droplet checkpoint: {e}"
        ))
    })?;
    Ok(net)
}

/// The greedy score now, with the mean team score of the games since the last score.
fn score(trainer: &mut TeamTrainer, started: std::time::Instant) -> EvalPoint {
    let mut p = trainer.evaluate(EVAL_GAMES);
    p.mean_reward = trainer.take_scores().1;
    p.wall_s = started.elapsed().as_secs_f64();
    p
}

/// Writes every policy's checkpoint, each with the team's joint steps beside it.
fn save(trainer: &mut TeamTrainer, files: &TeamFiles) -> Result<(), TrainError> {
    let (steps, scheme) = (trainer.steps_done, trainer.scheme);
    for (p, l) in trainer.learners_mut().iter_mut().enumerate() {
        l.steps_done = steps;
        l.checkpoint(&files.checkpoint(p, scheme))?;
    }
    Ok(())
}

/// Exports every policy and writes the manifest.
fn export(trainer: &TeamTrainer, files: &TeamFiles, last: &EvalPoint, run: &TeamRun) -> Result<(), TrainError> {
    let spec = &trainer.spec;
    let mut policies = Vec::new();
    for (p, l) in trainer.learners().iter().enumerate() {
        let path = files.onnx(p, trainer.scheme);
        export_onnx(l.model(), spec.channels, spec.size, &path)?;
        policies.push(
            path.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        );
    }
    let manifest = TeamManifest {
        kind: run.kind.into(),
        agents: trainer.agents,
        scheme: trainer.scheme,
        board_size: spec.size,
        input_shape: [1, spec.channels, spec.size, spec.size],
        channels: team_channel_names(spec.channels),
        outputs: "action logits [1,5] (N, S, E, W, stay); value [1,1]".into(),
        policies,
        steps: trainer.steps_done,
        success: last.success,
        makespan_ratio: last.path_ratio.is_finite().then_some(last.path_ratio),
        command: run.command.to_string(),
    };
    let text = serde_json::to_string_pretty(&manifest)?;
    crate::files::write_via(&files.manifest, |tmp| std::fs::write(tmp, text + "\n"))
        .map_err(TrainError::io(&files.manifest))
}
