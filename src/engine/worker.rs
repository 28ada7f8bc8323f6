//! The engine on its own thread: commands in over one channel, telemetry out over another, so
//! the console never blocks on the board. The worker's loop is a tokio `select!` over the
//! commands and the cycle timer (a tokio interval) on a runtime of its own thread, since a cycle
//! blocks on the board, the camera and the policy. It paces cycles, runs manual frames N times,
//! and leaves the board all-off whenever it stops.

use super::{Engine, Event, Stats};
use crate::chip::{Coord, DropletId, Frame, Rect};
use crate::route::{LearningStats, RouterKind};
use crate::sim::stream_seed;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;
use tokio::sync::mpsc::{UnboundedReceiver, UnboundedSender, unbounded_channel};
use tokio::time::{Instant, Interval, MissedTickBehavior, interval_at};

/// What the console asks of the engine.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Dispense a droplet from reservoir `0`.
    Dispense(usize),
    /// Route droplet `id` to an electrode.
    Route(DropletId, Coord),
    /// Give a free droplet (dispensing one if none) a random destination.
    RandomTask,
    /// Fire a manual frame `times` times at the cycle period.
    Fire(Frame, u32),
    /// Set an electrode's drive voltage (Vpp).
    SetVoltage(Coord, f64),
    /// Run cycles continuously.
    Run,
    /// Stop running cycles.
    Pause,
    /// Run one cycle now (also while paused).
    Step,
    /// Switch the router, with its model file (`None`: the shipped default).
    SetRouter(RouterKind, Option<std::path::PathBuf>),
    /// Turn the router's online learning on or off.
    SetLearning(bool),
    /// Set the cycle period, milliseconds.
    SetPeriod(u64),
    /// Start (or resume) the loaded driver (an assay run).
    DriveStart,
    /// Abort the loaded driver: all-off, every droplet reported where it is.
    DriveAbort,
    /// Panic key: stop everything, cancel tasks and repeats, de-energise the board.
    AllOff,
    /// Show the camera's last frame with the grid drawn over it, fitted into this box
    /// (width, height pixels), in every snapshot; `None` stops it.
    CameraView(Option<(u32, u32)>),
    /// Move the camera registration's corner `0` (0-3: top-left, clockwise) by (dx, dy) pixels.
    NudgeCorner(usize, f64, f64),
    /// Write the camera corners in use into the profile's `[camera]` section.
    SaveCorners,
    /// Stop the worker (the board is left all-off).
    Quit,
}

impl Command {
    /// ALL OFF and quit: the commands no queue may delay.
    pub fn is_stop(&self) -> bool {
        matches!(self, Command::AllOff | Command::Quit)
    }
}

/// Something that drives the engine's cycles itself (an assay run): once started, the worker's
/// cycles are its steps instead of plain routing steps.
pub trait Driver: Send {
    /// One cycle.
    fn step(&mut self, engine: &mut Engine) -> Result<(), super::EngineError>;
    /// Whether it has finished (every step done, or one failed).
    fn finished(&self) -> bool;
    /// Log lines written since the last call.
    fn take_log(&mut self) -> Vec<String>;
    /// Stops it now: the board all-off, its running work marked failed; returns what to log.
    fn abort(&mut self, engine: &mut Engine) -> Vec<String>;
    /// What the console shows of it.
    fn status(&self, engine: &Engine) -> DriverStatus;
}

/// Where a driver's step (an assay step) stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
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

impl std::fmt::Display for StepState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What the console shows of a driver: a title, one (state, label) line per step, a summary.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DriverStatus {
    /// E.g. "NuIP (protocols/nuip.toml)".
    pub title: String,
    /// Per step: its state and its label.
    pub lines: Vec<(StepState, String)>,
    /// One line: steps done, cycles, readings.
    pub summary: String,
    /// Droplet labels to show on the grid: (position, short reagent mix).
    pub labels: Vec<(Coord, String)>,
}

/// A droplet as the console sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DropletInfo {
    /// Id.
    pub id: DropletId,
    /// Position.
    pub pos: Coord,
    /// Destination, if routed.
    pub dest: Option<Coord>,
    /// Cycles on the current task.
    pub cycles: u64,
}

/// Everything the console draws, copied out of the engine after each change.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Chip name.
    pub chip: String,
    /// Board description.
    pub backend: String,
    /// The router.
    pub router: RouterKind,
    /// Rows and columns.
    pub size: (usize, usize),
    /// Missing electrodes, row-major.
    pub missing: Vec<bool>,
    /// Off-limits electrodes (modules and missing), row-major.
    pub blocked: Vec<bool>,
    /// Fixed and task modules.
    pub modules: Vec<(String, Rect)>,
    /// Reservoirs: id, reagent, port.
    pub reservoirs: Vec<(String, String, Coord)>,
    /// Droplets.
    pub droplets: Vec<DropletInfo>,
    /// Electrodes energised in the last cycle.
    pub energised: Vec<Coord>,
    /// Drive voltage per electrode, Vpp.
    pub voltages: Vec<f64>,
    /// Nominal drive voltage, Vpp.
    pub nominal_vpp: f64,
    /// Actuation counts.
    pub counts: Vec<u64>,
    /// Estimated health (posterior mean), row-major.
    pub health: Vec<f64>,
    /// The whole health estimate (the cursor chart carries it to other counts).
    pub estimate: crate::health::HealthEstimate,
    /// Moves observed from each electrode that failed, row-major.
    pub failed: Vec<u64>,
    /// True health (simulator only; empty otherwise).
    pub truth: Vec<f64>,
    /// Session statistics.
    pub stats: Stats,
    /// Whether cycles run continuously.
    pub running: bool,
    /// Cycle period, ms.
    pub period_ms: u64,
    /// Manual repeats still to fire.
    pub repeats_left: u32,
    /// Online learning, when the router learns (`rl-online`).
    pub learning: Option<LearningStats>,
    /// The loaded driver (an assay), if any.
    pub driver: Option<DriverStatus>,
    /// The camera's corners (and the thumbnail while the console asks for it); `None` without
    /// a camera.
    pub camera: Option<crate::board::CameraView>,
}

/// What the worker reports.
#[derive(Debug, Clone, PartialEq)]
pub enum Telemetry {
    /// The current state.
    Snapshot(Box<Snapshot>),
    /// The engine's events since the last report.
    Events(Vec<Event>),
    /// The worker's own lines: its answers to commands and a driver's log.
    Log(Vec<String>),
    /// The worker stopped; the board is all-off.
    Stopped,
}

/// The engine has stopped and takes no more commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the engine has stopped")]
pub struct Stopped;

/// The console's handle on a running worker. Dropping it stops the worker and waits for it,
/// so the board is all-off before the handle is gone (also when the console panics).
pub struct WorkerHandle {
    /// Commands to the engine.
    pub commands: UnboundedSender<Command>,
    /// Telemetry from the engine.
    pub telemetry: UnboundedReceiver<Telemetry>,
    join: Option<JoinHandle<()>>,
    stopped: Arc<AtomicBool>,
    /// Stops (ALL OFF, quit) sent so far: the worker skips every command queued before the
    /// latest one, so no backlog delays it.
    stops: Arc<AtomicU64>,
}

impl WorkerHandle {
    /// A flag the worker sets once it has stopped and the board is all-off; another task
    /// (the signal guard) can wait on it while this handle is busy elsewhere.
    pub fn stopped_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stopped)
    }

    /// Sends a command. ALL OFF and quit jump the queue: the worker drops every command sent
    /// before them that it has not started, and runs no cycle until they are done.
    pub fn send(&self, c: Command) -> Result<(), Stopped> {
        self.sender().send(c)
    }

    /// A sender of commands for another task (the signal guard), with the same stop rule.
    pub fn sender(&self) -> CommandSender {
        CommandSender {
            commands: self.commands.clone(),
            stops: Arc::clone(&self.stops),
        }
    }

    /// The next telemetry within `timeout`, for callers outside an async runtime.
    pub fn recv_timeout(&mut self, timeout: Duration) -> Option<Telemetry> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            match self.telemetry.try_recv() {
                Ok(t) => return Some(t),
                Err(tokio::sync::mpsc::error::TryRecvError::Disconnected) => return None,
                Err(tokio::sync::mpsc::error::TryRecvError::Empty) => {}
            }
            if std::time::Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Stops the worker and waits for it.
    pub fn shutdown(&mut self) {
        let _ = self.send(Command::Quit);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

/// A clonable sender of commands to a worker (see [`WorkerHandle::send`]).
#[derive(Clone)]
pub struct CommandSender {
    commands: UnboundedSender<Command>,
    stops: Arc<AtomicU64>,
}

impl CommandSender {
    /// Sends a command; ALL OFF and quit jump the queue.
    pub fn send(&self, c: Command) -> Result<(), Stopped> {
        if c.is_stop() {
            self.stops.fetch_add(1, Ordering::SeqCst);
        }
        self.commands.send(c).map_err(|_| Stopped)
    }
}

impl Drop for WorkerHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Starts the engine on a worker thread with the given cycle period.
pub fn spawn(engine: Engine, period_ms: u64) -> WorkerHandle {
    spawn_with(engine, period_ms, None)
}

/// [`spawn`] with a driver loaded (started by [`Command::DriveStart`]).
pub fn spawn_with(engine: Engine, period_ms: u64, driver: Option<Box<dyn Driver>>) -> WorkerHandle {
    let (ctx, crx) = unbounded_channel();
    let (ttx, trx) = unbounded_channel();
    let stopped = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stopped);
    let stops = Arc::new(AtomicU64::new(0));
    let stops_asked = Arc::clone(&stops);
    let join = std::thread::Builder::new()
        .name("dmfb-engine".into())
        .spawn(move || {
            let mut worker = Worker::new(engine, period_ms, ttx);
            worker.driver = driver;
            worker.stops_asked = stops_asked;
            match tokio::runtime::Builder::new_current_thread().enable_time().build() {
                Ok(rt) => rt.block_on(worker.run(crx)),
                Err(e) => worker.stop(Some(format!("cannot start the engine's timer: {e}"))),
            }
            flag.store(true, Ordering::SeqCst);
        })
        .ok();
    WorkerHandle {
        commands: ctx,
        telemetry: trx,
        join,
        stopped,
        stops,
    }
}

struct Worker {
    engine: Engine,
    out: UnboundedSender<Telemetry>,
    period: Duration,
    running: bool,
    manual: Option<(Frame, u32)>,
    rng: Pcg64Mcg,
    driver: Option<Box<dyn Driver>>,
    driving: bool,
    /// The box the console wants the camera thumbnail in, while it shows the camera.
    camera_box: Option<(u32, u32)>,
    /// Stops the console has sent, and those this worker has reached in its queue.
    stops_asked: Arc<AtomicU64>,
    stops_done: u64,
}

/// A cycle timer of `period` whose first tick is one period from now.
fn cycle_timer(period: Duration) -> Interval {
    let mut t = interval_at(Instant::now() + period, period);
    t.set_missed_tick_behavior(MissedTickBehavior::Delay);
    t
}

impl Worker {
    fn new(engine: Engine, period_ms: u64, out: UnboundedSender<Telemetry>) -> Self {
        let seed = stream_seed(engine.profile().simulator.seed, 11);
        Self {
            engine,
            out,
            period: Duration::from_millis(period_ms.max(1)),
            running: true,
            manual: None,
            rng: Pcg64Mcg::seed_from_u64(seed),
            driver: None,
            driving: false,
            camera_box: None,
            stops_asked: Arc::new(AtomicU64::new(0)),
            stops_done: 0,
        }
    }

    /// Whether a stop is queued that this worker has not reached yet.
    fn stop_pending(&self) -> bool {
        self.stops_asked.load(Ordering::SeqCst) > self.stops_done
    }

    async fn run(mut self, mut commands: UnboundedReceiver<Command>) {
        self.publish();
        let mut timer = cycle_timer(self.period);
        loop {
            tokio::select! {
                c = commands.recv() => match c {
                    None | Some(Command::Quit) => break,
                    // Queued before a stop: dropped unseen, so the stop is not kept waiting.
                    Some(c) if !c.is_stop() && self.stop_pending() => {}
                    Some(c) => {
                        self.stops_done += u64::from(c.is_stop());
                        let (period, fired) = (self.period, matches!(c, Command::Fire(..)));
                        self.handle(c);
                        self.publish();
                        if self.period != period || fired {
                            timer = cycle_timer(self.period);
                        }
                    }
                },
                _ = timer.tick() => {
                    if self.running && self.cycle_due() && !self.stop_pending() {
                        self.cycle();
                        self.publish();
                    }
                }
            }
        }
        self.stop(None);
    }

    /// Leaves the board all-off and says so.
    fn stop(mut self, why: Option<String>) {
        if let Some(why) = why {
            self.log(why);
        }
        let _ = self.engine.all_off();
        drop(self.engine);
        let _ = self.out.send(Telemetry::Stopped);
    }

    fn cycle_due(&self) -> bool {
        self.manual.is_some() || self.engine.busy() || self.driving
    }

    fn log(&self, line: String) {
        let _ = self.out.send(Telemetry::Log(vec![line]));
    }

    /// One cycle: a pending manual repeat first, else a routing step.
    fn cycle(&mut self) {
        let result = if let Some((frame, left)) = self.manual.take() {
            if left > 1 {
                self.manual = Some((frame.clone(), left - 1));
            }
            self.engine.actuate(frame)
        } else if let Some(d) = self.driver.as_mut().filter(|_| self.driving) {
            let r = d.step(&mut self.engine).map(|_| Default::default());
            let lines = d.take_log();
            if d.finished() {
                self.driving = false;
                let _ = self.engine.all_off();
            }
            let _ = self.out.send(Telemetry::Log(lines));
            r
        } else {
            self.engine.step()
        };
        if let Err(e) = result {
            self.running = false;
            self.manual = None;
            let _ = self.engine.all_off();
            self.log(format!("paused, board all-off: {e}"));
        } else if let Ok(r) = &result
            && r.refused.is_some()
        {
            // A refused manual frame is not repeated.
            self.manual = None;
        }
    }

    fn handle(&mut self, c: Command) {
        match c {
            Command::Dispense(i) => {
                if let Err(e) = self.engine.dispense(i) {
                    self.log(format!("dispense failed: {e}"));
                }
            }
            Command::Route(id, dest) => match self.engine.route(id, dest) {
                Ok(()) => self.log(format!(
                    "routing droplet #{id} to {dest} with {}",
                    self.engine.router_kind()
                )),
                Err(e) => self.log(format!("route refused: {e}")),
            },
            Command::RandomTask => self.random_task(),
            Command::Fire(frame, times) => {
                if times == 0 {
                    self.log("fire refused: repeat count must be at least 1".into());
                } else if frame.is_empty() {
                    self.log("fire refused: the manual frame is empty (select electrodes with 'a')".into());
                } else {
                    self.log(format!("firing {} electrodes x{times}", frame.electrodes.len()));
                    self.manual = Some((frame, times));
                    self.cycle();
                }
            }
            Command::SetVoltage(c, v) => match self.engine.set_voltage(c, v) {
                Ok(()) => self.log(format!("electrode {c} drive set to {v} Vpp")),
                Err(e) => self.log(format!("voltage refused: {e}")),
            },
            Command::Run => self.running = true,
            Command::Pause => self.running = false,
            Command::Step => self.cycle(),
            Command::SetRouter(kind, model) => {
                let (rows, cols) = (self.engine.grid().rows(), self.engine.grid().cols());
                match kind
                    .build(model.as_deref(), rows, cols, false)
                    .and_then(|r| self.engine.set_router(r))
                {
                    Ok(()) => self.log(format!("router: {kind}")),
                    Err(e) => self.log(format!("router not switched: {e}")),
                }
            }
            Command::SetLearning(on) => match self.engine.set_learning(on) {
                Ok(()) => self.log(format!("online learning {}", if on { "on" } else { "paused" })),
                Err(e) => self.log(format!("online learning refused: {e}")),
            },
            Command::SetPeriod(ms) => self.period = Duration::from_millis(ms.clamp(10, 60_000)),
            Command::DriveStart => self.drive_start(),
            Command::DriveAbort => self.drive_abort(),
            Command::AllOff => {
                self.drive_abort();
                self.running = false;
                self.manual = None;
                let ids: Vec<DropletId> = self.engine.droplets().iter().map(|d| d.id).collect();
                for id in ids {
                    self.engine.cancel(id);
                }
                match self.engine.all_off() {
                    Ok(()) => self.log("ALL OFF: board de-energised, tasks cancelled, paused".into()),
                    Err(e) => self.log(format!("ALL OFF failed: {e}")),
                }
            }
            Command::CameraView(fit) => self.camera_box = fit,
            Command::NudgeCorner(i, dx, dy) => match self.engine.nudge_corner(i, dx, dy) {
                Ok(c) => self.log(format!(
                    "camera corner {} moved to ({:.1}, {:.1})",
                    i + 1,
                    c[i.min(3)][0],
                    c[i.min(3)][1]
                )),
                Err(e) => self.log(e.to_string()),
            },
            Command::SaveCorners => self.save_corners(),
            Command::Quit => {}
        }
    }

    /// Writes the corners in use into the profile file the engine was started with.
    fn save_corners(&mut self) {
        let Some(view) = self.engine.camera_view(None) else {
            return self.log(format!("corners not saved: {}", crate::board::SensorError::NoCamera));
        };
        let path = self.engine.profile().source.clone();
        if path == std::path::Path::new(crate::profile::DEFAULT_PROFILE_NAME) {
            return self.log("corners not saved: the embedded profile has no file (start with --profile FILE)".into());
        }
        match crate::profile::write_camera_corners(&path, view.corners, view.resolution) {
            Ok(_) => self.log(format!("camera corners written to {}", path.display())),
            Err(e) => self.log(format!("corners not saved: {e}")),
        }
    }

    fn drive_start(&mut self) {
        match &self.driver {
            None => self.log("no assay loaded (start the console with --protocol P)".into()),
            Some(d) if d.finished() => self.log("the assay has finished".into()),
            Some(_) => {
                self.driving = true;
                self.running = true;
                self.log("assay running".into());
            }
        }
    }

    fn drive_abort(&mut self) {
        let Some(d) = self.driver.as_mut().filter(|d| !d.finished()) else {
            return;
        };
        self.driving = false;
        let lines = d.abort(&mut self.engine);
        let _ = self.out.send(Telemetry::Log(lines));
    }

    /// `t`: a random task for an idle droplet, dispensing one first when none is idle, so one
    /// key both dispenses and routes.
    fn random_task(&mut self) {
        let Some(id) = self.idle_droplet().or_else(|| self.dispense_for_task()) else {
            return;
        };
        match random_destination(&self.engine, id, &mut self.rng) {
            Some(dest) => self.handle(Command::Route(id, dest)),
            None => self.log("random task: no free destination".into()),
        }
    }

    /// The first droplet with no destination.
    fn idle_droplet(&self) -> Option<DropletId> {
        self.engine.droplets().iter().find(|d| d.dest.is_none()).map(|d| d.id)
    }

    /// Dispenses from a random source reservoir for a random task; the new droplet, or `None`
    /// (logged) when there is no source or the dispense was refused or failed.
    fn dispense_for_task(&mut self) -> Option<DropletId> {
        let p = self.engine.profile();
        let sources: Vec<usize> = (0..p.reservoirs.len()).filter(|&i| p.dispenses(i)).collect();
        if sources.is_empty() {
            self.log("random task: no free droplet and no reservoir to dispense from".into());
            return None;
        }
        let r = sources[self.rng.random_range(0..sources.len())];
        self.log(format!(
            "random task: dispensing from {}",
            self.engine.profile().reservoirs[r].id
        ));
        if let Err(e) = self.engine.dispense(r) {
            self.log(format!("dispense failed: {e}"));
            return None;
        }
        self.idle_droplet()
    }

    fn publish(&mut self) {
        let events = self.engine.take_events();
        if !events.is_empty() {
            let _ = self.out.send(Telemetry::Events(events));
        }
        let mut snap = snapshot(
            &mut self.engine,
            self.running,
            self.period,
            self.manual.as_ref().map_or(0, |m| m.1),
        );
        snap.driver = self.driver.as_ref().map(|d| d.status(&self.engine));
        snap.camera = self.engine.camera_view(self.camera_box);
        let _ = self.out.send(Telemetry::Snapshot(Box::new(snap)));
    }
}

/// A destination for droplet `id`'s random task: a free electrode it can reach, not where it
/// stands, more than two electrodes from every other droplet and more than one from every other
/// droplet's destination (so the tasks can all be done).
pub fn random_destination(engine: &Engine, id: DropletId, rng: &mut impl Rng) -> Option<Coord> {
    let grid = engine.grid();
    let blocked = engine.blocked();
    let me = engine.droplets().iter().find(|d| d.id == id)?;
    let reach = crate::chip::paths::bfs_distances(grid, blocked, me.pos);
    let others: Vec<_> = engine.droplets().iter().filter(|d| d.id != id).collect();
    let targets: Vec<Coord> = grid
        .coords()
        .filter(|c| grid.is_electrode(*c) && !blocked[grid.index(*c)] && *c != me.pos)
        .filter(|c| reach[grid.index(*c)] != crate::chip::paths::UNREACHABLE)
        .filter(|c| {
            others
                .iter()
                .all(|d| d.pos.chebyshev(*c) > 2 && d.dest.is_none_or(|g| g.chebyshev(*c) > 1))
        })
        .collect();
    (!targets.is_empty()).then(|| targets[rng.random_range(0..targets.len())])
}

/// Copies what the console draws out of the engine.
pub fn snapshot(engine: &mut Engine, running: bool, period: Duration, repeats_left: u32) -> Snapshot {
    let p = engine.profile().clone();
    let grid = engine.grid().clone();
    let mut modules: Vec<(String, Rect)> = p.modules.iter().map(|m| m.name.clone()).zip(p.module_rects()).collect();
    modules.extend(engine.task_modules().iter().map(|m| ("task module".to_string(), *m)));
    let truth = engine.truth().to_vec();
    Snapshot {
        chip: p.name.clone(),
        backend: engine.board_name(),
        router: engine.router_kind(),
        size: (grid.rows(), grid.cols()),
        missing: grid.missing_mask().to_vec(),
        blocked: engine.blocked().to_vec(),
        modules,
        reservoirs: p
            .reservoirs
            .iter()
            .enumerate()
            .filter_map(|(i, r)| p.port(i).map(|c| (r.id.clone(), r.reagent.clone(), c)))
            .collect(),
        droplets: engine
            .droplets()
            .iter()
            .map(|d| DropletInfo {
                id: d.id,
                pos: d.pos,
                dest: d.dest,
                cycles: d.task_cycles,
            })
            .collect(),
        energised: engine.last_frame().electrodes.clone(),
        voltages: engine.voltages().to_vec(),
        nominal_vpp: p.drive.vpp,
        counts: engine.health().counts().to_vec(),
        health: (0..grid.len()).map(|i| engine.health().mean(i)).collect(),
        estimate: engine.health().clone(),
        failed: (0..grid.len()).map(|i| engine.health().observations(i).1).collect(),
        truth,
        stats: engine.stats().clone(),
        running,
        period_ms: period.as_millis() as u64,
        repeats_left,
        learning: engine.learning(),
        driver: None,
        camera: None,
    }
}
