//! `dmfb assay check|run|import`: validate a protocol against a chip, run it (on the simulator,
//! through the camera pipeline, or on the bench), and import MFSim assay graphs.

use super::CmdError;
use super::args::{JsonArg, ModelArgs, ProfileArg, to_json};
use crate::assay::{AssayReport, Executor, Plan, Protocol, mfsim};
use crate::engine::{Engine, backend};
use crate::experiment::Lowered;
use crate::profile::Profile;
use crate::route::RouterKind;
use crate::vision::synth::Conditions;
use clap::{Args, Subcommand};
use std::path::PathBuf;

/// What to do with a protocol.
#[derive(Debug, Subcommand)]
pub enum AssayAction {
    /// Check a protocol against a chip: names, volumes, reservoirs and modules.
    Check(CheckArgs),
    /// Run a protocol on the simulated chip (on the bench, load it in the console: `dmfb tui --backend pi --protocol P`).
    ///
    /// A simulation: nothing is kept unless --store is given, so a seed always gives the same
    /// run.
    Run(RunArgs),
    /// Convert an MFSim assay graph (NODE/EDGE lines) into a protocol file.
    Import(ImportArgs),
}

/// `dmfb assay check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// The protocol file (TOML).
    pub protocol: PathBuf,
    #[command(flatten)]
    profile: ProfileArg,
    #[command(flatten)]
    json: JsonArg,
}

/// `dmfb assay run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The protocol file (TOML).
    pub protocol: PathBuf,
    #[command(flatten)]
    profile: ProfileArg,
    /// The router for every transport.
    #[arg(long, value_enum, default_value_t = RouterKind::Adaptive)]
    router: RouterKind,
    #[command(flatten)]
    models: ModelArgs,
    /// Seed of the simulated chip's wear and move outcomes (and the detector's noise).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    seed: u64,
    /// Fraction of degrading electrodes (overrides the profile; simulator only).
    #[arg(long, allow_negative_numbers = true)]
    degrade_frac: Option<f64>,
    /// Drive one electrode below nominal, ROW,COL:VPP (degradation injection).
    #[arg(long)]
    lower: Option<Lowered>,
    /// Runs back to back on the same chip (wear carries over; the chip is cleared between).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    runs: usize,
    /// See the simulated droplets through the camera pipeline (rendered frames and the
    /// detector) instead of reading them from the simulator.
    #[arg(long)]
    camera: bool,
    /// Print the run's log (steps started and done, stalls, merges, refusals) on stderr.
    #[arg(long)]
    log: bool,
    /// Print the schedule a healthy simulated chip gives, actuating nothing.
    #[arg(long)]
    dry_run: bool,
    #[command(flatten)]
    store: super::store::StoreArgs,
    #[command(flatten)]
    json: JsonArg,
}

/// `dmfb assay import`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The MFSim assay file.
    pub file: PathBuf,
    #[command(flatten)]
    profile: ProfileArg,
    /// Where to write the protocol (TOML).
    #[arg(long)]
    out: PathBuf,
}

/// Runs an assay subcommand.
pub fn run(action: AssayAction) -> Result<(), CmdError> {
    match action {
        AssayAction::Check(a) => check(a),
        AssayAction::Run(a) => run_assay(a),
        AssayAction::Import(a) => import(a),
    }
}

fn check(a: CheckArgs) -> Result<(), CmdError> {
    let profile = a.profile.load()?;
    let plan = Plan::new(&Protocol::load(&a.protocol)?, &profile)?;
    if a.json.json {
        println!("{}", to_json(&plan)?);
        return Ok(());
    }
    println!(
        "{}: {} steps, {} droplets, fits chip {}",
        plan.file,
        plan.steps.len(),
        plan.droplets.len(),
        plan.chip
    );
    for s in &plan.steps {
        let after: Vec<String> = s.deps.iter().map(|d| (d + 1).to_string()).collect();
        let after = if after.is_empty() {
            String::new()
        } else {
            format!("  (after {})", after.join(", "))
        };
        println!("  {:>3}  {:<9} {}{after}", s.number, s.op.name(), s.label);
    }
    Ok(())
}

/// Most back-to-back runs.
const MAX_RUNS: usize = 1000;

fn run_assay(a: RunArgs) -> Result<(), CmdError> {
    let profile = a.profile.load()?;
    let plan = Plan::new(&Protocol::load(&a.protocol)?, &profile)?;
    a.models.check_used_by(&[a.router])?;
    if !(1..=MAX_RUNS).contains(&a.runs) {
        return Err(CmdError::BadArg {
            flag: "--runs",
            value: a.runs.to_string(),
            reason: format!("must be between 1 and {MAX_RUNS}"),
        });
    }
    let (mut engine, chip) = open_engine(&profile, &a)?;
    let mut reports = Vec::with_capacity(a.runs);
    for _ in 0..a.runs {
        chip.lock().clear_droplets();
        engine.resync()?;
        let mut ex = Executor::new(&plan, &engine, Some(a.seed));
        if let Some(l) = a.lower {
            ex = ex.watching(l.at);
        }
        reports.push(run_one(&mut ex, &mut engine, a.log)?);
    }
    print_reports(&reports, &a)?;
    match reports.iter().find(|r| !r.completed) {
        Some(r) => Err(CmdError::AssayIncomplete(
            r.failure.clone().unwrap_or_else(|| "stopped".into()),
        )),
        None => Ok(()),
    }
}

/// Runs one executor to its end, printing its log on stderr when asked; all-off at the end.
fn run_one(ex: &mut Executor, engine: &mut Engine, log: bool) -> Result<AssayReport, CmdError> {
    while !ex.finished() {
        if let Err(e) = ex.step(engine) {
            let _ = engine.all_off();
            return Err(e.into());
        }
        let lines = ex.take_log();
        if log {
            lines.iter().for_each(|l| eprintln!("{l}"));
        }
    }
    engine.all_off()?;
    Ok(ex.report(engine))
}

/// The simulated engine for a run (healthy for a dry run), with the lowered electrode set.
fn open_engine(profile: &Profile, a: &RunArgs) -> Result<(Engine, crate::board::SimChip), CmdError> {
    let mut spec = profile.simulator.clone();
    if let Some(f) = a.degrade_frac {
        if !(0.0..=1.0).contains(&f) {
            return Err(CmdError::BadArg {
                flag: "--degrade-frac",
                value: f.to_string(),
                reason: "must be between 0 and 1".into(),
            });
        }
        spec.degrade_frac = f;
    }
    if a.dry_run {
        spec.degrade_frac = 0.0;
    }
    let (rows, cols) = (profile.grid.rows, profile.grid.cols);
    let router = a.router.build(a.models.for_router(a.router), rows, cols, true)?;
    let (engine, chip) = if a.camera {
        backend::simulated_camera(profile.clone(), &spec, a.seed, router, Conditions::default()).map_err(|e| {
            CmdError::InFile {
                path: profile.source.clone(),
                reason: e.to_string(),
            }
        })?
    } else {
        backend::simulated(profile.clone(), &spec, a.seed, router)?
    };
    let mut inputs = a.profile.inputs();
    inputs.push(("PROTOCOL", a.protocol.as_path()));
    inputs.extend(a.models.inputs());
    let mut engine = match a.store.choice(false, &inputs)?.filter(|_| !a.dry_run) {
        Some(choice) => attach_store(&choice, a, engine)?,
        None => engine,
    };
    if let Some(l) = a.lower.filter(|_| !a.dry_run) {
        engine.set_voltage(l.at, l.vpp).map_err(|e| CmdError::BadArg {
            flag: "--lower",
            value: format!("{}:{}", l.at, l.vpp),
            reason: e.to_string(),
        })?;
    }
    Ok((engine, chip))
}

/// The engine on its chip in the store (`--store`): the chip's wear restored, the run recorded.
fn attach_store(choice: &crate::store::StoreChoice, a: &RunArgs, engine: Engine) -> Result<Engine, CmdError> {
    let info = crate::store::RunInfo {
        command: "assay run".into(),
        router: Some(a.router.to_string()),
        model: a.models.for_router(a.router).map(PathBuf::from),
        protocol: Some(a.protocol.clone()),
        seed: Some(a.seed),
    };
    let (engine, session) = crate::store::attach(choice, "sim", &info, engine)?;
    eprintln!("{}", session.describe());
    if let Some(w) = &session.warning {
        eprintln!("warning: {w}");
    }
    Ok(engine)
}

fn print_reports(reports: &[AssayReport], a: &RunArgs) -> Result<(), CmdError> {
    if a.json.json {
        let v = if reports.len() == 1 {
            serde_json::to_value(&reports[0])?
        } else {
            serde_json::to_value(reports)?
        };
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    if a.dry_run {
        println!("dry run: the schedule on a healthy simulated chip; nothing was actuated");
    }
    for (k, r) in reports.iter().enumerate() {
        if reports.len() > 1 {
            println!("run {}:", k + 1);
        }
        print!("{}", render_report(r));
    }
    Ok(())
}

/// The report as a table of steps, the totals and the readings.
pub fn render_report(r: &AssayReport) -> String {
    let mut out = format!("{} on {} with {}\n", r.protocol, r.chip, r.router);
    out += "  step  op         state     start    end  cycles  failed  routes  label\n";
    for s in &r.steps {
        let at = |c: Option<u64>| c.map_or("-".to_string(), |c| c.to_string());
        out += &format!(
            "  {:>4}  {:<9}  {:<8} {:>6} {:>6}  {:>6}  {:>6}  {:>6}  {}\n",
            s.number,
            s.op,
            s.state.name(),
            at(s.start_cycle),
            at(s.end_cycle),
            s.cycles,
            s.failed_moves,
            s.routing_tasks,
            s.label
        );
    }
    out += &format!(
        "  total: {} cycles, {} routing tasks, {} failed moves, {} retries, {} stalls, {} refusals: {}\n",
        r.total_cycles,
        r.routing_tasks,
        r.failed_moves,
        r.retries,
        r.stalls,
        r.refusals,
        if r.completed {
            "completed".to_string()
        } else {
            format!("NOT completed ({})", r.failure.clone().unwrap_or_default())
        }
    );
    if let Some(w) = &r.watch {
        out += &format!(
            "  electrode {}: {} failed moves off it (first at cycle {}), {} visits, {} after the first failure\n",
            w.at,
            w.failures,
            w.first_failure_cycle.map_or("-".into(), |c| c.to_string()),
            w.visits,
            w.visits_after_failure
        );
    }
    for x in &r.readings {
        let signal = x.signal.map_or(String::new(), |s| format!(", signal {s:.3}"));
        let shares: Vec<String> = x.shares.iter().map(|(k, v)| format!("{k} {:.0}%", v * 100.0)).collect();
        out += &format!(
            "  reading (step {}): {} at {}: {}{signal}\n",
            x.step,
            x.droplet,
            x.at,
            shares.join(", ")
        );
    }
    out
}

fn import(a: ImportArgs) -> Result<(), CmdError> {
    let mut inputs = vec![("FILE", a.file.as_path())];
    inputs.extend(a.profile.profile.as_deref().map(|p| ("--profile", p)));
    let out = crate::files::Output::new("--out", &a.out, &inputs)?;
    let profile = a.profile.load()?;
    let text = std::fs::read_to_string(&a.file).map_err(CmdError::read(&a.file))?;
    let source = a.file.display().to_string();
    let imported = mfsim::import(&text, &source, &profile)?;
    let protocol = Protocol::from_toml(&imported.toml, &format!("{source} (as imported)"))?;
    Plan::new(&protocol, &profile)?;
    out.write_bytes(imported.toml.as_bytes())?;
    for note in &imported.notes {
        eprintln!("note: not mapped: {note}");
    }
    eprintln!("wrote {} ({} steps)", a.out.display(), protocol.steps.len());
    Ok(())
}
