//! Headless routing runs: `dmfb sim` (one router, N seeded tasks) and `dmfb eval` (every router
//! on the same seeded tasks and the same initial wear, bucketed by chip age as in Fig. 8).

use crate::board::SimChip;
use crate::chip::rules;
use crate::engine::{Engine, EngineError};
use crate::profile::Profile;
use crate::route::make_router_with;
use crate::sim::tasks::TaskGenerator;
use crate::sim::{Simulator, stream_seed};
use serde::Serialize;
use std::collections::BTreeMap;

/// Errors from a headless run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The router name is bad.
    #[error(transparent)]
    Route(#[from] crate::route::RouteError),
    /// The engine failed.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The simulator refused a placement.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// A bad argument.
    #[error("{0}")]
    Invalid(String),
}

/// Settings of one routing run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// Routing tasks to run, one after another on the same (wearing) chip.
    pub tasks: usize,
    /// Seed of the chip's wear, the tasks and the move outcomes.
    pub seed: u64,
    /// Overrides the profile's fraction of degrading electrodes.
    pub degrade_frac: Option<f64>,
    /// Cycles after which a task is abandoned (counted as incomplete, at this many cycles).
    pub cycle_cap: u64,
    /// Models for the learned routers.
    pub models: Models,
    /// An electrode driven below nominal (degradation injection) and its voltage, Vpp.
    pub lowered: Option<(crate::chip::Coord, f64)>,
}

/// Model files for `rl` and `rl-health` (defaults from `models/` when `None`).
#[derive(Debug, Clone, Default)]
pub struct Models {
    /// The `rl` policy.
    pub rl: Option<std::path::PathBuf>,
    /// The `rl-health` policy (also what `rl-twin` fine-tunes).
    pub rl_health: Option<std::path::PathBuf>,
}

impl Models {
    /// The model for router `name`, if one was given.
    pub fn for_router(&self, name: &str) -> Option<&std::path::Path> {
        match name {
            "rl" | "rl-raw" | "rl-online" => self.rl.as_deref(),
            "rl-health" | "rl-twin" => self.rl_health.as_deref(),
            _ => None,
        }
    }
}

impl RunConfig {
    /// Defaults for `profile`: cap of 20·(rows + cols) cycles per task.
    pub fn for_profile(profile: &Profile, tasks: usize, seed: u64) -> Self {
        Self {
            tasks,
            seed,
            degrade_frac: None,
            cycle_cap: 20 * (profile.grid.rows + profile.grid.cols) as u64,
            models: Models::default(),
            lowered: None,
        }
    }
}

/// Outcome of one run of one router.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    /// The router.
    pub router: String,
    /// Tasks run.
    pub tasks: usize,
    /// Tasks whose droplet arrived within the cap.
    pub completed: usize,
    /// Cycles over all tasks (abandoned tasks count their cap).
    pub cycles_total: u64,
    /// `cycles_total / tasks`.
    pub mean_cycles: f64,
    /// Moves that failed.
    pub failed_moves: u64,
    /// Joint moves that broke a fluidic rule on the simulated chip (must be 0).
    pub violations: u64,
    /// Frames the interlock refused.
    pub refusals: u64,
    /// Mean shortest-path length of the tasks on the healthy chip (the lower bound).
    pub mean_shortest_path: f64,
    /// Cycles of each task, in order.
    #[serde(skip)]
    pub per_task: Vec<u64>,
    /// Whether each task completed.
    #[serde(skip)]
    pub per_task_completed: Vec<bool>,
    /// With a lowered electrode: the tasks (0-based) whose droplet passed over it (tasks that
    /// start or end on it are not counted).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lowered_visits: Option<Vec<usize>>,
    /// For a learning router (`rl-online`, `rl-twin`): the updates it swapped in.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learning_updates: Option<u64>,
}

/// Runs `router` over `cfg.tasks` seeded routing tasks on a simulated `profile` chip.
pub fn run_routing(profile: &Profile, router: &str, cfg: &RunConfig) -> Result<RunResult, RunError> {
    let mut spec = profile.simulator.clone();
    if let Some(f) = cfg.degrade_frac {
        if !(0.0..=1.0).contains(&f) {
            return Err(RunError::Invalid(format!(
                "--degrade-frac '{f}' must be between 0 and 1"
            )));
        }
        spec.degrade_frac = f;
    }
    let chip = SimChip::new(Simulator::with_spec(profile, &spec, cfg.seed));
    let mut engine = Engine::new(
        profile.clone(),
        Box::new(chip.clone()),
        Box::new(chip.clone()),
        make_router_with(
            router,
            cfg.models.for_router(router),
            profile.grid.rows,
            profile.grid.cols,
            true,
        )?,
    )?;
    let fixed = engine.blocked().to_vec();
    let mut tasks = TaskGenerator::new(profile.grid(), fixed, stream_seed(cfg.seed, 3));
    let mut out = RunResult {
        router: router.to_string(),
        tasks: cfg.tasks,
        completed: 0,
        cycles_total: 0,
        mean_cycles: 0.0,
        failed_moves: 0,
        violations: 0,
        refusals: 0,
        mean_shortest_path: 0.0,
        per_task: Vec::with_capacity(cfg.tasks),
        per_task_completed: Vec::with_capacity(cfg.tasks),
        lowered_visits: cfg.lowered.map(|_| Vec::new()),
        learning_updates: None,
    };
    if let Some((c, vpp)) = cfg.lowered {
        engine.set_voltage(c, vpp).map_err(RunError::Invalid)?;
    }
    let mut shortest_total = 0u64;
    for _ in 0..cfg.tasks {
        let task = tasks.next_task();
        chip.lock().clear_droplets();
        chip.lock().place(task.start)?;
        engine.set_task_modules(task.modules.clone());
        engine.resync()?;
        shortest_total += crate::route::paths::bfs_distances(engine.grid(), engine.blocked(), task.dest)
            [engine.grid().index(task.start)] as u64;
        let id = engine
            .droplets()
            .first()
            .map(|d| d.id)
            .ok_or_else(|| RunError::Invalid("placed droplet not seen".into()))?;
        engine.route(id, task.dest).map_err(RunError::Invalid)?;
        let mut cycles = 0;
        let mut arrived = false;
        let mut before: Vec<_> = chip.lock().droplets().iter().map(|d| d.pos).collect();
        while cycles < cfg.cycle_cap {
            let report = engine.step()?;
            cycles += 1;
            let now: Vec<_> = chip.lock().droplets().iter().map(|d| d.pos).collect();
            if let (Some((c, _)), Some(visits)) = (cfg.lowered, out.lowered_visits.as_mut())
                && now.contains(&c)
                && task.start != c
                && task.dest != c
                && visits.last() != Some(&out.per_task.len())
            {
                visits.push(out.per_task.len());
            }
            if now.len() == before.len() && rules::check_joint(&before, &now).is_err() {
                out.violations += 1;
            }
            before = now;
            if report.arrived.contains(&id) {
                arrived = true;
                break;
            }
        }
        out.per_task.push(cycles);
        out.per_task_completed.push(arrived);
        out.cycles_total += cycles;
        out.completed += usize::from(arrived);
    }
    out.learning_updates = engine.learning().map(|l| l.updates);
    out.failed_moves = engine.stats().failed_moves;
    out.refusals = engine.stats().refusals;
    out.mean_cycles = out.cycles_total as f64 / cfg.tasks.max(1) as f64;
    out.mean_shortest_path = shortest_total as f64 / cfg.tasks.max(1) as f64;
    Ok(out)
}

/// Settings of an evaluation.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Routers to compare.
    pub routers: Vec<String>,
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
    pub models: Models,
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
    /// Per router.
    pub routers: BTreeMap<String, RouterSummary>,
    /// Router names in the order asked.
    pub order: Vec<String>,
}

/// Runs every router on the same seeded tasks and wear, in parallel threads per router.
pub fn evaluate(profile: &Profile, cfg: &EvalConfig) -> Result<EvalReport, RunError> {
    if cfg.tasks == 0 || cfg.seeds == 0 || cfg.buckets == 0 {
        return Err(RunError::Invalid(
            "--tasks, --seeds and --buckets must be at least 1".into(),
        ));
    }
    for r in &cfg.routers {
        make_router_with(r, cfg.models.for_router(r), profile.grid.rows, profile.grid.cols, true)?;
    }
    let buckets: Vec<[usize; 2]> = (0..cfg.buckets)
        .map(|b| {
            [
                b * cfg.tasks / cfg.buckets,
                ((b + 1) * cfg.tasks / cfg.buckets).max(1) - 1,
            ]
        })
        .filter(|[a, z]| a <= z)
        .collect();
    let results: Vec<Result<Vec<RunResult>, RunError>> = std::thread::scope(|s| {
        let handles: Vec<_> = cfg
            .routers
            .iter()
            .map(|r| {
                s.spawn(move || {
                    (0..cfg.seeds)
                        .map(|k| {
                            let mut rc =
                                RunConfig::for_profile(profile, cfg.tasks, stream_seed(cfg.base_seed, k as u64 + 100));
                            rc.degrade_frac = cfg.degrade_frac;
                            rc.models = cfg.models.clone();
                            run_routing(profile, r, &rc)
                        })
                        .collect()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(RunError::Invalid("a router thread panicked".into())))
            })
            .collect()
    });
    let mut routers = BTreeMap::new();
    for (name, runs) in cfg.routers.iter().zip(results) {
        let runs = runs?;
        let n = runs.len() as f64;
        let by_bucket = buckets
            .iter()
            .map(|[a, z]| {
                let sum: u64 = runs.iter().map(|r| r.per_task[*a..=*z].iter().sum::<u64>()).sum();
                sum as f64 / (n * (z - a + 1) as f64)
            })
            .collect();
        routers.insert(
            name.clone(),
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
            },
        );
    }
    Ok(EvalReport {
        profile: profile.label(),
        tasks: cfg.tasks,
        seeds: cfg.seeds,
        degrade_frac: cfg.degrade_frac.unwrap_or(profile.simulator.degrade_frac),
        buckets,
        routers,
        order: cfg.routers.clone(),
    })
}

/// Renders an evaluation as a text table: one row per bucket, one column per router.
pub fn render_table(r: &EvalReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "profile {}  tasks {}  seeds {}  degrading {:.0}%",
        r.profile,
        r.tasks,
        r.seeds,
        r.degrade_frac * 100.0
    );
    let _ = write!(s, "{:<14}", "tasks");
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
    let rows: [(&str, Cell); 5] = [
        ("mean cycles", |x| format!("{:.2}", x.mean_cycles)),
        ("completion", |x| format!("{:.1}%", x.completion * 100.0)),
        ("failed moves", |x| format!("{:.0}", x.failed_moves)),
        ("violations", |x| format!("{}", x.violations)),
        ("updates", |x| {
            x.learning_updates.map_or("-".into(), |u| format!("{u:.0}"))
        }),
    ];
    for (label, f) in rows {
        let _ = write!(s, "{label:<14}");
        for name in &r.order {
            let _ = write!(s, "{:>12}", f(&r.routers[name]));
        }
        s.push('\n');
    }
    s
}
