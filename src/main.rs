//! The `dmfb` binary: parses the command line, runs it, and maps failures to exit codes:
//! 2 bad input (profile, arguments, files, models), 1 runtime failure, 128 + N for signal N
//! (141 when stdout is closed under it).

use clap::Parser;
use dmfb::cmd::CmdError;
use dmfb::engine::backend::BackendError;
use dmfb::experiment::RunError;
use dmfb::tui::ConsoleError;

/// Bad input is 2, a signal 128 + its number, anything else 1.
fn exit_code(e: &CmdError) -> i32 {
    match e {
        CmdError::Profile(_)
        | CmdError::Route(_)
        | CmdError::Vision(_)
        | CmdError::Refused(_)
        | CmdError::Assay(_)
        | CmdError::Store(_)
        | CmdError::Measure(_)
        | CmdError::Import(_)
        | CmdError::Fit { .. }
        | CmdError::BadArg { .. }
        | CmdError::NotAnElectrode { .. }
        | CmdError::UnusedFlag { .. }
        | CmdError::InFile { .. }
        | CmdError::Read { .. } => 2,
        CmdError::Run(r) => run_code(r),
        CmdError::Console(c) => console_code(c),
        CmdError::Train(t) => train_code(t),
        CmdError::Output(o) => {
            if o.is_bad_input() {
                2
            } else {
                1
            }
        }
        CmdError::Engine(_)
        | CmdError::AssayIncomplete(_)
        | CmdError::Study(_)
        | CmdError::Write { .. }
        | CmdError::Json(_) => 1,
    }
}

/// A file given to `dmfb train` that is not what it should be is bad input (2); the rest are
/// failures of the run (1).
fn train_code(e: &dmfb::rl::TrainError) -> i32 {
    use dmfb::rl::TrainError as T;
    match e {
        T::LoadCheckpoint { .. } | T::BadLegs { .. } | T::Manifest { .. } | T::NoRoom { .. } => 2,
        _ => 1,
    }
}

fn run_code(e: &RunError) -> i32 {
    match e {
        RunError::Route(_)
        | RunError::Lower(_)
        | RunError::Request(_)
        | RunError::DegradeFrac(_)
        | RunError::ZeroCount
        | RunError::Count { .. }
        | RunError::DuplicateRouter(_)
        | RunError::NoTask(_)
        | RunError::NoGame(..) => 2,
        RunError::Store(_) => 2,
        RunError::Engine(_) | RunError::Sim(_) | RunError::NotSeen(_) | RunError::Panicked(_) => 1,
    }
}

fn console_code(e: &ConsoleError) -> i32 {
    match e {
        ConsoleError::Profile(_)
        | ConsoleError::Route(_)
        | ConsoleError::Store(_)
        | ConsoleError::NoTerminal
        | ConsoleError::DumbTerminal(_) => 2,
        ConsoleError::Backend(
            BackendError::Profile(_)
            | BackendError::NotBuilt { .. }
            | BackendError::SimulatorSensor { .. }
            | BackendError::Frames
            | BackendError::Vision(_),
        ) => 2,
        ConsoleError::Backend(_) | ConsoleError::Terminal(_) => 1,
        ConsoleError::Signal(sig) => 128 + sig,
    }
}

/// Whether a panic's message is the standard library refusing to print to a closed stdout (as
/// in `dmfb detect --json | head`).
fn is_broken_pipe(message: Option<&str>) -> bool {
    message.is_some_and(|m| m.starts_with("failed printing to stdout") && m.contains("Broken pipe"))
}

fn main() {
    let cli = dmfb::cmd::Cli::parse();
    // A closed stdout ends the command as the shell expects of a filter (quietly, 128 + SIGPIPE)
    // after unwinding, so whatever holds the board still de-energises it on the way out.
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        // tract's panics on a malformed model are caught and reported as a clear error.
        if !is_broken_pipe(info.payload_as_str()) && !dmfb::route::rl::in_tract_guard() {
            report(info);
        }
    }));
    match std::panic::catch_unwind(|| dmfb::cmd::run(cli)) {
        Ok(Ok(())) => {}
        Ok(Err(e)) => {
            eprintln!("dmfb: {e}");
            std::process::exit(exit_code(&e));
        }
        Err(payload) => {
            let message = payload
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| payload.downcast_ref::<&str>().copied());
            if is_broken_pipe(message) {
                std::process::exit(128 + 13);
            }
            std::panic::resume_unwind(payload);
        }
    }
}
