//! The engine on its own thread: commands in over one channel, telemetry out over another, so
//! the console never blocks on the board. The worker's loop is a tokio `select!` over the
//! commands and the cycle timer (a tokio interval) on a runtime of its own thread, since a cycle
//! blocks on the board, the camera and the policy. It paces cycles, runs manual frames N times,
//! and leaves the board all-off whenever it stops.

use super::Engine;
use super::bench_state::{BenchState, Happening};
use super::driver::{Driver, StepState};
use super::telemetry::{Live, Publisher, Telemetry};
use crate::chip::{Coord, DropletId, Frame};
use crate::route::RouterKind;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;
use tokio::sync::mpsc::{UnboundedReceiver, UnboundedSender, unbounded_channel};
use tokio::time::{Instant, Interval, MissedTickBehavior, interval_at};

/// What a [`Job`] does: its work on the engine, returning what to tell the console.
type JobWork = Box<dyn FnOnce(&mut Engine) -> Vec<Telemetry> + Send>;

/// A console's own work on the engine, run on the engine's thread between cycles.
pub struct Job {
    label: &'static str,
    run: JobWork,
    work: bool,
}

impl Job {
    /// Work named `label` (what tests and logs know it by).
    pub fn new(label: &'static str, run: impl FnOnce(&mut Engine) -> Vec<Telemetry> + Send + 'static) -> Self {
        Self {
            label,
            run: Box::new(run),
            work: false,
        }
    }

    /// Marks it as work the operator asked the bench to do (a random task): it ends a latched
    /// ALL OFF or assay end in the header's state.
    pub fn asking_work(mut self) -> Self {
        self.work = true;
        self
    }

    /// Its name.
    pub fn label(&self) -> &'static str {
        self.label
    }

    /// Does it on `engine`.
    pub fn run(self, engine: &mut Engine) -> Vec<Telemetry> {
        (self.run)(engine)
    }
}

impl std::fmt::Debug for Job {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Job({})", self.label)
    }
}

/// Jobs are told apart by their names.
impl PartialEq for Job {
    fn eq(&self, other: &Self) -> bool {
        self.label == other.label
    }
}

/// What the console asks of the engine.
#[derive(Debug, PartialEq)]
pub enum Command {
    /// Dispense a droplet from reservoir `0`.
    Dispense(usize),
    /// Route droplet `id` to an electrode.
    Route(DropletId, Coord),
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
    /// Work of the console's own run on the engine's thread between cycles (a random task,
    /// the camera's picture and corners); what it returns is sent as telemetry.
    Job(Job),
    /// Stop the worker (the board is left all-off).
    Quit,
}

impl Command {
    /// ALL OFF and quit: the commands no queue may delay.
    pub fn is_stop(&self) -> bool {
        matches!(self, Command::AllOff | Command::Quit)
    }

    /// Whether it asks the bench for work (which leaves an ALL OFF or an assay's end).
    pub fn asks_work(&self) -> bool {
        match self {
            Command::Dispense(_)
            | Command::Route(..)
            | Command::Fire(..)
            | Command::Run
            | Command::Step
            | Command::DriveStart => true,
            Command::Job(job) => job.work,
            _ => false,
        }
    }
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
    driver: Option<Box<dyn Driver>>,
    driving: bool,
    /// Stops the console has sent, and those this worker has reached in its queue.
    stops_asked: Arc<AtomicU64>,
    stops_done: u64,
    /// What the console has been told.
    publisher: Publisher,
    /// What the header says.
    state: BenchState,
}

/// A cycle timer of `period` whose first tick is one period from now.
fn cycle_timer(period: Duration) -> Interval {
    let mut t = interval_at(Instant::now() + period, period);
    t.set_missed_tick_behavior(MissedTickBehavior::Delay);
    t
}

impl Worker {
    fn new(engine: Engine, period_ms: u64, out: UnboundedSender<Telemetry>) -> Self {
        Self {
            engine,
            out,
            period: Duration::from_millis(period_ms.max(1)),
            running: true,
            manual: None,
            driver: None,
            driving: false,
            stops_asked: Arc::new(AtomicU64::new(0)),
            stops_done: 0,
            publisher: Publisher::new(),
            state: BenchState::default(),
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
                let failed = d
                    .status(&self.engine)
                    .lines
                    .iter()
                    .any(|(st, _)| *st == StepState::Failed);
                self.happen(Happening::AssayEnded { failed });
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
            self.happen(Happening::AllOff);
            self.log(format!("paused, board all-off: {e}"));
        } else if let Ok(r) = &result
            && r.refused.is_some()
        {
            // A refused manual frame is not repeated.
            self.manual = None;
        }
    }

    fn handle(&mut self, c: Command) {
        if c.asks_work() {
            self.happen(Happening::Asked);
        }
        match c {
            Command::Dispense(i) => {
                if let Err(e) = self.engine.dispense(i) {
                    self.log(format!("dispense failed: {e}"));
                }
            }
            Command::Route(id, dest) => self.route(id, dest),
            Command::Job(job) => {
                for t in job.run(&mut self.engine) {
                    let _ = self.out.send(t);
                }
            }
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
                self.happen(Happening::AllOff);
                match self.engine.all_off() {
                    Ok(()) => self.log("ALL OFF: board de-energised, tasks cancelled, paused".into()),
                    Err(e) => self.log(format!("ALL OFF failed: {e}")),
                }
            }
            Command::Quit => {}
        }
    }

    /// Routes droplet `id` to `dest`, warning when another droplet is on or beside it.
    fn route(&mut self, id: DropletId, dest: Coord) {
        let taken = self.engine.destination_taken(id, dest);
        match self.engine.route(id, dest) {
            Ok(()) => self.log(format!(
                "routing droplet #{id} to {dest} with {}",
                self.engine.router_kind()
            )),
            Err(e) => return self.log(format!("route refused: {e}")),
        }
        if let Some((other, at)) = taken {
            let k = self.engine.profile().routing.stall_cycles;
            self.log(format!(
                "warning: droplet #{other} at {at} is on or beside {dest}; unless it moves, #{id} stalls \
                 and its task is given up after {k} cycles (routing.stall_cycles)"
            ));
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
        self.happen(Happening::AssayAborted);
    }

    /// Moves the header's state on.
    fn happen(&mut self, h: Happening) {
        self.state = self.state.next(h);
    }

    fn publish(&mut self) {
        self.happen(Happening::Settled {
            running: self.running,
            busy: self.cycle_due(),
            driving: self.driving,
        });
        let events = self.engine.take_events();
        if !events.is_empty() {
            let _ = self.out.send(Telemetry::Events(events));
        }
        let live = Live {
            running: self.running,
            period: self.period,
            repeats_left: self.manual.as_ref().map_or(0, |m| m.1),
            driver: self.driver.as_ref().map(|d| d.status(&self.engine)),
            camera: self.engine.camera_view(None),
            state: self.state,
        };
        let telemetry = self.publisher.next(&mut self.engine, live);
        let _ = self.out.send(telemetry);
    }
}
