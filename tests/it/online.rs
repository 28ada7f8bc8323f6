//! Online learning (`rl-online`): transitions from the engine's cycles feed PPO updates on a
//! background thread and new weights are swapped in; lockstep runs are reproducible; learning
//! can be paused; the console shows it and toggles it with `o`. Imitation lowers the
//! cross-entropy to the teacher.

use crate::common;

use burn::prelude::*;
use dmfb::board::SimChip;
use dmfb::engine::worker::{self, Command};
use dmfb::engine::{Engine, backend};
use dmfb::profile::Profile;
use dmfb::rl::config::{PpoConfig, TrainSpec};
use dmfb::rl::env::{RoutingEnv, WearMode};
use dmfb::rl::export::export_onnx;
use dmfb::rl::policy::PolicyNet;
use dmfb::rl::ppo::Trainer;
use dmfb::route::RouterKind;
use dmfb::route::online::ONLINE_BATCH;
use dmfb::sim::tasks::TaskGenerator;
use dmfb::tui::app::App;
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::time::{Duration, Instant};

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("dmfb-online-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

fn spec(size: usize, steps: u64, imitate_steps: u64) -> TrainSpec {
    TrainSpec {
        size,
        channels: 3,
        wear: WearMode::Healthy,
        steps,
        seed: 4,
        eval_every: steps.max(1),
        imitate_steps,
        min_chip: size,
        modules: true,
        hidden: 0,
    }
}

/// A 5×5 model (fresh weights) with its checkpoint, as `dmfb train` leaves them.
fn model(name: &str) -> std::path::PathBuf {
    let onnx = temp(&format!("{name}.onnx"));
    let t = Trainer::new(spec(5, 0, 0), PpoConfig::default());
    export_onnx(t.model(), 3, 5, &onnx).expect("export");
    t.checkpoint(&onnx.with_extension("ckpt.safetensors"))
        .expect("checkpoint");
    onnx
}

fn engine(model: &std::path::Path, lockstep: bool) -> (Engine, SimChip, Profile) {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/sim-5x5.toml")).expect("profile");
    let profile = Profile::from_toml(&text, "sim-5x5.toml").expect("profile");
    let router = RouterKind::RlOnline.build(Some(model), 5, 5, lockstep).expect("router");
    let (e, chip) = backend::simulated(profile.clone(), &profile.simulator, 9, router).expect("engine");
    (e, chip, profile)
}

/// Runs seeded tasks (capped at 40 cycles each) and returns each task's cycles.
fn run_tasks(e: &mut Engine, chip: &SimChip, profile: &Profile, tasks: usize) -> Vec<u64> {
    let mut tasks_gen = TaskGenerator::new(profile.grid(), e.blocked().to_vec(), 17);
    let mut out = Vec::new();
    for _ in 0..tasks {
        let task = tasks_gen.next_task();
        chip.lock().clear_droplets();
        chip.lock().place(task.start).expect("place");
        e.set_task_modules(task.modules.clone());
        e.resync().expect("resync");
        let id = e.droplets()[0].id;
        e.route(id, task.dest).expect("route");
        let mut cycles = 0;
        while cycles < 40 {
            cycles += 1;
            if e.step().expect("step").arrived.contains(&id) {
                break;
            }
        }
        out.push(cycles);
    }
    out
}

#[test]
fn chip_transitions_become_ppo_updates_and_lockstep_runs_repeat() {
    let m = model("lockstep");
    let (mut a, chip_a, profile) = engine(&m, true);
    // Run tasks until two updates have been swapped in (a fresh policy with the revisit guard
    // arrives in a few cycles, so the count of tasks this takes varies with the weights).
    let mut cycles_a = Vec::new();
    while a.learning().is_some_and(|s| s.updates < 2) && cycles_a.len() < 400 {
        cycles_a.extend(run_tasks(&mut a, &chip_a, &profile, 10));
    }
    let tasks = cycles_a.len();
    let stats = a.learning().expect("rl-online reports learning");
    assert!(stats.enabled);
    assert!(stats.transitions >= ONLINE_BATCH as u64, "{stats:?}");
    assert!(stats.updates >= 1, "no update swapped in: {stats:?}");
    assert!(stats.episodes as usize >= tasks - 1, "{stats:?}");
    let (mut b, chip_b, _) = engine(&m, true);
    let mut cycles_b = Vec::new();
    while cycles_b.len() < tasks {
        cycles_b.extend(run_tasks(&mut b, &chip_b, &profile, 10));
    }
    assert_eq!(cycles_a, cycles_b, "lockstep learning is reproducible");
    assert_eq!(b.learning().map(|s| s.updates), Some(stats.updates));
}

#[test]
fn paused_learning_records_nothing_and_other_routers_refuse() {
    let m = model("paused");
    let (mut e, chip, profile) = engine(&m, true);
    e.set_learning(false).expect("pause");
    run_tasks(&mut e, &chip, &profile, 10);
    let s = e.learning().expect("stats");
    assert!(!s.enabled);
    assert_eq!((s.transitions, s.updates), (0, 0));
    e.set_router(RouterKind::Adaptive.build(None, 5, 5, true).expect("adaptive"))
        .expect("switch");
    let err = e.set_learning(true).expect_err("adaptive does not learn");
    let err = err.to_string();
    assert!(err.contains("adaptive") && err.contains("rl-online"), "{err}");
    assert!(e.learning().is_none());
}

#[test]
fn rl_online_without_a_checkpoint_is_a_clear_error() {
    let onnx = temp("bare.onnx");
    let net = PolicyNet::new(3, 5, 1, &Device::flex());
    export_onnx(&net, 3, 5, &onnx).expect("export");
    let Err(err) = RouterKind::RlOnline.build(Some(&onnx), 5, 5, false) else {
        panic!("rl-online started without a checkpoint");
    };
    let text = err.to_string();
    assert!(
        text.contains("ckpt.safetensors") && text.contains("does not exist"),
        "{text}"
    );
}

#[test]
fn the_console_shows_online_learning_and_o_toggles_it() {
    let m = model("console");
    let (e, _, _) = engine(&m, false);
    let mut handle = worker::spawn(e, 10);
    let commands = handle.commands.clone();
    let mut app = App::new(false);
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut wait = |app: &mut App, done: &dyn Fn(&App) -> bool| {
        while !done(app) {
            assert!(Instant::now() < deadline, "timed out; log: {:?}", app.log);
            if let Some(t) = handle.recv_timeout(Duration::from_millis(100)) {
                app.on_telemetry(t);
            }
        }
    };
    wait(&mut app, &|a| a.snap.as_ref().is_some_and(|s| s.learning.is_some()));
    assert!(app.snap.as_ref().and_then(|s| s.learning).is_some_and(|l| l.enabled));
    for c in app.on_key(KeyEvent::new(KeyCode::Char('o'), KeyModifiers::NONE)) {
        assert_eq!(c, Command::SetLearning(false));
        commands.send(c).expect("send");
    }
    wait(&mut app, &|a| {
        a.snap.as_ref().and_then(|s| s.learning).is_some_and(|l| !l.enabled)
    });
    assert!(
        app.log.iter().any(|l| l.contains("online learning paused")),
        "{:?}",
        app.log
    );
}

#[test]
fn imitation_lowers_the_cross_entropy_to_the_teacher() {
    // Mean −Σ teacher·log π over 200 fixed states (uniform π gives ln 4 ≈ 1.386).
    let cross_entropy = |t: &Trainer| {
        let mut env = RoutingEnv::new(&Profile::minimal(5, 5), 5, WearMode::Healthy, 3, 77);
        common::distance_to_teacher(&t.model().valid(), &mut env, 200).0
    };
    let cfg = PpoConfig {
        imitate_lr: 3e-3,
        ..PpoConfig::default()
    };
    // 8 rounds of 1 024 steps: seeds 1-6 all end at 0.60-0.69 (the first two or three rounds can
    // sit near ln 4 before the drop, so fewer rounds would make the test depend on the seed).
    let mut t = Trainer::new(spec(5, 8192, 8192), cfg);
    let before = cross_entropy(&t);
    while t.imitating() {
        t.iterate();
    }
    let after = cross_entropy(&t);
    assert!(after < before - 0.3, "cross-entropy {before:.3} -> {after:.3}");
}

/// Log-probabilities of `actions` under `net` for the flat observations `obs` of `env`'s shape.
fn log_probs(net: &PolicyNet, env: &RoutingEnv, obs: &[f32], actions: &[usize]) -> Vec<f32> {
    let s = env.shape();
    let input = Tensor::<4>::from_data(
        burn::tensor::TensorData::new(obs.to_vec(), [actions.len(), s.channels, s.height, s.width]),
        &Device::flex(),
    );
    let l: Vec<f32> = net.forward(input).0.into_data().try_into_vec().expect("logits");
    actions
        .iter()
        .enumerate()
        .map(|(k, &a)| {
            let row = &l[k * 4..(k + 1) * 4];
            let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            row[a] - max - row.iter().map(|x| (x - max).exp()).sum::<f32>().ln()
        })
        .collect()
}

#[test]
fn a_ppo_update_makes_actions_with_positive_advantage_likelier() {
    // What the removed DMFB_PPO_DEBUG print showed: after an update, the log-probability of the
    // actions with a positive advantage rose and that of the others fell.
    let mut env = RoutingEnv::new(&Profile::minimal(5, 5), 5, WearMode::Healthy, 3, 21);
    let (mut obs, mut actions, mut adv) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..128 {
        env.reset();
        obs.extend_from_slice(env.observation());
        actions.push(k % 4);
        adv.push(if k % 3 == 0 { 1.0 } else { -0.5 });
    }
    let cfg = PpoConfig {
        envs: 1,
        batch: 64,
        epochs: 2,
        lr: 1e-3,
        target_kl: None,
        ..PpoConfig::default()
    };
    let mut t = Trainer::new(spec(5, 0, 0), cfg);
    let logps = log_probs(&t.model().valid(), &env, &obs, &actions);
    let ret = vec![0.0; actions.len()];
    let rollout = dmfb::rl::rollout::Rollout {
        obs: obs.clone(),
        actions: actions.clone(),
        logps: logps.clone(),
        adv: adv.clone(),
        ret,
        targets: Vec::new(),
    };
    t.learn(&rollout);
    let after = log_probs(&t.model().valid(), &env, &obs, &actions);
    let moved = |positive: bool| -> f32 {
        (0..actions.len())
            .filter(|&i| (adv[i] > 0.0) == positive)
            .map(|i| after[i] - logps[i])
            .sum()
    };
    assert!(moved(true) > 0.0, "positive-advantage actions: {}", moved(true));
    assert!(moved(false) < 0.0, "other actions: {}", moved(false));
}
