//! The files of a training run beside its model: the sidecar, the learning-curve CSV, the
//! checkpoint and the record of its resumes.

use super::held_out::EvalPoint;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Paths written by a training run.
#[derive(Debug, Clone)]
pub struct RunFiles {
    /// The ONNX model.
    pub onnx: PathBuf,
    /// The sidecar JSON.
    pub sidecar: PathBuf,
    /// The learning curve CSV.
    pub curve: PathBuf,
    /// The checkpoint.
    pub checkpoint: PathBuf,
    /// The steps at which the run was resumed, one per line.
    pub legs: PathBuf,
}

impl RunFiles {
    /// Files beside `onnx`: NAME.json, NAME.curve.csv, NAME.ckpt.safetensors, NAME.ckpt.legs.
    pub fn beside(onnx: &Path) -> Self {
        Self {
            onnx: onnx.to_path_buf(),
            sidecar: onnx.with_extension("json"),
            curve: onnx.with_extension("curve.csv"),
            checkpoint: onnx.with_extension("ckpt.safetensors"),
            legs: onnx.with_extension("ckpt.legs"),
        }
    }
}

/// Records that the run was resumed at `steps`.
pub fn append_leg(path: &Path, steps: u64) -> std::io::Result<()> {
    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
    writeln!(f, "{steps}")
}

/// The steps at which the run was resumed (none when the record is absent); a line that is not
/// a number is an error naming the file.
pub fn read_legs(path: &Path) -> Result<Vec<u64>, super::TrainError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(super::TrainError::io(path)(e)),
    };
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.trim().parse().map_err(|_| super::TrainError::BadLegs {
                path: path.to_path_buf(),
                line: l.to_string(),
            })
        })
        .collect()
}

/// Appends one evaluation row to the learning-curve CSV (header on a new file).
pub fn append_curve(path: &Path, p: &EvalPoint) -> std::io::Result<()> {
    let new = !path.exists();
    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
    if new {
        writeln!(f, "steps,mean_episode_reward,success,path_ratio,wall_s")?;
    }
    writeln!(
        f,
        "{},{:.4},{:.4},{:.4},{:.1}",
        p.steps, p.mean_reward, p.success, p.path_ratio, p.wall_s
    )
}

/// Shows an evaluation's `line` on the progress bar, and off a terminal (a run in the
/// background, its output to a file, where the bar is hidden) prints it with the progress.
pub fn report_eval(bar: &indicatif::ProgressBar, done: u64, total: u64, unit: &str, wall_s: f64, line: String) {
    if bar.is_hidden() {
        eprintln!("{done} / {total} {unit}, {wall_s:.0} s: {line}");
    }
    bar.set_message(line);
}
