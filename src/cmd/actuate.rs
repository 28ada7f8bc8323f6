//! `dmfb actuate`: fire a frame N times through the interlock on the simulator, for
//! degradation studies; counts before and after.

use super::CmdError;
use super::args::{JsonArg, ProfileArg, to_json};
use crate::board::SimChip;
use crate::chip::{Coord, Frame};
use crate::engine::backend;
use crate::profile::Profile;
use crate::route::RouterKind;
use clap::Args;
use serde::Serialize;
use std::time::{Duration, Instant};

/// `dmfb actuate`.
#[derive(Debug, Clone, Args)]
pub struct ActuateArgs {
    #[command(flatten)]
    profile: ProfileArg,
    /// Electrode ROW,COL (repeat for a frame of several).
    #[arg(long = "electrode", required = true)]
    electrodes: Vec<Coord>,
    /// Times to fire, 1 to 10 000 000.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=10_000_000))]
    times: u32,
    /// Period between firings, ms, at most 60 000 (the board holds each for the profile's cycle).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=60_000))]
    period_ms: u64,
    #[command(flatten)]
    store: super::store::StoreArgs,
    #[command(flatten)]
    json: JsonArg,
}

/// What `dmfb actuate` did.
#[derive(Debug, Clone, Serialize)]
pub struct ActuateReport {
    /// The electrodes of the frame.
    pub electrodes: Vec<Coord>,
    /// Times the frame was fired.
    pub times: u32,
    /// Actuation count of each electrode before.
    pub before: Vec<u64>,
    /// And after.
    pub after: Vec<u64>,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Fires `electrodes` `times` times through the engine (interlock included) on the simulator,
/// one cycle every `period`; with `store`, on the chip the store remembers (its counts go on
/// from where they were and are kept).
pub fn actuate(
    profile: &Profile,
    electrodes: &[Coord],
    times: u32,
    period: Duration,
    store: Option<&crate::store::StoreChoice>,
) -> Result<ActuateReport, CmdError> {
    super::args::check_electrodes("--electrode", electrodes, profile)?;
    let grid = profile.grid();
    let router = RouterKind::Static.build(None, grid.rows(), grid.cols(), true)?;
    let (engine, chip) = backend::simulated(profile.clone(), &profile.simulator, profile.simulator.seed, router)?;
    let mut engine = match store {
        Some(choice) => {
            let info = crate::store::RunInfo {
                command: "actuate".into(),
                ..crate::store::RunInfo::default()
            };
            let (engine, session) = crate::store::attach(choice, "sim", &info, engine)?;
            eprintln!("{}", session.describe());
            engine
        }
        None => engine,
    };
    let count = |chip: &SimChip| -> Vec<u64> {
        electrodes
            .iter()
            .map(|c| chip.lock().counts()[grid.index(*c)])
            .collect()
    };
    let before = count(&chip);
    let frame = Frame::of(electrodes.iter().copied());
    let start = Instant::now();
    let progress = super::progress::bar(u64::from(times), "firings");
    for k in 0..times {
        if let Some(wait) = (start + period * k).checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        if let Some(refusal) = engine.actuate(frame.clone())?.refused {
            return Err(CmdError::Refused(refusal));
        }
        progress.inc(1);
    }
    progress.finish_and_clear();
    engine.all_off()?;
    Ok(ActuateReport {
        electrodes: electrodes.to_vec(),
        times,
        before,
        after: count(&chip),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Runs `dmfb actuate`.
pub fn run(args: ActuateArgs) -> Result<(), CmdError> {
    let profile = args.profile.load()?;
    let r = actuate(
        &profile,
        &args.electrodes,
        args.times,
        Duration::from_millis(args.period_ms),
        args.store.choice(false, &args.profile.inputs())?.as_ref(),
    )?;
    if args.json.json {
        println!("{}", to_json(&r)?);
    } else {
        for (k, c) in r.electrodes.iter().enumerate() {
            println!("electrode {c}: {} -> {} actuations", r.before[k], r.after[k]);
        }
        println!("{} firings in {:.2} s, board all-off", r.times, r.seconds);
    }
    Ok(())
}
