//! The store's cost per cycle at 35×35 with 3 droplets: the same engine cycles without a store
//! and with one (one SQLite transaction per cycle, WAL), and the store's size per 10⁶ cycles.

use criterion::{Criterion, criterion_group, criterion_main};
use dmfb::board::SimChip;
use dmfb::chip::Coord;
use dmfb::engine::{Engine, backend};
use dmfb::profile::Profile;
use dmfb::route::RouterKind;
use dmfb::store::{self, ProfileChange, RunInfo, StoreChoice};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::path::Path;

const SIDE: usize = 35;

/// An engine on a 35×35 simulated chip with three droplets, optionally on a store at `path`.
fn engine(path: Option<&Path>) -> (Engine, SimChip) {
    let profile = Profile::minimal(SIDE, SIDE);
    let router = RouterKind::Adaptive.build(None, SIDE, SIDE, true).expect("router");
    let (engine, chip) = backend::simulated(profile.clone(), &profile.simulator, 1, router).expect("engine");
    for c in [(2, 2), (17, 17), (32, 32)] {
        chip.lock().place(Coord { row: c.0, col: c.1 }).expect("place");
    }
    let mut engine = engine;
    engine.resync().expect("resync");
    let engine = match path {
        Some(p) => {
            let choice = StoreChoice {
                path: p.to_path_buf(),
                chip: None,
                on_change: ProfileChange::NewChip,
            };
            let info = RunInfo {
                command: "bench".into(),
                ..RunInfo::default()
            };
            store::attach(&choice, "sim", &info, engine).expect("store").0
        }
        None => engine,
    };
    (engine, chip)
}

/// One cycle, giving each idle droplet a new random destination first.
fn cycle(engine: &mut Engine, rng: &mut Pcg64Mcg) {
    let idle: Vec<_> = engine
        .droplets()
        .iter()
        .filter(|d| d.dest.is_none())
        .map(|d| d.id)
        .collect();
    for id in idle {
        let dest = Coord {
            row: rng.random_range(0..SIDE),
            col: rng.random_range(0..SIDE),
        };
        let _ = engine.route(id, dest);
    }
    engine.step().expect("step");
}

fn bench(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("dmfb-bench-store-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("bench.sqlite");
    let mut group = c.benchmark_group("cycle_35x35_3_droplets");
    for with_store in [false, true] {
        let (mut engine, _chip) = engine(with_store.then_some(path.as_path()));
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        let name = if with_store { "store" } else { "no_store" };
        group.bench_function(name, |b| b.iter(|| cycle(&mut engine, &mut rng)));
    }
    group.finish();
    size_per_million(&dir.join("size.sqlite"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs 20 000 cycles on a fresh store and prints its size scaled to 10⁶ cycles.
fn size_per_million(path: &Path) {
    const CYCLES: u64 = 20_000;
    {
        let (mut engine, _chip) = engine(Some(path));
        let mut rng = Pcg64Mcg::seed_from_u64(4);
        for _ in 0..CYCLES {
            cycle(&mut engine, &mut rng);
        }
    }
    let bytes: u64 = ["", "-wal"]
        .iter()
        .filter_map(|s| std::fs::metadata(format!("{}{s}", path.display())).ok())
        .map(|m| m.len())
        .sum();
    let per_million = bytes as f64 * (1_000_000.0 / CYCLES as f64) / (1024.0 * 1024.0);
    eprintln!("store size: {bytes} bytes after {CYCLES} cycles = {per_million:.0} MiB per 10^6 cycles");
}

criterion_group!(benches, bench);
criterion_main!(benches);
