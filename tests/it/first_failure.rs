//! Adapting on the first failure (issue 13's must-show): on the fabricated 6×6 with (3,4) at
//! 150 Vpp and no other wear, 100 tasks per seed, no task after the first failed move on (3,4)
//! crosses it while a route of the same length avoids it — adaptive and rl-health over 20
//! seeds, rl-twin (slower: it simulates rounds on its twin) over 8 — and static, which reads
//! no health, does.

use dmfb::chip::Coord;
use dmfb::experiment::{Lowered, RunSpec, run_routing};
use dmfb::profile::Profile;
use dmfb::route::RouterKind;
use std::path::Path;

/// Per seed 1..=seeds: (the avoidable crossings, whether a move on (3,4) failed at all).
fn avoidable_crossings(router: RouterKind, seeds: u64) -> Vec<(usize, bool)> {
    let profile =
        Profile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/fabricated-6x6.toml")).expect("profile");
    (1..=seeds)
        .map(|seed| {
            let mut cfg = RunSpec::for_profile(&profile, 100, seed);
            cfg.degrade_frac = Some(0.0);
            cfg.lowered = Some(Lowered {
                at: Coord::new(3, 4),
                vpp: 150.0,
            });
            let r = run_routing(&profile, router, &cfg).expect("run");
            let lowered = r.lowered.expect("measured with a lowered electrode");
            (
                lowered.avoidable_crossings.len(),
                lowered.first_lowered_failure.is_some(),
            )
        })
        .collect()
}

#[test]
fn after_the_first_failure_no_task_crosses_the_electrode_when_an_equal_route_avoids_it() {
    let routers = [
        (RouterKind::Adaptive, 20),
        (RouterKind::RlHealth, 20),
        (RouterKind::RlTwin, 8),
    ];
    for (router, seeds) in routers {
        let per_seed = avoidable_crossings(router, seeds);
        assert!(
            per_seed.iter().filter(|s| s.1).count() as u64 >= seeds - 2,
            "{router}: (3,4) failed in too few seeds: {per_seed:?}"
        );
        let bad: Vec<u64> = (1..=seeds)
            .zip(&per_seed)
            .filter(|(_, s)| s.0 > 0)
            .map(|(seed, _)| seed)
            .collect();
        assert!(bad.is_empty(), "{router} crossed (3,4) avoidably in seeds {bad:?}");
    }
    let blind = avoidable_crossings(RouterKind::Static, 8);
    assert!(
        blind.iter().filter(|s| s.0 > 0).count() >= 6,
        "static must show the measure can fail: {blind:?}"
    );
}
