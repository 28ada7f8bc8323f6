//! Behaviour kept across refactors: for fixed seeds, `dmfb sim --json` and `dmfb eval --json`
//! give exactly the bytes recorded in tests/golden/ (written by scripts/golden.sh from the
//! binary before the house refactor; the script checks all 35 cases, this test a few of them).

use std::path::Path;
use std::process::Command;

const ALL: &str = "static,adaptive,oracle,rl,rl-raw,rl-online,rl-health,rl-twin";

fn check(name: &str, args: &[&str]) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(args)
        .current_dir(root)
        .output()
        .expect("run dmfb");
    assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
    let want = std::fs::read_to_string(root.join("tests/golden").join(format!("{name}.json"))).expect("golden file");
    let got = String::from_utf8_lossy(&out.stdout);
    assert_eq!(got.trim_end(), want.trim_end(), "{name}: output changed");
}

/// `dmfb eval` of every router on `profile`: 20 tasks, 2 seeds, 4 buckets, base seed 3.
fn check_eval(profile: &str) {
    let path = format!("profiles/{profile}.toml");
    let args = ["eval", "--profile", &path, "--routers", ALL];
    let rest = [
        "--tasks",
        "20",
        "--seeds",
        "2",
        "--buckets",
        "4",
        "--seed",
        "3",
        "--json",
    ];
    check(&format!("eval-{profile}"), &[&args[..], &rest[..]].concat());
}

#[test]
fn eval_of_every_router_on_sim_10x10_is_unchanged() {
    check_eval("sim-10x10");
}

#[test]
fn eval_of_every_router_on_the_fabricated_chip_is_unchanged() {
    check_eval("fabricated-6x6");
}

#[test]
fn sim_of_rl_health_on_sim_5x5_is_unchanged() {
    let args = ["sim", "--profile", "profiles/sim-5x5.toml", "--router", "rl-health"];
    check(
        "sim-sim-5x5-rl-health",
        &[&args[..], &["--tasks", "30", "--seed", "7", "--json"]].concat(),
    );
}

#[test]
fn learning_routers_on_a_lowered_electrode_are_unchanged() {
    for router in ["adaptive", "rl-online", "rl-twin"] {
        let args = ["sim", "--profile", "profiles/fabricated-6x6.toml", "--router", router];
        let rest = ["--tasks", "300", "--seed", "2", "--lower", "3,4:150", "--json"];
        check(
            &format!("sim-fabricated-6x6-lowered-{router}"),
            &[&args[..], &rest[..]].concat(),
        );
    }
}
