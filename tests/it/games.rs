//! Multi-droplet games (`dmfb eval --agents N`): the space-time planner completes every game on
//! a wearing chip (three droplets; 95 % of five-droplet games) without breaking a fluidic rule
//! and close to the lower bound, where routing
//! each droplet on its own in id order deadlocks; the command reports makespans and refuses
//! bad agent counts.

use dmfb::cmd::games::run_games;
use dmfb::cmd::sim::RunConfig;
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
        let mut cfg = RunConfig::for_profile(&p, games, 11);
        cfg.degrade_frac = Some(0.1);
        let planner = run_games(&p, RouterKind::SpaceTime, &cfg, agents).expect("games");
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
        let id_order = run_games(&p, RouterKind::Static, &cfg, agents).expect("games");
        assert!(
            id_order.completed < games,
            "{chip}: static in id order must show the games are hard"
        );
    }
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
    for bad in ["0", "9", "x"] {
        let out = dmfb(&["eval", "--agents", bad, "--tasks", "5"]);
        assert_eq!(out.status.code(), Some(2), "--agents {bad}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("--agents"));
    }
}
