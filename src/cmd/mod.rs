//! The command line (clap): `dmfb` opens the console; each subcommand lives in a module of its
//! own here, with the flags it shares with others as flattened groups ([`args`]).

pub mod actuate;
pub mod args;
pub mod assay;
pub mod calibrate;
pub mod detect;
mod error;
pub mod eval;
pub mod profile;
mod progress;
pub mod render;
pub mod runs;
pub mod score;
pub mod sim;
pub mod store;
pub mod study;
pub mod train;
pub mod tui;

pub use error::CmdError;

use clap::{Parser, Subcommand};

/// Bench console for digital microfluidic biochips.
#[derive(Debug, Parser)]
#[command(name = "dmfb", version, about, args_conflicts_with_subcommands = true)]
pub struct Cli {
    /// What to do; without a subcommand the console opens on the simulator.
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Without a subcommand, the console's flags (`dmfb --no-store` is `dmfb tui --no-store`).
    #[command(flatten)]
    pub console: tui::TuiArgs,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Open the console.
    ///
    /// It drives a chip: the chip's wear and the run are kept in the bench store by default
    /// (--no-store keeps nothing).
    Tui(tui::TuiArgs),
    /// Run N seeded routing tasks headless with one router.
    ///
    /// A simulation: nothing is kept unless --store is given, so a seed always gives the same
    /// run.
    Sim(sim::SimArgs),
    /// Compare routers on the same seeded tasks and wear (the paper's Fig. 8).
    Eval(eval::EvalArgs),
    /// Train a routing policy with PPO and export it as ONNX.
    Train(train::TrainArgs),
    /// Score a routing policy as training does: the bare network, greedy, on held-out tasks.
    Score(score::ScoreArgs),
    /// Fire electrodes N times for degradation studies (counts before and after).
    ///
    /// It drives a chip: the chip's wear is kept in the bench store by default, so a second
    /// sequence goes on from the first (--no-store keeps nothing).
    Actuate(actuate::ActuateArgs),
    /// Detect droplets in one camera image.
    Detect(detect::DetectArgs),
    /// Render a synthetic camera frame of the simulated chip.
    Render(render::RenderArgs),
    /// Find (or set) the array's corners in a camera frame and write them into a profile.
    Calibrate(calibrate::CalibrateArgs),
    /// Assays: check a protocol against a chip, run it, import MFSim graphs.
    Assay {
        /// What to do with a protocol.
        #[command(subcommand)]
        action: assay::AssayAction,
    },
    /// List the runs a bench store holds.
    Runs(runs::RunsArgs),
    /// Write a run's cycle log as CSV or JSON lines.
    Export(runs::ExportArgs),
    /// Open the console on a recorded run (no board): step, seek, play.
    Replay(runs::ReplayArgs),
    /// Degradation studies: fit an electrode's wear rate.
    Study {
        /// Which study.
        #[command(subcommand)]
        action: study::StudyAction,
    },
    /// Chip profile tools.
    Profile {
        /// What to do with a profile.
        #[command(subcommand)]
        action: profile::ProfileAction,
    },
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<(), CmdError> {
    match cli.command {
        None => tui::run(cli.console),
        Some(Command::Tui(a)) => tui::run(a),
        Some(Command::Sim(a)) => sim::run(a),
        Some(Command::Eval(a)) => eval::run(a),
        Some(Command::Train(a)) => train::run(a),
        Some(Command::Score(a)) => score::run(a),
        Some(Command::Actuate(a)) => actuate::run(a),
        Some(Command::Detect(a)) => detect::run(a),
        Some(Command::Render(a)) => render::run(a),
        Some(Command::Calibrate(a)) => calibrate::run(a),
        Some(Command::Assay { action }) => assay::run(action),
        Some(Command::Runs(a)) => runs::run_runs(a),
        Some(Command::Export(a)) => runs::run_export(a),
        Some(Command::Replay(a)) => runs::run_replay(a),
        Some(Command::Study { action }) => study::run(action),
        Some(Command::Profile { action }) => profile::run(action),
    }
}
