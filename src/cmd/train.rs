//! `dmfb train`: imitation warm start and PPO, exported as ONNX with its sidecar, curve and
//! checkpoint.

use super::CmdError;
use crate::rl::config::{GradClip, PpoConfig, Ties, TrainSpec};
use crate::rl::env::WearMode;
use crate::rl::team::env::TeamTeacher;
use crate::rl::team::run::{TeamRun, train_team};
use crate::rl::team::train::Scheme;
use crate::route::RouterKind;
use crate::route::marl::PlannerTeacher;
use clap::Args;
use std::ops::RangeInclusive;
use std::path::PathBuf;

/// Most units `--hidden` takes (the layer's weights grow with it times the pooled features).
const MAX_HIDDEN: usize = 4096;

/// `dmfb train`.
#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    /// Model input side (serves chips up to this size).
    #[arg(long)]
    size: usize,
    /// Environment steps.
    #[arg(long, allow_negative_numbers = true, default_value_t = 300_000)]
    steps: u64,
    /// Output model, e.g. models/rl-10x10.onnx (sidecar, curve and checkpoint beside it).
    #[arg(long)]
    out: PathBuf,
    /// Observation channels: 3 (rl) or 4 with the health channel (rl-health); with --agents, 5
    /// (marl: droplet, destination, blocked, other droplets, their destinations) or 6 with wear.
    /// Default 3, or 5 with --agents.
    #[arg(long, allow_negative_numbers = true)]
    channels: Option<usize>,
    /// Wear while training.
    #[arg(long, value_enum, default_value_t = WearMode::Healthy)]
    wear: WearMode,
    /// Seed of the tasks, the wear and the initial weights (a seed fixes the run).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1)]
    seed: u64,
    /// Evaluate and checkpoint every this many steps.
    #[arg(long, allow_negative_numbers = true, default_value_t = 20_000)]
    eval_every: u64,
    /// Continue from the checkpoint beside --out (weights only; the resume is recorded in the
    /// sidecar's `resumed_at`).
    #[arg(long)]
    resume: bool,
    /// Learning rate of PPO (the paper's default 2.5e-4).
    #[arg(long, allow_negative_numbers = true, default_value_t = 2.5e-4)]
    lr: f64,
    /// Imitate the expected-cost teacher (shortest paths; with 4 channels, around worn
    /// electrodes; with --agents, the space-time planner) for the first this many steps, then
    /// PPO (0: PPO from the start).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0)]
    imitate_steps: u64,
    /// Learning rate while imitating.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1e-3)]
    imitate_lr: f64,
    /// Anneal the imitation learning rate linearly from --imitate-lr to this by the end of the
    /// imitation phase; default: constant.
    #[arg(long, allow_negative_numbers = true)]
    imitate_lr_end: Option<f64>,
    /// Extra imitation weight on the states where the policy's greedy move is not one the
    /// teacher allows (a state then counts 1 + this); default 0: all states weigh the same.
    /// Single-droplet policies only.
    #[arg(long, allow_negative_numbers = true)]
    imitate_hard_weight: Option<f32>,
    /// Chance that an imitation episode in which the policy's greedy move left the teacher's
    /// is started over on the same task, modules and wear (at most 4 times in a row), so the
    /// network sees the tasks it gets wrong again; default 0: every episode draws a new task.
    /// Single-droplet policies only.
    #[arg(long, allow_negative_numbers = true)]
    imitate_replay: Option<f64>,
    /// Show the network each imitation state turned or mirrored by one of the chip's eight
    /// symmetries, drawn at random, with the teacher's moves turned alike, so it learns that a
    /// turned chip is the same problem; default: each state as the environment saw it.
    #[arg(long)]
    imitate_symmetries: bool,
    /// How the imitation label shares out between moves the teacher rates equally good:
    /// evenly (the default), all on the first in N, S, E, W order, or `any`: the loss is on the
    /// probability they get together, so the network may favour any one of them.
    /// Single-droplet policies only.
    #[arg(long, value_enum)]
    teacher_ties: Option<Ties>,
    /// Units of a fully connected ReLU layer between the network's last pool and its heads
    /// (Table 1's row 10); default 0: none, the network of the shipped Table 1 models. A resumed
    /// run continues its checkpoint's layer (a --hidden that differs is refused). Single-droplet
    /// policies only.
    #[arg(long, allow_negative_numbers = true)]
    hidden: Option<usize>,
    /// Stop each PPO rollout's epochs once the policy's mean KL passes this (stable-baselines'
    /// target_kl); default: all epochs.
    #[arg(long, allow_negative_numbers = true)]
    target_kl: Option<f32>,
    /// Smallest chip side trained on (half the environments run smaller chips, padded), so
    /// the model serves smaller chips too; default: --size only.
    #[arg(long)]
    min_chip: Option<usize>,
    /// Train (and evaluate) on tasks without concurrent modules: the problem of the authors'
    /// DMFB-Env and of `scripts/sb3_reference.py --no-modules`.
    #[arg(long)]
    no_modules: bool,
    /// How gradients are clipped to norm 0.5: per parameter tensor, or by their global norm
    /// (stable-baselines3's `max_grad_norm`).
    #[arg(long, value_enum, default_value_t = GradClip::PerTensor)]
    grad_clip: GradClip,
    /// Train a team of this many droplets routed at once (multi-agent RL, 2 to 8); --out then
    /// names the team's manifest, e.g. models/marl-10x10-2.json.
    #[arg(long, allow_negative_numbers = true)]
    agents: Option<usize>,
    /// How a team's agents share policies: one each (concurrent, the paper's) or one for all.
    #[arg(long, value_enum, default_value_t = Scheme::Concurrent)]
    scheme: Scheme,
    /// Start from this single-droplet checkpoint: every policy of a team from one of the same
    /// size (3 channels for a 5-channel team, 4 for 6), e.g. models/rl-10x10.ckpt.safetensors;
    /// a single policy's six convolutions from one of the same channels and any size (its heads
    /// start fresh), e.g. a 30x30 run from models/rl-20x20.ckpt.safetensors.
    #[arg(long)]
    warm_start: Option<PathBuf>,
}

impl TrainArgs {
    /// The observation channels asked for, or the default for a single policy or a team.
    fn channels(&self) -> usize {
        self.channels.unwrap_or(if self.agents.is_some() { 5 } else { 3 })
    }

    /// The team part of the run, checked, when --agents is given.
    fn team(&self) -> Result<Option<(usize, Scheme)>, CmdError> {
        let Some(agents) = self.agents else {
            return Ok(None);
        };
        if !(2..=crate::experiment::MAX_AGENTS).contains(&agents) {
            return Err(CmdError::BadArg {
                flag: "--agents",
                value: agents.to_string(),
                reason: format!("must be between 2 and {}", crate::experiment::MAX_AGENTS),
            });
        }
        if self.out.extension().is_none_or(|e| !e.eq_ignore_ascii_case("json")) {
            return Err(CmdError::BadArg {
                flag: "--out",
                value: self.out.display().to_string(),
                reason: "with --agents, names the team's manifest, e.g. models/marl-10x10-2.json".into(),
            });
        }
        let profile = crate::profile::Profile::minimal(self.size, self.size);
        let mode = crate::rl::env::WearMode::Healthy;
        if crate::rl::team::env::TeamEnv::new(&profile, self.size, agents, mode, 5, 1).is_none() {
            return Err(CmdError::BadArg {
                flag: "--agents",
                value: agents.to_string(),
                reason: format!("a {0}x{0} chip has no room for {agents} droplets kept apart", self.size),
            });
        }
        let single_only = [
            ("--min-chip", self.min_chip.map(|m| m.to_string())),
            ("--imitate-hard-weight", self.imitate_hard_weight.map(|w| w.to_string())),
            ("--imitate-replay", self.imitate_replay.map(|r| r.to_string())),
            (
                "--teacher-ties",
                self.teacher_ties.and_then(|t| possible_value_name(&t)),
            ),
            ("--hidden", self.hidden.filter(|h| *h > 0).map(|h| h.to_string())),
        ];
        if let Some((flag, Some(value))) = single_only.into_iter().find(|(_, v)| v.is_some()) {
            return Err(CmdError::BadArg {
                flag,
                value,
                reason: "is for single-droplet policies, not teams (--agents)".into(),
            });
        }
        Ok(Some((agents, self.scheme)))
    }

    /// The learning rates and the KL target, each finite and positive (a NaN or negative rate
    /// would train a broken network for as long as asked), the hard-state weight and the replay
    /// chance.
    fn check_rates(&self) -> Result<(), CmdError> {
        let rates = [
            ("--lr", Some(self.lr)),
            ("--imitate-lr", Some(self.imitate_lr)),
            ("--imitate-lr-end", self.imitate_lr_end),
            ("--target-kl", self.target_kl.map(f64::from)),
        ];
        for (flag, value) in rates {
            if let Some(v) = value.filter(|v| !(v.is_finite() && *v > 0.0 && *v <= 1.0)) {
                return Err(CmdError::BadArg {
                    flag,
                    value: v.to_string(),
                    reason: "must be a number above 0 and at most 1".into(),
                });
            }
        }
        let hard = self.imitate_hard_weight.unwrap_or(0.0);
        within(
            "--imitate-hard-weight",
            hard,
            0.0..=100.0,
            "must be a number from 0 to 100",
        )?;
        let replay = self.imitate_replay.unwrap_or(0.0);
        within("--imitate-replay", replay, 0.0..=1.0, "must be a chance from 0 to 1")?;
        Ok(())
    }

    /// Without an imitation phase, no flag that acts only on it (each would do nothing).
    fn check_imitation_only(&self) -> Result<(), CmdError> {
        if self.imitate_steps > 0 {
            return Ok(());
        }
        let given = [
            ("--imitate-lr-end", self.imitate_lr_end.is_some()),
            ("--imitate-hard-weight", self.imitate_hard_weight.is_some()),
            ("--imitate-replay", self.imitate_replay.is_some()),
            ("--imitate-symmetries", self.imitate_symmetries),
            ("--teacher-ties", self.teacher_ties.is_some()),
        ];
        match given.into_iter().find(|(_, set)| *set) {
            Some((flag, _)) => Err(CmdError::BadArg {
                flag: "--imitate-steps",
                value: "0".into(),
                reason: format!(
                    "{flag} acts only while imitating: give --imitate-steps N, the imitation phase's steps"
                ),
            }),
            None => Ok(()),
        }
    }

    /// The run's specification, after checking the sizes.
    fn spec(&self) -> Result<TrainSpec, CmdError> {
        self.check_rates()?;
        self.check_imitation_only()?;
        let bad = |flag: &'static str, value: usize, reason: String| CmdError::BadArg {
            flag,
            value: value.to_string(),
            reason,
        };
        if !(5..=64).contains(&self.size) {
            return Err(bad("--size", self.size, "must be between 5 and 64".into()));
        }
        let channels = self.channels();
        if self.agents.is_some() {
            if channels != 5 && channels != 6 {
                return Err(bad("--channels", channels, "must be 5 or 6 with --agents".into()));
            }
        } else if channels != 3 && channels != 4 {
            return Err(bad(
                "--channels",
                channels,
                "must be 3 or 4 (5 or 6 with --agents)".into(),
            ));
        }
        let hidden = self.hidden.unwrap_or(0);
        if hidden > MAX_HIDDEN {
            return Err(bad("--hidden", hidden, format!("must be at most {MAX_HIDDEN}")));
        }
        let min_chip = self.min_chip.unwrap_or(self.size);
        if !(3..=self.size).contains(&min_chip) {
            return Err(bad(
                "--min-chip",
                min_chip,
                format!("must be between 3 and --size ({})", self.size),
            ));
        }
        Ok(TrainSpec {
            size: self.size,
            channels,
            wear: self.wear,
            steps: self.steps,
            seed: self.seed,
            eval_every: self.eval_every.max(1),
            imitate_steps: self.imitate_steps,
            min_chip,
            modules: !self.no_modules,
            hidden,
        })
    }
}

/// Refuses `value` of `flag` outside `range` (NaN is outside every range) with `reason`.
fn within<T>(flag: &'static str, value: T, range: RangeInclusive<T>, reason: &str) -> Result<(), CmdError>
where
    T: PartialOrd + std::fmt::Display,
{
    if range.contains(&value) {
        return Ok(());
    }
    Err(CmdError::BadArg {
        flag,
        value: value.to_string(),
        reason: reason.into(),
    })
}

/// Runs `dmfb train`.
pub fn run(args: TrainArgs) -> Result<(), CmdError> {
    let spec = args.spec()?;
    let command: Vec<String> = std::iter::once("dmfb".to_string())
        .chain(std::env::args().skip(1))
        .collect();
    let cfg = PpoConfig {
        lr: args.lr,
        imitate_lr: args.imitate_lr,
        imitate_lr_end: args.imitate_lr_end,
        target_kl: args.target_kl,
        grad_clip: args.grad_clip,
        hard_weight: args.imitate_hard_weight.unwrap_or(0.0),
        replay_share: args.imitate_replay.unwrap_or(0.0),
        ties: args.teacher_ties.unwrap_or(Ties::Uniform),
        symmetries: args.imitate_symmetries,
        ..Default::default()
    };
    let command = command.join(" ");
    check_outputs_spare_inputs(&args)?;
    if let Some((agents, scheme)) = args.team()? {
        let cells = spec.size * spec.size;
        let make = move || -> Box<dyn TeamTeacher> { Box::new(PlannerTeacher::new(cells)) };
        let run = TeamRun {
            teacher: (spec.imitate_steps > 0).then_some(&make as &dyn Fn() -> Box<dyn TeamTeacher>),
            agents,
            scheme,
            out: &args.out,
            warm_start: args.warm_start.as_deref(),
            resume: args.resume,
            command: &command,
            kind: RouterKind::Marl.name(),
        };
        let last = train_team(spec, cfg, &run)?;
        println!(
            "{}: {} joint steps, every droplet arrived in {:.1}% of held-out games, {}",
            args.out.display(),
            last.steps,
            last.success * 100.0,
            crate::rl::team::run::makespan_text(last.path_ratio)
        );
        return Ok(());
    }
    check_model_out(&args.out)?;
    check_resumed_layout(&args)?;
    let start = (args.resume, args.warm_start.as_deref());
    let last = crate::rl::train::train(spec, cfg, &args.out, start, &command)?;
    println!(
        "{}: {} steps, last evaluation: greedy success {:.1}%, path length x{:.3} of shortest",
        args.out.display(),
        last.steps,
        last.success * 100.0,
        last.path_ratio
    );
    if last.success < USABLE_SUCCESS {
        eprintln!("{}", not_usable(&args, last.success));
    }
    Ok(())
}

/// Held-out greedy success below which a trained model is said not to be ready to route.
const USABLE_SUCCESS: f64 = 0.9;

/// The warning for a model that did not learn its size: what it scored and what a shipped
/// model of the size took to train (its sidecar's command), if there is one.
fn not_usable(args: &TrainArgs, success: f64) -> String {
    let shipped = std::path::PathBuf::from(format!("models/rl-{0}x{0}.json", args.size));
    let took = std::fs::read_to_string(&shipped)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| Some((v["steps"].as_u64()?, v["command"].as_str()?.to_string())));
    let hint = match took {
        Some((steps, command)) => format!(
            "the shipped {} learnt this size in {steps} steps: {command}",
            shipped.display()
        ),
        None => "train longer: a larger --steps, --imitate-steps for a warm start, or --resume to go on".into(),
    };
    format!(
        "warning: this model is not ready to route: it reaches {:.1}% of held-out tasks greedily \
         (below {:.0}%); {hint}",
        success * 100.0,
        USABLE_SUCCESS * 100.0
    )
}

/// `--out` (and the checkpoint written beside it) must be a file in an existing folder and not
/// the `--warm-start` checkpoint, which a fresh run would overwrite.
fn check_outputs_spare_inputs(args: &TrainArgs) -> Result<(), CmdError> {
    let warm: Vec<(&str, &std::path::Path)> = args.warm_start.iter().map(|w| ("--warm-start", w.as_path())).collect();
    crate::files::Output::new("--out", &args.out, &warm)?;
    let checkpoint = crate::rl::run_files::RunFiles::beside(&args.out).checkpoint;
    crate::files::Output::new("--out's checkpoint", &checkpoint, &warm)?;
    Ok(())
}

/// A single policy's `--out` names its ONNX file: the sidecar, curve and checkpoint are named
/// from it, so another extension (`x.json`, which the sidecar would overwrite) is refused.
fn check_model_out(out: &std::path::Path) -> Result<(), CmdError> {
    if out.extension().is_some_and(|e| e.eq_ignore_ascii_case("onnx")) {
        return Ok(());
    }
    let team = out.extension().is_some_and(|e| e.eq_ignore_ascii_case("json"));
    Err(CmdError::BadArg {
        flag: "--out",
        value: out.display().to_string(),
        reason: format!(
            "names the ONNX model, e.g. models/rl-10x10.onnx (its .json, .curve.csv and .ckpt files go beside it){}",
            if team {
                "; a team's .json manifest needs --agents"
            } else {
                ""
            }
        ),
    })
}

/// A `--resume` continues its checkpoint's network: a `--hidden` that says otherwise is refused
/// rather than ignored.
fn check_resumed_layout(args: &TrainArgs) -> Result<(), CmdError> {
    let checkpoint = crate::rl::run_files::RunFiles::beside(&args.out).checkpoint;
    let (Some(asked), true, true) = (args.hidden, args.resume, checkpoint.exists()) else {
        return Ok(());
    };
    let saved = crate::rl::checkpoint::checkpoint_hidden_units(&checkpoint)?;
    if saved == asked {
        return Ok(());
    }
    Err(CmdError::BadArg {
        flag: "--hidden",
        value: asked.to_string(),
        reason: format!(
            "the checkpoint {} being resumed has {}",
            checkpoint.display(),
            if saved == 0 {
                "no hidden layer".to_string()
            } else {
                format!("{saved} hidden units")
            }
        ),
    })
}

/// A flag value as the user types it (clap's spelling of the variant), for echoing in an error.
fn possible_value_name<V: clap::ValueEnum>(value: &V) -> Option<String> {
    value.to_possible_value().map(|v| v.get_name().to_string())
}
