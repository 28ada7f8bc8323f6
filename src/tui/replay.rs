//! `dmfb replay`: the console on a recorded run, with no board. The grid, panels and log show
//! each cycle as it was; the operator steps forward and back, seeks to a cycle, and plays at a
//! chosen speed. One tokio `select!` over keys, the play timer and the signals.

use super::ConsoleError;
use super::app::{App, Mode};
use super::draw;
use crate::engine::bench_state::BenchState;
use crate::store::ReplayCursor;
use futures_util::StreamExt;
use ratatui::crossterm::event::{Event, EventStream, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use std::time::Duration;
use tokio::signal::unix::{SignalKind, signal};

/// Fastest and slowest play, cycles per second.
const SPEEDS: (f64, f64) = (0.25, 1000.0);

/// The replay's state beside the console's.
struct Player {
    cursor: ReplayCursor,
    playing: bool,
    cps: f64,
    /// Digits typed after `g` (seek), if seeking.
    seek: Option<String>,
    quit: bool,
}

/// Runs the replay console until `q` or a signal.
pub fn run_replay(cursor: ReplayCursor, cps: f64) -> Result<(), ConsoleError> {
    super::check_terminal()?;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async move {
        let mut terminal = ratatui::try_init().inspect_err(|_| ratatui::restore())?;
        let mut player = Player {
            cursor,
            playing: false,
            cps: cps.clamp(SPEEDS.0, SPEEDS.1),
            seek: None,
            quit: false,
        };
        let outcome = replay_loop(&mut terminal, &mut player).await;
        ratatui::restore();
        outcome
    })
}

async fn replay_loop(terminal: &mut ratatui::DefaultTerminal, p: &mut Player) -> Result<(), ConsoleError> {
    let mut input = EventStream::new();
    let (mut int, mut term, mut hup) = (
        signal(SignalKind::interrupt())?,
        signal(SignalKind::terminate())?,
        signal(SignalKind::hangup())?,
    );
    let mut app = App::new(super::truecolor_terminal());
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / p.cps));
    while !p.quit {
        show(&mut app, p);
        terminal.draw(|f| draw::draw(f, &app))?;
        tokio::select! {
            ev = input.next() => match ev.transpose()? {
                Some(Event::Key(k)) if k.kind == KeyEventKind::Press => {
                    let before = p.cps;
                    on_key(p, &mut app, k);
                    if p.cps != before {
                        tick = tokio::time::interval(Duration::from_secs_f64(1.0 / p.cps));
                    }
                }
                Some(_) => {}
                None => p.quit = true,
            },
            _ = tick.tick(), if p.playing => {
                let next = p.cursor.position() + 1;
                p.cursor.seek(next);
                p.playing = next < p.cursor.len();
            }
            _ = int.recv() => return Err(ConsoleError::Signal(2)),
            _ = term.recv() => return Err(ConsoleError::Signal(15)),
            _ = hup.recv() => return Err(ConsoleError::Signal(1)),
        }
    }
    Ok(())
}

/// One key: stepping, seeking, speed, play, quit, or the cursor.
fn on_key(p: &mut Player, app: &mut App, k: KeyEvent) {
    if let Some(digits) = p.seek.as_mut() {
        match k.code {
            KeyCode::Char(c) if c.is_ascii_digit() && digits.len() < 12 => digits.push(c),
            KeyCode::Backspace => drop(digits.pop()),
            KeyCode::Enter => {
                let to = digits.parse().unwrap_or(p.cursor.position());
                p.cursor.seek(to);
                p.seek = None;
            }
            _ => p.seek = None,
        }
        return;
    }
    let at = p.cursor.position();
    let ctrl_c = k.modifiers.contains(KeyModifiers::CONTROL) && k.code == KeyCode::Char('c');
    match k.code {
        _ if ctrl_c => p.quit = true,
        KeyCode::Char('q') | KeyCode::Esc => p.quit = true,
        KeyCode::Char(' ') => p.playing = !p.playing && at < p.cursor.len(),
        KeyCode::Right | KeyCode::Char('.') => p.cursor.seek(at + 1),
        KeyCode::Left | KeyCode::Char(',') => p.cursor.seek(at.saturating_sub(1)),
        KeyCode::Up => p.cursor.seek(at + 10),
        KeyCode::Down => p.cursor.seek(at.saturating_sub(10)),
        KeyCode::PageDown => p.cursor.seek(at + 100),
        KeyCode::PageUp => p.cursor.seek(at.saturating_sub(100)),
        KeyCode::Home => p.cursor.seek(0),
        KeyCode::End => p.cursor.seek(p.cursor.len()),
        KeyCode::Char('+') => p.cps = (p.cps * 2.0).min(SPEEDS.1),
        KeyCode::Char('-') => p.cps = (p.cps / 2.0).max(SPEEDS.0),
        KeyCode::Char('g') => p.seek = Some(String::new()),
        code @ KeyCode::Char('h' | 'j' | 'k' | 'l') => {
            let arrow = match code {
                KeyCode::Char('h') => KeyCode::Left,
                KeyCode::Char('j') => KeyCode::Down,
                KeyCode::Char('k') => KeyCode::Up,
                _ => KeyCode::Right,
            };
            app.move_cursor(arrow);
        }
        _ => {}
    }
}

/// Puts the replay's current cycle into the console: snapshot, header, log and status line.
fn show(app: &mut App, p: &Player) {
    let mut snap = p.cursor.snapshot();
    let (at, len) = (p.cursor.position(), p.cursor.len());
    snap.backend = format!("REPLAY run {} row {at}/{len}", p.cursor.replay().run);
    snap.running = p.playing;
    snap.period_ms = (1000.0 / p.cps).round() as u64;
    snap.state = if p.playing {
        BenchState::Running
    } else {
        BenchState::Paused
    };
    app.snap = Some(snap);
    app.log.clear();
    // The log the live console showed up to this cycle: its events in its words.
    let rows = &p.cursor.replay().rows;
    for row in &rows[at.saturating_sub(LOG_ROWS)..at] {
        for line in log_lines(row) {
            app.say(line);
        }
    }
    app.mode = Mode::Replay(match &p.seek {
        Some(d) => format!("seek to row: {d}_  (Enter, Esc)"),
        None => format!(
            "←/→ step  ↑/↓ ±10  PgUp/PgDn ±100  Home/End  spc {}  +/- speed ({} cycles/s)  g seek  hjkl cursor  q quit",
            if p.playing { "pause" } else { "play" },
            p.cps
        ),
    });
}

/// Rows back from the current one whose events the log shows.
const LOG_ROWS: usize = 50;

/// One logged cycle's lines as the live console logged them: each event, and a refusal that
/// logged no event of its own.
fn log_lines(row: &crate::store::CycleRow) -> Vec<String> {
    let events = row.typed_events();
    let mut lines: Vec<String> = events.iter().map(ToString::to_string).collect();
    if let Some(r) = row
        .refused
        .as_ref()
        .filter(|_| !events.iter().any(|e| e.kind() == "Refused"))
    {
        lines.push(format!("cycle {}: frame refused: {r}", row.cycle));
    }
    lines
}
