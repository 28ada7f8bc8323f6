//! `dmfb actuate`: fire a frame N times through the interlock on the simulator, for
//! degradation studies; counts before and after. It drives a chip, so the chip's wear is kept
//! in the bench store by default (`--no-store` keeps nothing).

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
    /// Time from one firing's start to the next, ms, at most 60 000 (default 0: back to back,
    /// as fast as the simulator fires; a bench holds each frame for the profile's
    /// drive.cycle_ms).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=60_000))]
    period_ms: u64,
    /// Drive one electrode below nominal while firing, ROW,COL:VPP (degradation injection; the
    /// profile's drive.lowering and wiring must allow it).
    #[arg(long)]
    lower: Option<crate::experiment::Lowered>,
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
    /// The period asked for between firings, ms (0: back to back).
    pub period_ms: u64,
    /// The electrode driven below nominal, and at what, if any.
    pub lowered: Option<(Coord, f64)>,
}

/// Fires `electrodes` `times` times through the engine (interlock included) on the simulator,
/// one cycle every `period`; with `store`, on the chip the store remembers (its counts go on
/// from where they were and are kept).
pub fn actuate(
    profile: &Profile,
    electrodes: &[Coord],
    times: u32,
    period: Duration,
    lower: Option<crate::experiment::Lowered>,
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
    if let Some(l) = lower {
        engine.set_voltage(l.at, l.vpp).map_err(|e| CmdError::BadArg {
            flag: "--lower",
            value: format!("{}:{}", l.at, l.vpp),
            reason: e.to_string(),
        })?;
    }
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
        period_ms: period.as_millis() as u64,
        lowered: lower.map(|l| (l.at, l.vpp)),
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
        args.lower,
        args.store.choice(true, &args.profile.inputs())?.as_ref(),
    )?;
    if args.json.json {
        println!("{}", to_json(&r)?);
    } else {
        for (k, c) in r.electrodes.iter().enumerate() {
            println!("electrode {c}: {} -> {} actuations", r.before[k], r.after[k]);
        }
        if let Some((c, vpp)) = r.lowered {
            println!("electrode {c} driven at {vpp} Vpp");
        }
        let period = match r.period_ms {
            0 => "back to back (no --period-ms)".to_string(),
            ms => format!("every {ms} ms"),
        };
        println!("{} firings {period} in {:.2} s, board all-off", r.times, r.seconds);
    }
    Ok(())
}
