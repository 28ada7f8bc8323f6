//! Simulator throughput: single-droplet environment steps per second on one thread, random
//! actions, observation encoding included, healthy and degrading, at 10×10 and 30×30.
//! `scripts/sim-vs-dmfb-env.sh CHECKOUT` runs it beside the authors' Python DMFB-Env on the same
//! pinned core (about 64 000–72 000 steps/s at 10×10 and 29 000–32 000 at 30×30 here).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dmfb::profile::Profile;
use dmfb::rl::env::{RoutingEnv, WearMode};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::hint::black_box;

const STEPS: u64 = 10_000;

fn steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("env_steps");
    group.throughput(Throughput::Elements(STEPS));
    for size in [10usize, 30] {
        for degrading in [false, true] {
            let profile = Profile::minimal(size, size);
            let mode = if degrading {
                WearMode::Degrading
            } else {
                WearMode::Healthy
            };
            let mut env = RoutingEnv::new(&profile, size, mode, 3, 1);
            let mut rng = Pcg64Mcg::seed_from_u64(9);
            let name = format!("{size}x{size}/{}", if degrading { "degrading" } else { "healthy" });
            group.bench_function(name, |b| {
                b.iter(|| {
                    let mut reward = 0.0f32;
                    for _ in 0..STEPS {
                        let s = env.step(rng.random_range(0..4));
                        reward += s.reward;
                        if s.done {
                            env.reset();
                        }
                    }
                    black_box((reward, env.observation()[0]))
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
