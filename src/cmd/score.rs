//! `dmfb score`: a routing policy's greedy success on held-out healthy tasks, as `dmfb train`
//! scored it (the same tasks for the same seed), with a 95% interval and how the failures ended;
//! `--symmetric` averages each move over the chip's eight symmetries.

use super::CmdError;
use super::args::{JsonArg, to_json};
use crate::rl::export::Sidecar;
use crate::route::rl::Policy;
use crate::route::score::{Score, ScoreSpec, score_policy};
use clap::Args;
use std::path::{Path, PathBuf};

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
    /// The training run's seed, whose held-out tasks are drawn (default: the seed in the
    /// command of the sidecar beside the model, else 1).
    #[arg(long, allow_negative_numbers = true)]
    seed: Option<u64>,
    /// Tasks without concurrent modules (default: as the sidecar's command trained).
    #[arg(long)]
    no_modules: bool,
    /// Average each move's logits over the chip's eight rotations and mirror images (eight
    /// passes of the network per move) instead of one pass.
    #[arg(long)]
    symmetric: bool,
    #[command(flatten)]
    json: JsonArg,
}

/// `dmfb score --json`: the score with what it was measured on and its share and interval.
#[derive(serde::Serialize)]
struct ScoreJson {
    model: String,
    /// What ran the network: `native` (the Table 1 network) or `tract`.
    runtime: &'static str,
    seed: u64,
    modules: bool,
    /// Whether each move averaged the network over the eight symmetries.
    symmetric: bool,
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
    let spec = spec(&args);
    let bar = super::progress::bar(args.tasks as u64, "tasks");
    let score = score_policy(&policy, spec, || bar.inc(1))?;
    bar.finish_and_clear();
    if args.json.json {
        let (lo, hi) = score.interval95();
        let out = ScoreJson {
            model: args.model.display().to_string(),
            runtime: policy.runtime(),
            seed: spec.seed,
            modules: spec.modules,
            symmetric: spec.symmetric,
            success: score.success(),
            interval95: [lo, hi],
            score,
        };
        println!("{}", to_json(&out)?);
    } else {
        print!("{}", report(&args.model, policy.runtime(), &spec, &score));
    }
    Ok(())
}

/// The tasks asked for, the seed and module setting taken from the sidecar beside the model
/// where the flags leave them open (a missing or unreadable sidecar gives the defaults).
fn spec(args: &ScoreArgs) -> ScoreSpec {
    let sidecar: Option<Sidecar> = std::fs::read_to_string(args.model.with_extension("json"))
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok());
    ScoreSpec {
        tasks: args.tasks,
        seed: args.seed.or(sidecar.as_ref().map(Sidecar::seed)).unwrap_or(1),
        modules: !(args.no_modules || sidecar.as_ref().is_some_and(Sidecar::without_modules)),
        symmetric: args.symmetric,
    }
}

/// The score in words.
fn report(model: &Path, runtime: &str, spec: &ScoreSpec, s: &Score) -> String {
    let (lo, hi) = s.interval95();
    let failed = s.tasks - s.arrived;
    format!(
        "{}: greedy success {:.1}% of {} held-out {}x{} tasks{} (seed {}; 95% interval {:.1}-{:.1}%), path length x{:.3} of shortest; run by {runtime}{}\n\
         {failed} failed: {} looped among a few electrodes, {} pushed into a wall or module, {} wandered\n",
        model.display(),
        s.success() * 100.0,
        s.tasks,
        s.size,
        s.size,
        if spec.modules { "" } else { " without modules" },
        spec.seed,
        lo * 100.0,
        hi * 100.0,
        s.path_ratio,
        if spec.symmetric {
            ", averaged over the 8 symmetries"
        } else {
            ""
        },
        s.looped,
        s.stuck,
        s.wandered
    )
}
