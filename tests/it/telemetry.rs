//! The console's telemetry: the whole snapshot once, then updates of what changed, which
//! rebuild exactly the state a fresh snapshot shows, and stay small however long the run.

use dmfb::chip::Coord;
use dmfb::engine::telemetry::{Live, Publisher, Snapshot, Telemetry, snapshot};
use dmfb::engine::{Engine, backend};
use dmfb::profile::Profile;
use dmfb::route::RouterKind;
use std::time::Duration;

/// An engine on a simulated `side`×`side` chip with one droplet at (1, 1).
fn engine(side: usize) -> Engine {
    let profile = Profile::minimal(side, side);
    let spec = profile.simulator.clone();
    let router = RouterKind::Adaptive.build(None, side, side, true).expect("router");
    let (mut e, chip) = backend::simulated(profile, &spec, 5, router).expect("engine");
    chip.lock().place(Coord::new(1, 1)).expect("place");
    e.resync().expect("resync");
    e
}

fn live() -> Live {
    Live {
        running: true,
        period: Duration::from_millis(100),
        ..Live::default()
    }
}

#[test]
fn updates_applied_to_the_first_snapshot_rebuild_a_fresh_snapshot_every_cycle() {
    let mut e = engine(10);
    let mut publisher = Publisher::new();
    let Telemetry::Snapshot(first) = publisher.next(&mut e, live()) else {
        panic!("the first report is the whole snapshot");
    };
    let mut seen: Snapshot = *first;
    let targets = [Coord::new(8, 8), Coord::new(1, 8), Coord::new(8, 1)];
    let mut changed = 0;
    for cycle in 0..300 {
        if e.droplets().iter().all(|d| d.dest.is_none()) {
            let id = e.droplets()[0].id;
            e.route(id, targets[cycle % targets.len()]).expect("route");
        }
        if cycle == 40 {
            e.set_voltage(Coord::new(4, 4), 150.0).expect("lower");
        }
        e.step().expect("step");
        e.take_events();
        let Telemetry::Update(u) = publisher.next(&mut e, live()) else {
            panic!("after the first report, updates");
        };
        assert!(
            u.electrodes.len() <= 4,
            "cycle {cycle}: {} electrodes changed",
            u.electrodes.len()
        );
        changed += u.electrodes.len();
        seen.apply(*u);
        let mut fresh = snapshot(&mut e, true, Duration::from_millis(100), 0);
        fresh.driver = None;
        assert_eq!(seen, fresh, "cycle {cycle}");
    }
    assert!(
        changed > 300,
        "the updates carried the electrodes the droplet wore: {changed}"
    );
}

#[test]
fn the_statistics_an_update_carries_keep_a_fixed_window_of_tasks() {
    let mut e = engine(8);
    let mut publisher = Publisher::new();
    publisher.next(&mut e, live());
    let mut last = None;
    for _ in 0..40_000 {
        if e.stats().tasks_completed > dmfb::engine::RECENT_TASKS as u64 + 40 {
            break;
        }
        if e.droplets().iter().all(|d| d.dest.is_none()) {
            let id = e.droplets()[0].id;
            let dest = if e.droplets()[0].pos.row > 3 {
                Coord::new(1, 1)
            } else {
                Coord::new(6, 6)
            };
            e.route(id, dest).expect("route");
        }
        e.step().expect("step");
        e.take_events();
        last = Some(publisher.next(&mut e, live()));
    }
    let Some(Telemetry::Update(u)) = last else {
        panic!("updates")
    };
    assert!(
        u.stats.tasks_completed > dmfb::engine::RECENT_TASKS as u64,
        "{}",
        u.stats.tasks_completed
    );
    assert_eq!(u.stats.recent_task_cycles.len(), dmfb::engine::RECENT_TASKS);
}
