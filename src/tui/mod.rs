//! The operator console: a ratatui TUI over the engine worker. The terminal is restored and the
//! board left all-off on every way out: quit, error, panic, and SIGINT/SIGTERM/SIGHUP.

pub mod app;
pub mod draw;

use crate::board::SimChip;
use crate::cli::Failure;
use crate::engine::Engine;
use crate::engine::worker::{self, Telemetry, WorkerHandle};
use crate::profile::Profile;
use crate::route::make_router_for;
use crate::sim::Simulator;
use app::App;
use ratatui::crossterm::event::{self, Event, KeyEventKind};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Smallest time between two redraws (~20 Hz).
pub const FRAME_INTERVAL: Duration = Duration::from_millis(50);

/// Options of `dmfb tui`.
#[derive(Debug, Clone)]
pub struct ConsoleOptions<'a> {
    /// Profile path; `None` = the embedded default.
    pub profile: Option<&'a Path>,
    /// `sim` (or `pi` once the bench backend is built).
    pub backend: &'a str,
    /// Router name.
    pub router: &'a str,
    /// Policy model for rl / rl-health.
    pub model: Option<&'a Path>,
    /// Cycle period override, ms.
    pub period_ms: Option<u64>,
}

/// Whether the terminal advertises 24-bit colour.
pub fn truecolor_terminal() -> bool {
    std::env::var("COLORTERM").is_ok_and(|v| v == "truecolor" || v == "24bit")
}

/// Builds the engine for the console's backend.
fn build_engine(profile: Profile, backend: &str, router: &str, model: Option<&Path>) -> Result<Engine, Failure> {
    let router = make_router_for(router, model, profile.grid.rows, profile.grid.cols).map_err(|e| Failure {
        code: 2,
        message: e.to_string(),
    })?;
    match backend {
        "sim" => {
            let chip = SimChip::new(Simulator::new(&profile, profile.simulator.seed));
            Engine::new(profile, Box::new(chip.clone()), Box::new(chip), router).map_err(|e| Failure {
                code: 1,
                message: e.to_string(),
            })
        }
        "pi" => pi_engine(profile, router),
        other => Err(Failure {
            code: 2,
            message: format!("unknown backend '{other}' (known: sim, pi)"),
        }),
    }
}

/// The bench: relay driver on the Pi's SPI/GPIO, droplets seen by the camera.
#[cfg(all(feature = "pi", feature = "camera"))]
fn pi_engine(profile: Profile, router: Box<dyn crate::route::Router>) -> Result<Engine, Failure> {
    use crate::vision::camera::V4l2Camera;
    use crate::vision::sensor::CameraSensor;
    let fail = |m: String| Failure { code: 1, message: m };
    let cam = profile.camera.clone().ok_or_else(|| Failure {
        code: 2,
        message: format!(
            "{}: backend 'pi' needs a [camera] section (run dmfb calibrate)",
            profile.source.display()
        ),
    })?;
    let board = crate::board::pi::open(&profile).map_err(|e| fail(e.to_string()))?;
    let source = V4l2Camera::open(&cam.device, cam.resolution).map_err(|e| fail(e.to_string()))?;
    let reg = crate::vision::register::Registration::from_corners(cam.corners, profile.grid.rows, profile.grid.cols)
        .map_err(|e| fail(e.to_string()))?;
    let sensor = CameraSensor::new(source, crate::vision::detect::Detector::single_frame(reg));
    Engine::new(profile, Box::new(board), Box::new(sensor), router).map_err(|e| fail(e.to_string()))
}

/// Without the bench features, `--backend pi` is a clear refusal.
#[cfg(not(all(feature = "pi", feature = "camera")))]
fn pi_engine(_profile: Profile, _router: Box<dyn crate::route::Router>) -> Result<Engine, Failure> {
    Err(Failure {
        code: 2,
        message: "backend 'pi' needs a build with the bench features: cargo build --release --features pi,camera"
            .into(),
    })
}

/// Opens the console and runs it until the operator quits or a signal arrives.
pub fn run_console(opts: ConsoleOptions) -> Result<(), Failure> {
    let profile = Profile::load_or_default(opts.profile)?;
    let period = opts.period_ms.unwrap_or(if opts.backend == "sim" {
        profile.drive.cycle_ms.min(250)
    } else {
        profile.drive.cycle_ms
    });
    let engine = build_engine(profile, opts.backend, opts.router, opts.model)?;
    let mut handle = worker::spawn(engine, period);
    let signal = watch_signals(&handle)?;
    // ratatui::init installs a panic hook that restores the terminal before the message prints;
    // unwinding then drops `handle`, which stops the engine (board all-off).
    let mut terminal = ratatui::init();
    let mut app = App::new(truecolor_terminal());
    app.say("console ready: '?' lists the keys");
    let outcome = event_loop(&mut terminal, &mut app, &handle, &signal);
    ratatui::restore();
    handle.shutdown();
    let confirmed = handle.stopped_flag().load(Ordering::SeqCst);
    let cycles = app.snap.as_ref().map_or(0, |s| s.stats.cycles);
    if confirmed {
        eprintln!("dmfb: board all-off ({cycles} cycles run)");
    } else {
        eprintln!("dmfb: WARNING: the engine did not confirm all-off; check the bench");
    }
    match (outcome, signal.load(Ordering::SeqCst)) {
        (Err(e), _) => Err(Failure {
            code: 1,
            message: format!("terminal error: {e}"),
        }),
        (Ok(()), 0) => Ok(()),
        (Ok(()), sig) => Err(Failure {
            code: 128 + sig as i32,
            message: format!("stopped by signal {sig}"),
        }),
    }
}

/// How long the console's own loop gets to exit after a signal before the watcher shuts the
/// engine down itself (the loop may be blocked on a terminal that has gone away).
pub const SIGNAL_GRACE: Duration = Duration::from_millis(1500);

/// Starts a thread that records SIGINT/SIGTERM/SIGHUP for the event loop and, if the loop does
/// not finish in [`SIGNAL_GRACE`], stops the engine, waits for the board to be all-off,
/// restores the terminal and exits with 128 + the signal.
fn watch_signals(handle: &WorkerHandle) -> Result<Arc<AtomicUsize>, Failure> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]).map_err(|e| Failure {
        code: 1,
        message: format!("cannot install signal handlers: {e}"),
    })?;
    let flag = Arc::new(AtomicUsize::new(0));
    let seen = Arc::clone(&flag);
    let commands = handle.commands.clone();
    let stopped = handle.stopped_flag();
    std::thread::Builder::new()
        .name("dmfb-signals".into())
        .spawn(move || {
            let Some(sig) = signals.forever().next() else { return };
            seen.store(sig as usize, Ordering::SeqCst);
            std::thread::sleep(SIGNAL_GRACE);
            let _ = commands.send(worker::Command::Quit);
            let deadline = Instant::now() + Duration::from_secs(5);
            while !stopped.load(Ordering::SeqCst) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
            ratatui::restore();
            if stopped.load(Ordering::SeqCst) {
                eprintln!("dmfb: board all-off (engine stopped by signal {sig})");
            } else {
                eprintln!("dmfb: WARNING: the engine did not confirm all-off; check the bench");
            }
            eprintln!("dmfb: stopped by signal {sig}");
            std::process::exit(128 + sig);
        })
        .map_err(|e| Failure {
            code: 1,
            message: format!("cannot start the signal watcher: {e}"),
        })?;
    Ok(flag)
}

fn event_loop(
    terminal: &mut ratatui::DefaultTerminal,
    app: &mut App,
    handle: &WorkerHandle,
    signal: &AtomicUsize,
) -> std::io::Result<()> {
    let mut dirty = true;
    let mut last_draw = Instant::now() - FRAME_INTERVAL;
    while !app.quit && signal.load(Ordering::SeqCst) == 0 {
        for t in handle.telemetry.try_iter() {
            if t == Telemetry::Stopped {
                app.say("engine stopped");
                app.quit = true;
            }
            app.on_telemetry(t);
            dirty = true;
        }
        if dirty && last_draw.elapsed() >= FRAME_INTERVAL {
            terminal.draw(|f| draw::draw(f, app))?;
            last_draw = Instant::now();
            dirty = false;
        }
        if event::poll(Duration::from_millis(20))? {
            match event::read()? {
                Event::Key(k) if k.kind == KeyEventKind::Press => {
                    for c in app.on_key(k) {
                        if let Err(e) = handle.send(c) {
                            app.say(e);
                        }
                    }
                    dirty = true;
                }
                Event::Resize(..) => dirty = true,
                _ => {}
            }
        }
    }
    Ok(())
}
