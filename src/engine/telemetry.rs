//! What the console is told of the engine: the whole [`Snapshot`] once, then after each change
//! a [`SnapshotUpdate`] of what changed (the droplets, the statistics' fixed window, and only
//! the electrodes whose count, estimate, voltage or true health moved), so a cycle's telemetry
//! costs the same however long the run.

use super::bench_state::BenchState;
use super::driver::DriverStatus;
use super::{Engine, Event, Stats};
use crate::chip::{Coord, DropletId, Rect};
use crate::health::ElectrodeState;
use crate::profile::ModuleKind;
use crate::route::{LearningStats, RouterKind};
use std::time::Duration;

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

/// A module as the console draws it.
#[derive(Debug, Clone, PartialEq)]
pub struct ModuleView {
    /// Its name in the profile ("task module" for a task's).
    pub name: String,
    /// Its kind; `None` for a random task's module (routing avoids it).
    pub kind: Option<ModuleKind>,
    /// Where it is.
    pub rect: Rect,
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
    pub modules: Vec<ModuleView>,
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
    /// What the header says the bench is doing.
    pub state: BenchState,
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

/// What changed since the last report: the small parts whole, the electrodes that changed.
#[derive(Debug, Clone, PartialEq)]
pub struct SnapshotUpdate {
    /// The router.
    pub router: RouterKind,
    /// Off-limits electrodes, when they changed (a task's modules).
    pub blocked: Option<Vec<bool>>,
    /// Fixed and task modules, when they changed.
    pub modules: Option<Vec<ModuleView>>,
    /// Droplets.
    pub droplets: Vec<DropletInfo>,
    /// Electrodes energised in the last cycle.
    pub energised: Vec<Coord>,
    /// The electrodes whose count, estimate, voltage or true health changed.
    pub electrodes: Vec<ElectrodeUpdate>,
    /// The true health of every electrode, when the sensor started or stopped giving it.
    pub truth: Option<Vec<f64>>,
    /// Session statistics.
    pub stats: Stats,
    /// Whether cycles run continuously.
    pub running: bool,
    /// What the header says the bench is doing.
    pub state: BenchState,
    /// Cycle period, ms.
    pub period_ms: u64,
    /// Manual repeats still to fire.
    pub repeats_left: u32,
    /// Online learning, when the router learns.
    pub learning: Option<LearningStats>,
    /// The loaded driver, if any.
    pub driver: Option<DriverStatus>,
    /// The camera's corners (and thumbnail), without a camera `None`.
    pub camera: Option<crate::board::CameraView>,
}

/// One electrode's new state.
#[derive(Debug, Clone, PartialEq)]
pub struct ElectrodeUpdate {
    /// Row-major index.
    pub index: usize,
    /// What the estimate knows of it.
    pub state: ElectrodeState,
    /// Its drive voltage, Vpp.
    pub vpp: f64,
    /// Its true health (simulator only).
    pub truth: Option<f64>,
}

impl Snapshot {
    /// Applies what changed.
    pub fn apply(&mut self, u: SnapshotUpdate) {
        if let Some(b) = u.blocked {
            self.blocked = b;
        }
        if let Some(m) = u.modules {
            self.modules = m;
        }
        if let Some(t) = u.truth {
            self.truth = t;
        }
        for e in u.electrodes {
            self.apply_electrode(e);
        }
        self.router = u.router;
        self.droplets = u.droplets;
        self.energised = u.energised;
        self.stats = u.stats;
        self.running = u.running;
        self.state = u.state;
        self.period_ms = u.period_ms;
        self.repeats_left = u.repeats_left;
        self.learning = u.learning;
        self.driver = u.driver;
        self.camera = u.camera;
    }

    fn apply_electrode(&mut self, e: ElectrodeUpdate) {
        let i = e.index;
        if i >= self.counts.len() || self.estimate.restore(i, &e.state).is_err() {
            return;
        }
        self.counts[i] = e.state.count;
        self.failed[i] = e.state.failed;
        self.health[i] = self.estimate.mean(i);
        self.voltages[i] = e.vpp;
        if let (Some(t), Some(slot)) = (e.truth, self.truth.get_mut(i)) {
            *slot = t;
        }
    }
}

/// What the worker reports.
#[derive(Debug, Clone, PartialEq)]
pub enum Telemetry {
    /// The whole state (the first report).
    Snapshot(Box<Snapshot>),
    /// What changed since the last report.
    Update(Box<SnapshotUpdate>),
    /// The engine's events since the last report.
    Events(Vec<Event>),
    /// The worker's own lines: its answers to commands and a driver's log.
    Log(Vec<String>),
    /// The camera's picture the console asked for (`None` without a camera).
    Camera(Option<Box<crate::board::CameraView>>),
    /// The worker stopped; the board is all-off.
    Stopped,
}

/// The worker's own state the console is shown beside the engine's.
#[derive(Debug, Clone, Default)]
pub struct Live {
    /// Whether cycles run continuously.
    pub running: bool,
    /// What the header says.
    pub state: BenchState,
    /// Cycle period.
    pub period: Duration,
    /// Manual repeats still to fire.
    pub repeats_left: u32,
    /// The loaded driver's status.
    pub driver: Option<DriverStatus>,
    /// The camera's view.
    pub camera: Option<crate::board::CameraView>,
}

/// Turns the engine's state into telemetry: the whole snapshot first, then updates of what
/// changed since the last one it made.
#[derive(Debug, Default)]
pub struct Publisher {
    sent: Option<Sent>,
}

/// What the last report said of every electrode.
#[derive(Debug)]
struct Sent {
    counts: Vec<u64>,
    observed: Vec<u64>,
    voltages: Vec<f64>,
    truth: Vec<f64>,
    blocked: Vec<bool>,
    task_modules: Vec<Rect>,
}

impl Publisher {
    /// A publisher that has sent nothing yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The telemetry for the engine now.
    pub fn next(&mut self, engine: &mut Engine, live: Live) -> Telemetry {
        let Some(sent) = self.sent.as_mut() else {
            let mut snap = snapshot(engine, live.running, live.period, live.repeats_left);
            snap.driver = live.driver;
            snap.camera = live.camera;
            snap.state = live.state;
            self.sent = Some(Sent::of(engine, &snap));
            return Telemetry::Snapshot(Box::new(snap));
        };
        Telemetry::Update(Box::new(sent.update(engine, live)))
    }
}

impl Sent {
    fn of(engine: &Engine, snap: &Snapshot) -> Self {
        let health = engine.health();
        Self {
            counts: snap.counts.clone(),
            observed: (0..health.len()).map(|i| health.observations(i).0).collect(),
            voltages: snap.voltages.clone(),
            truth: snap.truth.clone(),
            blocked: snap.blocked.clone(),
            task_modules: engine.task_modules().to_vec(),
        }
    }

    /// What changed since the last report, remembered as sent.
    fn update(&mut self, engine: &mut Engine, live: Live) -> SnapshotUpdate {
        let truth_now = engine.truth().to_vec();
        let truth_all = (truth_now.len() != self.truth.len()).then(|| truth_now.clone());
        self.truth.resize(truth_now.len(), 0.0);
        let electrodes = self.changed_electrodes(engine, &truth_now);
        let blocked = (engine.blocked() != self.blocked.as_slice()).then(|| engine.blocked().to_vec());
        if let Some(b) = &blocked {
            self.blocked.clone_from(b);
        }
        let modules = (engine.task_modules() != self.task_modules.as_slice()).then(|| {
            self.task_modules = engine.task_modules().to_vec();
            modules(engine)
        });
        SnapshotUpdate {
            router: engine.router_kind(),
            blocked,
            modules,
            droplets: droplets(engine),
            energised: engine.last_frame().electrodes.clone(),
            electrodes,
            truth: truth_all,
            stats: engine.stats().clone(),
            running: live.running,
            state: live.state,
            period_ms: live.period.as_millis() as u64,
            repeats_left: live.repeats_left,
            learning: engine.learning(),
            driver: live.driver,
            camera: live.camera,
        }
    }

    /// The electrodes whose count, observations, voltage or true health differ from the last
    /// report, remembered as sent.
    fn changed_electrodes(&mut self, engine: &Engine, truth: &[f64]) -> Vec<ElectrodeUpdate> {
        let health = engine.health();
        let mut out = Vec::new();
        for i in 0..health.len().min(self.counts.len()) {
            let (count, observed, vpp) = (health.count(i), health.observations(i).0, engine.voltages()[i]);
            let t = truth.get(i).copied();
            let truth_moved = t.is_some_and(|t| t.to_bits() != self.truth[i].to_bits());
            if count == self.counts[i]
                && observed == self.observed[i]
                && vpp.to_bits() == self.voltages[i].to_bits()
                && !truth_moved
            {
                continue;
            }
            (self.counts[i], self.observed[i], self.voltages[i]) = (count, observed, vpp);
            if let Some(t) = t {
                self.truth[i] = t;
            }
            out.push(ElectrodeUpdate {
                index: i,
                state: health.state(i),
                vpp,
                truth: t,
            });
        }
        out
    }
}

impl ModuleView {
    /// The profile's fixed modules.
    pub fn of_profile(p: &crate::profile::Profile) -> Vec<ModuleView> {
        p.modules
            .iter()
            .zip(p.module_rects())
            .map(|(m, rect)| ModuleView {
                name: m.name.clone(),
                kind: Some(m.kind),
                rect,
            })
            .collect()
    }
}

/// The fixed and the task's modules, named.
fn modules(engine: &Engine) -> Vec<ModuleView> {
    let fixed = ModuleView::of_profile(engine.profile()).into_iter();
    let task = engine.task_modules().iter().map(|rect| ModuleView {
        name: "task module".into(),
        kind: None,
        rect: *rect,
    });
    fixed.chain(task).collect()
}

/// The droplets as the console sees them.
fn droplets(engine: &Engine) -> Vec<DropletInfo> {
    engine
        .droplets()
        .iter()
        .map(|d| DropletInfo {
            id: d.id,
            pos: d.pos,
            dest: d.dest,
            cycles: d.task_cycles,
        })
        .collect()
}

/// Copies everything the console draws out of the engine (the camera's corners without a
/// picture; the worker adds its driver's status).
pub fn snapshot(engine: &mut Engine, running: bool, period: Duration, repeats_left: u32) -> Snapshot {
    let truth = engine.truth().to_vec();
    let camera = engine.camera_view(None);
    let (p, grid) = (engine.profile(), engine.grid());
    Snapshot {
        chip: p.name.clone(),
        backend: engine.board_name(),
        router: engine.router_kind(),
        size: (grid.rows(), grid.cols()),
        missing: grid.missing_mask().to_vec(),
        blocked: engine.blocked().to_vec(),
        modules: modules(engine),
        reservoirs: p
            .reservoirs
            .iter()
            .enumerate()
            .filter_map(|(i, r)| p.port(i).map(|c| (r.id.clone(), r.reagent.clone(), c)))
            .collect(),
        droplets: droplets(engine),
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
        state: if running { BenchState::Idle } else { BenchState::Paused },
        period_ms: period.as_millis() as u64,
        repeats_left,
        learning: engine.learning(),
        driver: None,
        camera,
    }
}
