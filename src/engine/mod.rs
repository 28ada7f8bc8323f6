//! The control loop: observe → estimate → decide → check → actuate → verify → learn, over a
//! [`Board`] and a [`DropletSensor`]. The console and the headless commands share it; the
//! console drives it from a worker thread over channels ([`worker`]).

pub mod backend;
pub mod bench_state;
pub mod driver;
mod event;
pub mod journal;
mod plan;
mod request;
pub mod telemetry;
pub mod worker;

use crate::board::{Board, BoardError, DropletSensor, HealthTruth, SensorError};
use crate::chip::{Coord, DropletId, Frame, Grid, Rect};
use crate::health::{ElectrodeState, HealthEstimate, RestoreError};
use crate::interlock::{Allowance, CheckedFrame, Interlock, Refusal};
use crate::profile::{MoveModel, Profile};
use crate::route::{DropletView, LearningStats, RouteError, RouteView, Router, RouterKind};
pub use event::{Event, RECENT_TASKS, StallReason, Stats};
pub use journal::{CycleRecord, Journal, JournalError, MoveOutcome, RunOutcome};
pub use plan::CyclePlan;
pub use request::RequestError;
use serde::Serialize;
use std::collections::VecDeque;

/// Errors that stop a cycle (after which the board is left all-off).
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// The board failed.
    #[error(transparent)]
    Board(#[from] BoardError),
    /// The sensor failed; actuation pauses until it is back.
    #[error(transparent)]
    Sensor(#[from] SensorError),
    /// The router could not decide.
    #[error(transparent)]
    Route(#[from] RouteError),
    /// The store could not keep a cycle; the board is off and the engine stops.
    #[error(transparent)]
    Journal(#[from] JournalError),
}

/// A droplet the engine tracks, with its current task.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackedDroplet {
    /// Identifier (assigned by the engine when the droplet is first seen).
    pub id: DropletId,
    /// Where the sensor last saw it.
    pub pos: Coord,
    /// Where it is being routed, if anywhere.
    pub dest: Option<Coord>,
    /// Cycles spent on the current task.
    pub task_cycles: u64,
    /// Failed moves on the current task.
    pub task_failed: u64,
    /// Cycles in a row it has waited on its task without a move.
    pub waiting: u64,
}

/// What one cycle did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CycleReport {
    /// The frame that was applied (empty when refused).
    pub frame: Frame,
    /// Ids of droplets that arrived this cycle.
    pub arrived: Vec<DropletId>,
    /// The refusal, when the interlock stopped the frame.
    pub refused: Option<Refusal>,
    /// Droplets seen for the first time (dispensed), with where.
    pub appeared: Vec<(DropletId, Coord)>,
    /// Planned merges that happened: (the droplet kept, the one absorbed).
    pub merged: Vec<(DropletId, DropletId)>,
    /// Planned splits that happened: (the droplet split, the id of its other half).
    pub split: Vec<(DropletId, DropletId)>,
    /// Droplets drawn into a reservoir as planned.
    pub drained: Vec<DropletId>,
    /// Every pulled droplet's verified move.
    pub moves: Vec<MoveOutcome>,
}

/// How one observation matched the tracked droplets.
struct Matched {
    /// Per droplet still tracked, whether its pull succeeded (None: no pull or unclear).
    outcomes: Vec<Option<bool>>,
    /// Tracked droplets no longer seen, with their last position.
    lost: Vec<(DropletId, Coord)>,
    /// Droplets seen for the first time, with their id and position.
    appeared: Vec<(DropletId, Coord)>,
}

/// The control loop over one board, one sensor and one router.
pub struct Engine {
    profile: Profile,
    grid: Grid,
    interlock: Interlock,
    board: Box<dyn Board>,
    sensor: Box<dyn DropletSensor>,
    truth_source: Option<Box<dyn HealthTruth>>,
    /// No sensor sees the droplets: routing is refused.
    open_loop: bool,
    /// Per reservoir, whether it has drawn a droplet in this run (waste, output): it is not
    /// dispensed from again.
    took_in: Vec<bool>,
    router: Box<dyn Router>,
    health: HealthEstimate,
    fixed_blocked: Vec<bool>,
    blocked: Vec<bool>,
    task_modules: Vec<Rect>,
    droplets: Vec<TrackedDroplet>,
    next_id: DropletId,
    voltages: Vec<f64>,
    last_frame: Frame,
    truth: Vec<f64>,
    stats: Stats,
    events: VecDeque<Event>,
    move_model: MoveModel,
    journal: Option<Box<dyn Journal>>,
    /// Events and electrodes of the cycle in progress, for the journal.
    cycle_events: Vec<Event>,
    touched: Vec<usize>,
}

/// Most events kept for the log.
const EVENT_CAP: usize = 1000;

/// A droplet its router's plan has wait for others to pass is given up after this many times
/// `routing.stall_cycles` without a move (one with no safe move after three times).
pub const PLANNED_WAIT_STALLS: u64 = 8;

impl Engine {
    /// An engine for `profile` over the given backends and router; observes once to find the
    /// droplets already on the chip.
    pub fn new(
        profile: Profile,
        board: Box<dyn Board>,
        sensor: Box<dyn DropletSensor>,
        router: Box<dyn Router>,
    ) -> Result<Self, EngineError> {
        let grid = profile.grid();
        let fixed_blocked = profile.fixed_blocked();
        let profile_reservoirs = profile.reservoirs.len();
        let mut engine = Self {
            interlock: Interlock::new(&profile),
            health: HealthEstimate::new(grid.len()),
            blocked: fixed_blocked.clone(),
            fixed_blocked,
            task_modules: Vec::new(),
            droplets: Vec::new(),
            next_id: 1,
            voltages: vec![profile.drive.vpp; grid.len()],
            last_frame: Frame::empty(),
            truth: Vec::new(),
            stats: Stats::default(),
            events: VecDeque::new(),
            move_model: profile.simulator.move_model,
            grid,
            profile,
            board,
            sensor,
            truth_source: None,
            open_loop: false,
            took_in: vec![false; profile_reservoirs],
            router,
            journal: None,
            cycle_events: Vec::new(),
            touched: Vec::new(),
        };
        engine.board.all_off()?;
        engine.resync()?;
        Ok(engine)
    }

    /// The engine with the simulator's true health available (for the oracle and the
    /// true-health view); only a simulated backend has one.
    pub fn with_truth(mut self, truth: Box<dyn HealthTruth>) -> Self {
        self.truth_source = Some(truth);
        self
    }

    /// The engine without a sensor: manual frames and voltages only, routing refused.
    pub fn open_loop(mut self) -> Self {
        self.open_loop = true;
        self
    }

    /// Whether it runs without a sensor.
    pub fn is_open_loop(&self) -> bool {
        self.open_loop
    }

    /// The engine recording every cycle in `journal` from now on.
    pub fn with_journal(mut self, journal: Box<dyn Journal>) -> Self {
        self.journal = Some(journal);
        self
    }

    /// Gives the engine what the store kept of its chip: each listed electrode's counts and
    /// health posterior, and the board the counts (the simulator takes them as its wear).
    pub fn restore_wear(&mut self, electrodes: &[(usize, ElectrodeState)]) -> Result<(), RestoreError> {
        for (i, state) in electrodes {
            self.health.restore(*i, state)?;
        }
        let counts = self.health.counts().to_vec();
        self.board.restore_counts(&counts);
        Ok(())
    }

    /// Hands the finished cycle to the journal, if there is one; when the journal fails the
    /// board goes all-off and the cycle's error stops the caller.
    fn commit(&mut self, report: CycleReport) -> Result<CycleReport, EngineError> {
        let events = std::mem::take(&mut self.cycle_events);
        let mut cells = std::mem::take(&mut self.touched);
        let Some(journal) = self.journal.as_mut() else {
            return Ok(report);
        };
        cells.sort_unstable();
        cells.dedup();
        let record = CycleRecord {
            cycle: self.stats.cycles,
            report: &report,
            droplets: &self.droplets,
            events: &events,
            electrodes: cells.iter().map(|&i| (i, self.health.state(i))).collect(),
        };
        if let Err(e) = journal.record(&record) {
            self.last_frame = Frame::empty();
            let _ = self.board.all_off();
            return Err(e.into());
        }
        Ok(report)
    }

    /// Reads the true health into the engine's buffer; false when the backend has none.
    fn read_truth(&mut self) -> bool {
        match &self.truth_source {
            Some(t) => {
                t.truth_into(&mut self.truth);
                true
            }
            None => false,
        }
    }

    /// The chip profile.
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// The electrode grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The tracked droplets.
    pub fn droplets(&self) -> &[TrackedDroplet] {
        &self.droplets
    }

    /// The health estimate.
    pub fn health(&self) -> &HealthEstimate {
        &self.health
    }

    /// Session statistics.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Electrodes off limits now (missing, fixed modules, task modules), row-major.
    pub fn blocked(&self) -> &[bool] {
        &self.blocked
    }

    /// The concurrent modules of the current task.
    pub fn task_modules(&self) -> &[Rect] {
        &self.task_modules
    }

    /// The last frame applied.
    pub fn last_frame(&self) -> &Frame {
        &self.last_frame
    }

    /// Drive voltage per electrode, Vpp, row-major.
    pub fn voltages(&self) -> &[f64] {
        &self.voltages
    }

    /// Which router routes.
    pub fn router_kind(&self) -> RouterKind {
        self.router.kind()
    }

    /// What the router's online learning has done, if it learns.
    pub fn learning(&self) -> Option<LearningStats> {
        self.router.learning()
    }

    /// Turns the router's online learning on or off (refused, with the reason, if it does not learn).
    pub fn set_learning(&mut self, on: bool) -> Result<(), RouteError> {
        self.router.set_learning(on)
    }

    /// The camera's registration (and, for a box `(width, height)`, a thumbnail of its last
    /// frame with the grid drawn over it); `None` when the sensor has no camera.
    pub fn camera_view(&mut self, thumbnail: Option<(u32, u32)>) -> Option<crate::board::CameraView> {
        self.sensor.camera().map(|c| c.view(thumbnail))
    }

    /// Moves the camera registration's corner `corner` by (`dx`, `dy`) pixels; the next cycle
    /// sees droplets through the new corners. Returns the corners now in use.
    pub fn nudge_corner(&mut self, corner: usize, dx: f64, dy: f64) -> Result<[[f64; 2]; 4], SensorError> {
        match self.sensor.camera() {
            Some(c) => c.nudge_corner(corner, dx, dy),
            None => Err(SensorError::NoCamera),
        }
    }

    /// The board's description (and, without a sensor, that it runs open loop).
    pub fn board_name(&self) -> String {
        if self.open_loop {
            return format!("{}, open loop: no sensor, routing refused", self.board.describe());
        }
        self.board.describe()
    }

    /// The simulator's true health (empty when the sensor is not a simulator).
    pub fn truth(&mut self) -> &[f64] {
        if !self.read_truth() {
            self.truth.clear();
        }
        &self.truth
    }

    /// Takes the events logged since the last call.
    pub fn take_events(&mut self) -> Vec<Event> {
        self.events.drain(..).collect()
    }

    fn log(&mut self, e: Event) {
        self.stats.count(&e, self.profile.routing.stall_cycles);
        if self.journal.is_some() {
            self.cycle_events.push(e.clone());
        }
        if self.events.len() >= EVENT_CAP {
            self.events.pop_front();
        }
        self.events.push_back(e);
    }

    /// Replaces the router (e.g. the operator switched it in the console).
    pub fn set_router(&mut self, router: Box<dyn Router>) -> Result<(), RouteError> {
        if router.needs_truth() && !self.read_truth() {
            return Err(RouteError::Unavailable {
                router: router.kind().to_string(),
                reason: "it needs the simulator's true health".into(),
            });
        }
        if let Some(j) = self.journal.as_mut() {
            // A store that cannot keep this fails the next cycle's record, which stops the run.
            let _ = j.router(&router.kind().to_string());
        }
        self.router = router;
        Ok(())
    }

    /// Logs a line of the assay's own log as an event, so the store keeps it with the cycles
    /// (it is recorded with the next cycle).
    pub fn assay_note(&mut self, line: String) {
        self.log(Event::Assay(line));
    }

    /// Keeps in the store how the run's assay ended (nothing without a store).
    pub fn keep_outcome(&mut self, outcome: RunOutcome) -> Result<(), EngineError> {
        match self.journal.as_mut() {
            Some(j) => Ok(j.outcome(outcome)?),
            None => Ok(()),
        }
    }

    /// Sets the concurrent modules of the running task (they join the fixed modules).
    pub fn set_task_modules(&mut self, modules: Vec<Rect>) {
        self.blocked = self.fixed_blocked.clone();
        for m in &modules {
            for c in m.cells() {
                if self.grid.in_bounds(c) {
                    self.blocked[self.grid.index(c)] = true;
                }
            }
        }
        self.task_modules = modules;
    }

    /// Another droplet on or beside `dest` (the fluidic rules keep droplet `id` from arriving
    /// while it stays there), if any.
    pub fn destination_taken(&self, id: DropletId, dest: Coord) -> Option<(DropletId, Coord)> {
        self.droplets
            .iter()
            .find(|d| d.id != id && d.pos.chebyshev(dest) <= 1)
            .map(|d| (d.id, d.pos))
    }

    /// Sends droplet `id` to `dest`. Refused when `dest` is off limits or not an electrode, and
    /// always in open loop.
    pub fn route(&mut self, id: DropletId, dest: Coord) -> Result<(), RequestError> {
        if self.open_loop {
            return Err(RequestError::OpenLoop);
        }
        if !self.grid.is_electrode(dest) {
            return Err(RequestError::NotAnElectrode(dest));
        }
        if self.blocked[self.grid.index(dest)] {
            return Err(RequestError::InsideModule(dest));
        }
        let d = self
            .droplets
            .iter_mut()
            .find(|d| d.id == id)
            .ok_or(RequestError::NoDroplet(id))?;
        d.dest = Some(dest);
        d.task_cycles = 0;
        d.task_failed = 0;
        d.waiting = 0;
        Ok(())
    }

    /// Cancels droplet `id`'s task.
    pub fn cancel(&mut self, id: DropletId) {
        if let Some(d) = self.droplets.iter_mut().find(|d| d.id == id) {
            d.dest = None;
        }
    }

    /// Whether any droplet still has somewhere to go.
    pub fn busy(&self) -> bool {
        self.droplets.iter().any(|d| d.dest.is_some_and(|g| g != d.pos))
    }

    /// Sets electrode `c`'s drive voltage within the profile's mechanism and limits.
    pub fn set_voltage(&mut self, c: Coord, vpp: f64) -> Result<(), RequestError> {
        if !self.grid.is_electrode(c) {
            return Err(RequestError::OffChip(c));
        }
        request::check_voltage(&self.profile, c, vpp)?;
        self.board.set_voltage_ratio(c, vpp / self.profile.drive.vpp)?;
        let i = self.grid.index(c);
        self.voltages[i] = vpp;
        if let Some(j) = self.journal.as_mut() {
            j.voltage(i, vpp).map_err(|e| RequestError::Journal(e.to_string()))?;
        }
        Ok(())
    }

    /// Re-reads droplet positions from the sensor and matches them to tracked droplets: a
    /// droplet on or next to its last position keeps its id, a new one gets a new id, and a
    /// tracked droplet that is no longer seen is dropped with an event.
    pub fn resync(&mut self) -> Result<(), EngineError> {
        let seen = self.sensor.observe()?;
        let m = self.match_observation(&seen, &[]);
        self.log_unplanned(&m);
        Ok(())
    }

    /// Logs every loss and appearance of `m` as such.
    fn log_unplanned(&mut self, m: &Matched) {
        for &(id, at) in &m.lost {
            self.log(Event::Lost { id, at });
        }
        for &(id, at) in &m.appeared {
            self.log(Event::Appeared { id, at });
        }
    }

    fn match_observation(&mut self, seen: &[Coord], pulls: &[Option<Coord>]) -> Matched {
        let mut taken = vec![false; seen.len()];
        let mut outcomes = vec![None; self.droplets.len()];
        let mut keep = vec![true; self.droplets.len()];
        for (k, d) in self.droplets.iter_mut().enumerate() {
            let target = pulls.get(k).copied().flatten();
            let pick = |want: Coord, taken: &[bool]| seen.iter().enumerate().position(|(j, s)| !taken[j] && *s == want);
            let found = target
                .and_then(|t| pick(t, &taken).map(|j| (j, Some(true))))
                .or_else(|| pick(d.pos, &taken).map(|j| (j, target.map(|_| false))))
                .or_else(|| {
                    seen.iter()
                        .enumerate()
                        .position(|(j, s)| !taken[j] && s.manhattan(d.pos) <= 1)
                        .map(|j| (j, None))
                });
            match found {
                Some((j, outcome)) => {
                    taken[j] = true;
                    d.pos = seen[j];
                    outcomes[k] = outcome;
                }
                None => keep[k] = false,
            }
        }
        let mut k = 0;
        let mut lost = Vec::new();
        self.droplets.retain(|d| {
            let ok = keep[k];
            k += 1;
            if !ok {
                lost.push((d.id, d.pos));
            }
            ok
        });
        let outcomes: Vec<Option<bool>> = outcomes
            .into_iter()
            .zip(keep)
            .filter(|(_, k)| *k)
            .map(|(o, _)| o)
            .collect();
        let mut appeared = Vec::new();
        for (j, s) in seen.iter().enumerate() {
            if !taken[j] {
                let id = self.next_id;
                self.next_id += 1;
                self.droplets.push(TrackedDroplet {
                    id,
                    pos: *s,
                    dest: None,
                    task_cycles: 0,
                    task_failed: 0,
                    waiting: 0,
                });
                appeared.push((id, *s));
            }
        }
        Matched {
            outcomes,
            lost,
            appeared,
        }
    }

    /// One routing cycle: the router proposes moves, the interlock checks them, the board
    /// applies them, the sensor verifies, and the health estimate learns.
    pub fn step(&mut self) -> Result<CycleReport, EngineError> {
        let (views, moves) = self.decide(None)?;
        let waiting: Vec<DropletId> = views
            .iter()
            .zip(&moves)
            .filter(|(v, m)| m.is_none() && v.dest.is_some_and(|g| g != v.pos))
            .map(|(v, _)| v.id)
            .collect();
        let frame = Frame::of(moves.into_iter().flatten());
        let report = self.actuate_frame(frame)?;
        self.supervise(&waiting);
        self.tell_outcome(&views, None);
        self.commit(report)
    }

    /// The droplets as the router sees them, and the router's moves for them, routing around
    /// `mask` (default: the blocked electrodes).
    fn decide(&mut self, mask: Option<&[bool]>) -> Result<(Vec<DropletView>, Vec<Option<Coord>>), EngineError> {
        let views: Vec<DropletView> = self
            .droplets
            .iter()
            .map(|d| DropletView {
                id: d.id,
                pos: d.pos,
                dest: d.dest,
            })
            .collect();
        let truth_ok = self.router.needs_truth() && self.read_truth();
        let view = RouteView {
            grid: &self.grid,
            blocked: mask.unwrap_or(&self.blocked),
            droplets: &views,
            health: &self.health,
            truth: truth_ok.then_some(self.truth.as_slice()),
            move_model: self.move_model,
        };
        let moves = self.router.decide(&view)?;
        Ok((views, moves))
    }

    /// Tells the router where its droplets went (a learning router turns this into rewards),
    /// with the destinations it was routing them to in `before`, before arrivals cleared them.
    fn tell_outcome(&mut self, before: &[DropletView], mask: Option<&[bool]>) {
        let after: Vec<DropletView> = self
            .droplets
            .iter()
            .map(|d| DropletView {
                id: d.id,
                pos: d.pos,
                dest: before.iter().find(|v| v.id == d.id).and_then(|v| v.dest).or(d.dest),
            })
            .collect();
        let view = RouteView {
            grid: &self.grid,
            blocked: mask.unwrap_or(&self.blocked),
            droplets: &after,
            health: &self.health,
            truth: None,
            move_model: self.move_model,
        };
        self.router.outcome(&view);
    }

    /// Applies an operator frame (manual actuation, dispensing) through the interlock.
    pub fn actuate(&mut self, frame: Frame) -> Result<CycleReport, EngineError> {
        let report = self.actuate_frame(frame)?;
        self.commit(report)
    }

    /// [`Self::actuate`] without the journal (the caller commits the cycle).
    fn actuate_frame(&mut self, frame: Frame) -> Result<CycleReport, EngineError> {
        let positions: Vec<Coord> = self.droplets.iter().map(|d| d.pos).collect();
        match self.interlock.check(&frame, &positions, &self.blocked) {
            Ok(checked) => self.apply_checked(checked, &Allowance::default()),
            Err(r) => Ok(self.refuse(r)),
        }
    }

    /// Energises a frame the interlock passed (with the exceptions `allow` it was checked
    /// under), observes, and updates the droplets, the health estimate and the statistics.
    fn apply_checked(&mut self, checked: CheckedFrame, allow: &Allowance) -> Result<CycleReport, EngineError> {
        if let Some(j) = &self.journal {
            j.ready()?;
        }
        if let Err(e) = self.board.apply(&checked) {
            let _ = self.board.all_off();
            return Err(e.into());
        }
        self.stats.cycles += 1;
        for &e in &checked.frame().electrodes {
            let i = self.grid.index(e);
            self.health.record_actuation(i);
            self.touched.push(i);
        }
        self.last_frame = checked.frame().clone();
        let seen = match self.sensor.observe() {
            Ok(s) => s,
            Err(e) => {
                let _ = self.board.all_off();
                return Err(e.into());
            }
        };
        let before: Vec<(DropletId, Coord)> = self.droplets.iter().map(|d| (d.id, d.pos)).collect();
        let matched = self.match_observation(&seen, checked.pulls());
        let mut report = CycleReport {
            frame: checked.frame().clone(),
            ..CycleReport::default()
        };
        self.classify(&matched, &before, allow, &mut report);
        self.score_moves(&matched.outcomes, &before, checked.pulls(), &mut report);
        Ok(report)
    }

    /// Per tracked droplet after a cycle: counts its task's cycles, records its move's outcome
    /// in the health estimate, and closes its task when it has arrived.
    fn score_moves(
        &mut self,
        outcomes: &[Option<bool>],
        before: &[(DropletId, Coord)],
        pulls: &[Option<Coord>],
        report: &mut CycleReport,
    ) {
        let mut log = Vec::new();
        for (k, outcome) in outcomes.iter().enumerate() {
            let d = &mut self.droplets[k];
            if d.dest.is_some() {
                d.task_cycles += 1;
            }
            let from = before.iter().find(|(id, _)| *id == d.id).map(|b| b.1);
            let pull = before
                .iter()
                .position(|(id, _)| *id == d.id)
                .and_then(|j| pulls.get(j).copied().flatten());
            if let (Some(success), Some(toward), Some(from)) = (*outcome, pull, from) {
                let i = match self.move_model {
                    MoveModel::Source => self.grid.index(from),
                    MoveModel::Target => self.grid.index(toward),
                };
                self.health.record_move(i, success);
                self.touched.push(i);
                report.moves.push(MoveOutcome {
                    id: d.id,
                    from,
                    toward,
                    moved: success,
                });
                self.stats.moves += 1;
                if !success {
                    self.stats.failed_moves += 1;
                    d.task_failed += 1;
                    log.push(Event::MoveFailed {
                        id: d.id,
                        at: from,
                        toward,
                    });
                }
            }
            if d.dest == Some(d.pos) {
                d.dest = None;
                report.arrived.push(d.id);
                log.push(Event::Arrived {
                    id: d.id,
                    cycles: d.task_cycles,
                    failed: d.task_failed,
                });
            }
        }
        for e in log {
            self.log(e);
        }
    }

    /// Dispenses a droplet from reservoir `index` onto its port (one cycle).
    pub fn dispense(&mut self, index: usize) -> Result<CycleReport, EngineError> {
        let report = self.dispense_frame(index)?;
        if self.open_loop && report.refused.is_none() {
            self.log(Event::Note(format!(
                "open loop: reservoir #{index} fired; no sensor sees the droplet, so none is tracked"
            )));
        }
        self.commit(report)
    }

    /// [`Self::dispense`] without the journal.
    fn dispense_frame(&mut self, index: usize) -> Result<CycleReport, EngineError> {
        let Some(port) = self.profile.port(index) else {
            return Ok(self.refuse(Refusal::NoReservoir(index)));
        };
        if !self.profile.dispenses(index) {
            return Ok(self.refuse(Refusal::Sink(index)));
        }
        if self.took_in.get(index).copied().unwrap_or(false) {
            return Ok(self.refuse(Refusal::TookIn(index)));
        }
        let heading = self
            .droplets
            .iter()
            .find(|d| d.dest.is_some_and(|g| g.chebyshev(port) <= 1));
        if let Some(d) = heading {
            let droplet = d.id;
            return Ok(self.refuse(Refusal::PortReserved { port, droplet }));
        }
        self.actuate_frame(Frame {
            electrodes: vec![port],
            reservoirs: vec![index],
        })
    }

    /// Counts and logs a refusal made before anything was energised.
    fn refuse(&mut self, r: Refusal) -> CycleReport {
        self.stats.refusals += 1;
        self.log(Event::Refused(r.clone()));
        CycleReport {
            refused: Some(r),
            ..CycleReport::default()
        }
    }

    /// After a cycle: counts how long each droplet in `waiting` has waited without a move,
    /// reports a stall every `stall_cycles`, and gives the task up when its destination is held
    /// by an idle droplet (at the first report), at three times `stall_cycles`, or, while the
    /// router's plan has it wait for others to pass, at [`PLANNED_WAIT_STALLS`] times.
    fn supervise(&mut self, waiting: &[DropletId]) {
        if waiting.is_empty() && self.droplets.iter().all(|d| d.waiting == 0) {
            return;
        }
        let planned = self.router.planned_waits().to_vec();
        let k = self.profile.routing.stall_cycles.max(1);
        let mut events = Vec::new();
        let positions: Vec<(DropletId, Coord, bool)> =
            self.droplets.iter().map(|d| (d.id, d.pos, d.dest.is_none())).collect();
        for d in &mut self.droplets {
            d.waiting = if waiting.contains(&d.id) { d.waiting + 1 } else { 0 };
            let Some(dest) = d.dest.filter(|_| d.waiting >= k && d.waiting % k == 0) else {
                continue;
            };
            let holder = positions
                .iter()
                .find(|(id, at, idle)| *id != d.id && *idle && at.chebyshev(dest) <= 1);
            let as_planned = planned.contains(&d.id);
            let reason = match holder {
                Some((by, at, _)) => StallReason::DestinationHeld { dest, by: *by, at: *at },
                None if as_planned => StallReason::WaitingAsPlanned { cycles: d.waiting },
                None => StallReason::NoSafeMove { cycles: d.waiting },
            };
            let limit = if as_planned { PLANNED_WAIT_STALLS } else { 3 };
            let give_up = holder.is_some() || d.waiting >= limit * k;
            if d.waiting < limit * k {
                events.push(Event::Stalled {
                    id: d.id,
                    at: d.pos,
                    cycles: d.waiting,
                    reason: reason.clone(),
                });
            }
            if give_up {
                d.dest = None;
                d.waiting = 0;
                events.push(Event::Abandoned { id: d.id, dest, reason });
            }
        }
        for e in events {
            self.log(e);
        }
    }

    /// De-energises everything now.
    pub fn all_off(&mut self) -> Result<(), EngineError> {
        self.last_frame = Frame::empty();
        self.board.all_off()?;
        Ok(())
    }
}

impl Drop for Engine {
    fn drop(&mut self) {
        // Safety: whatever ends the engine leaves the board de-energised.
        let _ = self.board.all_off();
    }
}
