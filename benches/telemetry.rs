//! What the console's telemetry costs per cycle at 35×35, after 0, 1 000 and 10 000 completed
//! tasks (a cost that grows with the run's length shows as a rising line): `snapshot`, the whole
//! state (what the worker sent after every cycle before, and now sends once), and `update`, what
//! the worker now sends after each cycle (`Publisher::next` after one routing cycle; the cycle
//! itself is not timed). `cargo bench --bench telemetry`.

use criterion::{Criterion, criterion_group, criterion_main};
use dmfb::board::SimChip;
use dmfb::engine::telemetry::{Live, Publisher, snapshot};
use dmfb::engine::{Engine, backend};
use dmfb::profile::Profile;
use dmfb::route::RouterKind;
use dmfb::sim::tasks::TaskGenerator;
use std::hint::black_box;
use std::time::{Duration, Instant};

const SIDE: usize = 35;

/// An engine on a simulated 35×35 chip (static router) that has completed `tasks` tasks.
fn engine_after(tasks: usize) -> (Engine, SimChip) {
    let profile = Profile::minimal(SIDE, SIDE);
    let spec = profile.simulator.clone();
    let router = RouterKind::Static.build(None, SIDE, SIDE, true).expect("router");
    let (mut engine, chip) = backend::simulated(profile.clone(), &spec, 1, router).expect("engine");
    let mut tasks_of = TaskGenerator::new(profile.grid(), engine.blocked().to_vec(), 3);
    let mut done = 0;
    while done < tasks {
        let task = tasks_of.next_task();
        chip.lock().clear_droplets();
        chip.lock().place(task.start).expect("place");
        engine.set_task_modules(task.modules.clone());
        engine.resync().expect("resync");
        let id = engine.droplets()[0].id;
        engine.route(id, task.dest).expect("route");
        for _ in 0..20 * 2 * SIDE {
            if engine.step().expect("step").arrived.contains(&id) {
                done += 1;
                break;
            }
        }
        engine.take_events();
    }
    (engine, chip)
}

/// One routing cycle, giving the droplet a new task when it has none.
fn keep_routing(engine: &mut Engine, chip: &SimChip) {
    if engine.droplets().first().is_none_or(|d| d.dest.is_none()) {
        let far = dmfb::chip::Coord::new(SIDE - 1, SIDE - 1);
        let near = dmfb::chip::Coord::new(0, 0);
        let at = engine.droplets().first().map(|d| d.pos);
        let dest = if at.is_some_and(|p| p.row > SIDE / 2) {
            near
        } else {
            far
        };
        if at.is_none() {
            chip.lock().place(near).expect("place");
            engine.resync().expect("resync");
        }
        engine.set_task_modules(Vec::new());
        let id = engine.droplets()[0].id;
        engine.route(id, dest).expect("route");
    }
    engine.step().expect("step");
    engine.take_events();
}

fn telemetry(c: &mut Criterion) {
    let mut group = c.benchmark_group("telemetry_35x35");
    for tasks in [0usize, 1_000, 10_000] {
        let (mut engine, chip) = engine_after(tasks);
        group.bench_function(format!("snapshot_after_{tasks}_tasks"), |b| {
            b.iter(|| black_box(snapshot(&mut engine, true, Duration::from_millis(250), 0)))
        });
        let mut publisher = Publisher::new();
        black_box(publisher.next(&mut engine, Live::default()));
        group.bench_function(format!("update_after_{tasks}_tasks"), |b| {
            b.iter_custom(|iters| {
                let mut spent = Duration::ZERO;
                for _ in 0..iters {
                    keep_routing(&mut engine, &chip);
                    let start = Instant::now();
                    black_box(publisher.next(&mut engine, Live::default()));
                    spent += start.elapsed();
                }
                spent
            })
        });
    }
    group.finish();
}

criterion_group!(benches, telemetry);
criterion_main!(benches);
