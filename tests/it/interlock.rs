//! The interlock under random joint moves of 2–4 droplets: whatever it accepts and the simulator
//! then does, no pair of droplets ever breaks the static or dynamic rule (checked here with an
//! independent formulation), and nothing is applied that it refused.

use dmfb::chip::{Coord, Dir, Frame};
use dmfb::interlock::Interlock;
use dmfb::profile::Profile;
use dmfb::sim::Simulator;
use proptest::prelude::*;

/// Independent check: two droplets "touch" when both row and column gaps are at most 1.
fn touch(a: Coord, b: Coord) -> bool {
    (a.row as i64 - b.row as i64).abs() <= 1 && (a.col as i64 - b.col as i64).abs() <= 1
}

fn violates(before: &[Coord], after: &[Coord]) -> bool {
    for i in 0..after.len() {
        for j in 0..after.len() {
            if i != j && (touch(after[i], after[j]) || touch(after[i], before[j])) {
                return true;
            }
        }
    }
    false
}

const CASES: u32 = 1000;
const MOVES_PER_CASE: usize = 100;

#[test]
fn accepted_frames_never_break_the_fluidic_rules() {
    use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
    let (pushed, accepted, moved) = (AtomicUsize::new(0), AtomicUsize::new(0), AtomicUsize::new(0));
    let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig {
        cases: CASES,
        ..ProptestConfig::default()
    });
    let strategy = (
        any::<u64>(),
        2usize..=4,
        proptest::collection::vec((0usize..8, 0usize..8), 4),
        proptest::collection::vec(proptest::collection::vec(0usize..6, 4), MOVES_PER_CASE),
    );
    let result = runner.run(&strategy, |(seed, n, starts, moves)| {
        let mut profile = Profile::minimal(8, 8);
        profile.simulator.degrade_frac = 0.5;
        profile.simulator.actuations_per_step = 3; // wear fast, so moves also fail
        let interlock = Interlock::new(&profile);
        let blocked = vec![false; 64];
        let mut sim = Simulator::new(&profile, seed);
        // Place n droplets: the first free spot at or after each drawn start.
        for &(r, c) in starts.iter().take(n) {
            for k in 0..64 {
                let i = (r * 8 + c + k) % 64;
                if sim.place(Coord::new(i / 8, i % 8)).is_ok() {
                    break;
                }
            }
        }
        prop_assert_eq!(sim.droplets().len(), n);
        for joint in &moves {
            pushed.fetch_add(1, Relaxed);
            let before: Vec<Coord> = sim.droplets().iter().map(|d| d.pos).collect();
            // 0..4: a direction; 4: hold; 5: energise its own electrode.
            let frame = Frame::of(before.iter().zip(joint).filter_map(|(p, m)| match m {
                0..=3 => p.step(Dir::ALL[*m]),
                5 => Some(*p),
                _ => None,
            }));
            match interlock.check(&frame, &before, &blocked) {
                Ok(checked) => {
                    accepted.fetch_add(1, Relaxed);
                    sim.apply(checked.frame());
                    let after: Vec<Coord> = sim.droplets().iter().map(|d| d.pos).collect();
                    moved.fetch_add(before.iter().zip(&after).filter(|(a, b)| a != b).count(), Relaxed);
                    prop_assert!(
                        !violates(&before, &after),
                        "accepted {:?}: {:?} -> {:?}",
                        frame,
                        before,
                        after
                    );
                }
                Err(_) => {
                    let after: Vec<Coord> = sim.droplets().iter().map(|d| d.pos).collect();
                    prop_assert_eq!(before, after);
                }
            }
        }
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    let (pushed, accepted, moved) = (pushed.into_inner(), accepted.into_inner(), moved.into_inner());
    assert!(pushed >= 100_000, "only {pushed} joint moves pushed");
    assert!(
        accepted > pushed / 10 && accepted < pushed,
        "accepted {accepted} of {pushed}: both outcomes must occur"
    );
    assert!(moved > 10_000, "droplets moved {moved} times");
    eprintln!("{pushed} joint moves, {accepted} accepted, {moved} droplet moves, 0 violations");
}

#[test]
fn the_interlock_refuses_each_kind_of_bad_frame() {
    let mut profile = Profile::minimal(6, 6);
    profile.drive.max_energised = 2;
    let il = Interlock::new(&profile);
    let mut blocked = vec![false; 36];
    blocked[5 * 6 + 5] = true;
    let drops = [Coord::new(0, 0), Coord::new(0, 3)];
    let cases: [(Frame, &str); 5] = [
        (Frame::of([Coord::new(6, 0)]), "outside the array"),
        (Frame::of([Coord::new(5, 5)]), "module"),
        (Frame::of([Coord::new(0, 1), Coord::new(1, 0)]), "pulled by both"),
        (
            Frame::of([Coord::new(3, 3), Coord::new(4, 4), Coord::new(2, 0)]),
            "allows 2",
        ),
        (
            Frame {
                electrodes: vec![],
                reservoirs: vec![3],
            },
            "reservoir #3",
        ),
    ];
    for (frame, expect) in cases {
        let e = il.check(&frame, &drops, &blocked).expect_err(expect).to_string();
        assert!(e.contains(expect), "{e} should mention {expect}");
    }
    // Both move, the ends are apart, but the first lands next to where the second is now.
    let e = il.check(
        &Frame::of([Coord::new(1, 0), Coord::new(3, 1)]),
        &[Coord::new(0, 0), Coord::new(2, 1)],
        &blocked,
    );
    assert!(e.expect_err("dynamic").to_string().contains("dynamic rule"));
    let e = il.check(
        &Frame::of([Coord::new(1, 0)]),
        &[Coord::new(0, 0), Coord::new(2, 1)],
        &blocked,
    );
    assert!(e.expect_err("static").to_string().contains("static rule"));
    // One electrode between two droplets would merge them.
    let e = il.check(
        &Frame::of([Coord::new(0, 2)]),
        &[Coord::new(0, 1), Coord::new(0, 3)],
        &blocked,
    );
    assert!(e.is_err());
    assert!(il.check(&Frame::of([Coord::new(1, 0)]), &drops, &blocked).is_ok());
}

/// A 7x7 chip with a reservoir on the left edge at (3,0).
fn planned_chip() -> Profile {
    let mut p = Profile::minimal(7, 7);
    p.reservoirs.push(dmfb::profile::Reservoir {
        id: "R".into(),
        reagent: "sample".into(),
        port: [3, 0],
        relays: 1,
        kind: Default::default(),
    });
    p
}

#[test]
fn only_the_planned_merge_split_and_drain_pass() {
    use dmfb::interlock::{Allowance, Refusal};
    let p = planned_chip();
    let lock = Interlock::new(&p);
    let blocked = vec![false; 49];
    let (a, b, c) = (Coord::new(1, 1), Coord::new(1, 3), Coord::new(5, 5));
    let mid = Frame::of([Coord::new(1, 2)]);
    // Unplanned, the shared pull onto (1,2) is refused; planned for (a, b) it passes.
    assert!(matches!(
        lock.check(&mid, &[a, b, c], &blocked),
        Err(Refusal::SharedPull { .. })
    ));
    let merge = Allowance {
        merges: vec![(b, a)],
        ..Allowance::default()
    };
    assert!(lock.check_with(&mid, &[a, b, c], &blocked, &merge).is_ok());
    // The allowance is for that pair only: b merging with another droplet is still refused.
    let row = [a, b, Coord::new(1, 5)];
    let other = Frame::of([Coord::new(1, 4)]);
    assert!(matches!(
        lock.check_with(&other, &row, &blocked, &merge),
        Err(Refusal::SharedPull { .. })
    ));
    // A split: two opposite pulls on c pass only when planned, and not as an L.
    let apart = Frame::of([Coord::new(5, 4), Coord::new(5, 6)]);
    assert!(matches!(
        lock.check(&apart, &[c], &blocked),
        Err(Refusal::TwoPulls { .. })
    ));
    let split = Allowance {
        splits: vec![c],
        ..Allowance::default()
    };
    assert!(lock.check_with(&apart, &[c], &blocked, &split).is_ok());
    let l_shape = Frame::of([Coord::new(5, 4), Coord::new(4, 5)]);
    assert!(lock.check_with(&l_shape, &[c], &blocked, &split).is_err());
    // The split halves still keep the rules with another droplet.
    assert!(
        lock.check_with(&apart, &[c, Coord::new(3, 6)], &blocked, &split)
            .is_ok()
    );
    assert!(
        lock.check_with(&apart, &[c, Coord::new(4, 3)], &blocked, &split)
            .is_err()
    );
    // A relay energised without its port while a droplet sits there would draw it in.
    let port = Coord::new(3, 0);
    let drain = Frame {
        electrodes: Vec::new(),
        reservoirs: vec![0],
    };
    assert!(matches!(
        lock.check(&drain, &[port], &blocked),
        Err(Refusal::UnplannedDrain { .. })
    ));
    let planned = Allowance {
        drains: vec![0],
        ..Allowance::default()
    };
    assert!(lock.check_with(&drain, &[port], &blocked, &planned).is_ok());
}

#[test]
fn the_simulator_splits_merges_and_drains_as_planned() {
    let p = planned_chip();
    let mut sim = Simulator::new(&p, 1);
    let (a, b) = (Coord::new(1, 1), Coord::new(1, 3));
    sim.place(a).expect("a");
    sim.place(b).expect("b");
    let t = sim.apply(&Frame::of([Coord::new(1, 2)]));
    assert_eq!(t.merged.len(), 1, "{t:?}");
    assert_eq!(sim.droplets().len(), 1);
    assert_eq!(sim.droplets()[0].pos, Coord::new(1, 2));
    let t = sim.apply(&Frame::of([Coord::new(1, 1), Coord::new(1, 3)]));
    assert_eq!(t.splits.len(), 1, "{t:?}");
    let mut at: Vec<Coord> = sim.droplets().iter().map(|d| d.pos).collect();
    at.sort();
    assert_eq!(at, vec![Coord::new(1, 1), Coord::new(1, 3)]);
    sim.clear_droplets();
    sim.place(Coord::new(3, 0)).expect("on the port");
    let t = sim.apply(&Frame {
        electrodes: Vec::new(),
        reservoirs: vec![0],
    });
    assert_eq!(t.drained.len(), 1);
    assert!(sim.droplets().is_empty());
}
