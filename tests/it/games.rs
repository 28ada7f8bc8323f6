//! Multi-droplet games (`dmfb eval --agents N`): the space-time planner completes every game on
//! a wearing chip (three droplets; 95 % of five-droplet games) without breaking a fluidic rule
//! and close to the lower bound, where routing
//! each droplet on its own in id order deadlocks; the command reports makespans and refuses
//! bad agent counts.

use dmfb::chip::joint::{Solvability, solvability};
use dmfb::chip::{Coord, Rect};
use dmfb::engine::{Event, StallReason, backend};
use dmfb::experiment::{RunSpec, run_games};
use dmfb::profile::Profile;
use dmfb::route::RouterKind;
use std::path::Path;
use std::process::Command;

fn profile(name: &str) -> Profile {
    Profile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles").join(name)).expect("profile")
}

#[test]
fn the_space_time_planner_completes_every_game_without_a_broken_rule() {
    for (chip, agents, games) in [
        ("sim-10x10.toml", 3, 300),
        ("sim-20x20.toml", 3, 100),
        ("sim-10x10.toml", 5, 100),
    ] {
        let p = profile(chip);
        let mut cfg = RunSpec::for_profile(&p, games, 11);
        cfg.degrade_frac = Some(0.1);
        let planner = run_games(&p, RouterKind::SpaceTime, &cfg, agents)
            .expect("games")
            .totals;
        // Five droplets on 10×10 can wall a droplet in behind one that already arrived (an
        // arrived droplet is not moved again): prioritized planning is not complete there.
        let need = if agents <= 3 { games } else { games * 95 / 100 };
        assert!(
            planner.completed >= need,
            "{chip}, {agents} droplets: {} of {games}",
            planner.completed
        );
        assert_eq!(planner.violations, 0);
        assert!(
            planner.mean_cycles <= 1.35 * planner.mean_shortest_path,
            "{chip}: makespan {} against the lower bound {}",
            planner.mean_cycles,
            planner.mean_shortest_path
        );
        let id_order = run_games(&p, RouterKind::Static, &cfg, agents).expect("games").totals;
        assert!(
            id_order.completed < games,
            "{chip}: static in id order must show the games are hard"
        );
    }
}

/// Plays one game with the space-time planner on `p` (no wear, `modules` blocked): asserts the
/// exhaustive search finds it solvable, and returns where each droplet stands after `cycles`
/// and every event.
fn play_planner(
    p: Profile,
    modules: Vec<Rect>,
    starts: &[Coord],
    dests: &[Coord],
    cycles: usize,
) -> (Vec<Coord>, Vec<Event>) {
    let mut spec = p.simulator.clone();
    spec.degrade_frac = 0.0;
    let router = RouterKind::SpaceTime
        .build(None, p.grid.rows, p.grid.cols, true)
        .expect("router");
    let (mut e, chip) = backend::simulated(p, &spec, 1, router).expect("engine");
    for s in starts {
        chip.lock().place(*s).expect("place");
    }
    e.set_task_modules(modules);
    e.resync().expect("resync");
    let ids: Vec<_> = starts
        .iter()
        .map(|s| e.droplets().iter().find(|d| d.pos == *s).expect("seen").id)
        .collect();
    for (id, d) in ids.iter().zip(dests) {
        e.route(*id, *d).expect("route");
    }
    let found = solvability(e.grid(), e.blocked(), starts, dests, 2_000_000);
    assert!(matches!(found, Solvability::Solvable(_)), "{found:?}");
    let mut events = Vec::new();
    for _ in 0..cycles {
        e.step().expect("cycle");
        events.extend(e.take_events());
    }
    let at = ids
        .iter()
        .map(|id| e.droplets().iter().find(|d| d.id == *id).expect("droplet").pos)
        .collect();
    (at, events)
}

fn square(row: usize, col: usize, side: usize) -> Rect {
    Rect {
        origin: Coord::new(row, col),
        rows: side,
        cols: side,
    }
}

#[test]
fn the_game_where_a_droplet_passed_over_its_destination_completes() {
    // A game of the 10 000-game table (10×10, 2 droplets): A's destination (8,5) cuts the bottom
    // band that B must cross to reach (6,0) in its pocket. There, on the chip's learned health,
    // A planned to pass over its destination, step aside while B went by and come back; the
    // engine ends a task on arrival, so A stopped there at once and walled B in. (On a fresh
    // chip's health the plan differs; the rule itself is the planner's unit test
    // `a_plan_reaches_its_destination_only_at_its_end`.)
    let modules = vec![square(6, 6, 2), square(2, 0, 2), square(4, 1, 3)];
    let (starts, dests) = (
        [Coord::new(6, 8), Coord::new(1, 0)],
        [Coord::new(8, 5), Coord::new(6, 0)],
    );
    let (at, events) = play_planner(Profile::minimal(10, 10), modules, &starts, &dests, 60);
    assert!(
        !events.iter().any(|ev| matches!(ev, Event::Abandoned { .. })),
        "{events:?}"
    );
    assert_eq!(at, dests, "both arrived: {events:?}");
}

#[test]
fn the_planner_plans_droplets_together_when_no_order_plans_them_all() {
    // A game of the 10 000-game table (10×10, 3 droplets) where two droplets meet head-on by
    // the left edge: whichever is planned first, the other cannot get out of its way in time,
    // so prioritized planning alone held both for good.
    let modules = vec![square(1, 6, 2), square(1, 4, 2), square(4, 7, 3)];
    let starts = [Coord::new(1, 9), Coord::new(7, 0), Coord::new(5, 1)];
    let dests = [Coord::new(7, 4), Coord::new(1, 1), Coord::new(8, 1)];
    let (at, events) = play_planner(Profile::minimal(10, 10), modules, &starts, &dests, 60);
    let stalls: Vec<_> = events
        .iter()
        .filter(|ev| matches!(ev, Event::Stalled { .. } | Event::Abandoned { .. }))
        .collect();
    assert!(stalls.is_empty(), "{stalls:?}");
    assert_eq!(at, dests, "all arrived: {events:?}");
}

#[test]
fn a_droplet_the_plan_has_wait_long_is_reported_and_not_given_up() {
    // A corridor 36 electrodes long with one bay near its east end: A runs from the west end to
    // the east end while B, in the bay, must wait for it to pass (about 34 cycles, more than the
    // three times stall_cycles after which a droplet with no safe move is given up), then run
    // to the west end.
    let (rows, cols) = (5, 36);
    let mut p = Profile::minimal(rows, cols);
    let k = p.routing.stall_cycles as usize;
    p.grid.missing = (0..rows)
        .filter(|&r| r != 2)
        .flat_map(|r| (0..cols).map(move |c| [r, c]))
        .filter(|&[r, c]| !(c == 33 && r > 2))
        .collect();
    let (starts, dests) = (
        [Coord::new(2, 0), Coord::new(4, 33)],
        [Coord::new(2, 35), Coord::new(2, 0)],
    );
    let (at, events) = play_planner(p, Vec::new(), &starts, &dests, 120);
    assert!(
        !events.iter().any(|ev| matches!(ev, Event::Abandoned { .. })),
        "{events:?}"
    );
    assert_eq!(at, dests, "both arrived: {events:?}");
    let reports: Vec<u64> = events
        .iter()
        .filter_map(|ev| match ev {
            Event::Stalled {
                cycles,
                reason: StallReason::WaitingAsPlanned { .. },
                ..
            } => Some(*cycles),
            _ => None,
        })
        .collect();
    assert!(
        reports.len() >= 3 && reports[0] == k as u64,
        "reported every {k} cycles: {events:?}"
    );
}

#[test]
fn eval_with_agents_reports_makespan_and_refuses_bad_counts() {
    let dmfb = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_dmfb"))
            .args(args)
            .output()
            .expect("run dmfb")
    };
    let out = dmfb(&[
        "eval",
        "--agents",
        "2",
        "--routers",
        "static,space-time",
        "--tasks",
        "20",
        "--seeds",
        "1",
        "--buckets",
        "2",
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["agents"], 2);
    let planner = &v["routers"]["space-time"];
    assert_eq!(planner["completion"], 1.0, "{v}");
    assert!(
        planner["refusals"].is_number() && planner["mean_lower_bound"].as_f64() > Some(0.0),
        "{v}"
    );
    assert_eq!(planner["completion_of_solvable"], 1.0, "{v}");
    assert_eq!(planner["incomplete_games"], serde_json::json!([[]]), "{v}");
    // Static in id order leaves games unfinished; each is listed with the search's verdict.
    let id_order = &v["routers"]["static"];
    let listed = id_order["incomplete_games"][0].as_array().expect("list").len() as f64;
    let incomplete = (20.0 * (1.0 - id_order["completion"].as_f64().expect("completion"))).round();
    assert_eq!(listed, incomplete, "{v}");
    for g in id_order["incomplete_games"][0].as_array().expect("list") {
        let kind = g["verdict"]["kind"].as_str().expect("verdict");
        assert!(["solvable", "unsolvable", "undecided"].contains(&kind), "{g}");
    }
    for bad in ["0", "9", "x"] {
        let out = dmfb(&["eval", "--agents", bad, "--tasks", "5"]);
        assert_eq!(out.status.code(), Some(2), "--agents {bad}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("--agents"));
    }
}
