//! `dmfb sim`: one router over N seeded routing tasks on a simulated chip, headless. The run
//! itself ([`run_routing`]) is what `dmfb eval` repeats per router and seed.

use super::args::{JsonArg, ModelArgs, ProfileArg, to_json};
use super::store::StoreArgs;
use super::{CmdError, progress};
use crate::board::SimChip;
use crate::chip::{Coord, CoordParseError, DropletId, paths, rules};
use crate::engine::{Engine, EngineError, MoveOutcome, RequestError, backend};
use crate::profile::{MoveModel, Profile};
use crate::route::{RouteError, RouterKind};
use crate::sim::stream_seed;
use crate::sim::tasks::{RoutingTask as Task, TaskGenerator};
use crate::store::{RunInfo, StoreChoice, StoreSession, attach};
use clap::Args;
use indicatif::ProgressBar;
use serde::Serialize;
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

/// An electrode driven below nominal: `ROW,COL:VPP`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lowered {
    /// The electrode.
    pub at: Coord,
    /// Its drive, Vpp.
    pub vpp: f64,
}

/// Why a `--lower` text is not `ROW,COL:VPP`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LoweredParseError {
    /// No colon before the voltage.
    #[error("'{0}' is not ROW,COL:VPP")]
    Shape(String),
    /// The electrode part is not a coordinate.
    #[error(transparent)]
    Coord(#[from] CoordParseError),
    /// The voltage is not a number.
    #[error("'{text}': '{vpp}' is not a voltage")]
    Vpp {
        /// The whole text.
        text: String,
        /// The voltage part.
        vpp: String,
    },
}

impl std::str::FromStr for Lowered {
    type Err = LoweredParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (at, vpp) = s.split_once(':').ok_or_else(|| LoweredParseError::Shape(s.into()))?;
        let vpp = vpp.trim().parse().map_err(|_| LoweredParseError::Vpp {
            text: s.into(),
            vpp: vpp.into(),
        })?;
        Ok(Lowered { at: at.parse()?, vpp })
    }
}

/// Errors from a headless run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The router could not be built.
    #[error(transparent)]
    Route(#[from] RouteError),
    /// The bench store could not be opened.
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    /// The engine failed.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The simulator refused a placement.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// The lowered electrode cannot take that voltage.
    #[error("--lower: {0}")]
    Lower(RequestError),
    /// The engine refused a task's route.
    #[error(transparent)]
    Request(#[from] RequestError),
    /// The degrading fraction is not a fraction.
    #[error("--degrade-frac '{0}' must be between 0 and 1")]
    DegradeFrac(f64),
    /// A count that must be positive is zero.
    #[error("--tasks, --seeds and --buckets must be at least 1")]
    ZeroCount,
    /// A count out of range.
    #[error("{flag} '{value}' must be between 1 and {max}")]
    Count {
        /// The flag.
        flag: &'static str,
        /// Its value.
        value: usize,
        /// The most allowed.
        max: usize,
    },
    /// The same router twice in `--routers`.
    #[error("--routers names '{0}' twice")]
    DuplicateRouter(RouterKind),
    /// The chip has no two free electrodes side by side.
    #[error("{0}: no routing task exists on this chip (no two free electrodes side by side)")]
    NoTask(String),
    /// The chip has no room for a game of that many droplets.
    #[error("{0}: no room for a game of {1} droplets (starts and destinations more than one electrode apart)")]
    NoGame(String, usize),
    /// The engine did not see the droplet the run placed.
    #[error("the placed droplet at {0} was not seen")]
    NotSeen(Coord),
    /// A router's run panicked.
    #[error("the run of router '{0}' panicked")]
    Panicked(RouterKind),
}

/// Most tasks of one run.
pub const MAX_TASKS: usize = 10_000_000;

/// An error unless `1 <= value <= max`.
pub fn check_count(flag: &'static str, value: usize, max: usize) -> Result<(), RunError> {
    if (1..=max).contains(&value) {
        Ok(())
    } else {
        Err(RunError::Count { flag, value, max })
    }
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
    pub models: ModelArgs,
    /// An electrode driven below nominal (degradation injection).
    pub lowered: Option<Lowered>,
    /// Advanced by one per task.
    pub progress: ProgressBar,
    /// The store to record the run in (`dmfb sim --store`), with the run's description.
    pub store: Option<(StoreChoice, RunInfo)>,
}

impl RunConfig {
    /// Defaults for `profile`: cap of 20·(rows + cols) cycles per task.
    pub fn for_profile(profile: &Profile, tasks: usize, seed: u64) -> Self {
        Self {
            tasks,
            seed,
            degrade_frac: None,
            cycle_cap: 20 * (profile.grid.rows + profile.grid.cols) as u64,
            models: ModelArgs::default(),
            lowered: None,
            progress: ProgressBar::hidden(),
            store: None,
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
    /// With a lowered electrode: the task (0-based) in which a move it governs first failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_lowered_failure: Option<usize>,
    /// With a lowered electrode: the tasks after its first failure that crossed it although a
    /// route of the same length avoided it (the goal is none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub avoidable_crossings: Option<Vec<usize>>,
    /// Whether the current task has a shortest route that avoids the lowered electrode.
    #[serde(skip)]
    avoidable_now: bool,
    /// For a learning router (`rl-online`, `rl-twin`): the updates it swapped in.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learning_updates: Option<u64>,
    /// For a learning router: the updates it discarded because they failed (only when some were).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learning_discarded: Option<u64>,
    /// The chip and run in the store, when the run was recorded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub store: Option<StoreSession>,
    /// Games only: each game that did not complete, with whether it had a solution at all.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub incomplete_games: Option<Vec<super::games::IncompleteGame>>,
}

impl RunResult {
    pub(super) fn empty(router: RouterKind, cfg: &RunConfig) -> Self {
        Self {
            router: router.to_string(),
            tasks: cfg.tasks,
            completed: 0,
            cycles_total: 0,
            mean_cycles: 0.0,
            failed_moves: 0,
            violations: 0,
            refusals: 0,
            mean_shortest_path: 0.0,
            per_task: Vec::with_capacity(cfg.tasks.min(100_000)),
            per_task_completed: Vec::with_capacity(cfg.tasks.min(100_000)),
            lowered_visits: cfg.lowered.map(|_| Vec::new()),
            first_lowered_failure: None,
            avoidable_crossings: cfg.lowered.map(|_| Vec::new()),
            avoidable_now: false,
            learning_updates: None,
            learning_discarded: None,
            store: None,
            incomplete_games: None,
        }
    }

    /// Notes a visit of the lowered electrode during the current task (once per task).
    fn note_lowered(&mut self, lowered: Option<Lowered>, task: &Task, now: &[Coord]) {
        let current = self.per_task.len();
        if let (Some(l), Some(visits)) = (lowered, self.lowered_visits.as_mut())
            && now.contains(&l.at)
            && task.start != l.at
            && task.dest != l.at
            && visits.last() != Some(&current)
        {
            visits.push(current);
            let after_failure = self.first_lowered_failure.is_some_and(|t| t < current);
            if let (true, true, Some(a)) = (after_failure, self.avoidable_now, self.avoidable_crossings.as_mut()) {
                a.push(current);
            }
        }
    }

    /// Fills in the run's totals from the engine once every task (or game) has run;
    /// `shortest_total` is the sum of their lower bounds.
    pub(super) fn finish(&mut self, engine: &Engine, shortest_total: u64) {
        let n = self.tasks.max(1) as f64;
        self.learning_updates = engine.learning().map(|l| l.updates);
        self.learning_discarded = engine.learning().map(|l| l.discarded).filter(|&d| d > 0);
        self.failed_moves = engine.stats().failed_moves;
        self.refusals = engine.stats().refusals;
        self.mean_cycles = self.cycles_total as f64 / n;
        self.mean_shortest_path = shortest_total as f64 / n;
    }

    /// Notes the first failed move the lowered electrode governed.
    fn note_failure(&mut self, lowered: Option<Lowered>, moves: &[MoveOutcome], model: MoveModel) {
        let Some(l) = lowered else { return };
        let governs = |m: &MoveOutcome| match model {
            MoveModel::Source => m.from == l.at,
            MoveModel::Target => m.toward == l.at,
        };
        if self.first_lowered_failure.is_none() && moves.iter().any(|m| !m.moved && governs(m)) {
            self.first_lowered_failure = Some(self.per_task.len());
        }
    }
}

/// Whether `task` has a route as short as its shortest that keeps off `lowered`.
fn avoidable(engine: &Engine, task: &Task, lowered: Option<Lowered>, shortest: u64) -> bool {
    let Some(l) = lowered else { return false };
    if task.start == l.at || task.dest == l.at {
        return false;
    }
    let mut blocked = engine.blocked().to_vec();
    blocked[engine.grid().index(l.at)] = true;
    let without = paths::bfs_distances(engine.grid(), &blocked, task.dest)[engine.grid().index(task.start)];
    u64::from(without) == shortest
}

/// The engine over a simulated `profile` chip for `router`, with the run's wear and lowering,
/// and its chip's wear and journal from the store when the run has one.
pub(super) fn simulated_engine(
    profile: &Profile,
    router: RouterKind,
    cfg: &RunConfig,
) -> Result<(Engine, SimChip, Option<StoreSession>), RunError> {
    let mut spec = profile.simulator.clone();
    if let Some(f) = cfg.degrade_frac {
        if !(0.0..=1.0).contains(&f) {
            return Err(RunError::DegradeFrac(f));
        }
        spec.degrade_frac = f;
    }
    let (rows, cols) = (profile.grid.rows, profile.grid.cols);
    let router = router.build(cfg.models.for_router(router), rows, cols, true)?;
    let (engine, chip) = backend::simulated(profile.clone(), &spec, cfg.seed, router)?;
    let (mut engine, session) = match &cfg.store {
        Some((choice, info)) => {
            let (engine, session) = attach(choice, "sim", info, engine)?;
            (engine, Some(session))
        }
        None => (engine, None),
    };
    if let Some(l) = cfg.lowered {
        engine.set_voltage(l.at, l.vpp).map_err(RunError::Lower)?;
    }
    Ok((engine, chip, session))
}

/// Runs `router` over `cfg.tasks` seeded routing tasks on a simulated `profile` chip.
pub fn run_routing(profile: &Profile, router: RouterKind, cfg: &RunConfig) -> Result<RunResult, RunError> {
    check_count("--tasks", cfg.tasks, MAX_TASKS)?;
    let (mut engine, chip, session) = simulated_engine(profile, router, cfg)?;
    let fixed = engine.blocked().to_vec();
    if !TaskGenerator::has_task(engine.grid(), &fixed) {
        return Err(RunError::NoTask(profile.label()));
    }
    let mut tasks = TaskGenerator::new(profile.grid(), fixed, stream_seed(cfg.seed, 3));
    let mut out = RunResult::empty(router, cfg);
    out.store = session;
    let mut shortest_total = 0u64;
    for _ in 0..cfg.tasks {
        let task = tasks.next_task();
        let (id, shortest) = start_task(&mut engine, &chip, &task)?;
        shortest_total += shortest;
        out.avoidable_now = avoidable(&engine, &task, cfg.lowered, shortest);
        let (cycles, arrived) = run_task(&mut engine, &chip, id, &task, cfg, &mut out)?;
        out.per_task.push(cycles);
        out.per_task_completed.push(arrived);
        out.cycles_total += cycles;
        out.completed += usize::from(arrived);
        cfg.progress.inc(1);
    }
    out.finish(&engine, shortest_total);
    Ok(out)
}

/// Places the task's droplet, sets its modules and routes it; returns its id and its shortest path.
fn start_task(engine: &mut Engine, chip: &SimChip, task: &Task) -> Result<(DropletId, u64), RunError> {
    chip.lock().clear_droplets();
    chip.lock().place(task.start)?;
    engine.set_task_modules(task.modules.clone());
    engine.resync()?;
    let shortest = paths::bfs_distances(engine.grid(), engine.blocked(), task.dest)[engine.grid().index(task.start)];
    let id = engine
        .droplets()
        .first()
        .map(|d| d.id)
        .ok_or(RunError::NotSeen(task.start))?;
    engine.route(id, task.dest)?;
    Ok((id, u64::from(shortest)))
}

/// Steps the engine until the task's droplet arrives or the cap; returns (cycles, arrived).
fn run_task(
    engine: &mut Engine,
    chip: &SimChip,
    id: DropletId,
    task: &Task,
    cfg: &RunConfig,
    out: &mut RunResult,
) -> Result<(u64, bool), RunError> {
    let mut before: Vec<Coord> = chip.lock().droplets().iter().map(|d| d.pos).collect();
    let mut cycles = 0;
    while cycles < cfg.cycle_cap {
        let report = engine.step()?;
        cycles += 1;
        let now: Vec<Coord> = chip.lock().droplets().iter().map(|d| d.pos).collect();
        out.note_lowered(cfg.lowered, task, &now);
        out.note_failure(cfg.lowered, &report.moves, engine.profile().simulator.move_model);
        if now.len() == before.len() && rules::check_joint(&before, &now).is_err() {
            out.violations += 1;
        }
        before = now;
        if report.arrived.contains(&id) {
            return Ok((cycles, true));
        }
    }
    Ok((cycles, false))
}

/// Runs `dmfb sim`.
pub fn run(args: SimArgs) -> Result<(), CmdError> {
    let profile = args.profile.load()?;
    args.models.check_used_by(&[args.router])?;
    let mut cfg = RunConfig::for_profile(&profile, args.tasks, args.seed);
    cfg.degrade_frac = args.degrade_frac;
    cfg.lowered = args.lower;
    cfg.models = args.models;
    cfg.progress = progress::bar(args.tasks as u64, "tasks");
    let info = RunInfo {
        command: "sim".into(),
        router: Some(args.router.to_string()),
        model: cfg.models.for_router(args.router).map(PathBuf::from),
        protocol: None,
        seed: Some(args.seed),
    };
    let mut inputs = args.profile.inputs();
    inputs.extend(cfg.models.inputs());
    cfg.store = args.store.choice(false, &inputs)?.map(|c| (c, info));
    let r = run_routing(&profile, args.router, &cfg)?;
    cfg.progress.finish_and_clear();
    if let Some(s) = &r.store {
        eprintln!("{}", s.describe());
        if let Some(w) = &s.warning {
            eprintln!("warning: {w}");
        }
    }
    if args.json.json {
        println!("{}", to_json(&r)?);
    } else {
        println!(
            "{}: {} tasks, {} completed, {} cycles ({:.2} per task, shortest {:.2}), {} failed moves, {} violations",
            r.router,
            r.tasks,
            r.completed,
            r.cycles_total,
            r.mean_cycles,
            r.mean_shortest_path,
            r.failed_moves,
            r.violations
        );
    }
    Ok(())
}
