//! Every router on the same seeded tasks and the same initial wear, bucketed by chip age as in
//! the paper's Fig. 8, routers in parallel threads; with more than one agent each task is a
//! game and its figure the makespan.

use super::error::{MAX_TASKS, RunError, check_count};
use super::games::{IncompleteGame, MAX_AGENTS, Verdict, run_games};
use super::spec::{ModelPaths, Progress, RunSpec};
use super::tasks::run_routing;
use super::totals::{Learning, RunTotals};
use crate::profile::Profile;
use crate::route::RouterKind;
use crate::sim::stream_seed;
use serde::Serialize;
use std::collections::BTreeMap;

/// Settings of an evaluation.
#[derive(Debug, Clone)]
pub struct EvalSpec {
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
    pub models: ModelPaths,
    /// Told of each task of every router and seed.
    pub progress: Progress,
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
    pub incomplete_games: Option<Vec<Vec<IncompleteGame>>>,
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

/// One seed's run of one router, tasks or games.
struct SeedRun {
    totals: RunTotals,
    learning: Learning,
    /// Games only: the games that did not complete.
    incomplete: Option<Vec<IncompleteGame>>,
}

/// One router's runs over every seed.
fn run_seeds(profile: &Profile, router: RouterKind, spec: &EvalSpec) -> Result<Vec<SeedRun>, RunError> {
    (0..spec.seeds)
        .map(|k| {
            let mut rs = RunSpec::for_profile(profile, spec.tasks, stream_seed(spec.base_seed, k as u64 + 100));
            rs.degrade_frac = spec.degrade_frac;
            rs.models = spec.models.clone();
            rs.progress = spec.progress.clone();
            Ok(match spec.agents {
                1 => {
                    let r = run_routing(profile, router, &rs)?;
                    SeedRun {
                        totals: r.totals,
                        learning: r.learning,
                        incomplete: None,
                    }
                }
                n => {
                    let g = run_games(profile, router, &rs, n)?;
                    SeedRun {
                        totals: g.totals,
                        learning: g.learning,
                        incomplete: Some(g.incomplete_games),
                    }
                }
            })
        })
        .collect()
}

/// Averages one router's runs over its seeds.
fn summarise(runs: &[SeedRun], buckets: &[[usize; 2]]) -> RouterSummary {
    let n = runs.len() as f64;
    let by_bucket = buckets
        .iter()
        .map(|[a, z]| {
            let sum: u64 = runs
                .iter()
                .map(|r| r.totals.per_task[*a..=*z].iter().sum::<u64>())
                .sum();
            sum as f64 / (n * (z - a + 1) as f64)
        })
        .collect();
    RouterSummary {
        completion: runs
            .iter()
            .map(|r| r.totals.completed as f64 / r.totals.tasks as f64)
            .sum::<f64>()
            / n,
        failed_moves: runs.iter().map(|r| r.totals.failed_moves as f64).sum::<f64>() / n,
        mean_cycles: runs.iter().map(|r| r.totals.mean_cycles).sum::<f64>() / n,
        mean_cycles_by_bucket: by_bucket,
        violations: runs.iter().map(|r| r.totals.violations).sum(),
        learning_updates: runs
            .iter()
            .map(|r| r.learning.learning_updates.map(|u| u as f64))
            .sum::<Option<f64>>()
            .map(|u| u / n),
        learning_discarded: runs
            .iter()
            .filter_map(|r| r.learning.learning_discarded)
            .reduce(|a, b| a + b),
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
fn summarise_games(summary: &mut RouterSummary, runs: &[SeedRun]) {
    let n = runs.len() as f64;
    summary.refusals = Some(runs.iter().map(|r| r.totals.refusals as f64).sum::<f64>() / n);
    summary.mean_lower_bound = Some(runs.iter().map(|r| r.totals.mean_shortest_path).sum::<f64>() / n);
    let done: Vec<u64> = runs
        .iter()
        .flat_map(|r| r.totals.per_task.iter().zip(&r.totals.per_task_completed))
        .filter(|(_, ok)| **ok)
        .map(|(c, _)| *c)
        .collect();
    summary.mean_completed_makespan = (!done.is_empty()).then(|| done.iter().sum::<u64>() as f64 / done.len() as f64);
    let incomplete: Vec<Vec<_>> = runs.iter().map(|r| r.incomplete.clone().unwrap_or_default()).collect();
    let count = |v: Verdict| incomplete.iter().flatten().filter(|g| g.verdict == v).count();
    let unsolvable = count(Verdict::Unsolvable);
    let games: usize = runs.iter().map(|r| r.totals.tasks).sum();
    let completed: usize = runs.iter().map(|r| r.totals.completed).sum();
    summary.unsolvable_games = Some(unsolvable as f64 / n);
    summary.undecided_games = Some(count(Verdict::Undecided) as f64 / n);
    summary.completion_of_solvable = Some(completed as f64 / games.saturating_sub(unsolvable).max(1) as f64);
    summary.incomplete_games = Some(incomplete);
}

/// Checks an evaluation before it runs: counts in range, no router twice, each router (and
/// its model) buildable on this chip.
pub fn check(profile: &Profile, spec: &EvalSpec) -> Result<(), RunError> {
    if spec.tasks == 0 || spec.seeds == 0 || spec.buckets == 0 {
        return Err(RunError::ZeroCount);
    }
    check_count("--tasks", spec.tasks, MAX_TASKS)?;
    check_count("--seeds", spec.seeds, 1000)?;
    check_count("--agents", spec.agents, MAX_AGENTS)?;
    if let Some(r) = spec
        .routers
        .iter()
        .enumerate()
        .find_map(|(i, r)| spec.routers[..i].contains(r).then_some(*r))
    {
        return Err(RunError::DuplicateRouter(r));
    }
    for r in &spec.routers {
        r.build(spec.models.for_router(*r), profile.grid.rows, profile.grid.cols, true)?;
    }
    Ok(())
}

/// Runs every router on the same seeded tasks and wear, in parallel threads per router.
pub fn evaluate(profile: &Profile, spec: &EvalSpec) -> Result<EvalReport, RunError> {
    check(profile, spec)?;
    evaluate_checked(profile, spec)
}

/// [`evaluate`] of a configuration [`check`] has passed.
pub fn evaluate_checked(profile: &Profile, spec: &EvalSpec) -> Result<EvalReport, RunError> {
    let buckets = bucket_ranges(spec.tasks, spec.buckets.min(spec.tasks));
    let results: Vec<Result<Vec<SeedRun>, RunError>> = std::thread::scope(|s| {
        let handles: Vec<_> = spec
            .routers
            .iter()
            .map(|r| (*r, s.spawn(move || run_seeds(profile, *r, spec))))
            .collect();
        handles
            .into_iter()
            .map(|(r, h)| h.join().unwrap_or(Err(RunError::Panicked(r))))
            .collect()
    });
    let mut routers = BTreeMap::new();
    for (kind, runs) in spec.routers.iter().zip(results) {
        let runs = runs?;
        let mut summary = summarise(&runs, &buckets);
        if spec.agents > 1 {
            summarise_games(&mut summary, &runs);
        }
        routers.insert(kind.to_string(), summary);
    }
    Ok(EvalReport {
        profile: profile.label(),
        tasks: spec.tasks,
        seeds: spec.seeds,
        degrade_frac: spec.degrade_frac.unwrap_or(profile.simulator.degrade_frac),
        buckets,
        routers,
        order: spec.routers.iter().map(|r| r.to_string()).collect(),
        agents: (spec.agents > 1).then_some(spec.agents),
    })
}
