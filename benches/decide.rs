//! Policy decision latency per cycle (batch 1) on the shipped `models/rl-{10x10,20x20,30x30,35x35}.onnx`,
//! natively (what the routers run) and through tract; and a team's for 3 droplets at 10×10 and
//! 30×30 (three calls, or one batched call through tract), on models written to
//! target/bench-models/. `scripts/decide-vs-ort.sh` runs this beside onnxruntime on the same files
//! and the same core.

use burn::prelude::*;
use criterion::{Criterion, criterion_group, criterion_main};
use dmfb::rl::export::{export_onnx, export_onnx_batch};
use dmfb::rl::policy::PolicyNet;
use dmfb::route::rl::Policy;
use std::hint::black_box;
use std::path::Path;

fn decide(c: &mut Criterion) {
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let mut policies = Vec::new();
    for size in [10usize, 20, 30, 35] {
        let policy = Policy::load(&models.join(format!("rl-{size}x{size}.onnx"))).expect("a shipped model");
        assert!(policy.is_native(), "the Table 1 network runs natively");
        let mut obs = vec![0.0f32; policy.shape.len()];
        obs[0] = 1.0;
        obs[size * size + size * size - 1] = 1.0;
        policies.push((size, policy, obs));
    }
    // What a router calls: the native network.
    let mut group = c.benchmark_group("decide_native");
    for (size, policy, obs) in &policies {
        group.bench_function(format!("{size}x{size}"), |b| {
            b.iter(|| black_box(policy.logits(obs).expect("run")))
        });
    }
    group.finish();
    // The same files through tract.
    let mut group = c.benchmark_group("decide_tract");
    for (size, policy, obs) in &policies {
        group.bench_function(format!("{size}x{size}"), |b| {
            b.iter(|| black_box(policy.evaluate_tract(obs).expect("run")))
        });
    }
    group.finish();
}

/// A team's decision for 3 droplets: one call of a shared policy exported for a batch of 3,
/// against three calls of batch 1 (what the `marl` router makes: one per droplet).
fn decide_team(c: &mut Criterion) {
    use tract_onnx::prelude::*;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bench-models");
    std::fs::create_dir_all(&dir).expect("dir");
    let mut group = c.benchmark_group("decide_team_tract");
    for size in [10usize, 30] {
        let net = PolicyNet::with_action_count(5, size, 5, 1, &Device::flex());
        let one = dir.join(format!("team-{size}x{size}-b1.onnx"));
        let three = dir.join(format!("team-{size}x{size}-b3.onnx"));
        export_onnx(&net, 5, size, &one).expect("export");
        export_onnx_batch(&net, 3, 5, size, &three).expect("export");
        let policy = Policy::load(&one).expect("load");
        let batched = tract_onnx::onnx()
            .model_for_path(&three)
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .expect("batched model");
        let obs = vec![0.0f32; policy.shape.len()];
        group.bench_function(format!("{size}x{size}_3_calls"), |b| {
            b.iter(|| {
                for _ in 0..3 {
                    black_box(policy.logits(&obs).expect("run"));
                }
            })
        });
        let input: Tensor = tract_ndarray::Array4::<f32>::zeros((3, 5, size, size)).into();
        group.bench_function(format!("{size}x{size}_1_batched_call"), |b| {
            b.iter(|| black_box(batched.run(tvec!(input.clone().into())).expect("run")))
        });
    }
    group.finish();
}

criterion_group!(benches, decide, decide_team);
criterion_main!(benches);
