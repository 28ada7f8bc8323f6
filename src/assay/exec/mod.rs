//! The assay executor: list scheduling of a [`Plan`]'s ready steps onto the chip's reservoirs,
//! modules and free cells, each step a short program of stages (route there, then dispense,
//! merge, shuttle, split, hold, dwell or drain), all of a cycle's stages joined with the
//! router's moves in one frame through the interlock. A stage that cannot progress is
//! reported and re-planned; a droplet that cannot reach its site is backed off and retried.

mod driver;
mod evict;
mod report;
mod stages;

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
pub use report::{AssayReport, DropletLeft, Reading, StepReport, StepState, Watch};
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};

/// Tries a droplet gets at reaching a site before its step fails.
const MAX_RETRIES: u64 = 12;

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
    /// Whether the store has been told how the run ended.
    outcome_kept: bool,
    /// Droplets the chip holds with room left to move them: dispenses wait beyond it.
    working_room: usize,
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

/// Share of the static rule's packing (one droplet per 2×2 block) that a running assay fills
/// before its dispenses wait: the rest is room to move, park and merge.
const WORKING_SHARE: f64 = 0.4;

/// The droplets `profile`'s chip holds with room to move them (at least two).
fn working_room(profile: &crate::profile::Profile) -> usize {
    let packed = profile.grid.rows.div_ceil(2) * profile.grid.cols.div_ceil(2);
    ((packed as f64 * WORKING_SHARE).floor() as usize).max(2)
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
            outcome_kept: false,
            working_room: working_room(profile),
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
        if !self.finished() && !self.outcome_kept {
            self.outcome_kept = true;
            // The board is off already; a store that cannot keep this shows at the next cycle.
            let _ = engine.keep_outcome(crate::engine::RunOutcome::Aborted);
        }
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
        let logged = self.log.len();
        let cycled = self.cycle_once(engine);
        for line in &self.log[logged.min(self.log.len())..] {
            engine.assay_note(line.clone());
        }
        cycled?;
        if self.finished() && !self.outcome_kept {
            self.outcome_kept = true;
            let outcome = if self.failure.is_some() {
                crate::engine::RunOutcome::Failed
            } else {
                crate::engine::RunOutcome::Completed
            };
            engine.keep_outcome(outcome)?;
        }
        Ok(())
    }

    /// [`Self::step`] without keeping the outcome.
    fn cycle_once(&mut self, engine: &mut Engine) -> Result<(), EngineError> {
        if self.finished() {
            return Ok(());
        }
        self.start_ready(engine.droplets().len());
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
    fn start_ready(&mut self, on_chip: usize) {
        let mut live = on_chip + self.dispensing();
        for s in 0..self.runs.len() {
            let step = &self.plan.steps[s];
            let ready = self.runs[s].state == StepState::Waiting
                && step.deps.iter().all(|&d| self.runs[d].state == StepState::Done)
                && self.consumer_ready(s);
            if !ready {
                continue;
            }
            let dispense = matches!(step.op, Op::Dispense { .. });
            if dispense && live >= self.working_room && !self.completes_a_pair(s) {
                continue;
            }
            live += usize::from(dispense);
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

    /// Dispenses under way (each adds a droplet to the chip).
    fn dispensing(&self) -> usize {
        self.runs
            .iter()
            .zip(&self.plan.steps)
            .filter(|(r, p)| r.state == StepState::Running && matches!(p.op, Op::Dispense { .. }))
            .count()
    }

    /// Whether dispense `s` gives the step that uses its droplet the last input it waits for
    /// (so it frees room soon, and holding it back could leave that step waiting for good).
    fn completes_a_pair(&self, s: usize) -> bool {
        let Some(consumer) = self.plan.steps[s].outputs.first().and_then(|&d| self.next_user(d)) else {
            return false;
        };
        let deps = &self.plan.steps[consumer].deps;
        deps.len() > 1 && deps.iter().all(|&d| d == s || self.runs[d].state == StepState::Done)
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

    /// Steps from droplet `id` at `from` to every cell, around the other idle droplets and the
    /// modules at work (a site's rank for [`Executor::steps_to`]).
    fn steps_from(&self, id: DropletId, from: Coord, engine: &Engine) -> Vec<u32> {
        self.sites.reach(from, &self.avoid_except(engine, Some(id)))
    }

    /// The steps to `c` in `reach`, or None when it cannot be reached.
    fn steps_to(&self, reach: &[u32], c: Coord) -> Option<u32> {
        Some(reach[self.sites.grid().index(c)]).filter(|r| *r != crate::chip::paths::UNREACHABLE)
    }

    /// Counts the engine's events against the steps whose droplets they concern, and logs them.
    fn absorb_events(&mut self, engine: &mut Engine) {
        // Its own lines, noted to the engine for the store, are in the log already.
        for e in engine
            .take_events()
            .into_iter()
            .filter(|e| !matches!(e, Event::Assay(_)))
        {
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
                self.log.push(format!("cycle {}: {}", self.cycle, e));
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
