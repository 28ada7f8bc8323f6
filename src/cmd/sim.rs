//! `dmfb sim`: one router over N seeded routing tasks on a simulated chip, headless
//! (`experiment::run_routing`), printed as a line or JSON.

use super::args::{JsonArg, ModelArgs, ProfileArg, to_json};
use super::store::StoreArgs;
use super::{CmdError, progress};
use crate::experiment::{Lowered, RunSpec, run_routing};
use crate::route::RouterKind;
use crate::store::RunInfo;
use clap::Args;
use std::path::PathBuf;

/// `dmfb sim`.
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    #[command(flatten)]
    profile: ProfileArg,
    /// The router.
    #[arg(long, value_enum, default_value_t = RouterKind::Adaptive)]
    router: RouterKind,
    #[command(flatten)]
    models: ModelArgs,
    /// Number of routing tasks.
    #[arg(long, allow_negative_numbers = true, default_value_t = 100)]
    tasks: usize,
    /// Drive one electrode below nominal, ROW,COL:VPP (degradation injection); the JSON then
    /// lists the tasks whose droplet passed over it.
    #[arg(long)]
    lower: Option<Lowered>,
    /// Seed of wear, tasks and outcomes.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    seed: u64,
    /// Fraction of degrading electrodes (overrides the profile).
    #[arg(long, allow_negative_numbers = true)]
    degrade_frac: Option<f64>,
    #[command(flatten)]
    store: StoreArgs,
    #[command(flatten)]
    json: JsonArg,
}

/// Runs `dmfb sim`.
pub fn run(args: SimArgs) -> Result<(), CmdError> {
    let profile = args.profile.load()?;
    args.models.check_used_by(&[args.router])?;
    let bar = progress::bar(args.tasks as u64, "tasks");
    let mut spec = RunSpec::for_profile(&profile, args.tasks, args.seed);
    spec.degrade_frac = args.degrade_frac;
    spec.lowered = args.lower;
    spec.models = args.models.paths();
    spec.progress = progress::told(&bar);
    let info = RunInfo {
        command: "sim".into(),
        router: Some(args.router.to_string()),
        model: spec.models.for_router(args.router).map(PathBuf::from),
        protocol: None,
        seed: Some(args.seed),
    };
    let mut inputs = args.profile.inputs();
    inputs.extend(args.models.inputs());
    spec.store = args.store.choice(false, &inputs)?.map(|c| (c, info));
    let r = run_routing(&profile, args.router, &spec)?;
    bar.finish_and_clear();
    if let Some(s) = &r.store {
        eprintln!("{}", s.describe());
        if let Some(w) = &s.warning {
            eprintln!("warning: {w}");
        }
    }
    if args.json.json {
        println!("{}", to_json(&r)?);
    } else {
        let t = &r.totals;
        println!(
            "{}: {} tasks, {} completed, {} cycles ({:.2} per task, shortest {:.2}), {} failed moves, {} violations",
            t.router,
            t.tasks,
            t.completed,
            t.cycles_total,
            t.mean_cycles,
            t.mean_shortest_path,
            t.failed_moves,
            t.violations
        );
    }
    Ok(())
}
