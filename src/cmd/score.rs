//! `dmfb score`: a routing policy's greedy success on held-out healthy tasks, as `dmfb train`
//! scored it (the same tasks for the same seed), with a 95% interval and how the failures ended.

use super::CmdError;
use super::args::{JsonArg, to_json};
use crate::route::rl::Policy;
use crate::route::score::{Score, ScoreSpec, score_policy};
use clap::Args;
use std::path::PathBuf;

/// The most tasks one run scores.
const MAX_TASKS: usize = 1_000_000;

/// `dmfb score`.
#[derive(Debug, Clone, Args)]
pub struct ScoreArgs {
    /// The ONNX policy, e.g. models/rl-20x20.onnx (3 or 4 channels).
    #[arg(long)]
    model: PathBuf,
    /// Held-out tasks to run (the sidecar's `held_out` score is the first 1 000 of its seed).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1000)]
    tasks: usize,
    /// The training run's seed: its held-out tasks are drawn (1 unless the model's command
    /// gave --seed).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    seed: u64,
    /// Tasks without concurrent modules (for a model trained with --no-modules).
    #[arg(long)]
    no_modules: bool,
    #[command(flatten)]
    json: JsonArg,
}

/// `dmfb score --json`: the score with what it was measured on and its share and interval.
#[derive(serde::Serialize)]
struct ScoreJson {
    model: String,
    seed: u64,
    success: f64,
    interval95: [f64; 2],
    #[serde(flatten)]
    score: Score,
}

/// Runs `dmfb score`.
pub fn run(args: ScoreArgs) -> Result<(), CmdError> {
    if !(1..=MAX_TASKS).contains(&args.tasks) {
        return Err(CmdError::BadArg {
            flag: "--tasks",
            value: args.tasks.to_string(),
            reason: format!("must be between 1 and {MAX_TASKS}"),
        });
    }
    let policy = Policy::load(&args.model)?;
    let spec = ScoreSpec {
        tasks: args.tasks,
        seed: args.seed,
        modules: !args.no_modules,
    };
    let bar = super::progress::bar(args.tasks as u64, "tasks");
    let score = score_policy(&policy, spec, || bar.inc(1))?;
    bar.finish_and_clear();
    if args.json.json {
        let (lo, hi) = score.interval95();
        let out = ScoreJson {
            model: args.model.display().to_string(),
            seed: args.seed,
            success: score.success(),
            interval95: [lo, hi],
            score,
        };
        println!("{}", to_json(&out)?);
    } else {
        print!("{}", report(&args, &score));
    }
    Ok(())
}

/// The score in words.
fn report(args: &ScoreArgs, s: &Score) -> String {
    let (lo, hi) = s.interval95();
    let failed = s.tasks - s.arrived;
    format!(
        "{}: greedy success {:.1}% of {} held-out {}x{} tasks (seed {}; 95% interval {:.1}-{:.1}%), path length x{:.3} of shortest\n\
         {failed} failed: {} looped among a few electrodes, {} pushed into a wall or module, {} wandered\n",
        args.model.display(),
        s.success() * 100.0,
        s.tasks,
        s.size,
        s.size,
        args.seed,
        lo * 100.0,
        hi * 100.0,
        s.path_ratio,
        s.looped,
        s.stuck,
        s.wandered
    )
}
