//! The operator console: a ratatui TUI over the engine worker, driven by one tokio `select!`
//! loop over one event enum (keys, resizes, telemetry, render ticks, signals). The terminal is
//! restored and the board left all-off on every way out: quit, error, panic, and
//! SIGINT/SIGTERM/SIGHUP.

pub mod app;
mod camera;
mod charts;
pub mod draw;
pub mod grid;
pub mod input;
pub mod layout;
pub mod replay;
pub mod session;
mod side;
mod signals;

use crate::engine::backend::{self, BackendError, BackendKind, BackendSpec};
use crate::engine::telemetry::Telemetry;
use crate::engine::worker::{self, WorkerHandle};
use crate::profile::{Profile, ProfileError};
use crate::route::{RouteError, RouterKind};
use app::App;
use input::{Input, InputQueue};
use ratatui::crossterm::event::{Event, KeyEvent, KeyEventKind};
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Smallest time between two redraws (~20 Hz).
pub const FRAME_INTERVAL: Duration = Duration::from_millis(50);

/// Render ticks between requests for the camera's picture while the camera screen is up (5 a
/// second).
const PICTURE_EVERY: u64 = 4;

pub use signals::SIGNAL_GRACE;

/// Options of `dmfb tui`.
#[derive(Debug, Clone)]
pub struct ConsoleOptions<'a> {
    /// Profile path; `None` = the embedded default.
    pub profile: Option<&'a Path>,
    /// The board (the simulator or the bench's relay board) and what sees the droplets.
    pub backend: BackendSpec,
    /// The router.
    pub router: RouterKind,
    /// Policy model for the learned routers.
    pub model: Option<&'a Path>,
    /// Cycle period override, ms.
    pub period_ms: Option<u64>,
    /// A protocol checked against the profile, loaded for `A` to run.
    pub plan: Option<crate::assay::Plan>,
    /// The bench store to keep the chip's wear and the run in; none for `--no-store`.
    pub store: Option<crate::store::StoreChoice>,
    /// Lines for the log when the console opens (warnings about the model).
    pub notes: Vec<String>,
}

/// Why the console stopped other than by the operator quitting.
#[derive(Debug, thiserror::Error)]
pub enum ConsoleError {
    /// The profile is bad.
    #[error(transparent)]
    Profile(#[from] ProfileError),
    /// The router could not be built.
    #[error(transparent)]
    Route(#[from] RouteError),
    /// The backend could not be opened.
    #[error(transparent)]
    Backend(#[from] BackendError),
    /// The terminal or the event loop failed.
    #[error("terminal error: {0}")]
    Terminal(#[from] std::io::Error),
    /// The bench store cannot be used (nothing was energised).
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    /// Standard input or output is not a terminal.
    #[error("the console needs a terminal on stdin and stdout (for headless runs use dmfb sim or dmfb eval)")]
    NoTerminal,
    /// The terminal cannot address the cursor (`TERM=dumb` or unset).
    #[error(
        "the console needs a terminal with cursor addressing, and TERM is '{0}' (set TERM=xterm-256color, or for headless runs use dmfb sim or dmfb eval)"
    )]
    DumbTerminal(String),
    /// A signal stopped the console (the board was left all-off).
    #[error("stopped by signal {0}")]
    Signal(i32),
}

/// Refuses to start without a terminal on stdin and stdout, or on one that cannot address
/// the cursor, before anything is opened.
pub fn check_terminal() -> Result<(), ConsoleError> {
    use std::io::IsTerminal;
    if !(std::io::stdin().is_terminal() && std::io::stdout().is_terminal()) {
        return Err(ConsoleError::NoTerminal);
    }
    let term = std::env::var("TERM").unwrap_or_default();
    if term.is_empty() || term == "dumb" {
        return Err(ConsoleError::DumbTerminal(term));
    }
    Ok(())
}

/// Whether the terminal advertises 24-bit colour.
pub fn truecolor_terminal() -> bool {
    std::env::var("COLORTERM").is_ok_and(|v| v == "truecolor" || v == "24bit")
}

/// Most terminal events taken in one wake-up of the loop; more wait for the next.
pub const INPUT_BATCH: usize = 4096;

/// Most engine commands one batch of input may send; keys past it that would send more are
/// dropped (and counted in the log), so a flood of keys cannot queue work behind a stop.
pub const COMMANDS_PER_BATCH: usize = 32;

/// One thing the console loop reacts to.
#[derive(Debug)]
enum ConsoleEvent {
    /// Key presses, pastes and resizes, as many as had arrived (at most [`INPUT_BATCH`]), each
    /// with the stop keys read up to it.
    Input(Vec<(Event, u64)>),
    /// The engine reported.
    Telemetry(Telemetry),
    /// Time to redraw, if anything changed.
    Render,
    /// SIGINT, SIGTERM or SIGHUP arrived.
    Signal,
    /// The terminal's input ended (the pty went away).
    InputClosed,
}

/// Opens the console and runs it until the operator quits or a signal arrives.
pub fn run_console(opts: ConsoleOptions) -> Result<(), ConsoleError> {
    check_terminal()?;
    let profile = Profile::load_or_default(opts.profile)?;
    // The profile's cycle, on the simulator as on the bench (`+`/`-` change it).
    let period = opts.period_ms.unwrap_or(profile.drive.cycle_ms);
    let router = opts
        .router
        .build(opts.model, profile.grid.rows, profile.grid.cols, false)?;
    let seed = profile.simulator.seed;
    let engine = backend::build(profile, &opts.backend, router)?.engine;
    let (engine, mut notes, history) = open_store(&opts, engine)?;
    notes.extend(opts.notes.iter().cloned());
    let driver = opts.plan.map(|plan| {
        let sim_seed = (opts.backend.board == BackendKind::Sim).then_some(seed);
        Box::new(crate::assay::Executor::new(&plan, &engine, sim_seed)) as Box<dyn crate::engine::driver::Driver>
    });
    let handle = worker::spawn_with(engine, period, driver);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("dmfb-console")
        .enable_all()
        .build()?;
    let model = opts
        .model
        .zip(opts.router.model_family())
        .map(|(m, family)| (family, m.to_path_buf()));
    rt.block_on(console(handle, notes, history, model))
}

/// The engine with its chip's wear and the run's journal from the store, if there is one,
/// what the console tells the operator about the chip, and the cycles of its earlier tasks.
fn open_store(
    opts: &ConsoleOptions,
    engine: crate::engine::Engine,
) -> Result<(crate::engine::Engine, Vec<String>, Vec<u64>), ConsoleError> {
    let Some(choice) = &opts.store else {
        return Ok((
            engine,
            vec!["no store: this chip's wear will not be kept (--no-store)".into()],
            Vec::new(),
        ));
    };
    let info = crate::store::RunInfo {
        command: "tui".into(),
        router: Some(opts.router.to_string()),
        model: opts.model.map(Path::to_path_buf),
        protocol: opts.plan.as_ref().map(|p| std::path::PathBuf::from(&p.file)),
        // On the simulator the run is the profile's seeded chip.
        seed: (opts.backend.board == BackendKind::Sim).then_some(engine.profile().simulator.seed),
    };
    let (engine, session) = crate::store::attach(choice, &opts.backend.board.to_string(), &info, engine)?;
    let mut notes = vec![session.describe()];
    notes.extend(session.warning.clone().map(|w| format!("warning: {w}")));
    Ok((engine, notes, session.task_history))
}

/// The console on a started engine: terminal up, loop, terminal down, engine stopped.
async fn console(
    mut handle: WorkerHandle,
    notes: Vec<String>,
    history: Vec<u64>,
    model: Option<(crate::route::ModelFamily, std::path::PathBuf)>,
) -> Result<(), ConsoleError> {
    let mut signals = signals::guard(&handle)?;
    // ratatui::init installs a panic hook that restores the terminal before the message prints;
    // unwinding then drops `handle`, which stops the engine (board all-off).
    let mut terminal = ratatui::try_init().inspect_err(|_| ratatui::restore())?;
    // A paste arrives as one event, not as thousands of keys.
    let _ = ratatui::crossterm::execute!(std::io::stdout(), ratatui::crossterm::event::EnableBracketedPaste);
    let mut app = App::new(truecolor_terminal());
    app.history = history;
    app.model = model;
    for note in notes {
        app.say(note);
    }
    app.say("console ready: '?' lists the keys");
    let outcome = event_loop(&mut terminal, &mut app, &mut handle, &mut signals).await;
    restore_terminal();
    handle.shutdown();
    let cycles = app.snap.as_ref().map_or(0, |s| s.stats.cycles);
    if handle.stopped_flag().load(Ordering::SeqCst) {
        eprintln!("dmfb: board all-off ({cycles} cycles run)");
    } else {
        eprintln!("dmfb: WARNING: the engine did not confirm all-off; check the bench");
    }
    match (signals.seen(), outcome) {
        (Some(sig), _) => Err(ConsoleError::Signal(sig)),
        (None, outcome) => Ok(outcome?),
    }
}

/// Leaves the terminal as the console found it (bracketed paste off, then ratatui's restore).
fn restore_terminal() {
    let _ = ratatui::crossterm::execute!(std::io::stdout(), ratatui::crossterm::event::DisableBracketedPaste);
    ratatui::restore();
}

/// Waits for the next event from the engine, the terminal, the render timer or a signal.
async fn next_event(
    handle: &mut WorkerHandle,
    input: &mut InputQueue,
    frames: &mut tokio::time::Interval,
    signals: &mut signals::SignalGuard,
) -> std::io::Result<ConsoleEvent> {
    Ok(tokio::select! {
        t = handle.telemetry.recv() => t.map_or(ConsoleEvent::Telemetry(Telemetry::Stopped), ConsoleEvent::Telemetry),
        _ = signals.recv() => ConsoleEvent::Signal,
        first = input.recv() => match first {
            Some(Input::Event(first, stops)) => ConsoleEvent::Input(drain_input((first, stops), input)?),
            Some(Input::Closed(e)) => return Err(e),
            None => ConsoleEvent::InputClosed,
        },
        _ = frames.tick() => ConsoleEvent::Render,
    })
}

/// `first` and every further event already queued, up to [`INPUT_BATCH`].
fn drain_input(first: (Event, u64), input: &mut InputQueue) -> std::io::Result<Vec<(Event, u64)>> {
    let mut batch = vec![first];
    while batch.len() < INPUT_BATCH {
        match input.try_recv() {
            Some(Input::Event(ev, stops)) => batch.push((ev, stops)),
            Some(Input::Closed(e)) => return Err(e),
            None => break,
        }
    }
    Ok(batch)
}

/// A key press as the console reads it (releases and repeats of the kitty protocol dropped).
fn pressed(ev: &Event) -> Option<KeyEvent> {
    match ev {
        Event::Key(k) if k.kind == KeyEventKind::Press => Some(*k),
        _ => None,
    }
}

/// Handles one batch of input. Keys typed before the latest stop key the input thread has read
/// (and sent straight to the engine), asked of `queue` at each event, are dropped unread, so
/// nothing typed ahead of a stop runs after it. At most [`COMMANDS_PER_BATCH`] commands go to
/// the engine (stops always go); the rest are dropped and counted in the log. Returns whether
/// the terminal was resized.
fn on_input(app: &mut App, handle: &WorkerHandle, batch: Vec<(Event, u64)>, queue: &InputQueue) -> bool {
    let (mut sent, mut dropped, mut skipped, mut resized) = (0, 0, 0, false);
    for (ev, stops) in batch {
        let latest_stop = queue.stops_read();
        match ev {
            Event::Paste(_) if stops < latest_stop => {}
            Event::Paste(text) => app.on_paste(&text),
            Event::Resize(..) => resized = true,
            ev => {
                let Some(k) = pressed(&ev) else { continue };
                if stops < latest_stop && input::stop_command(&k).is_none() {
                    skipped += 1;
                    continue;
                }
                // The input thread has sent a stop key's command already.
                let sent_by_input = input::stop_command(&k).is_some();
                for c in app.on_key(k) {
                    if c.is_stop() && sent_by_input {
                        continue;
                    }
                    if sent >= COMMANDS_PER_BATCH && !c.is_stop() {
                        dropped += 1;
                        continue;
                    }
                    sent += 1;
                    if let Err(e) = handle.send(c) {
                        app.say(e.to_string());
                    }
                }
            }
        }
    }
    if skipped > 0 {
        app.say(format!("{skipped} keys typed before the stop were dropped"));
    }
    if dropped > 0 {
        app.say(format!(
            "input flood: {dropped} commands dropped (at most {COMMANDS_PER_BATCH} at once)"
        ));
    }
    resized
}

async fn event_loop(
    terminal: &mut ratatui::DefaultTerminal,
    app: &mut App,
    handle: &mut WorkerHandle,
    signals: &mut signals::SignalGuard,
) -> std::io::Result<()> {
    let mut input = input::spawn(handle.sender())?;
    let mut frames = tokio::time::interval(FRAME_INTERVAL);
    frames.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let (mut dirty, mut ticks) = (true, 0u64);
    app.term_size = terminal.size().map(|s| (s.width, s.height))?;
    while !app.quit {
        match next_event(handle, &mut input, &mut frames, signals).await? {
            ConsoleEvent::Telemetry(t) => {
                if t == Telemetry::Stopped {
                    app.say("engine stopped");
                    app.quit = true;
                }
                app.on_telemetry(t);
                dirty = true;
            }
            ConsoleEvent::Input(batch) => {
                let lost = input.take_dropped();
                if lost > 0 {
                    app.say(format!(
                        "input flood: {lost} keys dropped (the console takes {} at once)",
                        input::QUEUE
                    ));
                }
                if on_input(app, handle, batch, &input) {
                    app.term_size = terminal.size().map(|s| (s.width, s.height))?;
                    if matches!(app.mode, app::Mode::Camera(_)) {
                        let _ = handle.send(app.camera_request());
                    }
                }
                dirty = true;
            }
            ConsoleEvent::Render => {
                ticks += 1;
                if ticks % PICTURE_EVERY == 0 {
                    for c in app.on_tick() {
                        let _ = handle.send(c);
                    }
                }
                if dirty {
                    terminal.draw(|f| draw::draw(f, app))?;
                    dirty = false;
                }
            }
            ConsoleEvent::Signal => break,
            ConsoleEvent::InputClosed => {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    "the terminal's input closed",
                ));
            }
        }
    }
    Ok(())
}
