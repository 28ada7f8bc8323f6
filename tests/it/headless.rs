//! The headless commands end to end: `dmfb sim` is reproducible, healthy `static` takes exactly
//! the shortest paths, `dmfb eval` prints its JSON contract, and bad input exits 2.

use std::process::Command;

fn dmfb(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run dmfb")
}

fn json(out: &std::process::Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

#[test]
fn sim_with_a_seed_is_reproducible() {
    let args = [
        "sim",
        "--profile",
        "profiles/sim-10x10.toml",
        "--router",
        "adaptive",
        "--tasks",
        "300",
        "--seed",
        "7",
        "--json",
    ];
    let a = dmfb(&args);
    let b = dmfb(&args);
    assert_eq!(a.stdout, b.stdout);
    let v = json(&a);
    for key in [
        "router",
        "tasks",
        "completed",
        "cycles_total",
        "mean_cycles",
        "failed_moves",
        "violations",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    let c = json(&dmfb(&[
        "sim", "--router", "adaptive", "--tasks", "300", "--seed", "8", "--json",
    ]));
    assert_ne!(v["cycles_total"], c["cycles_total"], "another seed gives another run");
}

#[test]
fn healthy_static_routes_every_task_on_a_shortest_path() {
    let v = json(&dmfb(&[
        "sim",
        "--router",
        "static",
        "--tasks",
        "1000",
        "--seed",
        "3",
        "--degrade-frac",
        "0",
        "--json",
    ]));
    assert_eq!(v["completed"], 1000);
    assert_eq!(v["failed_moves"], 0);
    assert_eq!(v["violations"], 0);
    assert_eq!(v["mean_cycles"], v["mean_shortest_path"]);
}

#[test]
fn eval_prints_the_json_contract() {
    let v = json(&dmfb(&[
        "eval",
        "--profile",
        "profiles/sim-5x5.toml",
        "--routers",
        "static,adaptive",
        "--tasks",
        "200",
        "--seeds",
        "2",
        "--buckets",
        "4",
        "--json",
    ]));
    assert_eq!(v["tasks"], 200);
    assert_eq!(v["seeds"], 2);
    assert_eq!(v["buckets"].as_array().map(|b| b.len()), Some(4));
    for r in ["static", "adaptive"] {
        let s = &v["routers"][r];
        assert_eq!(s["mean_cycles_by_bucket"].as_array().map(|b| b.len()), Some(4));
        assert!(s["completion"].as_f64().is_some_and(|c| c > 0.0 && c <= 1.0));
        assert!(s["failed_moves"].is_number());
    }
}

#[test]
fn adaptive_beats_static_once_the_chip_wears() {
    // The Fig. 8 claim at test scale: 5x5, half the electrodes degrading, enough tasks to wear.
    let v = json(&dmfb(&[
        "eval",
        "--profile",
        "profiles/sim-5x5.toml",
        "--tasks",
        "6000",
        "--seeds",
        "2",
        "--buckets",
        "4",
        "--json",
    ]));
    let late = |r: &str| v["routers"][r]["mean_cycles_by_bucket"][3].as_f64().expect("bucket");
    let early = |r: &str| v["routers"][r]["mean_cycles_by_bucket"][0].as_f64().expect("bucket");
    assert!(
        late("static") > 2.0 * early("static"),
        "static climbs: {} -> {}",
        early("static"),
        late("static")
    );
    assert!(
        late("adaptive") <= 0.7 * late("static"),
        "adaptive {} vs static {}",
        late("adaptive"),
        late("static")
    );
    assert!(late("oracle") <= late("adaptive") * 1.05, "the oracle is a lower bound");
}

#[test]
fn bad_arguments_exit_2_with_a_message() {
    let out = dmfb(&["sim", "--router", "teleport"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("invalid value 'teleport' for '--router"));
    let out = dmfb(&["sim", "--degrade-frac", "2"]);
    assert_eq!(out.status.code(), Some(2));
    let out = dmfb(&["sim", "--profile", "no/such/file.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such/file.toml"));
}

#[test]
fn a_model_flag_the_router_ignores_is_an_error_naming_both() {
    let stderr = |out: &std::process::Output| String::from_utf8_lossy(&out.stderr).into_owned();
    let out = dmfb(&[
        "sim",
        "--router",
        "rl-health",
        "--model",
        "models/rl-10x10.onnx",
        "--tasks",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("--model") && stderr(&out).contains("rl-health"),
        "{}",
        stderr(&out)
    );
    let out = dmfb(&[
        "sim",
        "--router",
        "static",
        "--health-model",
        "models/rl-health-10x10.onnx",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--health-model") && stderr(&out).contains("static"));
    let args = [
        "eval",
        "--routers",
        "static,adaptive",
        "--model",
        "models/rl-10x10.onnx",
    ];
    let out = dmfb(&[&args[..], &["--tasks", "2", "--seeds", "1"]].concat());
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("static,adaptive"), "{}", stderr(&out));
    let out = dmfb(&["tui", "--router", "adaptive", "--model", "models/rl-10x10.onnx"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    // Used by one of the routers: accepted.
    let args = ["eval", "--routers", "static,rl", "--model", "models/rl-10x10.onnx"];
    let out = dmfb(&[&args[..], &["--tasks", "2", "--seeds", "1", "--json"]].concat());
    assert!(out.status.success(), "{}", stderr(&out));
}

#[test]
fn headless_runs_keep_stdout_to_the_result() {
    // Not a terminal here: no progress bar anywhere, stdout is exactly the JSON.
    let out = dmfb(&["sim", "--tasks", "5", "--json"]);
    let v = json(&out);
    assert_eq!(v["tasks"], 5);
    assert!(
        out.stderr.is_empty(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_console_without_a_terminal_is_a_clear_error_not_a_panic() {
    // As from a cron job or a pipe: stdin and stdout are not a terminal.
    for args in [&[][..], &["tui"][..], &["--no-store"][..]] {
        let out = Command::new(env!("CARGO_BIN_EXE_dmfb"))
            .args(args)
            .stdin(std::process::Stdio::null())
            .output()
            .expect("run dmfb");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains("needs a terminal"), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
fn dmfb_alone_takes_the_consoles_flags_and_refuses_them_beside_a_subcommand() {
    let dmfb = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_dmfb"))
            .args(args)
            .stdin(std::process::Stdio::null())
            .output()
            .expect("run dmfb");
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    // The console's own check, so the flags reached it (before it looks for a terminal).
    let (code, stderr) = dmfb(&["--router", "static", "--model", "x.onnx"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("--model") && stderr.contains("static"), "{stderr}");
    assert!(!stderr.contains("needs a terminal"), "{stderr}");
    // A console flag before a subcommand is a usage error, not silently dropped.
    let (code, stderr) = dmfb(&["--no-store", "runs"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("runs"), "{stderr}");
}
