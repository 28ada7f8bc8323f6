//! Digital-twin fine-tuning (`rl-twin`): a round on twins of a chip brings the shipped
//! `rl-health` policy closer to the teacher on that chip's wear; rounds follow the health
//! estimate (none on a healthy chip), lockstep runs repeat, and a model it cannot fine-tune is a
//! clear error.

use crate::common;

use burn::prelude::*;
use dmfb::experiment::{Lowered, RunSpec, TaskRun, run_routing};
use dmfb::profile::Profile;
use dmfb::rl::env::RoutingEnv;
use dmfb::rl::ppo::Trainer;
use dmfb::route::RouterKind;
use dmfb::route::twin::twin_trainer;
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// A 10×10 health map: a third of the electrodes worn to 0.05–0.5, seeded.
fn worn_map(seed: u64) -> Vec<f64> {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    (0..100)
        .map(|_| {
            if rng.random_bool(0.33) {
                rng.random_range(0.05..0.5)
            } else {
                1.0
            }
        })
        .collect()
}

/// Mean KL(teacher ‖ π) over 300 states of a fresh twin (its own seed).
fn kl_to_teacher(t: &Trainer, health: &[f64]) -> f64 {
    let grid = Profile::minimal(10, 10).grid();
    let fixed = grid.missing_mask().to_vec();
    let mut env = RoutingEnv::twin(grid, fixed, health, 10, 4, 991);
    common::distance_to_teacher(&t.model().valid(), &mut env, 300).1
}

#[test]
fn twin_rounds_bring_the_shipped_policy_closer_to_the_teacher_on_this_chips_wear() {
    let health = worn_map(5);
    let mut t = twin_trainer(&Profile::minimal(10, 10).grid(), &health, 10);
    t.resume(&repo("models/rl-health-10x10.ckpt.safetensors"))
        .expect("the shipped checkpoint");
    let before = kl_to_teacher(&t, &health);
    // Eight rounds (4 096 imitation steps). With the rl-health-10x10 of 2026-12-20 (closer to
    // the teacher from the start: 0.36-0.49 on maps 5-8) they end at 0.89, 0.83, 0.93 and 0.69
    // of where they started; the earlier model's at 0.62-0.70.
    for _ in 0..8 {
        t.set_health(&health);
        t.iterate();
    }
    let after = kl_to_teacher(&t, &health);
    eprintln!("KL to the teacher on the twin's wear: {before:.4} -> {after:.4}");
    assert!(after < before * 0.95, "KL {before:.4} -> {after:.4}");
}

fn run(profile: &Profile, tasks: usize, lowered: Option<Lowered>) -> TaskRun {
    let mut cfg = RunSpec::for_profile(profile, tasks, 4);
    cfg.degrade_frac = Some(0.0);
    cfg.lowered = lowered;
    run_routing(profile, RouterKind::RlTwin, &cfg).expect("rl-twin runs")
}

#[test]
fn rounds_follow_the_health_estimate_and_lockstep_runs_repeat() {
    let profile = Profile::load(&repo("profiles/fabricated-6x6.toml")).expect("profile");
    let lowered = Some(Lowered {
        at: dmfb::chip::Coord::new(3, 4),
        vpp: 150.0,
    });
    let a = run(&profile, 150, lowered);
    let updates = a.learning.learning_updates.expect("rl-twin reports its rounds");
    assert!(updates >= 1, "a failing electrode starts a round: {a:?}");
    assert_eq!(a.totals.completed, 150);
    let b = run(&profile, 150, lowered);
    assert_eq!(
        a.totals.per_task, b.totals.per_task,
        "lockstep fine-tuning is reproducible"
    );
    assert_eq!(b.learning.learning_updates, Some(updates));
    // A healthy chip's estimate never moves far enough: no round, nothing spent.
    let healthy = run(&profile, 150, None);
    assert_eq!(healthy.learning.learning_updates, Some(0));
}

#[test]
fn a_model_rl_twin_cannot_fine_tune_is_a_clear_error() {
    let three = RouterKind::RlTwin
        .build(Some(&repo("models/rl-10x10.onnx")), 6, 6, true)
        .err()
        .expect("a 3-channel model is refused");
    assert!(three.to_string().contains("4-channel"), "{three}");
    let dir = std::env::temp_dir().join(format!("dmfb-twin-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let alone = dir.join("rl-health-alone.onnx");
    std::fs::copy(repo("models/rl-health-10x10.onnx"), &alone).expect("copy");
    let err = RouterKind::RlTwin
        .build(Some(&alone), 6, 6, true)
        .err()
        .expect("no checkpoint beside it is refused");
    let msg = err.to_string();
    assert!(
        msg.contains("rl-health-alone.ckpt.safetensors") && msg.contains("does not exist"),
        "{msg}"
    );
}
