//! The command line (clap): `dmfb` opens the console; subcommands run headless. Exit codes:
//! 0 ok, 1 runtime failure, 2 bad input.

use crate::bench;
use crate::eval::{self, EvalConfig, Models, RunConfig, RunError};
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
        /// Router: static, adaptive, oracle, rl, rl-raw, rl-online, rl-health, rl-twin.
        #[arg(long, default_value = "adaptive")]
        router: String,
        /// ONNX policy for the rl, rl-raw, rl-online, rl-health or rl-twin router.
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
        /// Router: static, adaptive, oracle, rl, rl-raw, rl-online, rl-health, rl-twin.
        #[arg(long, default_value = "adaptive")]
        router: String,
        /// ONNX policy for rl, rl-raw and rl-online (default: the smallest fitting models/rl-NxN.onnx;
        /// rl-online also needs the checkpoint beside it).
        #[arg(long)]
        model: Option<PathBuf>,
        /// ONNX policy for rl-health and rl-twin (default: models/rl-health-NxN.onnx; rl-twin also
        /// needs the checkpoint beside it).
        #[arg(long)]
        health_model: Option<PathBuf>,
        /// Number of routing tasks.
        #[arg(long, default_value_t = 100)]
        tasks: usize,
        /// Drive one electrode below nominal, ROW,COL:VPP (degradation injection); the JSON then
        /// lists the tasks whose droplet passed over it.
        #[arg(long)]
        lower: Option<String>,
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
        /// ONNX policy for rl, rl-raw and rl-online (default: the smallest fitting models/rl-NxN.onnx;
        /// rl-online also needs the checkpoint beside it).
        #[arg(long)]
        model: Option<PathBuf>,
        /// ONNX policy for rl-health and rl-twin (default: models/rl-health-NxN.onnx; rl-twin also
        /// needs the checkpoint beside it).
        #[arg(long)]
        health_model: Option<PathBuf>,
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
    /// Train a routing policy with PPO and export it as ONNX.
    Train {
        /// Model input side (serves chips up to this size).
        #[arg(long)]
        size: usize,
        /// Environment steps.
        #[arg(long, default_value_t = 300_000)]
        steps: u64,
        /// Output model, e.g. models/rl-10x10.onnx (sidecar, curve and checkpoint beside it).
        #[arg(long)]
        out: PathBuf,
        /// Observation channels: 3 (rl) or 4 with the health channel (rl-health).
        #[arg(long, default_value_t = 3)]
        channels: usize,
        /// Wear while training: healthy, degrading, randomised.
        #[arg(long, default_value = "healthy")]
        wear: String,
        /// Seed of the tasks, the wear and the initial weights (a seed fixes the run).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Evaluate and checkpoint every this many steps.
        #[arg(long, default_value_t = 20_000)]
        eval_every: u64,
        /// Continue from the checkpoint beside --out.
        #[arg(long)]
        resume: bool,
        /// Learning rate of PPO (the paper's default 2.5e-4).
        #[arg(long, default_value_t = 2.5e-4)]
        lr: f64,
        /// Imitate the expected-cost teacher (shortest paths; with 4 channels, around worn
        /// electrodes) for the first this many steps, then PPO (0: PPO from the start).
        #[arg(long, default_value_t = 0)]
        imitate_steps: u64,
        /// Learning rate while imitating.
        #[arg(long, default_value_t = 1e-3)]
        imitate_lr: f64,
        /// Stop each PPO rollout's epochs once the policy's mean KL passes this (stable-baselines'
        /// target_kl); default: all epochs.
        #[arg(long)]
        target_kl: Option<f32>,
        /// Smallest chip side trained on (half the environments run smaller chips, padded), so
        /// the model serves smaller chips too; default: --size only.
        #[arg(long)]
        min_chip: Option<usize>,
    },
    /// Fire electrodes N times for degradation studies (counts before and after).
    Actuate {
        /// Chip profile (default: the embedded sim-10x10).
        #[arg(long)]
        profile: Option<PathBuf>,
        /// Electrode ROW,COL (repeat for a frame of several).
        #[arg(long = "electrode", required = true)]
        electrodes: Vec<String>,
        /// Times to fire.
        #[arg(long, default_value_t = 1)]
        times: u32,
        /// Period between firings, ms (the board holds each for the profile's cycle).
        #[arg(long, default_value_t = 0)]
        period_ms: u64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Detect droplets in one camera image.
    Detect {
        /// Chip profile (its [camera] corners register the array).
        #[arg(long)]
        profile: Option<PathBuf>,
        /// The image (PNG or JPEG).
        #[arg(long)]
        image: PathBuf,
        /// A frame of the empty chip to compare with (default: single-frame mode).
        #[arg(long)]
        reference: Option<PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Render a synthetic camera frame of the simulated chip.
    Render {
        /// Chip profile.
        #[arg(long)]
        profile: Option<PathBuf>,
        /// Droplet at ROW,COL (repeatable; dyed and clear alternate).
        #[arg(long = "droplet")]
        droplets: Vec<String>,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
        /// Seed of light, glare and noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Even light, no glare.
        #[arg(long)]
        plain: bool,
    },
    /// Find (or set) the array's corners in a camera frame and write them into a profile.
    Calibrate {
        /// Chip profile to update.
        #[arg(long)]
        profile: PathBuf,
        /// A camera frame of the chip.
        #[arg(long)]
        image: PathBuf,
        /// Corners "x,y;x,y;x,y;x,y" (TL, TR, BR, BL) instead of finding them.
        #[arg(long)]
        corners: Option<String>,
        /// Where to write the updated profile (default: print it).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Where to write the frame with the registered grid drawn on it.
        #[arg(long)]
        overlay: Option<PathBuf>,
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

fn parse_corners(text: &str) -> Result<[[f64; 2]; 4], String> {
    let pts: Vec<[f64; 2]> = text
        .split(';')
        .map(|p| {
            let (x, y) = p
                .split_once(',')
                .ok_or_else(|| format!("--corners: '{p}' is not x,y"))?;
            let f = |v: &str| {
                v.trim()
                    .parse::<f64>()
                    .map_err(|_| format!("--corners: '{v}' is not a number"))
            };
            Ok([f(x)?, f(y)?])
        })
        .collect::<Result<_, String>>()?;
    pts.try_into()
        .map_err(|v: Vec<[f64; 2]>| format!("--corners needs 4 points (TL;TR;BR;BL), got {}", v.len()))
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        None => crate::tui::run_console(ConsoleOptions {
            profile: None,
            backend: "sim",
            router: "adaptive",
            model: None,
            period_ms: None,
        }),
        Some(Command::Tui {
            profile,
            backend,
            router,
            model,
            period_ms,
        }) => crate::tui::run_console(ConsoleOptions {
            profile: profile.as_deref(),
            backend: &backend,
            router: &router,
            model: model.as_deref(),
            period_ms,
        }),
        Some(Command::Sim {
            profile,
            router,
            model,
            health_model,
            tasks,
            lower,
            seed,
            degrade_frac,
            json,
        }) => {
            let profile = Profile::load_or_default(profile.as_deref())?;
            let mut cfg = RunConfig::for_profile(&profile, tasks, seed);
            cfg.degrade_frac = degrade_frac;
            if let Some(text) = lower {
                let bad = |m: String| Failure { code: 2, message: m };
                let (at, vpp) = text
                    .split_once(':')
                    .ok_or_else(|| bad(format!("--lower '{text}' is not ROW,COL:VPP")))?;
                let vpp: f64 = vpp
                    .trim()
                    .parse()
                    .map_err(|_| bad(format!("--lower '{text}': '{vpp}' is not a voltage")))?;
                cfg.lowered = Some((bench::parse_coord(at).map_err(bad)?, vpp));
            }
            cfg.models = Models {
                rl: model,
                rl_health: health_model,
            };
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
            model,
            health_model,
            tasks,
            seeds,
            seed,
            buckets,
            degrade_frac,
            json,
        }) => {
            let profile = Profile::load_or_default(profile.as_deref())?;
            let models = Models {
                rl: model,
                rl_health: health_model,
            };
            let cfg = EvalConfig {
                routers,
                tasks,
                seeds,
                base_seed: seed,
                buckets,
                degrade_frac,
                models,
            };
            let report = eval::evaluate(&profile, &cfg)?;
            if json {
                println!("{}", to_json(&report)?);
            } else {
                print!("{}", eval::render_table(&report));
            }
            Ok(())
        }
        Some(Command::Train {
            size,
            steps,
            out,
            channels,
            wear,
            seed,
            eval_every,
            resume,
            lr,
            imitate_steps,
            imitate_lr,
            target_kl,
            min_chip,
        }) => {
            let bad = |m: String| Failure { code: 2, message: m };
            if !(5..=64).contains(&size) {
                return Err(bad(format!("--size '{size}' must be between 5 and 64")));
            }
            if channels != 3 && channels != 4 {
                return Err(bad(format!("--channels '{channels}' must be 3 or 4")));
            }
            let wear = crate::rl::train::wear_mode(&wear).map_err(bad)?;
            let min_chip = min_chip.unwrap_or(size);
            if !(3..=size).contains(&min_chip) {
                return Err(bad(format!(
                    "--min-chip '{min_chip}' must be between 3 and --size ({size})"
                )));
            }
            let command: Vec<String> = std::iter::once("dmfb".to_string())
                .chain(std::env::args().skip(1))
                .collect();
            let spec = crate::rl::ppo::TrainSpec {
                size,
                channels,
                wear,
                steps,
                seed,
                eval_every: eval_every.max(1),
                imitate_steps,
                min_chip,
            };
            let last = crate::rl::train::train(
                spec,
                crate::rl::ppo::PpoConfig {
                    lr,
                    imitate_lr,
                    target_kl,
                    ..Default::default()
                },
                &out,
                resume,
                &command.join(" "),
            )
            .map_err(|m| Failure { code: 1, message: m })?;
            println!(
                "{}: {} steps, greedy success {:.1}%, path length x{:.3} of shortest",
                out.display(),
                last.steps,
                last.success * 100.0,
                last.path_ratio
            );
            Ok(())
        }
        Some(Command::Actuate {
            profile,
            electrodes,
            times,
            period_ms,
            json,
        }) => {
            let profile = Profile::load_or_default(profile.as_deref())?;
            let bad = |m: String| Failure { code: 2, message: m };
            let coords = bench::parse_coords(&electrodes).map_err(bad)?;
            let r =
                bench::actuate(&profile, &coords, times, std::time::Duration::from_millis(period_ms)).map_err(bad)?;
            if json {
                println!("{}", to_json(&r)?);
            } else {
                for (k, c) in r.electrodes.iter().enumerate() {
                    println!("electrode {c}: {} -> {} actuations", r.before[k], r.after[k]);
                }
                println!("{} firings in {:.2} s, board all-off", r.times, r.seconds);
            }
            Ok(())
        }
        Some(Command::Detect {
            profile,
            image,
            reference,
            json,
        }) => {
            let profile = Profile::load_or_default(profile.as_deref())?;
            let d =
                bench::detect(&profile, &image, reference.as_deref()).map_err(|m| Failure { code: 2, message: m })?;
            if json {
                println!("{}", to_json(&d)?);
            } else {
                print!("{}", bench::picture(&d));
                for x in &d.droplets {
                    println!("droplet at {} (confidence {:.2})", x.pos, x.confidence);
                }
                if !d.ambiguous.is_empty() {
                    let cells: Vec<String> = d.ambiguous.iter().map(|c| c.to_string()).collect();
                    println!("ambiguous: {}", cells.join(" "));
                }
            }
            Ok(())
        }
        Some(Command::Render {
            profile,
            droplets,
            out,
            seed,
            plain,
        }) => {
            let profile = Profile::load_or_default(profile.as_deref())?;
            let bad = |m: String| Failure { code: 2, message: m };
            let coords = bench::parse_coords(&droplets).map_err(bad)?;
            let grid = profile.grid();
            if let Some(c) = coords.iter().find(|c| !grid.is_electrode(**c)) {
                return Err(bad(format!("--droplet {c} is not an electrode of {}", profile.name)));
            }
            let img = bench::render_frame(&profile, &coords, seed, plain).map_err(bad)?;
            img.save(&out).map_err(|e| Failure {
                code: 1,
                message: format!("{}: {e}", out.display()),
            })?;
            println!(
                "{}: {}x{} frame, {} droplets",
                out.display(),
                img.width(),
                img.height(),
                coords.len()
            );
            Ok(())
        }
        Some(Command::Calibrate {
            profile,
            image,
            corners,
            out,
            overlay,
        }) => {
            let bad = |m: String| Failure { code: 2, message: m };
            let p = Profile::load(&profile)?;
            let frame = crate::vision::source::load_image(&image).map_err(|e| bad(e.to_string()))?;
            let corners = match corners {
                Some(text) => parse_corners(&text).map_err(bad)?,
                None => bench::find_corners(&frame).map_err(|m| bad(format!("{}: {m}", image.display())))?,
            };
            let reg = crate::vision::register::Registration::from_corners(corners, p.grid.rows, p.grid.cols)
                .map_err(|e| bad(e.to_string()))?;
            if let Some(o) = overlay {
                bench::overlay(&frame, &reg).save(&o).map_err(|e| Failure {
                    code: 1,
                    message: format!("{}: {e}", o.display()),
                })?;
                eprintln!("grid overlay written to {}", o.display());
            }
            let text = std::fs::read_to_string(&profile).map_err(|e| bad(format!("{}: {e}", profile.display())))?;
            let updated = bench::with_corners(&text, corners, [frame.width(), frame.height()]).map_err(bad)?;
            Profile::from_toml(&updated, &profile.display().to_string())?;
            match out {
                Some(o) => {
                    std::fs::write(&o, &updated).map_err(|e| Failure {
                        code: 1,
                        message: format!("{}: {e}", o.display()),
                    })?;
                    println!("corners {corners:?} written to {}", o.display());
                }
                None => print!("{updated}"),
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
