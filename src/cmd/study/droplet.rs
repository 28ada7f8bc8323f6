//! `dmfb study droplet`: shuttle a droplet over one electrode at a chosen drive, record each move
//! it governs with its count, and fit the wear rate (`crate::study`); the points, the fitted
//! curve (CSV and PNG) and, if asked, the law into a profile.

use super::output;
use crate::chip::Coord;
use crate::cmd::CmdError;
use crate::cmd::args::{JsonArg, ProfileArg, to_json};
use crate::cmd::store::StoreArgs;
use crate::engine::{Engine, backend};
use crate::route::RouterKind;
use crate::store::{RunInfo, attach};
use crate::study::droplet::{Observation, ShuttleError, shuttle};
use crate::study::plot::Plot;
use crate::study::{DecayFit, fit_moves};
use clap::Args;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `dmfb study droplet`.
#[derive(Debug, Clone, Args)]
pub struct DropletArgs {
    #[command(flatten)]
    profile: ProfileArg,
    /// The studied electrode, ROW,COL.
    #[arg(long)]
    electrode: Coord,
    /// The neighbour the droplet shuttles to (default: the first free neighbour).
    #[arg(long)]
    partner: Option<Coord>,
    /// Drive of the studied electrode, Vpp (default: the profile's drive.vpp; the simulated
    /// chip answers to either through simulator.full_force_vpp).
    #[arg(long, allow_negative_numbers = true)]
    vpp: Option<f64>,
    /// Moves off (or onto) the electrode to observe, 20 to 1 000 000.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(20..=1_000_000))]
    moves: u64,
    /// Seed of the simulated chip.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The c to give τ at (τ and c are not told apart by the data; default 500, the health
    /// estimate's).
    #[arg(long, allow_negative_numbers = true, default_value_t = 500.0)]
    c: f64,
    /// Folder for points.csv (count, moved), fit.csv (count, fitted, low, high) and fit.png.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the fitted tau's 95% interval at --c into this profile's [simulator] section
    /// (comments and other keys kept).
    #[arg(long)]
    write_profile: Option<PathBuf>,
    #[command(flatten)]
    store: StoreArgs,
    #[command(flatten)]
    json: JsonArg,
}

/// What a droplet study found.
#[derive(Debug, Clone, Serialize)]
pub struct DropletStudy {
    /// The studied electrode.
    pub electrode: Coord,
    /// Its shuttle partner.
    pub partner: Coord,
    /// Its drive, Vpp.
    pub vpp: f64,
    /// (V/Va)².
    pub force: f64,
    /// Moves observed.
    pub observed: usize,
    /// Of those, failed.
    pub failed: usize,
    /// The fit.
    pub fit: DecayFit,
}

/// Runs `dmfb study droplet`.
pub fn run(a: DropletArgs) -> Result<(), CmdError> {
    let store = a.store.path(false);
    let store_input: Vec<(&str, &Path)> = store.iter().map(|s| ("--store", s.as_path())).collect();
    let mut inputs = a.profile.inputs();
    inputs.extend(store_input.iter().copied());
    if let Some(path) = &a.write_profile {
        // The fit may be written into the studied profile itself (an edit in place).
        crate::files::Output::new("--write-profile", path, &store_input)?;
        crate::profile::Profile::load(path)?;
    }
    inputs.extend(a.write_profile.iter().map(|p| ("--write-profile", p.as_path())));
    let out = a.out.as_deref().map(|d| output::OutDir::new(d, &inputs)).transpose()?;
    let profile = a.profile.load()?;
    let grid = profile.grid();
    let blocked = profile.fixed_blocked();
    let free = |c: Coord| grid.is_electrode(c) && !blocked[grid.index(c)];
    if !free(a.electrode) {
        return Err(bad("--electrode", a.electrode, "must be a free electrode of the chip"));
    }
    let partner = match a.partner {
        Some(p) if free(p) && p.manhattan(a.electrode) == 1 => p,
        Some(p) => return Err(bad("--partner", p, "must be a free electrode next to --electrode")),
        None => grid
            .neighbours(a.electrode)
            .map(|(_, c)| c)
            .find(|&c| free(c))
            .ok_or_else(|| bad("--electrode", a.electrode, "has no free neighbour to shuttle to"))?,
    };
    if !(a.c.is_finite() && a.c > 0.0) {
        return Err(bad("--c", a.c, "must be a positive number"));
    }
    let vpp = a.vpp.unwrap_or(profile.drive.vpp);
    let router = RouterKind::Static.build(None, grid.rows(), grid.cols(), true)?;
    let (engine, chip) = backend::simulated(profile.clone(), &profile.simulator, a.seed, router)?;
    let mut engine = open_store(&a, engine)?;
    engine
        .set_voltage(a.electrode, vpp)
        .map_err(|e| bad("--vpp", vpp, &e.to_string()))?;
    chip.lock().place(partner).map_err(crate::experiment::RunError::from)?;
    engine.resync()?;
    let obs = shuttle(&mut engine, a.electrode, partner, a.moves as usize, 50 * a.moves).map_err(shuttle_error)?;
    drop(engine);
    // The simulated chip answers to the drive itself, the profile's or --vpp (one source).
    let force = profile.simulator.force(vpp);
    let points: Vec<(u64, bool)> = obs.iter().map(|o| (o.count, o.moved)).collect();
    let fit = fit_moves(&points, force, a.c).map_err(ShuttleError::from)?;
    let study = DropletStudy {
        electrode: a.electrode,
        partner,
        vpp,
        force,
        observed: obs.len(),
        failed: obs.iter().filter(|o| !o.moved).count(),
        fit,
    };
    if let Some(dir) = &out {
        write_outputs(dir, &obs, &study)?;
    }
    if let Some(path) = &a.write_profile {
        output::write_profile(path, study.fit.tau_ci, study.fit.c)?;
    }
    print(&study, a.json.json)
}

fn open_store(a: &DropletArgs, engine: Engine) -> Result<Engine, CmdError> {
    let Some(choice) = a.store.choice(false, &a.profile.inputs())? else {
        return Ok(engine);
    };
    let info = RunInfo {
        command: "study droplet".into(),
        seed: Some(a.seed),
        ..RunInfo::default()
    };
    let (engine, session) = attach(&choice, "sim", &info, engine)?;
    eprintln!("{}", session.describe());
    Ok(engine)
}

fn shuttle_error(e: ShuttleError) -> CmdError {
    match e {
        ShuttleError::Engine(e) => CmdError::Engine(e),
        other => CmdError::Study(other),
    }
}

fn bad(flag: &'static str, value: impl ToString, reason: &str) -> CmdError {
    CmdError::BadArg {
        flag,
        value: value.to_string(),
        reason: reason.into(),
    }
}

fn print(s: &DropletStudy, json: bool) -> Result<(), CmdError> {
    if json {
        println!("{}", to_json(s)?);
        return Ok(());
    }
    println!(
        "electrode {} (shuttled with {}) at {} Vpp: {} moves, {} failed",
        s.electrode, s.partner, s.vpp, s.observed, s.failed
    );
    println!("{}", output::fit_line(&s.fit));
    Ok(())
}

/// points.csv, fit.csv and fit.png in `dir`.
fn write_outputs(dir: &output::OutDir, obs: &[Observation], s: &DropletStudy) -> Result<(), CmdError> {
    dir.file("points.csv")?.write(|w| write_points(w, obs))?;
    let top = obs.iter().map(|o| o.count).max().unwrap_or(0);
    output::write_fit_csv(dir, &s.fit, s.force, top)?;
    let plot = Plot {
        title: format!("Droplet study: electrode {} at {} Vpp", s.electrode, s.vpp),
        x_label: "actuation count".into(),
        y_label: "moves that succeeded".into(),
        series: vec![crate::study::plot::Points {
            label: format!("electrode {}: observed rate (25 bins)", s.electrode),
            points: success_rates(obs, 25),
        }],
        curve: output::curve(&s.fit, s.force, top),
        fit_note: output::fit_note(&s.fit),
    };
    output::write_plot(dir, &plot)
}

fn write_points(points: &mut dyn Write, obs: &[Observation]) -> std::io::Result<()> {
    writeln!(points, "count,moved")?;
    for o in obs {
        writeln!(points, "{},{}", o.count, u8::from(o.moved))?;
    }
    Ok(())
}

/// The share of moves that succeeded in each of `bins` equal runs of observations, at their
/// mean count.
fn success_rates(obs: &[Observation], bins: usize) -> Vec<(f64, f64)> {
    let per = obs.len().div_ceil(bins.max(1)).max(1);
    obs.chunks(per)
        .map(|c| {
            let n = c.len() as f64;
            let count = c.iter().map(|o| o.count as f64).sum::<f64>() / n;
            (count, c.iter().filter(|o| o.moved).count() as f64 / n)
        })
        .collect()
}
