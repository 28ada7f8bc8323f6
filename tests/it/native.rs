//! The native Table 1 network (src/route/native) against tract on the same ONNX files: every
//! shipped policy runs natively and gives tract's logits and value, and so do fresh networks at
//! the sizes where the Winograd tiles and the ceil-mode pools have ragged edges; a network that
//! is not Table 1's stays with tract.

use burn::prelude::*;
use dmfb::rl::export::export_onnx;
use dmfb::rl::policy::PolicyNet;
use dmfb::route::rl::Policy;
use rand::{Rng, SeedableRng};
use std::path::Path;

/// Random 0/1 observations (cells of the droplet, goal, blocked and wear channels) and
/// graded ones, as many as `n`.
fn observations(len: usize, n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    (0..n)
        .map(|k| {
            (0..len)
                .map(|_| match k % 2 {
                    0 => f32::from(u8::from(rng.random_bool(0.15))),
                    _ => rng.random_range(0.0..1.0),
                })
                .collect()
        })
        .collect()
}

/// Native and tract outputs agree to float rounding, and pick the same action unless tract's
/// two best logits are within rounding of each other.
fn assert_agrees(policy: &Policy, what: &str, seed: u64) {
    for (k, obs) in observations(policy.shape.len(), 12, seed).iter().enumerate() {
        let (native, native_value) = policy.evaluate(obs).expect("native");
        let (tract, tract_value) = policy.evaluate_tract(obs).expect("tract");
        let scale = 1.0 + tract.iter().fold(tract_value.abs(), |m, x| m.max(x.abs()));
        for (a, b) in native.iter().zip(&tract).chain([(&native_value, &tract_value)]) {
            assert!(
                (a - b).abs() <= 1e-4 * scale,
                "{what}, observation {k}: native {native:?} {native_value} against tract {tract:?} {tract_value}"
            );
        }
        let best = |v: &[f32]| (0..v.len()).max_by(|&i, &j| v[i].total_cmp(&v[j])).expect("logits");
        let mut sorted = tract.clone();
        sorted.sort_by(|a, b| b.total_cmp(a));
        if sorted[0] - sorted[1] > 1e-4 * scale {
            assert_eq!(best(&native), best(&tract), "{what}, observation {k}: another action");
        }
    }
}

#[test]
fn every_shipped_policy_runs_natively_and_gives_tracts_outputs() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let mut models: Vec<_> = std::fs::read_dir(&dir)
        .expect("models/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
        .collect();
    models.sort();
    assert!(models.len() >= 10, "the shipped models are found");
    for (k, path) in models.iter().enumerate() {
        let policy = Policy::load(path).expect("load");
        assert!(policy.is_native(), "{} runs natively", path.display());
        assert_agrees(&policy, &path.display().to_string(), k as u64);
    }
}

#[test]
fn fresh_networks_with_ragged_tiles_and_pools_agree_with_tract() {
    let dir = tempfile_dir();
    // Odd sides give half-empty Winograd tiles and ceil-mode pools over the edge; maps of side 5
    // and up go through Winograd, smaller ones and every first layer through im2col; 4 to 6
    // channels are the wear channel and a team's policies (5 actions).
    for (channels, size, actions) in [(3, 5, 4), (4, 6, 4), (3, 7, 4), (5, 13, 5), (6, 13, 5), (4, 35, 4)] {
        let net = PolicyNet::with_action_count(channels, size, actions, 7 + size as u64, &Device::flex());
        let path = dir.join(format!("fresh-{channels}-{size}.onnx"));
        export_onnx(&net, channels, size, &path).expect("export");
        let policy = Policy::load(&path).expect("load");
        assert!(policy.is_native(), "{channels}×{size}×{size} runs natively");
        assert_agrees(&policy, &format!("{channels}×{size}×{size}"), size as u64);
    }
}

#[test]
fn a_network_that_is_not_table_ones_stays_with_tract() {
    let dir = tempfile_dir();
    let net = PolicyNet::with_hidden(3, 10, 64, 3, &Device::flex());
    let path = dir.join("hidden.onnx");
    export_onnx(&net, 3, 10, &path).expect("export");
    let policy = Policy::load(&path).expect("load");
    assert!(!policy.is_native(), "a hidden layer at the heads is not recognised");
    let obs = observations(policy.shape.len(), 1, 5).remove(0);
    assert_eq!(
        policy.evaluate(&obs).expect("run"),
        policy.evaluate_tract(&obs).expect("tract")
    );
    let foreign = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/foreign-policy-8x8.onnx");
    assert!(
        !Policy::load(&foreign).expect("load").is_native(),
        "a hand-made graph stays with tract"
    );
}

fn tempfile_dir() -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "dmfb-native-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// `dmfb` run with `args`, natively or (`tract_only`) with every policy on tract: its stdout.
fn dmfb(args: &[&str], tract_only: bool) -> String {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"));
    cmd.args(args).current_dir(env!("CARGO_MANIFEST_DIR"));
    if tract_only {
        cmd.env(dmfb::route::rl::TRACT_ONLY_VAR, "1");
    } else {
        cmd.env_remove(dmfb::route::rl::TRACT_ONLY_VAR);
    }
    let out = cmd.output().expect("dmfb runs");
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8")
}

#[test]
fn scores_and_routes_are_the_same_natively_and_through_tract() {
    for model in ["models/rl-20x20.onnx", "models/rl-health-10x10.onnx"] {
        let score = ["score", "--model", model, "--tasks", "100", "--json"];
        let (native, tract) = (dmfb(&score, false), dmfb(&score, true));
        assert!(native.contains(r#""runtime": "native""#), "{native}");
        assert!(tract.contains(r#""runtime": "tract""#), "{tract}");
        assert_eq!(native.replace("native", "tract"), tract, "{model}: the same score");
    }
    let sim = [
        "sim",
        "--profile",
        "profiles/sim-10x10.toml",
        "--router",
        "rl-health",
        "--tasks",
        "40",
        "--seed",
        "3",
        "--json",
    ];
    assert_eq!(dmfb(&sim, false), dmfb(&sim, true), "the same run on a wearing chip");
}
