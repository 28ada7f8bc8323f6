//! The terminal's input on a thread of its own: it reads every event as soon as the terminal
//! delivers it, sends a stop key (`x`, `!`, Ctrl-C) straight to the engine before anything
//! else, and queues the rest, at most [`QUEUE`] deep, for the console's loop. A flood of keys
//! can fill the queue (the excess is dropped and counted) but never delays a stop.

use crate::engine::worker::{Command, CommandSender};
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use tokio::sync::mpsc::{Receiver, Sender, channel, error::TrySendError};

/// Events queued for the console's loop at most; more are dropped while it catches up.
pub const QUEUE: usize = 4096;

/// What the input thread hands the console's loop.
#[derive(Debug)]
pub enum Input {
    /// A terminal event, with the number of stop keys read up to and including it: an event
    /// whose number is below [`InputQueue::stops_read`] was typed before a stop.
    Event(Event, u64),
    /// The terminal's input failed or closed (the pty went away).
    Closed(std::io::Error),
}

/// The console loop's end of the input thread.
pub struct InputQueue {
    rx: Receiver<Input>,
    dropped: Arc<AtomicU64>,
    stops: Arc<AtomicU64>,
}

impl InputQueue {
    /// Waits for the next input; `None` once the thread has ended.
    pub async fn recv(&mut self) -> Option<Input> {
        self.rx.recv().await
    }

    /// The next input already queued, without waiting.
    pub fn try_recv(&mut self) -> Option<Input> {
        self.rx.try_recv().ok()
    }

    /// Stop keys read so far.
    pub fn stops_read(&self) -> u64 {
        self.stops.load(Ordering::SeqCst)
    }

    /// Events dropped because the queue was full since the last call.
    pub fn take_dropped(&self) -> u64 {
        self.dropped.swap(0, Ordering::SeqCst)
    }
}

/// Whether `k` is a key press that stops the chip: `x` or `!` (ALL OFF) or Ctrl-C (quit).
pub fn stop_command(k: &KeyEvent) -> Option<Command> {
    if k.kind != KeyEventKind::Press {
        return None;
    }
    let ctrl = k.modifiers.contains(KeyModifiers::CONTROL);
    match k.code {
        KeyCode::Char('c') if ctrl => Some(Command::Quit),
        KeyCode::Char('x' | '!') if !ctrl => Some(Command::AllOff),
        _ => None,
    }
}

/// Starts the input thread; stop keys go to `engine` at once (and are queued too, so the
/// console shows them and clears its own state).
pub fn spawn(engine: CommandSender) -> std::io::Result<InputQueue> {
    let (tx, rx) = channel(QUEUE);
    let dropped = Arc::new(AtomicU64::new(0));
    let stops = Arc::new(AtomicU64::new(0));
    let counters = (Arc::clone(&dropped), Arc::clone(&stops));
    std::thread::Builder::new()
        .name("dmfb-input".into())
        .spawn(move || read_loop(&tx, &engine, &counters.0, &counters.1))?;
    Ok(InputQueue { rx, dropped, stops })
}

fn read_loop(tx: &Sender<Input>, engine: &CommandSender, dropped: &AtomicU64, stops: &AtomicU64) {
    loop {
        let item = match event::read() {
            Ok(ev) => {
                if let Some(stop) = pressed_stop(&ev) {
                    stops.fetch_add(1, Ordering::SeqCst);
                    let _ = engine.send(stop);
                }
                Input::Event(ev, stops.load(Ordering::SeqCst))
            }
            Err(e) => Input::Closed(e),
        };
        let closed = matches!(item, Input::Closed(_));
        match tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(Input::Closed(e))) => {
                // The loop must hear that the terminal went away, whatever is queued.
                if tx.blocking_send(Input::Closed(e)).is_err() {
                    return;
                }
            }
            Err(TrySendError::Full(_)) => {
                dropped.fetch_add(1, Ordering::SeqCst);
            }
            Err(TrySendError::Closed(_)) => return,
        }
        if closed {
            return;
        }
    }
}

fn pressed_stop(ev: &Event) -> Option<Command> {
    match ev {
        Event::Key(k) => stop_command(k),
        _ => None,
    }
}
