//! `dmfb score --symmetric`: a policy's logits averaged over the chip's eight symmetries turn
//! with the chip (the shipped network, run for real), and the command scores with them.

use dmfb::rl::symmetry::Symmetry;
use dmfb::route::rl::Policy;
use dmfb::route::score::{ScoreSpec, score_policy};
use dmfb::route::symmetry::symmetric_logits;
use rand::{Rng, SeedableRng};
use std::path::Path;

fn shipped(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models").join(name)
}

#[test]
fn symmetric_logits_turn_with_the_chip() {
    let policy = Policy::load(&shipped("rl-10x10.onnx")).expect("the shipped model loads");
    let len = policy.shape.len();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
    for k in 0..4 {
        let obs: Vec<f32> = (0..len).map(|_| f32::from(u8::from(rng.random_bool(0.2)))).collect();
        let plain = symmetric_logits(&policy, &obs).expect("logits");
        for sym in Symmetry::ALL {
            let mut turned = vec![0.0; len];
            sym.apply(policy.shape, &obs, &mut turned);
            let logits = symmetric_logits(&policy, &turned).expect("logits");
            for (a, want) in plain.iter().enumerate() {
                let got = logits[sym.action(a)];
                assert!(
                    (got - want).abs() <= 1e-4 * (1.0 + want.abs()),
                    "observation {k}, {sym:?}: move {a} has {want} unturned and {got} turned"
                );
            }
        }
    }
}

#[test]
fn dmfb_score_symmetric_scores_with_the_averaged_logits() {
    let model = shipped("rl-10x10.onnx");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["score", "--symmetric", "--tasks", "150", "--json", "--model"])
        .arg(&model)
        .output()
        .expect("run dmfb score");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(json["symmetric"], true, "{json}");
    let policy = Policy::load(&model).expect("loads");
    let spec = |symmetric| ScoreSpec {
        tasks: 150,
        seed: 1,
        modules: true,
        symmetric,
    };
    let averaged = score_policy(&policy, spec(true), || ()).expect("scores");
    assert_eq!(json["arrived"].as_u64(), Some(averaged.arrived as u64), "{json}");
    assert_eq!(json["path_ratio"].as_f64(), Some(averaged.path_ratio), "{json}");
    let single = score_policy(&policy, spec(false), || ()).expect("scores");
    assert_ne!(
        (single.arrived, single.path_ratio),
        (averaged.arrived, averaged.path_ratio),
        "150 tasks routed alike with one pass and with eight: the flag changed nothing"
    );
}
