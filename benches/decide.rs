//! Policy decision latency per cycle through tract (batch 1, the Table 1 network) at 10×10,
//! 20×20, 30×30 and 35×35. The models are written to target/bench-models/ so that
//! `python3 scripts/bench_ort.py target/bench-models/*.onnx` times onnxruntime on the same files
//! in the same session.

use burn::prelude::*;
use criterion::{Criterion, criterion_group, criterion_main};
use dmfb::rl::export::export_onnx;
use dmfb::rl::policy::PolicyNet;
use dmfb::route::rl::Policy;
use std::hint::black_box;
use std::path::Path;

fn decide(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bench-models");
    std::fs::create_dir_all(&dir).expect("dir");
    let mut group = c.benchmark_group("decide_tract");
    for size in [10usize, 20, 30, 35] {
        let path = dir.join(format!("table1-{size}x{size}.onnx"));
        export_onnx(&PolicyNet::new(3, size, 1, &Device::flex()), 3, size, &path).expect("export");
        let policy = Policy::load(&path).expect("load");
        let mut obs = vec![0.0f32; policy.shape.len()];
        obs[0] = 1.0;
        obs[size * size + size * size - 1] = 1.0;
        group.bench_function(format!("{size}x{size}"), |b| {
            b.iter(|| black_box(policy.logits(&obs).expect("run")))
        });
    }
    group.finish();
}

criterion_group!(benches, decide);
criterion_main!(benches);
