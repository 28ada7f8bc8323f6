//! `dmfb eval`: every router on the same seeded tasks and the same initial wear, bucketed by
//! chip age as in the paper's Fig. 8 (`experiment::eval`), printed as a table or JSON. With
//! `--agents N` each task is a game of N droplets routed at once and its figure the makespan.

use super::args::{JsonArg, ModelArgs, ProfileArg, to_json};
use super::{CmdError, progress};
use crate::experiment::eval::{EvalReport, EvalSpec, RouterSummary, check, evaluate_checked};
use crate::route::RouterKind;
use clap::Args;

/// `dmfb eval`.
#[derive(Debug, Clone, Args)]
pub struct EvalArgs {
    #[command(flatten)]
    profile: ProfileArg,
    /// Comma-separated routers.
    #[arg(long, value_enum, default_value = "static,adaptive,oracle", value_delimiter = ',')]
    routers: Vec<RouterKind>,
    #[command(flatten)]
    models: ModelArgs,
    /// Tasks per seed.
    #[arg(long, allow_negative_numbers = true, default_value_t = 5000)]
    tasks: usize,
    /// Number of seeds (simulated chips).
    #[arg(long, allow_negative_numbers = true, default_value_t = 3)]
    seeds: usize,
    /// Base seed.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    seed: u64,
    /// Chip-age buckets (at most one per task).
    #[arg(long, allow_negative_numbers = true, default_value_t = 10)]
    buckets: usize,
    /// Fraction of degrading electrodes (overrides the profile).
    #[arg(long, allow_negative_numbers = true)]
    degrade_frac: Option<f64>,
    /// Droplets routed at once per task (a game; 1 to 8): the figure is the makespan.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    agents: usize,
    #[command(flatten)]
    json: JsonArg,
}

/// Renders an evaluation as a text table: one row per bucket, one column per router.
pub fn render_table(r: &EvalReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let unit = match r.agents {
        Some(n) => format!("games of {n} droplets"),
        None => "tasks".to_string(),
    };
    let _ = writeln!(
        s,
        "profile {}  {} {}  seeds {}  degrading {:.0}%",
        r.profile,
        unit,
        r.tasks,
        r.seeds,
        r.degrade_frac * 100.0
    );
    let _ = write!(s, "{:<14}", if r.agents.is_some() { "games" } else { "tasks" });
    for name in &r.order {
        let _ = write!(s, "{name:>12}");
    }
    s.push('\n');
    for (b, [a, z]) in r.buckets.iter().enumerate() {
        let _ = write!(s, "{:<14}", format!("{a}-{z}"));
        for name in &r.order {
            let _ = write!(s, "{:>12.2}", r.routers[name].mean_cycles_by_bucket[b]);
        }
        s.push('\n');
    }
    type Cell = fn(&RouterSummary) -> String;
    let rows: [(&str, Cell); 10] = [
        ("mean cycles", |x| format!("{:.2}", x.mean_cycles)),
        ("mean of done", |x| {
            x.mean_completed_makespan.map_or("-".into(), |b| format!("{b:.2}"))
        }),
        ("bound of all", |x| {
            x.mean_lower_bound.map_or("-".into(), |b| format!("{b:.2}"))
        }),
        ("refusals", |x| x.refusals.map_or("-".into(), |v| format!("{v:.0}"))),
        ("completion", |x| format!("{:.1}%", x.completion * 100.0)),
        ("of solvable", |x| {
            x.completion_of_solvable
                .map_or("-".into(), |c| format!("{:.1}%", c * 100.0))
        }),
        ("unsolvable", |x| match (x.unsolvable_games, x.undecided_games) {
            (Some(u), Some(d)) if d > 0.0 => format!("{u:.0}+{d:.0}?"),
            (Some(u), _) => format!("{u:.0}"),
            _ => "-".into(),
        }),
        ("failed moves", |x| format!("{:.0}", x.failed_moves)),
        ("violations", |x| format!("{}", x.violations)),
        ("updates", |x| {
            x.learning_updates.map_or("-".into(), |u| format!("{u:.0}"))
        }),
    ];
    for (label, f) in rows {
        if r.agents.is_none()
            && matches!(
                label,
                "mean of done" | "bound of all" | "refusals" | "of solvable" | "unsolvable"
            )
        {
            continue;
        }
        let _ = write!(s, "{label:<14}");
        for name in &r.order {
            let _ = write!(s, "{:>12}", f(&r.routers[name]));
        }
        s.push('\n');
    }
    s.push_str(&footnotes(r));
    s
}

/// The lines under the table: what the games' two means are, and discarded updates.
fn footnotes(r: &EvalReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    if r.agents.is_some() {
        let _ = writeln!(
            s,
            "mean of done: makespan over the completed games only (the easier ones), so it may sit \
             below bound of all, the mean lower bound (longest shortest path) over every game"
        );
    }
    for name in &r.order {
        if let Some(d) = r.routers[name].learning_discarded {
            let _ = writeln!(
                s,
                "{name}: {d} update(s) failed (weights not finite) and were discarded; it went on with the policy before each"
            );
        }
    }
    s
}

/// Runs `dmfb eval`.
pub fn run(args: EvalArgs) -> Result<(), CmdError> {
    let profile = args.profile.load()?;
    args.models.check_used_by(&args.routers)?;
    let total = (args.routers.len() as u64)
        .saturating_mul(args.seeds as u64)
        .saturating_mul(args.tasks as u64);
    // The bar counts every router's run of every task: say so, so the total reads right.
    let unit = if args.agents > 1 { "games" } else { "tasks" };
    let what = format!(
        "{unit} ({} routers × {} seeds × {})",
        args.routers.len(),
        args.seeds,
        args.tasks
    );
    let bar = progress::bar(total, &what);
    let cfg = EvalSpec {
        routers: args.routers,
        tasks: args.tasks,
        seeds: args.seeds,
        base_seed: args.seed,
        buckets: args.buckets,
        degrade_frac: args.degrade_frac,
        models: args.models.paths(),
        progress: progress::told(&bar),
        agents: args.agents,
    };
    check(&profile, &cfg)?;
    if args.buckets > args.tasks && args.tasks > 0 {
        eprintln!(
            "dmfb: --buckets {} is more than --tasks {}: one bucket per task",
            args.buckets, args.tasks
        );
    }
    let report = evaluate_checked(&profile, &cfg)?;
    bar.finish_and_clear();
    if args.json.json {
        println!("{}", to_json(&report)?);
    } else {
        print!("{}", render_table(&report));
    }
    Ok(())
}
