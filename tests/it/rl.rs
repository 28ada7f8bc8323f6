//! The learned router's plumbing: a burn network exported to ONNX runs in tract with the same
//! outputs, the rl router loads it and routes (padding smaller chips), a chip larger than the
//! model and a broken model file are clear errors, and PPO updates change the policy.

use burn::prelude::*;
use burn::tensor::TensorData;
use dmfb::chip::{Coord, Grid};
use dmfb::health::HealthEstimate;
use dmfb::profile::MoveModel;
use dmfb::rl::config::{PpoConfig, TrainSpec};
use dmfb::rl::env::WearMode;
use dmfb::rl::export::export_onnx;
use dmfb::rl::policy::PolicyNet;
use dmfb::rl::ppo::Trainer;
use dmfb::route::rl::{Policy, RlRouter};
use dmfb::route::{DropletView, RouteView, Router, RouterKind};
use rand::{Rng, SeedableRng};

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("dmfb-rl-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

fn exported(channels: usize, size: usize) -> (PolicyNet, std::path::PathBuf) {
    let net = PolicyNet::new(channels, size, 1, &Device::flex());
    let path = temp(&format!("net-{channels}x{size}.onnx"));
    export_onnx(&net, channels, size, &path).expect("export");
    (net, path)
}

#[test]
fn tract_runs_the_exported_model_with_burns_outputs() {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
    for (channels, size) in [(3, 10), (4, 10), (3, 5), (3, 20)] {
        let (net, path) = exported(channels, size);
        let policy = Policy::load(&path).expect("tract loads the export");
        assert_eq!(
            (policy.shape.channels, policy.shape.height, policy.shape.width),
            (channels, size, size)
        );
        for _ in 0..5 {
            let obs: Vec<f32> = (0..channels * size * size)
                .map(|_| if rng.random_bool(0.2) { 1.0 } else { 0.0 })
                .collect();
            let x = Tensor::<4>::from_data(TensorData::new(obs.clone(), [1, channels, size, size]), &Device::flex());
            let (logits, _) = net.forward(x);
            let burn: Vec<f32> = logits.into_data().try_into_vec::<f32>().expect("vec");
            let tract = policy.logits(&obs).expect("tract");
            let diff = burn
                .iter()
                .zip(&tract)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(diff <= 1e-5, "{channels}x{size}: max |burn - tract| = {diff}");
        }
    }
}

#[test]
fn the_rl_router_pads_a_smaller_chip_and_refuses_a_larger_one() {
    let (_, path) = exported(3, 10);
    let mut router = RlRouter::new(Policy::load(&path).expect("load"));
    let grid = Grid::new(6, 6);
    let blocked = vec![false; 36];
    let health = HealthEstimate::new(36);
    let droplets = [DropletView {
        id: 1,
        pos: Coord::new(0, 0),
        dest: Some(Coord::new(5, 5)),
    }];
    let view = RouteView {
        grid: &grid,
        blocked: &blocked,
        droplets: &droplets,
        health: &health,
        truth: None,
        move_model: MoveModel::Source,
    };
    let moves = router.decide(&view).expect("decide");
    let m = moves[0].expect("a move");
    assert!(m == Coord::new(0, 1) || m == Coord::new(1, 0), "only legal moves: {m}");
    let err = RouterKind::Rl
        .build(Some(&path), 12, 12, false)
        .err()
        .expect("too large");
    assert!(err.to_string().contains("serves chips up to 10x10"), "{err}");
}

#[test]
fn a_broken_model_file_is_a_clear_error() {
    let path = temp("broken.onnx");
    std::fs::write(&path, b"this is not a protobuf").expect("write");
    let err = Policy::load(&path).expect_err("garbage");
    assert!(err.to_string().contains("broken.onnx"), "{err}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["sim", "--router", "rl", "--tasks", "1", "--model"])
        .arg(&path)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    let missing = Policy::load(&temp("absent.onnx")).expect_err("missing");
    assert!(missing.to_string().contains("no such file"));
}

#[test]
fn the_training_convolution_gives_the_values_and_gradients_of_burns() {
    // `forward_train` routes the convolutions through the backend extension (libtorch's own
    // gradients under train-tch); the values, and one SGD step from the gradients, must be
    // those of the plain `forward`.
    use burn::optim::{GradientsParams, SgdConfig};
    let device = dmfb::rl::device::train_device();
    let net = PolicyNet::new(3, 10, 7, &device);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
    let values: Vec<f32> = (0..4 * 3 * 100).map(|_| rng.random_range(0.0..1.0)).collect();
    let x = Tensor::<4>::from_data(TensorData::new(values, [4, 3, 10, 10]), &device);
    let mix = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, -2.0, 0.5, 3.0], [1, 4]), &device);
    let as_vec = |t: Tensor<2>| t.into_data().try_into_vec::<f32>().expect("vec");
    let run = |train: bool| {
        let (logits, value) = if train {
            net.forward_train(x.clone())
        } else {
            net.forward(x.clone())
        };
        let out = as_vec(logits.clone());
        let loss = (logits * mix.clone()).sum() + value.sum();
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        let stepped = SgdConfig::new().init().step(0.05, net.clone(), grads);
        (out, as_vec(stepped.valid().forward(x.clone().inner()).0))
    };
    let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(p, q)| (p - q).abs() <= 1e-4 * (1.0 + q.abs()));
    let (plain, plain_stepped) = run(false);
    let (train, train_stepped) = run(true);
    assert!(close(&train, &plain), "values {train:?} vs {plain:?}");
    assert_ne!(plain_stepped, plain, "the step moved the network");
    assert!(
        close(&train_stepped, &plain_stepped),
        "after a step {train_stepped:?} vs {plain_stepped:?}"
    );
}

#[test]
fn ppo_updates_change_the_policy() {
    let spec = TrainSpec {
        size: 5,
        channels: 3,
        wear: WearMode::Healthy,
        steps: 512,
        seed: 1,
        eval_every: 512,
        imitate_steps: 0,
        min_chip: 5,
        modules: true,
        hidden: 0,
    };
    let cfg = PpoConfig {
        n_steps: 32,
        batch: 64,
        epochs: 2,
        ..PpoConfig::default()
    };
    let mut t = Trainer::new(spec, cfg);
    let obs = Tensor::<4>::zeros([1, 3, 5, 5], &dmfb::rl::device::infer_device());
    let before: Vec<f32> = t
        .model()
        .valid()
        .forward(obs.clone())
        .0
        .into_data()
        .try_into_vec::<f32>()
        .expect("vec");
    t.iterate();
    assert_eq!(t.steps_done, 256);
    let after: Vec<f32> = t
        .model()
        .valid()
        .forward(obs)
        .0
        .into_data()
        .try_into_vec::<f32>()
        .expect("vec");
    assert_ne!(before, after, "a PPO iteration moved the weights");
    assert!(after.iter().all(|x| x.is_finite()));
}

#[test]
fn a_warm_start_carries_the_convolutions_across_chip_sides_and_refuses_other_channels() {
    // rl-10x10's convolutions go into a 20x20 network, are checkpointed there, and go on into
    // a 5x5 one: it must answer as the 5x5 network started from rl-10x10 directly (the same
    // seeded heads), and unlike the same network started fresh.
    let spec = |size: usize, channels: usize, seed: u64| TrainSpec {
        size,
        channels,
        wear: WearMode::Healthy,
        steps: 1024,
        seed,
        eval_every: 1024,
        imitate_steps: 0,
        min_chip: size,
        modules: true,
        hidden: 0,
    };
    let started = |size: usize, seed: u64, from: Option<&std::path::Path>| {
        let mut t = Trainer::new(spec(size, 3, seed), PpoConfig::default());
        if let Some(ckpt) = from {
            t.warm_start_convolutions(ckpt).expect("warm start");
        }
        t
    };
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/rl-10x10.ckpt.safetensors");
    let via = temp("via-20x20.ckpt.safetensors");
    started(20, 9, Some(&shipped)).checkpoint(&via).expect("checkpoint");
    let answer = |t: &Trainer| {
        let mut obs = vec![0.0f32; 3 * 25];
        (obs[6], obs[25 + 18], obs[50 + 12]) = (1.0, 1.0, 1.0);
        let x = Tensor::<4>::from_data(TensorData::new(obs, [1, 3, 5, 5]), &dmfb::rl::device::infer_device());
        let logits = t.model().valid().forward(x).0;
        logits.into_data().try_into_vec::<f32>().expect("logits")
    };
    let direct = answer(&started(5, 4, Some(&shipped)));
    assert_eq!(answer(&started(5, 4, Some(&via))), direct);
    assert_ne!(answer(&started(5, 4, None)), direct);
    let mut health = Trainer::new(spec(5, 4, 1), PpoConfig::default());
    let err = health
        .warm_start_convolutions(&shipped)
        .expect_err("3 channels into 4")
        .to_string();
    assert!(
        err.contains("rl-10x10.ckpt.safetensors") && err.contains("4-channel"),
        "{err}"
    );
}

#[test]
fn a_training_run_is_fixed_by_its_seed() {
    // The initial weights come from the run's seed, not burn's process-wide generator (which the
    // tests running beside this one also draw from), so a seed gives the same network after an
    // iteration, and another seed another one.
    let run = |seed: u64| {
        let spec = TrainSpec {
            size: 5,
            channels: 3,
            wear: WearMode::Healthy,
            steps: 256,
            seed,
            eval_every: 256,
            imitate_steps: 0,
            min_chip: 5,
            modules: true,
            hidden: 0,
        };
        let cfg = PpoConfig {
            n_steps: 32,
            ..PpoConfig::default()
        };
        let mut t = Trainer::new(spec, cfg);
        t.iterate();
        let obs = Tensor::<4>::ones([1, 3, 5, 5], &dmfb::rl::device::infer_device());
        let (logits, value) = t.model().valid().forward(obs);
        let mut out: Vec<f32> = logits.into_data().try_into_vec().expect("logits");
        out.extend(value.into_data().try_into_vec::<f32>().expect("value"));
        out
    };
    assert_eq!(run(9), run(9));
    assert_ne!(run(9), run(10));
}

#[test]
fn a_training_run_off_a_terminal_reports_each_evaluation_and_its_sidecar_says_how_it_trained() {
    use dmfb::rl::export::Sidecar;
    use dmfb::rl::train::FINAL_EVAL_TASKS;
    // Two iterations of 1 024 steps, run as a user runs one in the background (no terminal):
    // the first imitates (--imitate-steps 100 rounds up to one whole iteration), the second is
    // PPO.
    let out = temp("sidecar-5x5.onnx");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["train", "--size", "5", "--steps", "2048", "--imitate-steps", "100"])
        .args(["--seed", "4", "--eval-every", "1024", "--out"])
        .arg(&out)
        .output()
        .expect("run dmfb train");
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    for done in ["1024 / 2048 steps", "2048 / 2048 steps"] {
        assert!(err.contains(done), "a line per evaluation ({done}): {err}");
    }
    let sidecar: Sidecar = serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).expect("sidecar"))
        .expect("sidecar JSON");
    assert_eq!(sidecar.steps, 2048);
    assert_eq!(sidecar.imitation_steps, Some(1024));
    assert!(sidecar.command.starts_with("dmfb train --size 5 --steps 2048"));
    let held = sidecar.held_out.expect("the final score");
    assert_eq!(held.tasks, FINAL_EVAL_TASKS);
    // The score is the exported network's own, re-measured through tract on the same tasks by
    // `dmfb score`, which takes the run's seed from the sidecar.
    let model = out.to_str().expect("utf-8 path");
    let tasks = FINAL_EVAL_TASKS.to_string();
    let args = ["score", "--model", model, "--tasks", &tasks, "--json"];
    let scored = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(args)
        .output()
        .expect("run dmfb");
    assert!(scored.status.success(), "{}", String::from_utf8_lossy(&scored.stderr));
    let v: serde_json::Value = serde_json::from_slice(&scored.stdout).expect("json");
    assert_eq!(v["tasks"], FINAL_EVAL_TASKS);
    assert_eq!(v["seed"], 4, "the seed of the sidecar's command");
    let got = v["success"].as_f64().expect("success");
    assert!(
        (got - held.success).abs() <= 0.003,
        "tract {got} vs sidecar {}",
        held.success
    );
}

#[test]
fn a_resumed_run_says_where_it_was_resumed_and_a_fresh_run_forgets_it() {
    use dmfb::rl::export::Sidecar;
    let out = temp("legs-5x5.onnx");
    let train = |steps: &str, resume: bool| {
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"));
        cmd.args(["train", "--size", "5", "--steps", steps, "--imitate-steps", "0"])
            .args(["--eval-every", "1024", "--out"])
            .arg(&out);
        if resume {
            cmd.arg("--resume");
        }
        let run = cmd.output().expect("run dmfb train");
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        let text = std::fs::read_to_string(out.with_extension("json")).expect("sidecar");
        serde_json::from_str::<Sidecar>(&text).expect("sidecar JSON")
    };
    assert!(train("1024", false).resumed_at.is_empty());
    // A resume continues the checkpoint's network: asking for another layout is refused.
    let wide = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args([
            "train", "--size", "5", "--steps", "2048", "--resume", "--hidden", "8", "--out",
        ])
        .arg(&out)
        .output()
        .expect("run dmfb train");
    let err = String::from_utf8_lossy(&wide.stderr);
    assert_eq!(wide.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--hidden '8': the checkpoint") && err.contains("has no hidden layer"),
        "{err}"
    );
    let resumed = train("2048", true);
    assert_eq!((resumed.steps, resumed.resumed_at.clone()), (2048, vec![1024]));
    assert!(resumed.command.ends_with("--resume"), "{}", resumed.command);
    let curve = std::fs::read_to_string(out.with_extension("curve.csv")).expect("curve");
    assert_eq!(curve.lines().count(), 3, "header and one row per leg: {curve}");
    // Resuming a finished run only re-exports it: no new leg.
    assert_eq!(train("2048", true).resumed_at, vec![1024]);
    assert!(
        train("1024", false).resumed_at.is_empty(),
        "a fresh run starts a new record"
    );
    // A damaged record stops a resume before it trains, naming the file and the line.
    let legs = out.with_extension("ckpt.legs");
    std::fs::write(&legs, "1024\nabc\n").expect("write record");
    let err = resume_refused(&out, "2048");
    assert!(err.contains("ckpt.legs") && err.contains("\"abc\""), "{err}");
    assert!(!err.contains("2048 / 2048"), "it stopped before training: {err}");
}

#[test]
fn a_file_that_is_not_a_checkpoint_is_bad_input_and_loses_nothing() {
    let out = temp("garbage-ckpt.onnx");
    std::fs::write(out.with_extension("ckpt.safetensors"), "garbage").expect("write");
    let err = resume_refused(&out, "1024");
    assert!(
        err.contains("garbage-ckpt.ckpt.safetensors: cannot load checkpoint"),
        "{err}"
    );
    // Nor does a fresh run whose warm start is not a checkpoint lose the earlier run's curve.
    let curve = out.with_extension("curve.csv");
    std::fs::write(&curve, "steps\n").expect("write curve");
    let warm = temp("garbage-warm.ckpt.safetensors");
    std::fs::write(&warm, "garbage").expect("write");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["train", "--size", "5", "--warm-start"])
        .arg(&warm)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run dmfb train");
    let err = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{err}");
    assert!(curve.exists(), "the earlier curve is kept");
    assert!(
        err.contains("garbage-warm.ckpt.safetensors: cannot load checkpoint"),
        "{err}"
    );
}

/// `dmfb train --size 5 --steps STEPS --resume --out OUT`, which must exit 2; its stderr.
fn resume_refused(out: &std::path::Path, steps: &str) -> String {
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["train", "--size", "5", "--steps", steps, "--resume", "--out"])
        .arg(out)
        .output()
        .expect("run dmfb train");
    let err = String::from_utf8_lossy(&run.stderr).into_owned();
    assert_eq!(run.status.code(), Some(2), "{err}");
    err
}

#[test]
fn the_revisit_guard_ranks_fresh_electrodes_first_and_forgets_on_a_new_task() {
    use dmfb::route::rl::RevisitGuard;
    let (a, b, c) = (Coord::new(2, 2), Coord::new(2, 3), Coord::new(3, 2));
    let view = |pos: Coord, dest: Coord| {
        [DropletView {
            id: 1,
            pos,
            dest: Some(dest),
        }]
    };
    let dest = Coord::new(7, 7);
    let mut g = RevisitGuard::default();
    g.observe(&view(a, dest));
    g.observe(&view(b, dest));
    g.observe(&view(a, dest));
    // The policy prefers going back to b (visited once) over c (fresh): the guard overrules.
    assert_eq!(g.order(1, vec![b, c]), vec![c, b]);
    assert_eq!(g.overrules, 1);
    // Equally fresh moves keep the policy's order; another droplet is untouched.
    assert_eq!(g.order(1, vec![c, Coord::new(1, 2)]), vec![c, Coord::new(1, 2)]);
    assert_eq!(g.order(2, vec![b, c]), vec![b, c]);
    // A new destination is a new task: the visits are forgotten.
    g.observe(&view(a, Coord::new(0, 0)));
    assert_eq!(g.order(1, vec![b, c]), vec![b, c]);
    assert_eq!(g.overrules, 1);
}

#[test]
fn ppo_from_scratch_routes_every_5x5_task_within_80_000_steps() {
    // The paper's settings, no imitation, tasks without modules (the problem stable-baselines3
    // solves in 51 200–61 440 steps on the Python port, scripts/sb3_reference.py --no-modules;
    // dmfb's seeds 1–3 reached 100% at 56 320, 40 960 and 46 080 steps).
    let spec = TrainSpec {
        size: 5,
        channels: 3,
        wear: WearMode::Healthy,
        steps: 80_000,
        seed: 1,
        eval_every: 5_120,
        imitate_steps: 0,
        min_chip: 5,
        modules: false,
        hidden: 0,
    };
    let mut t = Trainer::new(spec, PpoConfig::default());
    let mut curve = Vec::new();
    while t.steps_done < 80_000 {
        t.iterate();
        if t.steps_done.is_multiple_of(5_120) {
            let (success, path) = t.evaluate(200);
            curve.push((t.steps_done, success));
            if success >= 0.99 {
                assert!(path <= 1.01, "{path}");
                return;
            }
        }
    }
    panic!("greedy success below 99% after 80 000 steps: {curve:?}");
}
