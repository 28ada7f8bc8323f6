//! The assay executor: list scheduling of a [`Plan`]'s ready steps onto the chip's reservoirs,
//! modules and free cells, each step a short program of stages (route there, then dispense,
//! merge, shuttle, split, hold, dwell or drain), all of a cycle's stages joined with the
//! router's moves in one frame through the interlock. A stage that cannot progress is
//! reported and re-planned; a droplet that cannot reach its site is backed off and retried.

use super::plan::{DropletSpec, Plan, PlannedStep};
use super::protocol::Op;
use super::sites::{Rank, Seen, Sites, mixer_loop};
use crate::chip::{Coord, DropletId, Rect};
use crate::engine::{CyclePlan, CycleReport, Engine, EngineError, Event};
use crate::interlock::Allowance;
use crate::profile::ModuleKind;
use crate::sim::stream_seed;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};

/// Tries a droplet gets at reaching a site before its step fails.
const MAX_RETRIES: u64 = 12;

/// Where a step stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StepState {
    /// Its inputs or its module are not ready.
    Waiting,
    /// Under way.
    Running,
    /// Finished.
    Done,
    /// Given up (the assay stops).
    Failed,
}

impl StepState {
    /// The state's name.
    pub fn name(self) -> &'static str {
        match self {
            StepState::Waiting => "waiting",
            StepState::Running => "running",
            StepState::Done => "done",
            StepState::Failed => "failed",
        }
    }
}

/// A detector reading.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reading {
    /// The step that took it.
    pub step: usize,
    /// The droplet measured.
    pub droplet: String,
    /// The electrode it sat on.
    pub at: Coord,
    /// Each reagent's share of the droplet.
    pub shares: BTreeMap<String, f64>,
    /// The simulated signal: the measured reagent's share with ±1% noise (simulation only).
    pub signal: Option<f64>,
}

/// What one step did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepReport {
    /// Its number in the file.
    pub number: usize,
    /// Its operation.
    pub op: String,
    /// Its label.
    pub label: String,
    /// Where it stands.
    pub state: StepState,
    /// The cycle it started.
    pub start_cycle: Option<u64>,
    /// The cycle it finished.
    pub end_cycle: Option<u64>,
    /// Cycles from start to end.
    pub cycles: u64,
    /// Failed moves of its droplets while it ran.
    pub failed_moves: u64,
    /// Routing tasks it gave the router.
    pub routing_tasks: u64,
    /// Routes given up (stalled) and tried again.
    pub retries: u64,
    /// Stall reports of its droplets.
    pub stalls: u64,
    /// Why it failed.
    pub failure: Option<String>,
}

/// A droplet left on the chip at the end (or where it was when the run stopped).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DropletLeft {
    /// Its name.
    pub name: String,
    /// Where it is.
    pub at: Coord,
    /// Volume in units.
    pub volume: u32,
    /// Its reagents' shares.
    pub mix: String,
}

/// What happened on one watched electrode (e.g. the one driven at a lowered voltage).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Watch {
    /// The electrode.
    pub at: Coord,
    /// Failed moves off it.
    pub failures: u64,
    /// The cycle of the first failure there.
    pub first_failure_cycle: Option<u64>,
    /// Times a droplet moved onto it.
    pub visits: u64,
    /// Times a droplet moved onto it after the first failure there.
    pub visits_after_failure: u64,
}

/// The whole run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AssayReport {
    /// The protocol's name.
    pub protocol: String,
    /// The chip's name.
    pub chip: String,
    /// The router.
    pub router: String,
    /// Whether every step is done.
    pub completed: bool,
    /// Why the run stopped short, if it did.
    pub failure: Option<String>,
    /// Cycles run.
    pub total_cycles: u64,
    /// Routing tasks over all steps.
    pub routing_tasks: u64,
    /// Failed moves over all steps.
    pub failed_moves: u64,
    /// Routes tried again.
    pub retries: u64,
    /// Stall reports.
    pub stalls: u64,
    /// Frames (or plan parts) the interlock refused.
    pub refusals: u64,
    /// Per step.
    pub steps: Vec<StepReport>,
    /// The detector readings.
    pub readings: Vec<Reading>,
    /// The droplets on the chip at the end.
    pub droplets: Vec<DropletLeft>,
    /// The watched electrode, if one was watched.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub watch: Option<Watch>,
}

/// A droplet a stage works on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Who {
    /// The step's k-th input.
    In(usize),
    /// The step's k-th output.
    Out(usize),
    /// The wash's supernatant.
    Supernatant,
}

/// Where a routing stage takes its droplet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Target {
    /// A parking spot.
    Park,
    /// A cell of the step's module (a mixer's loop, a detector, a heater).
    Module,
    /// The cell two electrodes from the other input, for a merge.
    Approach,
    /// A cell where it can be split (inside the magnet for a wash).
    SplitSite,
    /// The step's reservoir's port.
    Port,
}

/// One stage of a step's program.
#[derive(Debug, Clone, PartialEq)]
enum Stage {
    Goto {
        who: Who,
        target: Target,
        dest: Option<Coord>,
        backoff: u64,
        age: u64,
    },
    Dispense,
    Merge,
    Shuttle {
        left: u64,
        cursor: Option<usize>,
    },
    Hold {
        left: u64,
        energised: bool,
    },
    Dwell {
        left: u64,
    },
    Split,
    Drain {
        who: Who,
    },
}

/// A routing stage's fields.
#[derive(Debug, Clone, Copy)]
struct Goto {
    who: Who,
    target: Target,
    dest: Option<Coord>,
    backoff: u64,
    age: u64,
}

impl Goto {
    fn stage(self, dest: Option<Coord>, backoff: u64, age: u64) -> Stage {
        Stage::Goto {
            who: self.who,
            target: self.target,
            dest,
            backoff,
            age,
        }
    }
}

/// A step's run state.
#[derive(Debug, Clone)]
struct Run {
    state: StepState,
    stages: VecDeque<Stage>,
    start: Option<u64>,
    end: Option<u64>,
    failed_moves: u64,
    routing_tasks: u64,
    retries: u64,
    stalls: u64,
    waited: u64,
    module: Option<usize>,
    reservoir: Option<usize>,
    supernatant: Option<DropletId>,
    failure: Option<String>,
}

/// What a stage wants this cycle.
enum Want {
    /// Nothing to actuate (routing, or waiting).
    Nothing,
    /// These electrodes, relays and exceptions.
    Actuate(CyclePlan),
    /// The stage is over.
    Next,
    /// A stage was put in front: ask again.
    Again,
    /// The step cannot go on.
    Fail(String),
}

/// Runs a plan on an engine, one cycle at a time.
pub struct Executor {
    plan: Plan,
    sites: Sites,
    module_kinds: Vec<ModuleKind>,
    runs: Vec<Run>,
    ids: Vec<Option<DropletId>>,
    held: Vec<Option<usize>>,
    held_reservoirs: Vec<Option<usize>>,
    cycle: u64,
    stall_cycles: u64,
    max_cycles: u64,
    noise: Option<Pcg64Mcg>,
    readings: Vec<Reading>,
    log: Vec<String>,
    refusals_at_start: u64,
    failure: Option<String>,
    watch: Option<Watch>,
    on_watch: Vec<DropletId>,
    /// Idle droplets sent out of the way, with their parking spot.
    evictions: Vec<(DropletId, Coord)>,
    evicted_routes: u64,
    pending_eviction: Option<usize>,
    /// A step stuck for long runs alone until its stage moves on (the others wait idle and
    /// any of their droplets may be moved out of its way).
    priority: Option<usize>,
    /// Whether the end of the run has been told (once) in the log.
    announced: bool,
}

/// Seen droplets of the engine.
fn seen(engine: &Engine) -> Vec<Seen> {
    engine
        .droplets()
        .iter()
        .map(|d| Seen {
            id: d.id,
            pos: d.pos,
            dest: d.dest,
        })
        .collect()
}

/// A stage's program for each operation.
fn program(op: &Op) -> VecDeque<Stage> {
    let go = |who, target| Stage::Goto {
        who,
        target,
        dest: None,
        backoff: 0,
        age: 0,
    };
    let park_in = go(Who::In(0), Target::Park);
    let stages = match op {
        Op::Dispense { .. } => vec![Stage::Dispense, go(Who::Out(0), Target::Park)],
        Op::Merge { .. } => vec![go(Who::In(0), Target::Approach), Stage::Merge],
        Op::Mix { cycles, .. } => vec![
            go(Who::In(0), Target::Module),
            Stage::Shuttle {
                left: *cycles,
                cursor: None,
            },
            park_in,
        ],
        Op::Split { .. } => vec![Stage::Split],
        Op::Wash { .. } => vec![
            Stage::Split,
            go(Who::Out(0), Target::Park),
            Stage::Drain { who: Who::Supernatant },
        ],
        Op::Incubate {
            cycles,
            heater,
            energised,
            ..
        } => {
            let hold = Stage::Hold {
                left: *cycles,
                energised: *energised,
            };
            if *heater {
                vec![go(Who::In(0), Target::Module), hold, park_in]
            } else {
                vec![hold]
            }
        }
        Op::Detect { cycles, .. } => vec![go(Who::In(0), Target::Module), Stage::Dwell { left: *cycles }, park_in],
        Op::Output { .. } | Op::Waste { .. } => vec![Stage::Drain { who: Who::In(0) }],
    };
    stages.into()
}

impl Executor {
    /// An executor for `plan` on `engine`'s chip; `sim_seed` gives simulated detector readings
    /// a seeded noise (None on a bench: readings carry the reagent shares only).
    pub fn new(plan: &Plan, engine: &Engine, sim_seed: Option<u64>) -> Self {
        let profile = engine.profile();
        let runs = plan
            .steps
            .iter()
            .map(|_| Run {
                state: StepState::Waiting,
                stages: VecDeque::new(),
                start: None,
                end: None,
                failed_moves: 0,
                routing_tasks: 0,
                retries: 0,
                stalls: 0,
                waited: 0,
                module: None,
                reservoir: None,
                supernatant: None,
                failure: None,
            })
            .collect();
        Self {
            plan: plan.clone(),
            sites: Sites::new(profile),
            module_kinds: profile.modules.iter().map(|m| m.kind).collect(),
            runs,
            ids: vec![None; plan.droplets.len()],
            held: vec![None; profile.modules.len()],
            held_reservoirs: vec![None; profile.reservoirs.len()],
            cycle: 0,
            stall_cycles: profile.routing.stall_cycles.max(1),
            max_cycles: 20_000 + 1_000 * plan.steps.len() as u64,
            noise: sim_seed.map(|s| Pcg64Mcg::seed_from_u64(stream_seed(s, 7))),
            readings: Vec::new(),
            log: Vec::new(),
            refusals_at_start: engine.stats().refusals,
            failure: None,
            watch: None,
            on_watch: Vec::new(),
            evictions: Vec::new(),
            evicted_routes: 0,
            pending_eviction: None,
            priority: None,
            announced: false,
        }
    }

    /// Watches electrode `at`: failures off it and the droplets that move onto it.
    pub fn watching(mut self, at: Coord) -> Self {
        self.watch = Some(Watch {
            at,
            failures: 0,
            first_failure_cycle: None,
            visits: 0,
            visits_after_failure: 0,
        });
        self
    }

    /// Counts this cycle's arrivals on the watched electrode.
    fn note_watch(&mut self, engine: &Engine) {
        let Some(w) = self.watch.as_mut() else { return };
        let now: Vec<DropletId> = engine
            .droplets()
            .iter()
            .filter(|d| d.pos == w.at)
            .map(|d| d.id)
            .collect();
        let new = now.iter().filter(|id| !self.on_watch.contains(id)).count() as u64;
        w.visits += new;
        if w.first_failure_cycle.is_some() {
            w.visits_after_failure += new;
        }
        self.on_watch = now;
    }

    /// Whether the run is over (every step done, or one failed).
    pub fn finished(&self) -> bool {
        self.failure.is_some() || self.runs.iter().all(|r| r.state == StepState::Done)
    }

    /// Each step's state, in file order.
    pub fn states(&self) -> Vec<StepState> {
        self.runs.iter().map(|r| r.state).collect()
    }

    /// The plan being run.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Cycles run so far.
    pub fn cycle(&self) -> u64 {
        self.cycle
    }

    /// Takes the log lines written since the last call.
    pub fn take_log(&mut self) -> Vec<String> {
        std::mem::take(&mut self.log)
    }

    /// The plan droplet `engine_id` is, if any.
    pub fn droplet_of(&self, engine_id: DropletId) -> Option<&DropletSpec> {
        let k = self.ids.iter().position(|i| *i == Some(engine_id))?;
        self.plan.droplets.get(k)
    }

    /// Runs cycles until the run is over; the board is left all-off.
    pub fn run(&mut self, engine: &mut Engine) -> Result<AssayReport, EngineError> {
        while !self.finished() {
            if let Err(e) = self.step(engine) {
                let _ = engine.all_off();
                return Err(e);
            }
        }
        engine.all_off()?;
        Ok(self.report(engine))
    }

    /// Stops the run now: all-off, the running steps failed, every droplet reported where it is.
    pub fn abort(&mut self, engine: &mut Engine, why: &str) -> AssayReport {
        let _ = engine.all_off();
        for r in self.runs.iter_mut().filter(|r| r.state == StepState::Running) {
            r.state = StepState::Failed;
            r.failure = Some(why.to_string());
        }
        self.failure.get_or_insert_with(|| why.to_string());
        self.report(engine)
    }
}

impl Executor {
    /// One cycle: starts the steps that are ready, collects what each running step's stage
    /// wants, runs the cycle on the engine, and moves the stages on.
    pub fn step(&mut self, engine: &mut Engine) -> Result<(), EngineError> {
        if self.finished() {
            return Ok(());
        }
        self.start_ready();
        let mut plan = CyclePlan::default();
        let mut acting = Vec::new();
        for s in 0..self.runs.len() {
            if self.runs[s].state != StepState::Running || self.priority.is_some_and(|p| p != s) {
                continue;
            }
            if let Some(part) = self.settle(s, engine) {
                if part.reservoirs.iter().any(|r| plan.reservoirs.contains(r)) {
                    continue;
                }
                let joined = join(&plan, &part);
                if engine.plan_check(&joined).is_ok() {
                    plan = joined;
                    acting.push(s);
                } else {
                    self.held_back(s);
                }
            }
        }
        self.hold_others(engine);
        self.evict(engine);
        plan.avoid = self.avoid(engine);
        let report = engine.step_planned(&plan)?;
        self.cycle += 1;
        self.absorb_events(engine);
        self.note_watch(engine);
        for s in acting {
            self.after(s, &report, engine);
        }
        self.close_steps();
        if !self.finished() && self.cycle >= self.max_cycles {
            self.failure = Some(format!("did not finish within {} cycles", self.max_cycles));
        }
        Ok(())
    }

    /// Starts, in file order, each waiting step whose dependencies are done and whose module
    /// is free.
    fn start_ready(&mut self) {
        for s in 0..self.runs.len() {
            let step = &self.plan.steps[s];
            let ready = self.runs[s].state == StepState::Waiting
                && step.deps.iter().all(|&d| self.runs[d].state == StepState::Done)
                && self.consumer_ready(s);
            if !ready {
                continue;
            }
            let module = match step.module {
                Some(kind) => {
                    match (0..self.held.len()).find(|&m| self.module_kinds[m] == kind && self.held[m].is_none()) {
                        Some(m) => Some(m),
                        None => continue,
                    }
                }
                None => None,
            };
            let reservoir = step
                .reservoirs
                .iter()
                .copied()
                .find(|&r| self.held_reservoirs[r].is_none());
            if reservoir.is_none() && !step.reservoirs.is_empty() {
                continue;
            }
            if let Some(m) = module {
                self.held[m] = Some(s);
            }
            if let Some(r) = reservoir {
                self.held_reservoirs[r] = Some(s);
            }
            let run = &mut self.runs[s];
            run.module = module;
            run.reservoir = reservoir;
            run.stages = program(&step.op);
            run.state = StepState::Running;
            run.start = Some(self.cycle);
            self.log.push(format!(
                "cycle {}: step {} ({}) started",
                self.cycle, step.number, step.label
            ));
        }
    }

    /// A dispense starts just in time: once every other input of the step that takes its
    /// droplet is ready or being dispensed too (so that fresh droplets do not crowd the chip
    /// while they wait). Other steps are always ready.
    fn consumer_ready(&self, s: usize) -> bool {
        let step = &self.plan.steps[s];
        if !matches!(step.op, Op::Dispense { .. }) {
            return true;
        }
        let Some(consumer) = step.outputs.first().and_then(|&d| self.next_user(d)) else {
            return true;
        };
        self.plan.steps[consumer].deps.iter().all(|&d| {
            d == s || self.runs[d].state == StepState::Done || matches!(self.plan.steps[d].op, Op::Dispense { .. })
        })
    }

    /// The first step after the one that makes droplet `d` that uses it.
    fn next_user(&self, d: usize) -> Option<usize> {
        let made = self.plan.droplets[d].made_by;
        (made + 1..self.plan.steps.len()).find(|&k| self.plan.steps[k].inputs.contains(&d))
    }

    /// Moves step `s` through the stages that are already over and returns what its current
    /// stage wants energised this cycle, if anything.
    fn settle(&mut self, s: usize, engine: &mut Engine) -> Option<CyclePlan> {
        for _ in 0..8 {
            let stage = self.runs[s].stages.front().cloned()?;
            match self.want(s, stage, engine) {
                Want::Nothing => return None,
                Want::Actuate(p) => return Some(p),
                Want::Next => {
                    self.runs[s].stages.pop_front();
                    self.runs[s].waited = 0;
                    if self.priority == Some(s) {
                        self.priority = None;
                    }
                }
                Want::Again => {}
                Want::Fail(why) => {
                    self.fail(s, why);
                    return None;
                }
            }
        }
        None
    }

    /// A step stuck for eight stall periods takes priority (when none has it).
    fn escalate(&mut self, s: usize) {
        if self.priority.is_none() && self.runs[s].waited == 8 * self.stall_cycles {
            let step = &self.plan.steps[s];
            self.log.push(format!(
                "cycle {}: step {} ({}) stuck: it goes first, the others wait",
                self.cycle,
                step.number,
                step.op.name()
            ));
            self.priority = Some(s);
        }
    }

    /// Under a priority step, the other steps' routes are called off (their droplets wait idle
    /// where they are, and may be moved out of the way).
    fn hold_others(&mut self, engine: &mut Engine) {
        let Some(p) = self.priority else { return };
        let others: Vec<usize> = (0..self.runs.len())
            .filter(|&t| t != p && self.runs[t].state == StepState::Running)
            .collect();
        for t in others {
            if let Some(Stage::Goto { who, dest: Some(_), .. }) = self.runs[t].stages.front().cloned() {
                if let Some(id) = self.id_of(t, who) {
                    engine.cancel(id);
                }
                if let Some(Stage::Goto { dest, backoff, .. }) = self.runs[t].stages.front_mut() {
                    *dest = None;
                    *backoff = 0;
                }
            }
        }
    }

    /// Step `s`'s actuation was held back this cycle (another droplet too close): after a while
    /// droplets in its way are moved; after long the step fails.
    fn held_back(&mut self, s: usize) {
        let k = self.stall_cycles;
        let run = &mut self.runs[s];
        run.waited += 1;
        if run.waited.is_multiple_of(2 * k) {
            self.pending_eviction = Some(s);
        }
        self.escalate(s);
        // A droplet working in place (mixing, holding, dwelling) that is held back steps aside
        // to a parking spot for a while and comes back: it may be what blocks the blocker.
        let in_place = matches!(
            self.runs[s].stages.front(),
            Some(Stage::Shuttle { .. } | Stage::Hold { .. } | Stage::Dwell { .. })
        );
        if in_place && self.runs[s].waited.is_multiple_of(3 * k) {
            let step = &self.plan.steps[s];
            self.log.push(format!(
                "cycle {}: step {} ({}) steps aside to let others pass",
                self.cycle,
                step.number,
                step.op.name()
            ));
            self.detour(s, Who::In(0), Target::Park);
        }
        let run = &mut self.runs[s];
        if run.waited > 60 * k {
            let why = format!("held back by other droplets for {} cycles", run.waited);
            self.fail(s, why);
        }
    }

    fn fail(&mut self, s: usize, why: String) {
        let step = &self.plan.steps[s];
        let line = format!("step {} ({}) failed: {why}", step.number, step.op.name());
        self.log.push(format!("cycle {}: {line}", self.cycle));
        self.failure.get_or_insert(line);
        let run = &mut self.runs[s];
        run.state = StepState::Failed;
        run.failure = Some(why);
    }

    /// The engine id of `who` in step `s`.
    fn id_of(&self, s: usize, who: Who) -> Option<DropletId> {
        let step = &self.plan.steps[s];
        match who {
            Who::In(k) => self.ids[*step.inputs.get(k)?],
            Who::Out(k) => self.ids[*step.outputs.get(k)?],
            Who::Supernatant => self.runs[s].supernatant,
        }
    }

    /// The module rectangles held by steps other than `s`.
    fn held_by_others(&self, s: usize) -> Vec<Rect> {
        (0..self.held.len())
            .filter(|&m| self.held[m].is_some_and(|h| h != s))
            .map(|m| self.sites.modules()[m])
            .collect()
    }

    /// Electrodes routing avoids: every droplet not being routed, with its neighbourhood, and
    /// the modules whose step is working in them.
    fn avoid(&self, engine: &Engine) -> Vec<bool> {
        self.avoid_except(engine, None)
    }

    /// [`Executor::avoid`] without droplet `except`'s own neighbourhood (to plan its route).
    fn avoid_except(&self, engine: &Engine, except: Option<DropletId>) -> Vec<bool> {
        let grid = self.sites.grid();
        let mut mask = vec![false; grid.len()];
        let mut mark = |c: Coord| {
            if grid.in_bounds(c) {
                mask[grid.index(c)] = true;
            }
        };
        for d in engine
            .droplets()
            .iter()
            .filter(|d| d.dest.is_none() && Some(d.id) != except)
        {
            around(d.pos).for_each(&mut mark);
        }
        for (m, h) in self.held.iter().enumerate() {
            let working = h.is_some_and(|s| !matches!(self.runs[s].stages.front(), Some(Stage::Goto { .. }) | None));
            if working {
                self.sites.modules()[m].cells().for_each(&mut mark);
            }
        }
        mask
    }

    /// Counts the engine's events against the steps whose droplets they concern, and logs them.
    fn absorb_events(&mut self, engine: &mut Engine) {
        for e in engine.take_events() {
            let id = match &e {
                Event::MoveFailed { id, .. } | Event::Stalled { id, .. } | Event::Abandoned { id, .. } => Some(*id),
                _ => None,
            };
            if let (Event::MoveFailed { at, .. }, Some(w)) = (&e, self.watch.as_mut())
                && *at == w.at
            {
                w.failures += 1;
                w.first_failure_cycle.get_or_insert(self.cycle);
            }
            if let Some(s) = id.and_then(|id| self.owner(id)) {
                let run = &mut self.runs[s];
                match e {
                    Event::MoveFailed { .. } => run.failed_moves += 1,
                    Event::Stalled { .. } => run.stalls += 1,
                    _ => {}
                }
            }
            if !matches!(
                e,
                Event::MoveFailed { .. } | Event::Arrived { .. } | Event::Appeared { .. }
            ) {
                self.log
                    .push(format!("cycle {}: {}", self.cycle, crate::engine::worker::describe(&e)));
            }
        }
    }

    /// The running step working on engine droplet `id`.
    fn owner(&self, id: DropletId) -> Option<usize> {
        (0..self.runs.len()).find(|&s| {
            self.runs[s].state == StepState::Running
                && [Who::In(0), Who::In(1), Who::Out(0), Who::Out(1), Who::Supernatant]
                    .into_iter()
                    .any(|w| self.id_of(s, w) == Some(id))
        })
    }

    /// Marks the steps with no stages left done and frees their modules.
    fn close_steps(&mut self) {
        for s in 0..self.runs.len() {
            let run = &mut self.runs[s];
            if run.state == StepState::Running && run.stages.is_empty() {
                run.state = StepState::Done;
                run.end = Some(self.cycle);
                if let Some(m) = run.module {
                    self.held[m] = None;
                }
                if let Some(r) = run.reservoir {
                    self.held_reservoirs[r] = None;
                }
                let step = &self.plan.steps[s];
                self.log.push(format!(
                    "cycle {}: step {} ({}) done",
                    self.cycle, step.number, step.label
                ));
            }
        }
    }
}

impl Executor {
    /// Clears finished evictions, and when a step has waited long for room, sends the idle
    /// droplet no running step owns that lies nearest its site to a parking spot.
    fn evict(&mut self, engine: &mut Engine) {
        self.evictions.retain(|&(id, spot)| {
            engine
                .droplets()
                .iter()
                .any(|d| d.id == id && d.pos != spot && d.dest == Some(spot))
        });
        let Some(s) = self.pending_eviction.take() else {
            return;
        };
        let near = self.wanted_area(s, engine);
        let seen = seen(engine);
        let path = self.way_through(s, engine);
        // Idle droplets no step is working with, and those of later steps that are waiting for
        // a way themselves (priority goes to the earlier step).
        let idle: Vec<&crate::engine::TrackedDroplet> = engine
            .droplets()
            .iter()
            .filter(|d| d.dest.is_none() && self.ids.contains(&Some(d.id)) && self.yields_to(d.id, s))
            .collect();
        // The idle droplet in the way of the waiting droplet's way there, else the nearest.
        let on_path = |d: &crate::engine::TrackedDroplet| path.iter().position(|c| c.chebyshev(d.pos) <= 1);
        let blocker = idle
            .iter()
            .filter_map(|d| on_path(d).map(|k| (k, d.id, *d)))
            .min_by_key(|(k, id, _)| (*k, *id));
        let nearest = || {
            idle.iter()
                .min_by_key(|d| (near.iter().map(|c| c.chebyshev(d.pos)).min().unwrap_or(0), d.id))
                .copied()
        };
        let Some(d) = blocker.map(|b| b.2).or_else(nearest).cloned() else {
            return;
        };
        let held = self.held_by_others(usize::MAX);
        let reach = self.sites.reach(d.pos, &self.avoid_except(engine, Some(d.id)));
        let grid = self.sites.grid();
        let rank = |c: Coord| Some(reach[grid.index(c)]).filter(|r| *r != crate::chip::paths::UNREACHABLE);
        let mut clear: Vec<Coord> = near.iter().chain(&path).flat_map(|&c| around(c)).collect();
        clear.push(d.pos);
        let spot = self.sites.park_away(d.id, &rank, &seen, &held, &clear).or_else(|| {
            let mut off_path = path.clone();
            off_path.push(d.pos);
            self.sites.park_away(d.id, &rank, &seen, &held, &off_path)
        });
        if let Some(spot) = spot.filter(|&p| p != d.pos)
            && engine.route(d.id, spot).is_ok()
        {
            if let Some(t) = self.owner(d.id)
                && let Some(Stage::Goto { backoff, .. }) = self.runs[t].stages.front_mut()
            {
                *backoff = 4 * self.stall_cycles;
            }
            self.evicted_routes += 1;
            self.evictions.push((d.id, spot));
            let name = self.droplet_of(d.id).map(|x| x.name.clone()).unwrap_or_default();
            let step = self.plan.steps[s].number;
            self.log.push(format!(
                "cycle {}: moving idle droplet {name} from {} to {spot} to make room for step {step}",
                self.cycle, d.pos
            ));
        }
    }

    /// Whether droplet `id` may be moved out of step `s`'s way: no step works with it, or a later
    /// step owns it and is itself waiting for a route.
    fn yields_to(&self, id: DropletId, s: usize) -> bool {
        match self.owner(id) {
            None => true,
            Some(t) if self.priority == Some(s) => t != s,
            Some(t) => t > s && matches!(self.runs[t].stages.front(), Some(Stage::Goto { dest: None, .. })),
        }
    }

    /// The shortest way, around the fixed obstacles only, from step `s`'s moving droplet to
    /// where it wants to go (a port or its module), if it has one.
    fn way_through(&self, s: usize, engine: &Engine) -> Vec<Coord> {
        let Some(Stage::Goto { who, target, .. }) = self.runs[s].stages.front() else {
            return Vec::new();
        };
        let Some(from) = self.pos_of(s, *who, engine) else {
            return Vec::new();
        };
        let goal = match target {
            Target::Port => self.runs[s].reservoir.and_then(|r| engine.profile().port(r)),
            Target::Module => self.runs[s].module.map(|m| self.sites.modules()[m].origin),
            Target::Approach => [Who::In(0), Who::In(1)]
                .into_iter()
                .filter(|w| w != who)
                .find_map(|w| self.pos_of(s, w, engine)),
            _ => None,
        };
        let no_avoid = vec![false; self.sites.grid().len()];
        let reach = self.sites.reach(from, &no_avoid);
        let Some(goal) = goal.filter(|g| reach[self.sites.grid().index(*g)] != crate::chip::paths::UNREACHABLE) else {
            return Vec::new();
        };
        let mask: Vec<bool> = (0..self.sites.grid().len())
            .map(|i| !self.sites.usable(self.sites.grid().coord(i)))
            .collect();
        crate::chip::paths::shortest_path(self.sites.grid(), &mask, from, goal).unwrap_or_default()
    }

    /// The cells step `s` is waiting to use or get out of: where its moving droplet is, its
    /// module, or its reservoirs' ports.
    fn wanted_area(&self, s: usize, engine: &Engine) -> Vec<Coord> {
        let mut area: Vec<Coord> = match self.runs[s].stages.front() {
            Some(Stage::Goto { who, .. }) => self.pos_of(s, *who, engine).into_iter().collect(),
            _ => {
                let port = self.runs[s].reservoir.and_then(|r| engine.profile().port(r));
                let own = [Who::In(0), Who::In(1), Who::Supernatant]
                    .into_iter()
                    .filter_map(|w| self.pos_of(s, w, engine));
                port.into_iter().chain(own).collect()
            }
        };
        if let Some(m) = self.runs[s].module {
            area.extend(self.sites.modules()[m].cells());
        }
        area
    }
}

/// `c` and its eight neighbours (those on the array's near side of zero are left out).
fn around(c: Coord) -> impl Iterator<Item = Coord> {
    (0..3).flat_map(move |dr| {
        (0..3).filter_map(move |dc| Some(Coord::new((c.row + dr).checked_sub(1)?, (c.col + dc).checked_sub(1)?)))
    })
}

/// Two plan parts as one.
fn join(a: &CyclePlan, b: &CyclePlan) -> CyclePlan {
    let mut out = a.clone();
    out.electrodes.extend(&b.electrodes);
    out.reservoirs.extend(&b.reservoirs);
    out.allow.merges.extend(&b.allow.merges);
    out.allow.splits.extend(&b.allow.splits);
    out.allow.drains.extend(&b.allow.drains);
    out
}

/// A plan part energising `electrodes` with the exceptions `allow`.
fn part(electrodes: Vec<Coord>, reservoirs: Vec<usize>, allow: Allowance) -> CyclePlan {
    CyclePlan {
        electrodes,
        reservoirs,
        allow,
        avoid: Vec::new(),
    }
}

impl Executor {
    /// What stage `stage` of step `s` wants this cycle.
    fn want(&mut self, s: usize, stage: Stage, engine: &mut Engine) -> Want {
        match stage {
            Stage::Goto {
                who,
                target,
                dest,
                backoff,
                age,
            } => self.goto(
                s,
                Goto {
                    who,
                    target,
                    dest,
                    backoff,
                    age,
                },
                engine,
            ),
            Stage::Dispense => self.want_dispense(s, engine),
            Stage::Merge => self.want_merge(s, engine),
            Stage::Shuttle { left, cursor } => self.want_shuttle(s, left, cursor, engine),
            Stage::Hold { left, energised } => {
                let Some(pos) = self.pos_of(s, Who::In(0), engine) else {
                    return Want::Fail(self.lost(s, Who::In(0)));
                };
                if left == 0 {
                    return Want::Next;
                }
                self.set_front(
                    s,
                    Stage::Hold {
                        left: left - 1,
                        energised,
                    },
                );
                match energised {
                    true => Want::Actuate(part(vec![pos], Vec::new(), Allowance::default())),
                    false => Want::Nothing,
                }
            }
            Stage::Dwell { left } => self.want_dwell(s, left, engine),
            Stage::Split => self.want_split(s, engine),
            Stage::Drain { who } => self.want_drain(s, who, engine),
        }
    }

    fn set_front(&mut self, s: usize, stage: Stage) {
        if let Some(f) = self.runs[s].stages.front_mut() {
            *f = stage;
        }
    }

    fn pos_of(&self, s: usize, who: Who, engine: &Engine) -> Option<Coord> {
        let id = self.id_of(s, who)?;
        engine.droplets().iter().find(|d| d.id == id).map(|d| d.pos)
    }

    fn lost(&self, s: usize, who: Who) -> String {
        let step = &self.plan.steps[s];
        let name = match who {
            Who::In(k) => step.inputs.get(k).map(|&d| self.plan.droplets[d].name.clone()),
            Who::Out(k) => step.outputs.get(k).map(|&d| self.plan.droplets[d].name.clone()),
            Who::Supernatant => Some("the supernatant".to_string()),
        };
        format!("droplet {} is no longer seen on the chip", name.unwrap_or_default())
    }

    /// Puts a routing stage in front of the current one (and says to look again at once).
    fn detour(&mut self, s: usize, who: Who, target: Target) -> Want {
        self.runs[s].stages.push_front(Stage::Goto {
            who,
            target,
            dest: None,
            backoff: 0,
            age: 0,
        });
        Want::Again
    }

    /// A routing stage: picks a free site, routes there, waits for the arrival; a route the
    /// engine gave up, or one that has not arrived in a generous time (a droplet going back and
    /// forth), is cancelled, backed off for a few cycles and tried again.
    fn goto(&mut self, s: usize, g: Goto, engine: &mut Engine) -> Want {
        let Some(id) = self.id_of(s, g.who) else {
            return Want::Fail(self.lost(s, g.who));
        };
        let Some(d) = engine.droplets().iter().find(|d| d.id == id).cloned() else {
            return Want::Fail(self.lost(s, g.who));
        };
        if let Some(dest) = g.dest {
            if d.pos == dest {
                return Want::Next;
            }
            let budget = 6 * self.stall_cycles + 4 * self.sites.grid().rows().max(self.sites.grid().cols()) as u64;
            if d.dest == Some(dest) && g.age < budget {
                self.set_front(s, g.stage(Some(dest), 0, g.age + 1));
                return Want::Nothing;
            }
            engine.cancel(id);
            let run = &mut self.runs[s];
            run.retries += 1;
            if run.retries > MAX_RETRIES {
                return Want::Fail(format!("could not reach {dest} after {MAX_RETRIES} tries"));
            }
            let step = &self.plan.steps[s];
            self.log.push(format!(
                "cycle {}: step {} ({}): no way to {dest} yet, backing off",
                self.cycle,
                step.number,
                step.op.name()
            ));
            self.pending_eviction = Some(s);
            if self.runs[s].retries >= 3 && self.priority.is_none() {
                self.log.push(format!(
                    "cycle {}: step {} stuck: it goes first, the others wait",
                    self.cycle, self.plan.steps[s].number
                ));
                self.priority = Some(s);
            }
            self.set_front(s, g.stage(None, self.stall_cycles + (s as u64 % 3), 0));
            return Want::Nothing;
        }
        if g.backoff > 0 {
            self.set_front(s, g.stage(None, g.backoff - 1, 0));
            return Want::Nothing;
        }
        let (who, site) = self.choose(s, g.who, g.target, &d, engine);
        let Some(site) = site else {
            return self.no_site(s, g.target);
        };
        if site == d.pos && who_is(self, s, who, id) {
            return Want::Next;
        }
        let Some(mover) = self.id_of(s, who) else {
            return Want::Fail(self.lost(s, who));
        };
        if engine.route(mover, site).is_err() {
            return self.no_site(s, g.target);
        }
        self.runs[s].routing_tasks += 1;
        self.set_front(s, Goto { who, ..g }.stage(Some(site), 0, 0));
        Want::Nothing
    }

    /// No site this cycle: wait, say so every few stall periods, and give up after long.
    fn no_site(&mut self, s: usize, target: Target) -> Want {
        let k = self.stall_cycles;
        self.escalate(s);
        let run = &mut self.runs[s];
        run.waited += 1;
        if run.waited.is_multiple_of(2 * k) {
            self.pending_eviction = Some(s);
        }
        let run = &mut self.runs[s];
        if run.waited.is_multiple_of(4 * k) {
            let step = &self.plan.steps[s];
            self.log.push(format!(
                "cycle {}: step {} ({}) waiting {} cycles for room ({target:?})",
                self.cycle,
                step.number,
                step.op.name(),
                run.waited
            ));
        }
        if run.waited > 60 * k {
            return Want::Fail(format!("no free site ({target:?}) for {} cycles", run.waited));
        }
        Want::Nothing
    }

    /// The site for `target`, and which droplet goes there (a merge may send the other input
    /// when the first has no way in).
    fn choose(
        &self,
        s: usize,
        who: Who,
        target: Target,
        d: &crate::engine::TrackedDroplet,
        engine: &Engine,
    ) -> (Who, Option<Coord>) {
        let seen = seen(engine);
        let held = self.held_by_others(s);
        let me = Seen {
            id: d.id,
            pos: d.pos,
            dest: None,
        };
        let reach = self.sites.reach(d.pos, &self.avoid_except(engine, Some(d.id)));
        let grid = self.sites.grid();
        let health = engine.health();
        // Sites on electrodes the estimate doubts come last (a droplet leaves its site later).
        let doubt = |c: Coord| if health.mean(grid.index(c)) < 0.9 { 1000 } else { 0 };
        let rank = |c: Coord| {
            Some(reach[grid.index(c)])
                .filter(|r| *r != crate::chip::paths::UNREACHABLE)
                .map(|r| r + doubt(c))
        };
        let site = match target {
            Target::Park => self.sites.park(d.id, &rank, &seen, &held),
            Target::Module => self.module_site(s, me, &rank, &seen, &held),
            Target::Port => {
                let port = self.runs[s].reservoir.and_then(|r| engine.profile().port(r));
                port.filter(|&p| self.sites.free_for(p, &[d.id], &seen, &held) && rank(p).is_some())
            }
            Target::SplitSite => self.split_site(s, me, &rank, &seen, &held),
            Target::Approach => {
                let other = if who == Who::In(0) { Who::In(1) } else { Who::In(0) };
                let anchor = self
                    .id_of(s, other)
                    .and_then(|id| seen.iter().find(|x| x.id == id).copied());
                let Some(anchor) = anchor else { return (who, None) };
                if let Some((wait, _)) = self.sites.approach(me, anchor, &rank, &doubt, &seen, &held) {
                    return (who, Some(wait));
                }
                let back = self
                    .sites
                    .reach(anchor.pos, &self.avoid_except(engine, Some(anchor.id)));
                let rank_back = |c: Coord| Some(back[grid.index(c)]).filter(|r| *r != crate::chip::paths::UNREACHABLE);
                let swapped = self
                    .sites
                    .approach(anchor, me, &rank_back, &doubt, &seen, &held)
                    .map(|(w, _)| w);
                return (other, swapped);
            }
        };
        (who, site)
    }

    fn module_site(&self, s: usize, me: Seen, rank: Rank, seen: &[Seen], held: &[Rect]) -> Option<Coord> {
        let m = self.runs[s].module?;
        let rect = self.sites.modules()[m];
        let lp = if self.module_kinds[m] == ModuleKind::Mixer {
            mixer_loop(rect)
        } else {
            rect.cells().collect()
        };
        self.sites.in_module(rect, me.id, rank, seen, held, |c| lp.contains(&c))
    }

    fn split_site(&self, s: usize, me: Seen, rank: Rank, seen: &[Seen], held: &[Rect]) -> Option<Coord> {
        match self.runs[s].module {
            Some(m) => {
                let rect = self.sites.modules()[m];
                self.sites.split_site(me.id, rank, rect.cells(), seen, held)
            }
            None => {
                let cells = self.sites.all_cells().filter(|&c| self.sites.off_modules(c));
                self.sites.split_site(me.id, rank, cells, seen, held)
            }
        }
    }
}

/// Whether `who` of step `s` is the droplet `id`.
fn who_is(ex: &Executor, s: usize, who: Who, id: DropletId) -> bool {
    ex.id_of(s, who) == Some(id)
}

impl Executor {
    fn want_dispense(&mut self, s: usize, engine: &Engine) -> Want {
        let seen = seen(engine);
        let held = self.held_by_others(s);
        let profile = engine.profile();
        let free = self.runs[s].reservoir.filter(|&r| {
            profile
                .port(r)
                .is_some_and(|p| self.sites.free_for(p, &[], &seen, &held))
        });
        match free.and_then(|r| profile.port(r).map(|p| (r, p))) {
            Some((r, port)) => Want::Actuate(part(vec![port], vec![r], Allowance::default())),
            None => self.no_site(s, Target::Port),
        }
    }

    fn want_merge(&mut self, s: usize, engine: &Engine) -> Want {
        let (Some(a), Some(b)) = (self.pos_of(s, Who::In(0), engine), self.pos_of(s, Who::In(1), engine)) else {
            return Want::Fail(self.lost(s, Who::In(1)));
        };
        let straight = (a.row == b.row || a.col == b.col) && a.manhattan(b) == 2;
        if !straight {
            return self.detour(s, Who::In(0), Target::Approach);
        }
        let mid = Coord::new((a.row + b.row) / 2, (a.col + b.col) / 2);
        let allow = Allowance {
            merges: vec![(a, b)],
            ..Allowance::default()
        };
        Want::Actuate(part(vec![mid], Vec::new(), allow))
    }

    fn want_shuttle(&mut self, s: usize, left: u64, cursor: Option<usize>, engine: &Engine) -> Want {
        let Some(pos) = self.pos_of(s, Who::In(0), engine) else {
            return Want::Fail(self.lost(s, Who::In(0)));
        };
        if left == 0 {
            return Want::Next;
        }
        let Some(m) = self.runs[s].module else {
            return Want::Fail("no mixer held".into());
        };
        let lp = mixer_loop(self.sites.modules()[m]);
        let n = lp.len();
        let cur = match cursor {
            Some(c) if lp[(c + 1) % n] == pos => (c + 1) % n,
            Some(c) if lp[c] == pos => c,
            _ => match lp.iter().position(|&c| c == pos) {
                Some(c) => c,
                None => return self.detour(s, Who::In(0), Target::Module),
            },
        };
        self.set_front(
            s,
            Stage::Shuttle {
                left,
                cursor: Some(cur),
            },
        );
        Want::Actuate(part(vec![lp[(cur + 1) % n]], Vec::new(), Allowance::default()))
    }

    fn want_dwell(&mut self, s: usize, left: u64, engine: &Engine) -> Want {
        let Some(pos) = self.pos_of(s, Who::In(0), engine) else {
            return Want::Fail(self.lost(s, Who::In(0)));
        };
        let on_module = self.runs[s]
            .module
            .is_none_or(|m| self.sites.modules()[m].contains(pos));
        if !on_module {
            return self.detour(s, Who::In(0), Target::Module);
        }
        if left > 0 {
            self.set_front(s, Stage::Dwell { left: left - 1 });
            return Want::Nothing;
        }
        self.read(s, pos);
        Want::Next
    }

    /// The detector's reading of step `s`'s droplet at `at`.
    fn read(&mut self, s: usize, at: Coord) {
        let step = &self.plan.steps[s];
        let spec = &self.plan.droplets[step.inputs[0]];
        let total: f64 = spec.reagents.values().sum();
        let shares: BTreeMap<String, f64> = spec.reagents.iter().map(|(k, v)| (k.clone(), v / total)).collect();
        let measure = match &step.op {
            Op::Detect { measure, .. } => measure.clone(),
            _ => None,
        };
        let signal = self.noise.as_mut().map(|rng| {
            let share = measure.as_ref().map_or(1.0, |m| {
                shares
                    .iter()
                    .filter(|(k, _)| k.eq_ignore_ascii_case(m))
                    .map(|(_, v)| *v)
                    .sum()
            });
            (share + (rng.random::<f64>() - 0.5) * 0.02).clamp(0.0, 1.0)
        });
        self.log.push(format!(
            "cycle {}: step {} read {}: {}",
            self.cycle,
            step.number,
            spec.name,
            spec.mix_label()
        ));
        self.readings.push(Reading {
            step: step.number,
            droplet: spec.name.clone(),
            at,
            shares,
            signal,
        });
    }

    fn want_split(&mut self, s: usize, engine: &Engine) -> Want {
        let Some(id) = self.id_of(s, Who::In(0)) else {
            return Want::Fail(self.lost(s, Who::In(0)));
        };
        let Some(pos) = self.pos_of(s, Who::In(0), engine) else {
            return Want::Fail(self.lost(s, Who::In(0)));
        };
        let in_magnet = self.runs[s]
            .module
            .is_none_or(|m| self.sites.modules()[m].contains(pos));
        let axis = self.sites.split_axis(id, pos, &seen(engine), &self.held_by_others(s));
        match axis.filter(|_| in_magnet) {
            Some((x, y)) => {
                let allow = Allowance {
                    splits: vec![pos],
                    ..Allowance::default()
                };
                Want::Actuate(part(vec![x, y], Vec::new(), allow))
            }
            None => self.detour(s, Who::In(0), Target::SplitSite),
        }
    }

    fn want_drain(&mut self, s: usize, who: Who, engine: &Engine) -> Want {
        let Some(pos) = self.pos_of(s, who, engine) else {
            return Want::Fail(self.lost(s, who));
        };
        let Some(r) = self.runs[s].reservoir else {
            return Want::Fail("no reservoir held".into());
        };
        if engine.profile().port(r) != Some(pos) {
            return self.detour(s, who, Target::Port);
        }
        let allow = Allowance {
            drains: vec![r],
            ..Allowance::default()
        };
        Want::Actuate(part(Vec::new(), vec![r], allow))
    }
}

impl Executor {
    /// After the cycle: whether step `s`'s actuation did what it was for.
    fn after(&mut self, s: usize, report: &CycleReport, engine: &Engine) {
        let Some(stage) = self.runs[s].stages.front().cloned() else {
            return;
        };
        let step = &self.plan.steps[s];
        let done = match stage {
            Stage::Dispense => {
                let ports: Vec<Coord> = self.runs[s]
                    .reservoir
                    .and_then(|r| engine.profile().port(r))
                    .into_iter()
                    .collect();
                let new = report
                    .appeared
                    .iter()
                    .find(|(id, at)| ports.contains(at) && !self.ids.contains(&Some(*id)));
                new.map(|&(id, _)| self.ids[step.outputs[0]] = Some(id)).is_some()
            }
            Stage::Merge => {
                let (a, b) = (self.id_of(s, Who::In(0)), self.id_of(s, Who::In(1)));
                let hit = report
                    .merged
                    .iter()
                    .find(|(k, g)| (Some(*k), Some(*g)) == (a, b) || (Some(*k), Some(*g)) == (b, a));
                if let Some(&(kept, _)) = hit {
                    self.ids[step.inputs[0]] = None;
                    self.ids[step.inputs[1]] = None;
                    self.ids[step.outputs[0]] = Some(kept);
                }
                hit.is_some()
            }
            Stage::Shuttle { left, cursor } => {
                let target = self.runs[s].module.zip(cursor).map(|(m, c)| {
                    let lp = mixer_loop(self.sites.modules()[m]);
                    lp[(c + 1) % lp.len()]
                });
                let sent = target.is_some_and(|t| report.frame.electrodes.contains(&t));
                if sent {
                    self.set_front(s, Stage::Shuttle { left: left - 1, cursor });
                }
                false
            }
            Stage::Split => self.after_split(s, report, engine),
            Stage::Drain { who } => {
                let id = self.id_of(s, who);
                let gone = id.is_some_and(|id| report.drained.contains(&id));
                if gone {
                    match who {
                        Who::Supernatant => self.runs[s].supernatant = None,
                        _ => self.ids[step.inputs[0]] = None,
                    }
                }
                gone
            }
            _ => false,
        };
        if done {
            self.runs[s].stages.pop_front();
            self.runs[s].waited = 0;
            if self.priority == Some(s) {
                self.priority = None;
            }
        }
    }

    /// A planned split happened: names the halves (the wash's beads are the half in the magnet).
    fn after_split(&mut self, s: usize, report: &CycleReport, engine: &Engine) -> bool {
        let Some(id) = self.id_of(s, Who::In(0)) else {
            return false;
        };
        let Some(&(_, other)) = report.split.iter().find(|(from, _)| *from == id) else {
            return false;
        };
        let pos = |x: DropletId| engine.droplets().iter().find(|d| d.id == x).map(|d| d.pos);
        let (Some(pa), Some(pb)) = (pos(id), pos(other)) else {
            return false;
        };
        let step = &self.plan.steps[s];
        let mut halves = [(pa, id), (pb, other)];
        halves.sort();
        if let Some(m) = self.runs[s].module {
            let magnet = self.sites.modules()[m];
            if magnet.contains(halves[1].0) && !magnet.contains(halves[0].0) {
                halves.swap(0, 1);
            }
        }
        self.ids[step.inputs[0]] = None;
        self.ids[step.outputs[0]] = Some(halves[0].1);
        match step.outputs.get(1) {
            Some(&o) => self.ids[o] = Some(halves[1].1),
            None => self.runs[s].supernatant = Some(halves[1].1),
        }
        true
    }

    /// The report of the run so far.
    pub fn report(&self, engine: &Engine) -> AssayReport {
        let steps: Vec<StepReport> = self
            .plan
            .steps
            .iter()
            .zip(&self.runs)
            .map(|(p, r)| step_report(p, r, self.cycle))
            .collect();
        let droplets = self
            .ids
            .iter()
            .enumerate()
            .filter_map(|(k, id)| {
                let id = (*id)?;
                let d = engine.droplets().iter().find(|d| d.id == id)?;
                let spec = &self.plan.droplets[k];
                Some(DropletLeft {
                    name: spec.name.clone(),
                    at: d.pos,
                    volume: spec.volume,
                    mix: spec.mix_label(),
                })
            })
            .collect();
        AssayReport {
            protocol: self.plan.name.clone(),
            chip: self.plan.chip.clone(),
            router: engine.router_kind().to_string(),
            completed: self.runs.iter().all(|r| r.state == StepState::Done),
            failure: self.failure.clone(),
            total_cycles: self.cycle,
            routing_tasks: steps.iter().map(|s| s.routing_tasks).sum::<u64>() + self.evicted_routes,
            failed_moves: steps.iter().map(|s| s.failed_moves).sum(),
            retries: steps.iter().map(|s| s.retries).sum(),
            stalls: steps.iter().map(|s| s.stalls).sum(),
            refusals: engine.stats().refusals - self.refusals_at_start,
            steps,
            readings: self.readings.clone(),
            droplets,
            watch: self.watch.clone(),
        }
    }
}

fn step_report(p: &PlannedStep, r: &Run, now: u64) -> StepReport {
    let cycles = match (r.start, r.end) {
        (Some(a), Some(b)) => b - a,
        (Some(a), None) => now - a,
        _ => 0,
    };
    StepReport {
        number: p.number,
        op: p.op.name().to_string(),
        label: p.label.clone(),
        state: r.state,
        start_cycle: r.start,
        end_cycle: r.end,
        cycles,
        failed_moves: r.failed_moves,
        routing_tasks: r.routing_tasks,
        retries: r.retries,
        stalls: r.stalls,
        failure: r.failure.clone(),
    }
}

impl crate::engine::worker::Driver for Executor {
    fn step(&mut self, engine: &mut Engine) -> Result<(), EngineError> {
        Executor::step(self, engine)
    }

    fn finished(&self) -> bool {
        Executor::finished(self)
    }

    fn take_log(&mut self) -> Vec<String> {
        let mut lines = Executor::take_log(self);
        if self.finished() && !self.announced {
            self.announced = true;
            lines.push(match &self.failure {
                None => format!(
                    "assay {} complete in {} cycles: board all-off",
                    self.plan.name, self.cycle
                ),
                Some(why) => format!("assay {} stopped: {why}; board all-off", self.plan.name),
            });
        }
        lines
    }

    fn abort(&mut self, engine: &mut Engine) -> Vec<String> {
        let report = Executor::abort(self, engine, "aborted by the operator");
        self.announced = true;
        let mut lines = vec![format!("assay aborted at cycle {}: board all-off", self.cycle)];
        lines.extend(
            report
                .droplets
                .iter()
                .map(|d| format!("  {} ({}) left at {}", d.name, d.mix, d.at)),
        );
        lines
    }

    fn status(&self, engine: &Engine) -> crate::engine::worker::DriverStatus {
        let done = self.runs.iter().filter(|r| r.state == StepState::Done).count();
        let mut summary = format!("{done}/{} steps done, cycle {}", self.runs.len(), self.cycle);
        for r in &self.readings {
            summary += &format!("; reading {}: {:.3}", r.droplet, r.signal.unwrap_or(f64::NAN));
        }
        let labels = self
            .ids
            .iter()
            .enumerate()
            .filter_map(|(k, id)| {
                let d = engine.droplets().iter().find(|d| Some(d.id) == *id)?;
                Some((d.pos, short_mix(&self.plan.droplets[k])))
            })
            .collect();
        crate::engine::worker::DriverStatus {
            title: format!("{} ({})", self.plan.name, self.plan.file),
            lines: self
                .plan
                .steps
                .iter()
                .zip(&self.runs)
                .map(|(p, r)| {
                    (
                        r.state.name().to_string(),
                        format!("{:>2} {} {}", p.number, p.op.name(), p.label),
                    )
                })
                .collect(),
            summary,
            labels,
        }
    }
}

/// A droplet's reagents as initials, largest share first (e.g. "SW" for sample + wash buffer).
fn short_mix(d: &DropletSpec) -> String {
    let mut parts: Vec<(&String, f64)> = d.reagents.iter().map(|(k, v)| (k, *v)).collect();
    parts.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(b.0)));
    parts
        .iter()
        .filter_map(|(k, _)| k.chars().next())
        .map(|c| c.to_ascii_uppercase())
        .take(3)
        .collect()
}
