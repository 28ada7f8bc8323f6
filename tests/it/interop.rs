//! Interop: policies made outside dmfb — tests/fixtures/foreign-policy-8x8.onnx (onnx.helper,
//! hand-set) and tests/fixtures/torch-policy-8x8.onnx (trained and exported by PyTorch), each
//! built by the script beside it — load and route, and the shipped models and both fixtures give
//! onnxruntime's outputs in tract. The onnxruntime comparison needs python3 with onnxruntime; it is skipped with a
//! message when that is missing, unless DMFB_REQUIRE_ORT=1 (CI sets it).

use dmfb::route::rl::Policy;
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn foreign() -> PathBuf {
    root().join("tests/fixtures/foreign-policy-8x8.onnx")
}

/// `dmfb sim` on the fabricated 6×6 chip (healthy) with `router` over `model`: its JSON.
fn route_6x6(router: &str, model: &Path, tasks: &str, extra: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args([
            "sim",
            "--profile",
            "profiles/fabricated-6x6.toml",
            "--router",
            router,
            "--degrade-frac",
            "0",
            "--tasks",
            tasks,
            "--json",
        ])
        .args(extra)
        .arg("--model")
        .arg(model)
        .current_dir(root())
        .output()
        .expect("run");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("json")
}

#[test]
fn a_foreign_policy_with_the_contract_loads_and_routes() {
    let p = Policy::load(&foreign()).expect("foreign model loads");
    assert_eq!((p.shape.channels, p.shape.height, p.shape.width), (3, 8, 8));
    let v = route_6x6("rl", &foreign(), "100", &[]);
    let completed = v["completed"].as_u64().unwrap_or(0);
    assert!(
        completed >= 90,
        "the hand-set foreign policy routes most tasks on the 6x6 chip: {completed}/100"
    );
    assert_eq!(v["violations"], 0);
}

fn torch_made() -> PathBuf {
    root().join("tests/fixtures/torch-policy-8x8.onnx")
}

#[test]
fn a_policy_trained_and_exported_by_pytorch_loads_and_routes() {
    let p = Policy::load(&torch_made()).expect("the PyTorch export loads");
    assert_eq!((p.shape.channels, p.shape.height, p.shape.width), (3, 8, 8));
    // The bare policy (no revisit guard), so the score is the PyTorch network's own.
    let v = route_6x6("rl-raw", &torch_made(), "200", &["--seed", "3"]);
    let completed = v["completed"].as_u64().unwrap_or(0);
    assert!(
        completed >= 190,
        "the PyTorch policy routes the 6x6 chip: {completed}/200"
    );
    assert_eq!(v["violations"], 0);
}

fn have_ort() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import onnxruntime, numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("DMFB_REQUIRE_ORT").is_err(),
            "onnxruntime is required (DMFB_REQUIRE_ORT is set)"
        );
        eprintln!("SKIPPED: python3 with onnxruntime not found (pip install onnxruntime numpy)");
    }
    ok
}

#[test]
fn tract_and_onnxruntime_agree_on_every_shipped_model() {
    if !have_ort() {
        return;
    }
    let mut models: Vec<PathBuf> = std::fs::read_dir(root().join("models"))
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
                .collect()
        })
        .unwrap_or_default();
    models.push(foreign());
    models.push(torch_made());
    models.sort();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(21);
    for m in models {
        let policy = Policy::load(&m).expect("load");
        let s = policy.shape;
        let observations: Vec<Vec<f32>> = (0..8)
            .map(|_| {
                (0..s.len())
                    .map(|_| if rng.random_bool(0.15) { 1.0 } else { 0.0 })
                    .collect()
            })
            .collect();
        let file = std::env::temp_dir().join(format!("dmfb-ort-{}.json", std::process::id()));
        let spec = serde_json::json!({"shape": [1, s.channels, s.height, s.width], "observations": observations});
        std::fs::write(&file, spec.to_string()).expect("write");
        let out = Command::new("python3")
            .arg(root().join("scripts/ort_logits.py"))
            .arg(&m)
            .arg(&file)
            .output()
            .expect("python");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
        for (k, obs) in observations.iter().enumerate() {
            let tract = policy.logits(obs).expect("tract");
            let ort: Vec<f64> = v["logits"][k]
                .as_array()
                .expect("row")
                .iter()
                .map(|x| x.as_f64().unwrap_or(f64::NAN))
                .collect();
            // Relative to the logit's size (the foreign model's logits reach ±70).
            let diff = tract
                .iter()
                .zip(&ort)
                .map(|(a, b)| (f64::from(*a) - b).abs() / b.abs().max(1.0))
                .fold(0.0, f64::max);
            // float32 sums taken in another order: up to 1.03e-5 measured on the 20×20 model
            // (its logits reach ~30), well under 1e-5 on the smaller ones.
            assert!(
                diff <= 3e-5,
                "{}: max |tract - onnxruntime| / max(1, |onnxruntime|) = {diff}",
                m.display()
            );
        }
    }
}
