//! `dmfb eval`: every router on the same seeded tasks and the same initial wear, bucketed by
//! chip age as in the paper's Fig. 8; routers run in parallel threads. With `--agents N` each
//! task is a game of N droplets routed at once (`cmd::games`) and its figure the makespan.

use super::args::{JsonArg, ModelArgs, ProfileArg, to_json};
use super::sim::{MAX_TASKS, RunConfig, RunError, RunResult, check_count, run_routing};
use super::{CmdError, progress};
use crate::profile::Profile;
use crate::route::RouterKind;
use crate::sim::stream_seed;
use clap::Args;
use indicatif::ProgressBar;
use serde::Serialize;
use std::collections::BTreeMap;

/// `dmfb eval`.
#[derive(Debug, Clone, Args)]
pub struct EvalArgs {
    #[command(flatten)]
    profile: ProfileArg,
    /// Comma-separated routers.
    #[arg(long, value_enum, default_value = "static,adaptive,oracle", value_delimiter = ',')]
    routers: Vec<RouterKind>,
    #[command(flatten)]
    models: ModelArgs,
    /// Tasks per seed.
    #[arg(long, allow_negative_numbers = true, default_value_t = 5000)]
    tasks: usize,
    /// Number of seeds (simulated chips).
    #[arg(long, allow_negative_numbers = true, default_value_t = 3)]
    seeds: usize,
    /// Base seed.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    seed: u64,
    /// Chip-age buckets (at most one per task).
    #[arg(long, allow_negative_numbers = true, default_value_t = 10)]
    buckets: usize,
    /// Fraction of degrading electrodes (overrides the profile).
    #[arg(long, allow_negative_numbers = true)]
    degrade_frac: Option<f64>,
    /// Droplets routed at once per task (a game; 1 to 8): the figure is the makespan.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    agents: usize,
    #[command(flatten)]
    json: JsonArg,
}

/// Settings of an evaluation.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Routers to compare.
    pub routers: Vec<RouterKind>,
    /// Tasks per seed.
    pub tasks: usize,
    /// Number of seeds (chips), 0..seeds mixed with `base_seed`.
    pub seeds: usize,
    /// Base seed.
    pub base_seed: u64,
    /// Chip-age buckets (Fig. 8's x axis).
    pub buckets: usize,
    /// Overrides the profile's fraction of degrading electrodes.
    pub degrade_frac: Option<f64>,
    /// Models for the learned routers.
    pub models: ModelArgs,
    /// Advanced by one per task of every router and seed.
    pub progress: ProgressBar,
    /// Droplets per task: 1 for single-droplet tasks, more for games.
    pub agents: usize,
}

/// One router's evaluation figures, averaged over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct RouterSummary {
    /// Share of tasks completed.
    pub completion: f64,
    /// Failed moves per seed.
    pub failed_moves: f64,
    /// Mean cycles per task.
    pub mean_cycles: f64,
    /// Mean cycles per task in each chip-age bucket.
    pub mean_cycles_by_bucket: Vec<f64>,
    /// Rule violations on the simulated chip (must be 0).
    pub violations: u64,
    /// Updates a learning router swapped in, per seed (`None` for one that does not learn).
    pub learning_updates: Option<f64>,
    /// Updates a learning router discarded because they failed, in all seeds (only when some
    /// were).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learning_discarded: Option<u64>,
    /// Frames the interlock refused, per seed (games only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refusals: Option<f64>,
    /// Mean lower bound of a game's makespan: its longest shortest path (games only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_lower_bound: Option<f64>,
    /// Mean makespan of the games that completed (games only; an incomplete game ends early
    /// when the engine gives a droplet up, so the plain mean flatters a router that deadlocks).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_completed_makespan: Option<f64>,
    /// Games with no solution at all on a healthy chip, per seed (games only; `chip::joint`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unsolvable_games: Option<f64>,
    /// Incomplete games the exhaustive search could not decide within its bound, per seed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub undecided_games: Option<f64>,
    /// Share of the games that have a solution (undecided ones counted as having one) that
    /// completed (games only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub completion_of_solvable: Option<f64>,
    /// Every incomplete game, per seed, with the search's verdict (games only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub incomplete_games: Option<Vec<Vec<super::games::IncompleteGame>>>,
}

/// The result of `dmfb eval`.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// Profile label.
    pub profile: String,
    /// Tasks per seed.
    pub tasks: usize,
    /// Seeds.
    pub seeds: usize,
    /// Fraction of degrading electrodes used.
    pub degrade_frac: f64,
    /// Task index ranges of the buckets, inclusive.
    pub buckets: Vec<[usize; 2]>,
    /// Per router, by name.
    pub routers: BTreeMap<String, RouterSummary>,
    /// Router names in the order asked.
    pub order: Vec<String>,
    /// Droplets per task (absent for single-droplet tasks).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub agents: Option<usize>,
}

/// Task index ranges of `buckets` chip-age buckets over `tasks` tasks, inclusive.
fn bucket_ranges(tasks: usize, buckets: usize) -> Vec<[usize; 2]> {
    (0..buckets)
        .map(|b| [b * tasks / buckets, ((b + 1) * tasks / buckets).max(1) - 1])
        .filter(|[a, z]| a <= z)
        .collect()
}

/// One router's runs over every seed.
fn run_seeds(profile: &Profile, router: RouterKind, cfg: &EvalConfig) -> Result<Vec<RunResult>, RunError> {
    (0..cfg.seeds)
        .map(|k| {
            let mut rc = RunConfig::for_profile(profile, cfg.tasks, stream_seed(cfg.base_seed, k as u64 + 100));
            rc.degrade_frac = cfg.degrade_frac;
            rc.models = cfg.models.clone();
            rc.progress = cfg.progress.clone();
            match cfg.agents {
                1 => run_routing(profile, router, &rc),
                n => super::games::run_games(profile, router, &rc, n),
            }
        })
        .collect()
}

/// Averages one router's runs over its seeds.
fn summarise(runs: &[RunResult], buckets: &[[usize; 2]]) -> RouterSummary {
    let n = runs.len() as f64;
    let by_bucket = buckets
        .iter()
        .map(|[a, z]| {
            let sum: u64 = runs.iter().map(|r| r.per_task[*a..=*z].iter().sum::<u64>()).sum();
            sum as f64 / (n * (z - a + 1) as f64)
        })
        .collect();
    RouterSummary {
        completion: runs.iter().map(|r| r.completed as f64 / r.tasks as f64).sum::<f64>() / n,
        failed_moves: runs.iter().map(|r| r.failed_moves as f64).sum::<f64>() / n,
        mean_cycles: runs.iter().map(|r| r.mean_cycles).sum::<f64>() / n,
        mean_cycles_by_bucket: by_bucket,
        violations: runs.iter().map(|r| r.violations).sum(),
        learning_updates: runs
            .iter()
            .map(|r| r.learning_updates.map(|u| u as f64))
            .sum::<Option<f64>>()
            .map(|u| u / n),
        learning_discarded: runs.iter().filter_map(|r| r.learning_discarded).reduce(|a, b| a + b),
        refusals: None,
        mean_lower_bound: None,
        mean_completed_makespan: None,
        unsolvable_games: None,
        undecided_games: None,
        completion_of_solvable: None,
        incomplete_games: None,
    }
}

/// Adds the figures only games have: refusals, the lower bound, the makespan of completed games
/// and completion among the games that have a solution.
fn summarise_games(summary: &mut RouterSummary, runs: &[RunResult]) {
    use super::games::Verdict;
    let n = runs.len() as f64;
    summary.refusals = Some(runs.iter().map(|r| r.refusals as f64).sum::<f64>() / n);
    summary.mean_lower_bound = Some(runs.iter().map(|r| r.mean_shortest_path).sum::<f64>() / n);
    let done: Vec<u64> = runs
        .iter()
        .flat_map(|r| r.per_task.iter().zip(&r.per_task_completed))
        .filter(|(_, ok)| **ok)
        .map(|(c, _)| *c)
        .collect();
    summary.mean_completed_makespan = (!done.is_empty()).then(|| done.iter().sum::<u64>() as f64 / done.len() as f64);
    let incomplete: Vec<Vec<_>> = runs
        .iter()
        .map(|r| r.incomplete_games.clone().unwrap_or_default())
        .collect();
    let count = |v: Verdict| incomplete.iter().flatten().filter(|g| g.verdict == v).count();
    let unsolvable = count(Verdict::Unsolvable);
    let games: usize = runs.iter().map(|r| r.tasks).sum();
    let completed: usize = runs.iter().map(|r| r.completed).sum();
    summary.unsolvable_games = Some(unsolvable as f64 / n);
    summary.undecided_games = Some(count(Verdict::Undecided) as f64 / n);
    summary.completion_of_solvable = Some(completed as f64 / games.saturating_sub(unsolvable).max(1) as f64);
    summary.incomplete_games = Some(incomplete);
}

/// Checks an evaluation before it runs: counts in range, no router twice, each router (and
/// its model) buildable on this chip.
pub fn check(profile: &Profile, cfg: &EvalConfig) -> Result<(), RunError> {
    if cfg.tasks == 0 || cfg.seeds == 0 || cfg.buckets == 0 {
        return Err(RunError::ZeroCount);
    }
    check_count("--tasks", cfg.tasks, MAX_TASKS)?;
    check_count("--seeds", cfg.seeds, 1000)?;
    check_count("--agents", cfg.agents, super::games::MAX_AGENTS)?;
    if let Some(r) = cfg
        .routers
        .iter()
        .enumerate()
        .find_map(|(i, r)| cfg.routers[..i].contains(r).then_some(*r))
    {
        return Err(RunError::DuplicateRouter(r));
    }
    for r in &cfg.routers {
        r.build(cfg.models.for_router(*r), profile.grid.rows, profile.grid.cols, true)?;
    }
    Ok(())
}

/// Runs every router on the same seeded tasks and wear, in parallel threads per router.
pub fn evaluate(profile: &Profile, cfg: &EvalConfig) -> Result<EvalReport, RunError> {
    check(profile, cfg)?;
    evaluate_checked(profile, cfg)
}

/// [`evaluate`] of a configuration [`check`] has passed.
fn evaluate_checked(profile: &Profile, cfg: &EvalConfig) -> Result<EvalReport, RunError> {
    let buckets = bucket_ranges(cfg.tasks, cfg.buckets.min(cfg.tasks));
    let results: Vec<Result<Vec<RunResult>, RunError>> = std::thread::scope(|s| {
        let handles: Vec<_> = cfg
            .routers
            .iter()
            .map(|r| (*r, s.spawn(move || run_seeds(profile, *r, cfg))))
            .collect();
        handles
            .into_iter()
            .map(|(r, h)| h.join().unwrap_or(Err(RunError::Panicked(r))))
            .collect()
    });
    let mut routers = BTreeMap::new();
    for (kind, runs) in cfg.routers.iter().zip(results) {
        let runs = runs?;
        let mut summary = summarise(&runs, &buckets);
        if cfg.agents > 1 {
            summarise_games(&mut summary, &runs);
        }
        routers.insert(kind.to_string(), summary);
    }
    Ok(EvalReport {
        profile: profile.label(),
        tasks: cfg.tasks,
        seeds: cfg.seeds,
        degrade_frac: cfg.degrade_frac.unwrap_or(profile.simulator.degrade_frac),
        buckets,
        routers,
        order: cfg.routers.iter().map(|r| r.to_string()).collect(),
        agents: (cfg.agents > 1).then_some(cfg.agents),
    })
}

/// Renders an evaluation as a text table: one row per bucket, one column per router.
pub fn render_table(r: &EvalReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let unit = match r.agents {
        Some(n) => format!("games of {n} droplets"),
        None => "tasks".to_string(),
    };
    let _ = writeln!(
        s,
        "profile {}  {} {}  seeds {}  degrading {:.0}%",
        r.profile,
        unit,
        r.tasks,
        r.seeds,
        r.degrade_frac * 100.0
    );
    let _ = write!(s, "{:<14}", if r.agents.is_some() { "games" } else { "tasks" });
    for name in &r.order {
        let _ = write!(s, "{name:>12}");
    }
    s.push('\n');
    for (b, [a, z]) in r.buckets.iter().enumerate() {
        let _ = write!(s, "{:<14}", format!("{a}-{z}"));
        for name in &r.order {
            let _ = write!(s, "{:>12.2}", r.routers[name].mean_cycles_by_bucket[b]);
        }
        s.push('\n');
    }
    type Cell = fn(&RouterSummary) -> String;
    let rows: [(&str, Cell); 10] = [
        ("mean cycles", |x| format!("{:.2}", x.mean_cycles)),
        ("mean if done", |x| {
            x.mean_completed_makespan.map_or("-".into(), |b| format!("{b:.2}"))
        }),
        ("lower bound", |x| {
            x.mean_lower_bound.map_or("-".into(), |b| format!("{b:.2}"))
        }),
        ("refusals", |x| x.refusals.map_or("-".into(), |v| format!("{v:.0}"))),
        ("completion", |x| format!("{:.1}%", x.completion * 100.0)),
        ("of solvable", |x| {
            x.completion_of_solvable
                .map_or("-".into(), |c| format!("{:.1}%", c * 100.0))
        }),
        ("unsolvable", |x| match (x.unsolvable_games, x.undecided_games) {
            (Some(u), Some(d)) if d > 0.0 => format!("{u:.0}+{d:.0}?"),
            (Some(u), _) => format!("{u:.0}"),
            _ => "-".into(),
        }),
        ("failed moves", |x| format!("{:.0}", x.failed_moves)),
        ("violations", |x| format!("{}", x.violations)),
        ("updates", |x| {
            x.learning_updates.map_or("-".into(), |u| format!("{u:.0}"))
        }),
    ];
    for (label, f) in rows {
        if r.agents.is_none()
            && matches!(
                label,
                "mean if done" | "lower bound" | "refusals" | "of solvable" | "unsolvable"
            )
        {
            continue;
        }
        let _ = write!(s, "{label:<14}");
        for name in &r.order {
            let _ = write!(s, "{:>12}", f(&r.routers[name]));
        }
        s.push('\n');
    }
    for name in &r.order {
        if let Some(d) = r.routers[name].learning_discarded {
            let _ = writeln!(
                s,
                "{name}: {d} update(s) failed (weights not finite) and were discarded; it went on with the policy before each"
            );
        }
    }
    s
}

/// Runs `dmfb eval`.
pub fn run(args: EvalArgs) -> Result<(), CmdError> {
    let profile = args.profile.load()?;
    args.models.check_used_by(&args.routers)?;
    let total = (args.routers.len() as u64)
        .saturating_mul(args.seeds as u64)
        .saturating_mul(args.tasks as u64);
    let cfg = EvalConfig {
        routers: args.routers,
        tasks: args.tasks,
        seeds: args.seeds,
        base_seed: args.seed,
        buckets: args.buckets,
        degrade_frac: args.degrade_frac,
        models: args.models,
        progress: progress::bar(total, if args.agents > 1 { "games" } else { "tasks" }),
        agents: args.agents,
    };
    check(&profile, &cfg)?;
    if args.buckets > args.tasks && args.tasks > 0 {
        eprintln!(
            "dmfb: --buckets {} is more than --tasks {}: one bucket per task",
            args.buckets, args.tasks
        );
    }
    let report = evaluate_checked(&profile, &cfg)?;
    cfg.progress.finish_and_clear();
    if args.json.json {
        println!("{}", to_json(&report)?);
    } else {
        print!("{}", render_table(&report));
    }
    Ok(())
}
