//! SIGINT, SIGTERM and SIGHUP for the console, through `tokio::signal`: the first one is handed
//! to the event loop, which stops the engine and restores the terminal; if the loop has not
//! finished within [`SIGNAL_GRACE`] (it may be blocked on a terminal that has gone away), the
//! guard stops the engine itself, waits for all-off, restores the terminal and exits with
//! 128 + the signal.

use crate::engine::worker::{Command, CommandSender, WorkerHandle};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::time::Duration;
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc::{UnboundedReceiver, unbounded_channel};

/// How long the console's own loop gets to exit after a signal before the guard shuts the
/// engine down itself.
pub const SIGNAL_GRACE: Duration = Duration::from_millis(1500);

/// The event loop's end of the signal guard.
pub struct SignalGuard {
    rx: UnboundedReceiver<i32>,
    seen: Arc<AtomicI32>,
}

impl SignalGuard {
    /// The next signal (waits forever once the guard has reported one).
    pub async fn recv(&mut self) -> i32 {
        match self.rx.recv().await {
            Some(sig) => sig,
            None => std::future::pending().await,
        }
    }

    /// The signal that arrived, if one did.
    pub fn seen(&self) -> Option<i32> {
        Some(self.seen.load(Ordering::SeqCst)).filter(|s| *s != 0)
    }
}

/// Installs the handlers and starts the guard task for the engine behind `handle` (call it on
/// the console's runtime).
pub fn guard(handle: &WorkerHandle) -> std::io::Result<SignalGuard> {
    let mut int = signal(SignalKind::interrupt())?;
    let mut term = signal(SignalKind::terminate())?;
    let mut hup = signal(SignalKind::hangup())?;
    let (tx, rx) = unbounded_channel();
    let seen = Arc::new(AtomicI32::new(0));
    let flag = Arc::clone(&seen);
    let commands = handle.sender();
    let stopped = handle.stopped_flag();
    tokio::spawn(async move {
        let sig = tokio::select! {
            _ = int.recv() => 2,
            _ = term.recv() => 15,
            _ = hup.recv() => 1,
        };
        flag.store(sig, Ordering::SeqCst);
        let _ = tx.send(sig);
        tokio::time::sleep(SIGNAL_GRACE).await;
        force_stop(sig, &commands, &stopped).await;
    });
    Ok(SignalGuard { rx, seen })
}

/// The loop did not finish in time: stop the engine here, confirm all-off, and exit.
async fn force_stop(sig: i32, commands: &CommandSender, stopped: &AtomicBool) {
    let _ = commands.send(Command::Quit);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    while !stopped.load(Ordering::SeqCst) && tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    super::restore_terminal();
    if stopped.load(Ordering::SeqCst) {
        eprintln!("dmfb: board all-off (engine stopped by signal {sig})");
    } else {
        eprintln!("dmfb: WARNING: the engine did not confirm all-off; check the bench");
    }
    eprintln!("dmfb: stopped by signal {sig}");
    std::process::exit(128 + sig);
}
