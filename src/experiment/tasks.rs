//! One router over N seeded single-droplet routing tasks on a simulated chip, one after another
//! on the same wearing chip: what `dmfb sim` prints and `dmfb eval` repeats per router and seed.
//! With a lowered electrode it also follows which tasks crossed it and when it first failed.

use super::error::{MAX_TASKS, RunError, check_count};
use super::spec::{Lowered, RunSpec};
use super::totals::{Learning, RunTotals};
use crate::board::SimChip;
use crate::chip::{Coord, DropletId, paths, rules};
use crate::engine::{Engine, MoveOutcome, backend};
use crate::profile::{MoveModel, Profile};
use crate::route::RouterKind;
use crate::sim::stream_seed;
use crate::sim::tasks::{RoutingTask as Task, TaskGenerator};
use crate::store::{StoreSession, attach};
use serde::Serialize;

/// Outcome of one run of one router over single-droplet tasks.
#[derive(Debug, Clone, Serialize)]
pub struct TaskRun {
    /// The run's figures.
    #[serde(flatten)]
    pub totals: RunTotals,
    /// With a lowered electrode: which tasks crossed it and when it failed.
    #[serde(flatten)]
    pub lowered: Option<LoweredReport>,
    /// What a learning router did.
    #[serde(flatten)]
    pub learning: Learning,
    /// The chip and run in the store, when the run was recorded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub store: Option<StoreSession>,
}

/// What a run saw of its lowered electrode.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LoweredReport {
    /// The tasks (0-based) whose droplet passed over it (tasks that start or end on it are not
    /// counted).
    pub lowered_visits: Vec<usize>,
    /// The task (0-based) in which a move it governs first failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_lowered_failure: Option<usize>,
    /// The tasks after its first failure that crossed it although a route of the same length
    /// avoided it (the goal is none).
    pub avoidable_crossings: Vec<usize>,
}

/// Follows the lowered electrode through a run.
struct LoweredWatch {
    at: Lowered,
    report: LoweredReport,
    /// Whether the current task has a shortest route that avoids it.
    avoidable_now: bool,
}

impl LoweredWatch {
    /// Notes a visit during task `current` (once per task).
    fn note_visit(&mut self, current: usize, task: &Task, now: &[Coord]) {
        let (l, r) = (self.at, &mut self.report);
        if now.contains(&l.at) && task.start != l.at && task.dest != l.at && r.lowered_visits.last() != Some(&current) {
            r.lowered_visits.push(current);
            let after_failure = r.first_lowered_failure.is_some_and(|t| t < current);
            if after_failure && self.avoidable_now {
                r.avoidable_crossings.push(current);
            }
        }
    }

    /// Notes the first failed move it governed, in task `current`.
    fn note_failure(&mut self, current: usize, moves: &[MoveOutcome], model: MoveModel) {
        let at = self.at.at;
        let governs = |m: &MoveOutcome| match model {
            MoveModel::Source => m.from == at,
            MoveModel::Target => m.toward == at,
        };
        if self.report.first_lowered_failure.is_none() && moves.iter().any(|m| !m.moved && governs(m)) {
            self.report.first_lowered_failure = Some(current);
        }
    }
}

/// Whether `task` has a route as short as its shortest that keeps off `lowered`.
fn avoidable(engine: &Engine, task: &Task, lowered: Lowered, shortest: u64) -> bool {
    if task.start == lowered.at || task.dest == lowered.at {
        return false;
    }
    let mut blocked = engine.blocked().to_vec();
    blocked[engine.grid().index(lowered.at)] = true;
    let without = paths::bfs_distances(engine.grid(), &blocked, task.dest)[engine.grid().index(task.start)];
    u64::from(without) == shortest
}

/// The engine over a simulated `profile` chip for `router`, with the run's wear and lowering,
/// and its chip's wear and journal from the store when the run has one.
pub(super) fn simulated_engine(
    profile: &Profile,
    router: RouterKind,
    spec: &RunSpec,
) -> Result<(Engine, SimChip, Option<StoreSession>), RunError> {
    let mut sim = profile.simulator.clone();
    if let Some(f) = spec.degrade_frac {
        if !(0.0..=1.0).contains(&f) {
            return Err(RunError::DegradeFrac(f));
        }
        sim.degrade_frac = f;
    }
    let (rows, cols) = (profile.grid.rows, profile.grid.cols);
    let router = router.build(spec.models.for_router(router), rows, cols, true)?;
    let (engine, chip) = backend::simulated(profile.clone(), &sim, spec.seed, router)?;
    let (mut engine, session) = match &spec.store {
        Some((choice, info)) => {
            let (engine, session) = attach(choice, "sim", info, engine)?;
            (engine, Some(session))
        }
        None => (engine, None),
    };
    if let Some(l) = spec.lowered {
        engine.set_voltage(l.at, l.vpp).map_err(RunError::Lower)?;
    }
    Ok((engine, chip, session))
}

/// Runs `router` over `spec.tasks` seeded routing tasks on a simulated `profile` chip.
pub fn run_routing(profile: &Profile, router: RouterKind, spec: &RunSpec) -> Result<TaskRun, RunError> {
    check_count("--tasks", spec.tasks, MAX_TASKS)?;
    let (mut engine, chip, session) = simulated_engine(profile, router, spec)?;
    let fixed = engine.blocked().to_vec();
    if !TaskGenerator::has_task(engine.grid(), &fixed) {
        return Err(RunError::NoTask(profile.label()));
    }
    let mut tasks = TaskGenerator::new(profile.grid(), fixed, stream_seed(spec.seed, 3));
    let mut totals = RunTotals::empty(router, spec.tasks);
    let mut watch = spec.lowered.map(|at| LoweredWatch {
        at,
        report: LoweredReport::default(),
        avoidable_now: false,
    });
    let mut shortest_total = 0u64;
    for _ in 0..spec.tasks {
        let task = tasks.next_task();
        let (id, shortest) = start_task(&mut engine, &chip, &task)?;
        shortest_total += shortest;
        if let Some(w) = watch.as_mut() {
            w.avoidable_now = avoidable(&engine, &task, w.at, shortest);
        }
        let mut run = TaskInRun {
            engine: &mut engine,
            chip: &chip,
            totals: &mut totals,
            watch: watch.as_mut(),
        };
        let (cycles, arrived) = run.play(id, &task, spec.cycle_cap)?;
        totals.record(cycles, arrived);
        spec.progress.tick();
    }
    let learning = totals.finish(&engine, shortest_total);
    Ok(TaskRun {
        totals,
        lowered: watch.map(|w| w.report),
        learning,
        store: session,
    })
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

/// One task being played: the engine, the chip it drives, and what the run counts.
struct TaskInRun<'a> {
    engine: &'a mut Engine,
    chip: &'a SimChip,
    totals: &'a mut RunTotals,
    watch: Option<&'a mut LoweredWatch>,
}

impl TaskInRun<'_> {
    /// Steps the engine until droplet `id` arrives or `cap` cycles; returns (cycles, arrived).
    fn play(&mut self, id: DropletId, task: &Task, cap: u64) -> Result<(u64, bool), RunError> {
        let current = self.totals.per_task.len();
        let model = self.engine.profile().simulator.move_model;
        let mut before: Vec<Coord> = self.chip.lock().droplets().iter().map(|d| d.pos).collect();
        let mut cycles = 0;
        while cycles < cap {
            let report = self.engine.step()?;
            cycles += 1;
            let now: Vec<Coord> = self.chip.lock().droplets().iter().map(|d| d.pos).collect();
            if let Some(w) = self.watch.as_deref_mut() {
                w.note_visit(current, task, &now);
                w.note_failure(current, &report.moves, model);
            }
            if now.len() == before.len() && rules::check_joint(&before, &now).is_err() {
                self.totals.violations += 1;
            }
            before = now;
            if report.arrived.contains(&id) {
                return Ok((cycles, true));
            }
        }
        Ok((cycles, false))
    }
}
