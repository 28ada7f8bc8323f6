//! The command line (clap): `dmfb` opens the console; subcommands run headless. Exit codes:
//! 0 ok, 1 runtime failure, 2 bad input.

use crate::eval::{self, EvalConfig, RunConfig, RunError};
use crate::profile::{Profile, ProfileError};
use crate::tui::ConsoleOptions;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Bench console for digital microfluidic biochips.
#[derive(Debug, Parser)]
#[command(name = "dmfb", version, about)]
pub struct Cli {
    /// What to do; without a subcommand the console opens on the simulator.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Open the console.
    Tui {
        /// Chip profile (default: the embedded sim-10x10).
        #[arg(long)]
        profile: Option<PathBuf>,
        /// Backend: sim (the simulator) or pi (the bench).
        #[arg(long, default_value = "sim")]
        backend: String,
        /// Router: static, adaptive, oracle.
        #[arg(long, default_value = "adaptive")]
        router: String,
        /// ONNX policy for the rl router.
        #[arg(long)]
        model: Option<PathBuf>,
        /// Cycle period in ms (default: the profile's, at most 250 ms on the simulator).
        #[arg(long)]
        period_ms: Option<u64>,
    },
    /// Run N seeded routing tasks headless with one router.
    Sim {
        /// Chip profile (default: the embedded sim-10x10).
        #[arg(long)]
        profile: Option<PathBuf>,
        /// Router: static, adaptive, oracle.
        #[arg(long, default_value = "adaptive")]
        router: String,
        /// Number of routing tasks.
        #[arg(long, default_value_t = 100)]
        tasks: usize,
        /// Seed of wear, tasks and outcomes.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Fraction of degrading electrodes (overrides the profile).
        #[arg(long)]
        degrade_frac: Option<f64>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Compare routers on the same seeded tasks and wear (the paper's Fig. 8).
    Eval {
        /// Chip profile (default: the embedded sim-10x10).
        #[arg(long)]
        profile: Option<PathBuf>,
        /// Comma-separated routers.
        #[arg(long, default_value = "static,adaptive,oracle", value_delimiter = ',')]
        routers: Vec<String>,
        /// Tasks per seed.
        #[arg(long, default_value_t = 5000)]
        tasks: usize,
        /// Number of seeds (simulated chips).
        #[arg(long, default_value_t = 3)]
        seeds: usize,
        /// Base seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Chip-age buckets.
        #[arg(long, default_value_t = 10)]
        buckets: usize,
        /// Fraction of degrading electrodes (overrides the profile).
        #[arg(long)]
        degrade_frac: Option<f64>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Chip profile tools.
    Profile {
        /// What to do with a profile.
        #[command(subcommand)]
        action: ProfileAction,
    },
}

/// `dmfb profile …`.
#[derive(Debug, Subcommand)]
pub enum ProfileAction {
    /// Validate a profile: exit 0, or print what is wrong and where and exit 2.
    Check {
        /// The profile file.
        path: PathBuf,
    },
}

/// A failure with its exit code.
#[derive(Debug)]
pub struct Failure {
    /// 1 runtime, 2 bad input.
    pub code: i32,
    /// The message for stderr.
    pub message: String,
}

impl From<ProfileError> for Failure {
    fn from(e: ProfileError) -> Self {
        Failure {
            code: 2,
            message: e.to_string(),
        }
    }
}

impl From<RunError> for Failure {
    fn from(e: RunError) -> Self {
        let code = match e {
            RunError::Route(_) | RunError::Invalid(_) => 2,
            RunError::Engine(_) | RunError::Sim(_) => 1,
        };
        Failure {
            code,
            message: e.to_string(),
        }
    }
}

fn to_json<T: serde::Serialize>(v: &T) -> Result<String, Failure> {
    serde_json::to_string_pretty(v).map_err(|e| Failure {
        code: 1,
        message: format!("cannot encode JSON: {e}"),
    })
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        None => crate::tui::run_console(ConsoleOptions {
            profile: None,
            backend: "sim",
            router: "adaptive",
            period_ms: None,
        }),
        Some(Command::Tui {
            profile,
            backend,
            router,
            model,
            period_ms,
        }) => {
            if let Some(m) = model {
                return Err(Failure {
                    code: 2,
                    message: format!(
                        "--model '{}': the rl router is not part of this build yet; use --router static|adaptive|oracle",
                        m.display()
                    ),
                });
            }
            crate::tui::run_console(ConsoleOptions {
                profile: profile.as_deref(),
                backend: &backend,
                router: &router,
                period_ms,
            })
        }
        Some(Command::Sim {
            profile,
            router,
            tasks,
            seed,
            degrade_frac,
            json,
        }) => {
            let profile = Profile::load_or_default(profile.as_deref())?;
            let mut cfg = RunConfig::for_profile(&profile, tasks, seed);
            cfg.degrade_frac = degrade_frac;
            let r = eval::run_routing(&profile, &router, &cfg)?;
            if json {
                println!("{}", to_json(&r)?);
            } else {
                println!(
                    "{}: {} tasks, {} completed, {} cycles ({:.2} per task, shortest {:.2}), {} failed moves, {} violations",
                    r.router,
                    r.tasks,
                    r.completed,
                    r.cycles_total,
                    r.mean_cycles,
                    r.mean_shortest_path,
                    r.failed_moves,
                    r.violations
                );
            }
            Ok(())
        }
        Some(Command::Eval {
            profile,
            routers,
            tasks,
            seeds,
            seed,
            buckets,
            degrade_frac,
            json,
        }) => {
            let profile = Profile::load_or_default(profile.as_deref())?;
            let cfg = EvalConfig {
                routers,
                tasks,
                seeds,
                base_seed: seed,
                buckets,
                degrade_frac,
            };
            let report = eval::evaluate(&profile, &cfg)?;
            if json {
                println!("{}", to_json(&report)?);
            } else {
                print!("{}", eval::render_table(&report));
            }
            Ok(())
        }
        Some(Command::Profile {
            action: ProfileAction::Check { path },
        }) => {
            let p = Profile::load(&path)?;
            println!(
                "{}: ok ({}x{} electrodes, {} reservoirs, {} modules)",
                path.display(),
                p.grid.rows,
                p.grid.cols,
                p.reservoirs.len(),
                p.modules.len()
            );
            Ok(())
        }
    }
}
