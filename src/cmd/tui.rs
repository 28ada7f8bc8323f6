//! `dmfb tui` (and `dmfb` alone): the console.

use super::CmdError;
use super::args::ProfileArg;
use super::store::StoreArgs;
use crate::assay::{Plan, Protocol};
use crate::engine::backend::{BackendKind, BackendSpec, SensorKind};
use crate::route::RouterKind;
use crate::tui::{ConsoleOptions, run_console};
use clap::Args;
use std::path::PathBuf;

/// `dmfb tui`.
#[derive(Debug, Clone, Args)]
pub struct TuiArgs {
    #[command(flatten)]
    profile: ProfileArg,
    /// The board: the simulator, or the bench's relay board (a build with the pi feature).
    #[arg(long, value_enum, default_value_t = BackendKind::Sim)]
    backend: BackendKind,
    /// What sees the droplets: the board's own (the simulator, or the bench's camera), the
    /// simulator through rendered frames, recorded frames (--frames), the V4L2 camera, or none
    /// (open loop: manual frames and voltages only, routing refused).
    #[arg(long, value_enum, default_value_t = SensorKind::Auto)]
    sensor: SensorKind,
    /// The image files `--sensor frames` sees the chip through (a file or a folder, in name
    /// order).
    #[arg(long)]
    frames: Option<PathBuf>,
    /// The router.
    #[arg(long, value_enum, default_value_t = RouterKind::Adaptive)]
    router: RouterKind,
    /// ONNX policy for the rl, rl-raw, rl-online, rl-health or rl-twin router.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Cycle period in ms, 10 to 60 000 as `+`/`-` allow (default: the profile's
    /// drive.cycle_ms, on the simulator as on the bench).
    #[arg(long, allow_negative_numbers = true, value_parser = clap::value_parser!(u64).range(10..=60_000))]
    period_ms: Option<u64>,
    /// A protocol to load (checked against the profile first); `A` runs it, `X` aborts it.
    #[arg(long)]
    protocol: Option<PathBuf>,
    /// On the simulator, see the droplets through the camera pipeline (rendered frames of the
    /// profile's camera view and the detector), as on the bench; `N` shows the camera. The same
    /// as `--sensor rendered`.
    #[arg(long, conflicts_with = "sensor")]
    camera: bool,
    #[command(flatten)]
    store: StoreArgs,
}

/// Runs the console.
pub fn run(args: TuiArgs) -> Result<(), CmdError> {
    if args.model.is_some() && args.router.model_family().is_none() {
        return Err(CmdError::UnusedFlag {
            flag: "--model",
            routers: args.router.to_string(),
        });
    }
    let notes = match (&args.model, args.router.model_family()) {
        (Some(m), Some(family)) => crate::route::model_warnings(m, family)?
            .into_iter()
            .map(|w| format!("warning: {w}"))
            .collect(),
        _ => Vec::new(),
    };
    let plan = match &args.protocol {
        Some(p) => Some(Plan::new(&Protocol::load(p)?, &args.profile.load()?)?),
        None => None,
    };
    let mut inputs = args.profile.inputs();
    inputs.extend(args.protocol.iter().map(|p| ("--protocol", p.as_path())));
    inputs.extend(args.model.iter().map(|p| ("--model", p.as_path())));
    inputs.extend(args.frames.iter().map(|p| ("--frames", p.as_path())));
    let backend = BackendSpec {
        board: args.backend,
        sensor: if args.camera { SensorKind::Rendered } else { args.sensor },
        frames: args.frames.clone(),
    };
    backend.check().map_err(crate::tui::ConsoleError::from)?;
    Ok(run_console(ConsoleOptions {
        profile: args.profile.profile.as_deref(),
        backend,
        router: args.router,
        model: args.model.as_deref(),
        period_ms: args.period_ms,
        plan,
        store: args.store.choice(true, &inputs)?,
        notes,
    })?)
}
