//! No silent stall: a routed droplet that waits without a move is reported within
//! `routing.stall_cycles` cycles, and its task is given up (with the reason) when an idle
//! droplet holds its destination or after three times that; dispensing onto a port another
//! droplet is heading for is refused with the reason. The shapes: the console case (a
//! destination held by an idle droplet), head-on in a corridor, a ring of three, and a droplet
//! walled in by others; then 10 000 random multi-droplet games.

use dmfb::board::SimChip;
use dmfb::chip::{Coord, DropletId};
use dmfb::engine::{Engine, Event, backend};
use dmfb::profile::{ModuleKind, ModuleSpec, Profile};
use dmfb::route::RouterKind;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// An engine on `profile` (no wear) with `router`, and droplets placed at `at`.
fn engine_with(profile: Profile, router: RouterKind, at: &[Coord]) -> (Engine, SimChip) {
    let mut spec = profile.simulator.clone();
    spec.degrade_frac = 0.0;
    let (rows, cols) = (profile.grid.rows, profile.grid.cols);
    let r = router.build(None, rows, cols, true).expect("router");
    let (mut e, chip) = backend::simulated(profile, &spec, 1, r).expect("engine");
    for c in at {
        chip.lock().place(*c).expect("place");
    }
    e.resync().expect("resync");
    (e, chip)
}

fn id_at(e: &Engine, c: Coord) -> DropletId {
    e.droplets()
        .iter()
        .find(|d| d.pos == c)
        .map(|d| d.id)
        .expect("droplet there")
}

/// Steps up to `cycles` cycles, collecting the events.
fn run(e: &mut Engine, cycles: u64) -> Vec<Event> {
    let mut events = Vec::new();
    for _ in 0..cycles {
        e.step().expect("cycle");
        events.extend(e.take_events());
    }
    events
}

fn stalled(events: &[Event], id: DropletId) -> Option<&Event> {
    events
        .iter()
        .find(|e| matches!(e, Event::Stalled { id: x, .. } if *x == id))
}

fn abandoned(events: &[Event], id: DropletId) -> Option<String> {
    events.iter().find_map(|e| match e {
        Event::Abandoned { id: x, reason, .. } if *x == id => Some(reason.to_string()),
        _ => None,
    })
}

#[test]
fn a_destination_held_by_an_idle_droplet_is_reported_and_given_up() {
    // The console case: #1 heads for (5,0) while #2 sits idle on it.
    let profile = Profile::default_embedded();
    let k = profile.routing.stall_cycles;
    let (mut e, _) = engine_with(profile, RouterKind::Adaptive, &[Coord::new(5, 6), Coord::new(5, 0)]);
    let one = id_at(&e, Coord::new(5, 6));
    e.route(one, Coord::new(5, 0)).expect("route");
    let events = run(&mut e, 20);
    assert!(stalled(&events, one).is_some(), "{events:?}");
    let why = abandoned(&events, one).expect("given up");
    assert!(why.contains("held by idle droplet #2"), "{why}");
    let d = e.droplets().iter().find(|d| d.id == one).expect("droplet");
    assert_eq!(d.dest, None);
    assert!(
        d.task_cycles <= 5 + k,
        "reported within {k} cycles of waiting: {}",
        d.task_cycles
    );
    assert_eq!((e.stats().stalls, e.stats().abandoned), (1, 1));
}

#[test]
fn dispensing_onto_a_port_a_droplet_is_heading_for_is_refused() {
    let profile = Profile::default_embedded();
    let (mut e, chip) = engine_with(profile, RouterKind::Adaptive, &[Coord::new(5, 6)]);
    let one = id_at(&e, Coord::new(5, 6));
    e.route(one, Coord::new(5, 1)).expect("route");
    let r = e.dispense(3).expect("cycle"); // R4's port is (5,0)
    let refusal = r.refused.expect("refused").to_string();
    assert!(refusal.contains("(5,0)") && refusal.contains("#1"), "{refusal}");
    assert_eq!(chip.lock().droplets().len(), 1, "nothing dispensed");
}

/// A 3×12 chip whose rows 0 and 2 are modules: a one-electrode corridor along row 1.
fn corridor() -> Profile {
    let mut p = Profile::minimal(3, 12);
    for (name, row) in [("top", 0), ("bottom", 2)] {
        p.modules.push(ModuleSpec {
            name: name.into(),
            origin: [row, 0],
            size: [1, 12],
            kind: ModuleKind::Obstacle,
        });
    }
    p
}

#[test]
fn head_on_in_a_corridor_is_reported_and_resolved() {
    let p = corridor();
    let k = p.routing.stall_cycles;
    let (a, b) = (Coord::new(1, 1), Coord::new(1, 10));
    let (mut e, _) = engine_with(p, RouterKind::Adaptive, &[a, b]);
    let (one, two) = (id_at(&e, a), id_at(&e, b));
    e.route(one, b).expect("route");
    e.route(two, a).expect("route");
    let events = run(&mut e, 12 + 3 * k);
    for id in [one, two] {
        assert!(stalled(&events, id).is_some(), "#{id} reported: {events:?}");
    }
    let given_up: Vec<_> = [one, two].into_iter().filter_map(|id| abandoned(&events, id)).collect();
    assert!(!given_up.is_empty(), "the deadlock is broken: {events:?}");
    assert!(given_up.iter().all(|w| w.contains("no safe move")), "{given_up:?}");
    assert!(
        e.droplets().iter().all(|d| d.waiting < k),
        "nobody left waiting silently"
    );
}

#[test]
fn a_ring_of_three_arrives_or_is_reported() {
    // A 3x3 chip with its centre a module: an 8-cell ring. Three droplets, each heading for the
    // next one's cell, with no room to pass. (Measured: id-order coordination rotates them round
    // the ring and all three arrive in 5-8 cycles; whatever a router does, none waits silently.)
    let mut p = Profile::minimal(3, 3);
    p.modules.push(ModuleSpec {
        name: "centre".into(),
        origin: [1, 1],
        size: [1, 1],
        kind: ModuleKind::Obstacle,
    });
    let k = p.routing.stall_cycles;
    let cells = [Coord::new(0, 0), Coord::new(0, 2), Coord::new(2, 1)];
    let (mut e, _) = engine_with(p, RouterKind::Adaptive, &cells);
    let ids: Vec<DropletId> = cells.iter().map(|c| id_at(&e, *c)).collect();
    for (i, id) in ids.iter().enumerate() {
        e.route(*id, cells[(i + 1) % 3]).expect("route");
    }
    let events = run(&mut e, 4 * k);
    for id in &ids {
        let arrived = events
            .iter()
            .any(|ev| matches!(ev, Event::Arrived { id: x, .. } if x == id));
        assert!(arrived || stalled(&events, *id).is_some(), "#{id}: {events:?}");
    }
    assert!(
        e.droplets().iter().all(|d| d.waiting < k),
        "nobody left waiting silently"
    );
}

#[test]
fn a_droplet_walled_in_by_others_is_reported_and_given_up() {
    // #1 in a corner cell of a corridor end, walled in by idle droplets blocking the way out.
    let p = corridor();
    let k = p.routing.stall_cycles;
    let (mut e, _) = engine_with(p, RouterKind::Adaptive, &[Coord::new(1, 0), Coord::new(1, 3)]);
    let one = id_at(&e, Coord::new(1, 0));
    e.route(one, Coord::new(1, 11)).expect("route");
    let events = run(&mut e, 4 * k);
    assert!(stalled(&events, one).is_some(), "{events:?}");
    let why = abandoned(&events, one).expect("given up");
    assert!(why.contains("no safe move"), "{why}");
}

/// One random game: 2-3 droplets at random cells of a random 5-8 x 5-8 chip, each sent to a
/// random cell. Returns (cycles a routed droplet waited, stall reports), and fails when a routed
/// droplet waits `stall_cycles` cycles in a row without a report.
fn random_game(rng: &mut Pcg64Mcg) -> (u64, u64) {
    let p = Profile::minimal(rng.random_range(5..9), rng.random_range(5..9));
    let k = p.routing.stall_cycles;
    let cells: Vec<Coord> = p.grid().coords().collect();
    let n = rng.random_range(2..4);
    let mut starts: Vec<Coord> = Vec::new();
    for _ in 0..200 {
        let c = cells[rng.random_range(0..cells.len())];
        if starts.len() < n && starts.iter().all(|o| o.chebyshev(c) > 1) {
            starts.push(c);
        }
    }
    let (mut e, _) = engine_with(p, RouterKind::Adaptive, &starts);
    let ids: Vec<DropletId> = e.droplets().iter().map(|d| d.id).collect();
    for id in &ids {
        let _ = e.route(*id, cells[rng.random_range(0..cells.len())]);
    }
    let (mut waited, mut reports) = (0, 0);
    let mut silent = std::collections::BTreeMap::<DropletId, u64>::new();
    for _ in 0..(6 * k) {
        e.step().expect("cycle");
        let events = e.take_events();
        for d in e.droplets() {
            let reported = stalled(&events, d.id).is_some();
            reports += u64::from(reported);
            waited += u64::from(d.waiting > 0);
            let w = silent.entry(d.id).or_default();
            *w = if d.waiting == 0 || reported { 0 } else { *w + 1 };
            assert!(*w < k, "droplet #{} waited {} cycles without a report", d.id, d.waiting);
        }
    }
    (waited, reports)
}

#[test]
fn no_droplet_waits_silently_in_10_000_random_games() {
    let mut rng = Pcg64Mcg::seed_from_u64(11);
    let (mut waited, mut reports) = (0, 0);
    for _ in 0..10_000 {
        let (w, r) = random_game(&mut rng);
        waited += w;
        reports += r;
    }
    eprintln!("10 000 games: {waited} waiting droplet-cycles, {reports} stall reports");
    // The games do make droplets wait and stall, so the property is not empty.
    assert!(
        waited > 1000 && reports > 10,
        "waited {waited} cycles, {reports} reports"
    );
}
