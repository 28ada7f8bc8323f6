//! The bench store on real SQLite files: a chip's wear survives the process, a kill -9 loses at
//! most the cycle in flight, the routers use yesterday's wear from today's first task, runs
//! export to CSV and JSON lines, and every bad store is refused before anything is energised.

use dmfb::board::SimChip;
use dmfb::chip::Coord;
use dmfb::engine::{EngineError, backend};
use dmfb::experiment::{Lowered, RunSpec, run_routing};
use dmfb::health::HealthEstimate;
use dmfb::profile::Profile;
use dmfb::route::RouterKind;
use dmfb::store::{self, ChipSpec, ProfileChange, RunInfo, Store, StoreChoice};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn fabricated() -> Profile {
    Profile::load(&root().join("profiles/fabricated-6x6.toml")).expect("fabricated profile")
}

fn temp(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dmfb-store-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn choice(path: &Path) -> StoreChoice {
    StoreChoice {
        path: path.to_path_buf(),
        chip: None,
        on_change: ProfileChange::Refuse,
    }
}

fn info() -> RunInfo {
    RunInfo {
        command: "test".into(),
        ..RunInfo::default()
    }
}

/// `dmfb` with `args`, the simulated board tracing every frame it is sent into `trace`.
fn dmfb(args: &[&str], trace: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(args)
        .env("DMFB_SIM_TRACE", trace)
        .output()
        .expect("run dmfb")
}

/// Routes a droplet back and forth across the chip for `cycles` cycles.
fn shuttle(engine: &mut dmfb::engine::Engine, chip: &SimChip, cycles: usize) {
    if engine.droplets().is_empty() {
        chip.lock().place(Coord { row: 0, col: 0 }).expect("place");
        engine.resync().expect("resync");
    }
    let ends = [Coord { row: 5, col: 5 }, Coord { row: 0, col: 0 }];
    let mut k = 0;
    for _ in 0..cycles {
        if !engine.busy() {
            let id = engine.droplets()[0].id;
            k += 1;
            let _ = engine.route(id, ends[k % 2]);
        }
        engine.step().expect("step");
    }
}

#[test]
fn a_reopened_chip_has_the_wear_and_counts_it_was_closed_with() {
    let dir = temp("reopen");
    let path = dir.join("bench.sqlite");
    let router = || RouterKind::Adaptive.build(None, 6, 6, true).expect("router");
    let (engine, chip) = backend::simulated(fabricated(), &fabricated().simulator, 5, router()).expect("engine");
    let (mut engine, session) = store::attach(&choice(&path), "sim", &info(), engine).expect("attach");
    assert_eq!(session.age.cycles, 0);
    engine.set_voltage(Coord { row: 3, col: 4 }, 150.0).expect("lower");
    shuttle(&mut engine, &chip, 300);
    let health: HealthEstimate = engine.health().clone();
    let counts = chip.lock().counts().to_vec();
    drop(engine);

    let (engine, chip2) = backend::simulated(fabricated(), &fabricated().simulator, 5, router()).expect("engine");
    let (engine, session) = store::attach(&choice(&path), "sim", &info(), engine).expect("reattach");
    assert_eq!(session.age.cycles, 300);
    assert_eq!(session.age.runs, 1);
    assert_eq!(engine.health(), &health, "the posterior and counts come back exactly");
    assert_eq!(
        chip2.lock().counts(),
        counts.as_slice(),
        "the simulated chip takes the counts as its wear"
    );
    assert_eq!(engine.voltages()[3 * 6 + 4], 150.0, "the lowered drive is restored");
    drop(engine);
    let conn = rusqlite::Connection::open(&path).expect("open");
    let same: i64 = conn
        .query_row(
            "SELECT COUNT(*) FROM run_wear w JOIN electrodes e ON e.idx = w.idx AND e.count = w.count AND e.posterior = w.posterior WHERE w.run = 2",
            [],
            |r| r.get(0),
        )
        .expect("run_wear");
    let touched: i64 = conn
        .query_row("SELECT COUNT(*) FROM electrodes", [], |r| r.get(0))
        .expect("electrodes");
    assert_eq!(same, touched, "run 2 keeps the wear it started from, for a replay");
    let logged: i64 = conn
        .query_row(
            "SELECT COUNT(*) FROM voltage_log WHERE run = 1 AND idx = 22 AND vpp = 150.0",
            [],
            |r| r.get(0),
        )
        .expect("voltage_log");
    assert_eq!(logged, 1);
}

/// Electrode counts of the chip in the store, and the same counts summed from its cycle log.
fn counts_and_log(path: &Path) -> (Vec<i64>, Vec<i64>, i64) {
    let conn = rusqlite::Connection::open(path).expect("open store");
    let mut counts = vec![0i64; 36];
    let mut stmt = conn.prepare("SELECT idx, count FROM electrodes").expect("prepare");
    for row in stmt
        .query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?)))
        .expect("query")
    {
        let (i, n) = row.expect("row");
        counts[i as usize] = n;
    }
    let mut logged = vec![0i64; 36];
    let mut sent = 0;
    let mut stmt = conn.prepare("SELECT electrodes, refused FROM cycles").expect("prepare");
    for row in stmt
        .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, Option<String>>(1)?)))
        .expect("query")
    {
        let (json, refused) = row.expect("row");
        let on: Vec<[usize; 2]> = serde_json::from_str(&json).expect("electrodes json");
        for [r, c] in on {
            logged[r * 6 + c] += 1;
        }
        sent += i64::from(refused.is_none());
    }
    (counts, logged, sent)
}

#[test]
fn kill_9_at_random_cycles_loses_at_most_the_cycle_in_flight() {
    let dir = temp("kill");
    let (path, trace) = (dir.join("bench.sqlite"), dir.join("trace"));
    let profile = root().join("profiles/fabricated-6x6.toml");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(20);
    for kill in 0..20u64 {
        let mut child = Command::new(env!("CARGO_BIN_EXE_dmfb"))
            .args([
                "sim",
                "--profile",
                profile.to_str().expect("utf-8"),
                "--tasks",
                "1000000",
            ])
            .args(["--seed", &kill.to_string(), "--store", path.to_str().expect("utf-8")])
            .env("DMFB_SIM_TRACE", &trace)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn dmfb sim");
        std::thread::sleep(Duration::from_millis(rng.random_range(300..900)));
        child.kill().expect("kill -9");
        child.wait().expect("reap");
        let (counts, logged, sent) = counts_and_log(&path);
        assert_eq!(
            counts, logged,
            "kill {kill}: the chip's counts are the counts its log recorded"
        );
        let board = std::fs::read_to_string(&trace).expect("trace").lines().count() as i64;
        assert!(
            (0..=1).contains(&(board - sent)),
            "kill {kill}: the board was sent {board} frames, the log holds {sent}"
        );
        assert!(sent > 0, "kill {kill}: the run got going before the kill");
        // The log may be a cycle short: the restart resumes from the store, so start the trace
        // afresh from what the store holds.
        std::fs::write(&trace, "x\n".repeat(sent as usize)).expect("trace");
    }
    let out = Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["runs", "--store", path.to_str().expect("utf-8")])
        .output()
        .expect("dmfb runs");
    let listing = String::from_utf8_lossy(&out.stdout);
    assert_eq!(listing.matches("interrupted").count(), 20, "{listing}");
}

/// Tasks of a seeded run that crossed electrode (3,4), lowered to 150 Vpp, on a fresh chip or
/// on the chip worn by an earlier run kept in `store`.
fn visits(router: RouterKind, seed: u64, store: Option<&Path>) -> Vec<usize> {
    let profile = fabricated();
    let mut cfg = RunSpec::for_profile(&profile, 30, seed);
    cfg.lowered = Some(Lowered {
        at: Coord { row: 3, col: 4 },
        vpp: 150.0,
    });
    cfg.store = store.map(|p| (choice(p), info()));
    let r = run_routing(&profile, router, &cfg).expect("run");
    r.lowered.expect("visits").lowered_visits
}

#[test]
fn a_worn_chip_reopened_is_avoided_from_the_first_task() {
    let dir = temp("worn");
    for router in [RouterKind::Adaptive, RouterKind::RlHealth] {
        let worn = dir.join(format!("{router}.sqlite"));
        let profile = fabricated();
        let mut first = RunSpec::for_profile(&profile, 100, 1);
        first.lowered = Some(Lowered {
            at: Coord { row: 3, col: 4 },
            vpp: 150.0,
        });
        first.store = Some((choice(&worn), info()));
        run_routing(&profile, router, &first).expect("first run wears the chip");
        let (mut fresh_total, mut worn_total) = (0, 0);
        for seed in 2..=5 {
            let copy = dir.join(format!("{router}-{seed}.sqlite"));
            std::fs::copy(&worn, &copy).expect("copy store");
            let fresh = visits(router, seed, None);
            let again = visits(router, seed, Some(&copy));
            assert!(
                again.iter().all(|t| fresh.contains(t)),
                "{router} seed {seed}: the worn chip crossed (3,4) where a fresh one did not: {again:?} vs {fresh:?}"
            );
            fresh_total += fresh.len();
            worn_total += again.len();
        }
        assert!(
            worn_total < fresh_total,
            "{router}: the worn chip crossed (3,4) in {worn_total} tasks, a fresh one in {fresh_total}"
        );
    }
}

#[test]
fn a_full_store_turns_the_board_off_and_refuses_the_next_cycle() {
    let dir = temp("full");
    let path = dir.join("bench.sqlite");
    let router = RouterKind::Adaptive.build(None, 6, 6, true).expect("router");
    let (engine, chip) = backend::simulated(fabricated(), &fabricated().simulator, 5, router).expect("engine");
    let mut store = Store::open(&path).expect("open");
    let opened = store
        .open_chip(&ChipSpec::new(None, "sim", &fabricated()), ProfileChange::Refuse)
        .expect("chip");
    let pages: i64 = rusqlite::Connection::open(&path)
        .expect("peek")
        .query_row("PRAGMA page_count", [], |r| r.get(0))
        .expect("page count");
    store.limit_pages(pages as u64 + 8).expect("cap");
    let (mut engine, _) = store.attach(&opened, &info(), engine).expect("attach");
    chip.lock().place(Coord { row: 0, col: 0 }).expect("place");
    engine.resync().expect("resync");
    let id = engine.droplets()[0].id;
    let mut failed = None;
    for k in 0..5000 {
        if !engine.busy() {
            let _ = engine.route(
                id,
                if k % 2 == 0 {
                    Coord { row: 5, col: 5 }
                } else {
                    Coord { row: 0, col: 0 }
                },
            );
        }
        if let Err(e) = engine.step() {
            failed = Some(e);
            break;
        }
    }
    let e = failed.expect("the capped store fills up");
    assert!(matches!(e, EngineError::Journal(_)), "{e}");
    assert!(e.to_string().contains("full"), "{e}");
    assert!(engine.last_frame().is_empty(), "all-off after the failure");
    let before = chip.lock().counts().to_vec();
    let again = engine.step();
    assert!(
        matches!(again, Err(EngineError::Journal(_))),
        "the next cycle is refused"
    );
    assert_eq!(
        chip.lock().counts(),
        before.as_slice(),
        "nothing was energised without a store"
    );
}

#[test]
fn bad_stores_are_refused_before_anything_is_energised() {
    let dir = temp("bad");
    let profile = root().join("profiles/fabricated-6x6.toml");
    let profile = profile.to_str().expect("utf-8");
    let run = |store: &Path, tag: &str| {
        let trace = dir.join(format!("trace-{tag}"));
        let out = dmfb(
            &[
                "sim",
                "--profile",
                profile,
                "--tasks",
                "3",
                "--store",
                store.to_str().expect("utf-8"),
            ],
            &trace,
        );
        let sent = std::fs::read_to_string(&trace).unwrap_or_default();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).to_string(),
            sent,
        )
    };
    // Locked by another console.
    let locked = dir.join("locked.sqlite");
    let holder = Store::open(&locked).expect("first console");
    let (code, err, sent) = run(&locked, "locked");
    assert_eq!((code, sent.as_str()), (Some(2), ""), "{err}");
    assert!(err.contains("in use by another console"), "{err}");
    drop(holder);
    assert_eq!(
        run(&locked, "unlocked").0,
        Some(0),
        "free again once the first console closes"
    );
    // Read-only.
    let ro = dir.join("ro.sqlite");
    drop(Store::open(&ro).expect("create"));
    let mut perms = std::fs::metadata(&ro).expect("meta").permissions();
    perms.set_readonly(true);
    std::fs::set_permissions(&ro, perms).expect("chmod");
    let (code, err, sent) = run(&ro, "ro");
    assert_eq!((code, sent.as_str()), (Some(2), ""), "{err}");
    assert!(err.contains("read-only"), "{err}");
    // Not a database at all.
    let junk = dir.join("junk.sqlite");
    std::fs::write(&junk, "this is not a database, it is a lab notebook\n".repeat(200)).expect("junk");
    let (code, err, sent) = run(&junk, "junk");
    assert_eq!((code, sent.as_str()), (Some(2), ""), "{err}");
    assert!(err.contains("not a dmfb store or damaged"), "{err}");
    // Another program's database: left untouched.
    let other = dir.join("other.sqlite");
    let conn = rusqlite::Connection::open(&other).expect("other");
    conn.execute_batch("CREATE TABLE samples (id INTEGER PRIMARY KEY, name TEXT)")
        .expect("table");
    drop(conn);
    let before = std::fs::read(&other).expect("read");
    let (code, err, sent) = run(&other, "other");
    assert_eq!((code, sent.as_str()), (Some(2), ""), "{err}");
    assert!(err.contains("another program"), "{err}");
    assert!(
        std::fs::read(&other).expect("read") == before,
        "not a byte of the other database changed"
    );
    // A dmfb store with a table gone (found by hand: it said only "no such table: runs").
    let dropped = dir.join("dropped.sqlite");
    drop(Store::open(&dropped).expect("create"));
    let conn = rusqlite::Connection::open(&dropped).expect("open");
    conn.execute_batch("DROP TABLE runs").expect("drop");
    drop(conn);
    let (code, err, sent) = run(&dropped, "dropped");
    assert_eq!((code, sent.as_str()), (Some(2), ""), "{err}");
    assert!(
        err.contains("not a dmfb store or damaged (no such table: runs)"),
        "{err}"
    );
    // Written by a newer dmfb.
    let newer = dir.join("newer.sqlite");
    drop(Store::open(&newer).expect("create"));
    let conn = rusqlite::Connection::open(&newer).expect("open");
    conn.pragma_update(None, "user_version", 99).expect("bump");
    drop(conn);
    let (code, err, sent) = run(&newer, "newer");
    assert_eq!((code, sent.as_str()), (Some(2), ""), "{err}");
    assert!(err.contains("schema version 99 is newer"), "{err}");
    // A folder.
    let (code, err, _) = run(&dir, "folder");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("is a folder"), "{err}");
}

#[test]
fn a_changed_profile_is_the_operators_choice() {
    let dir = temp("changed");
    let store = dir.join("bench.sqlite");
    let original = std::fs::read_to_string(root().join("profiles/fabricated-6x6.toml")).expect("profile");
    let profile = dir.join("chip.toml");
    std::fs::write(&profile, &original).expect("write");
    let trace = dir.join("trace");
    let args = |extra: &[&'static str]| -> Vec<String> {
        let mut a: Vec<String> = ["sim", "--tasks", "3", "--chip", "bench-7", "--profile"]
            .map(String::from)
            .to_vec();
        a.push(profile.display().to_string());
        a.push("--store".into());
        a.push(store.display().to_string());
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let call = |extra: &[&'static str]| {
        let a = args(extra);
        let refs: Vec<&str> = a.iter().map(String::as_str).collect();
        dmfb(&refs, &trace)
    };
    assert!(call(&[]).status.success());
    let edited = original.replacen("cycle_ms", "cycle_ms = 900\n# was:\n# cycle_ms", 1);
    std::fs::write(&profile, edited).expect("edit");
    let out = call(&[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("chip 'bench-7' was last used with another profile") && err.contains("--keep-wear"),
        "{err}"
    );
    // Which key changed, not only the hashes (issue 48).
    assert!(err.contains("changed: drive.cycle_ms 1000 → 900"), "{err}");
    let kept = call(&["--keep-wear", "--json"]);
    let kept: serde_json::Value = serde_json::from_slice(&kept.stdout).expect("json");
    assert!(kept["store"]["age"]["cycles"].as_u64().expect("cycles") > 0, "{kept}");
    let fresh = call(&["--new-chip", "--json"]);
    let fresh: serde_json::Value = serde_json::from_slice(&fresh.stdout).expect("json");
    assert_eq!(fresh["store"]["age"]["cycles"], 0, "{fresh}");
}

#[test]
fn runs_export_as_csv_and_json_lines() {
    let dir = temp("export");
    let store = dir.join("bench.sqlite");
    let s = store.to_str().expect("utf-8");
    let trace = dir.join("trace");
    let profile = root().join("profiles/fabricated-6x6.toml");
    let out = dmfb(
        &[
            "sim",
            "--profile",
            profile.to_str().expect("utf-8"),
            "--tasks",
            "5",
            "--store",
            s,
        ],
        &trace,
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let listing = dmfb(&["runs", "--store", s, "--json"], &trace);
    let runs: serde_json::Value = serde_json::from_slice(&listing.stdout).expect("runs json");
    assert_eq!(runs[0]["id"], 1);
    assert!(runs[0]["ended_ms"].is_i64(), "{runs}");
    let cycles = runs[0]["cycles"].as_u64().expect("cycles");
    let jsonl = dmfb(&["export", "1", "--store", s, "--jsonl"], &trace);
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&jsonl.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON object per line"))
        .collect();
    assert_eq!(lines.len() as u64, cycles);
    let moves: usize = lines
        .iter()
        .map(|l| l["moves"].as_array().map_or(0, Vec::len).max(1))
        .sum();
    let csv_path = dir.join("run1.csv");
    let csv = dmfb(
        &[
            "export",
            "1",
            "--store",
            s,
            "--csv",
            "--out",
            csv_path.to_str().expect("utf-8"),
        ],
        &trace,
    );
    assert!(csv.status.success());
    let text = std::fs::read_to_string(&csv_path).expect("csv");
    assert_eq!(text.lines().next(), Some(store::CSV_HEADER));
    assert_eq!(text.lines().count(), moves + 1, "one row per cycle and move");
    let nothing = dir.join("not-yet.sqlite");
    let empty = dmfb(&["runs", "--store", nothing.to_str().expect("utf-8")], &trace);
    assert!(empty.status.success());
    assert!(String::from_utf8_lossy(&empty.stdout).starts_with("no runs in"));
    assert!(!nothing.exists(), "listing runs creates no store");
    let replay = dmfb(&["replay", "7", "--store", s], &trace);
    assert_eq!(replay.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&replay.stderr).contains("no run 7"));
    let none = dmfb(&["export", "7", "--store", s, "--csv"], &trace);
    assert_eq!(none.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&none.stderr).contains("no run 7"));
}

#[test]
fn nuip_on_a_reopened_chip_keeps_off_the_electrode_that_failed_yesterday() {
    let dir = temp("nuip");
    let trace = dir.join("trace");
    for router in ["adaptive", "rl-health"] {
        let store = dir.join(format!("{router}.sqlite"));
        let day = || {
            let out = dmfb(
                &[
                    "assay",
                    "run",
                    root().join("protocols/nuip.toml").to_str().expect("utf-8"),
                    "--profile",
                    root().join("profiles/fabricated-6x6.toml").to_str().expect("utf-8"),
                    "--lower",
                    "3,4:150",
                    "--router",
                    router,
                    "--store",
                    store.to_str().expect("utf-8"),
                    "--json",
                ],
                &trace,
            );
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
            assert_eq!(report["completed"], true);
            report["watch"].clone()
        };
        let first = day();
        let second = day();
        assert!(
            first["failures"].as_u64() > Some(0),
            "{router}: the first day finds (3,4) weak: {first}"
        );
        assert_eq!(
            second["failures"], 0,
            "{router}: the second day does not fail on it: {second}"
        );
        assert!(
            second["visits"].as_u64() < first["visits"].as_u64(),
            "{router}: fewer visits on the second day: {first} then {second}"
        );
    }
}

/// The console drawn from `snap` at 100×32, as text (the header aside: a replay says so there).
fn frame_text(snap: &dmfb::engine::telemetry::Snapshot) -> String {
    let mut app = dmfb::tui::app::App::new(false);
    app.snap = Some(snap.clone());
    let mut t = ratatui::Terminal::new(ratatui::backend::TestBackend::new(100, 32)).expect("terminal");
    t.draw(|f| dmfb::tui::draw::draw(f, &app)).expect("draw");
    let buf = t.backend().buffer().clone();
    let lines: Vec<String> = (1..buf.area.height)
        .map(|y| (0..buf.area.width).map(|x| buf[(x, y)].symbol().to_string()).collect())
        .collect();
    lines.join("\n")
}

#[test]
fn a_replayed_run_shows_each_cycle_as_it_was_live() {
    let dir = temp("replay");
    let path = dir.join("bench.sqlite");
    // A worn chip first, so the replay starts from stored wear, not from zero.
    let router = || RouterKind::Adaptive.build(None, 6, 6, true).expect("router");
    let (engine, chip) = backend::simulated(fabricated(), &fabricated().simulator, 8, router()).expect("engine");
    let (mut engine, _) = store::attach(&choice(&path), "sim", &info(), engine).expect("attach");
    shuttle(&mut engine, &chip, 150);
    drop(engine);
    let (engine, chip) = backend::simulated(fabricated(), &fabricated().simulator, 9, router()).expect("engine");
    let (mut engine, session) = store::attach(&choice(&path), "sim", &info(), engine).expect("attach");
    let mut live = Vec::new();
    let mut record = |engine: &mut dmfb::engine::Engine| {
        let mut s = dmfb::engine::telemetry::snapshot(engine, false, Duration::ZERO, 0);
        s.truth.clear();
        live.push(s);
    };
    engine.dispense(0).expect("dispense");
    record(&mut engine);
    for k in 0..240 {
        if k == 60 {
            engine.set_voltage(Coord { row: 3, col: 4 }, 150.0).expect("lower");
        }
        shuttle(&mut engine, &chip, 1);
        record(&mut engine);
    }
    drop(engine);
    let mut cursor = store::Replay::load(&path, session.run).expect("load").cursor();
    assert_eq!(cursor.len(), live.len());
    for (k, want) in live.iter().enumerate() {
        cursor.seek(k + 1);
        let got = cursor.snapshot();
        assert_eq!(&got, want, "cycle {}: the replayed state differs", k + 1);
        assert_eq!(frame_text(&got), frame_text(want), "cycle {}", k + 1);
    }
    // Back and forth: seeking back replays from the start to the same state.
    cursor.seek(17);
    assert_eq!(&cursor.snapshot(), &live[16]);
    cursor.seek(cursor.len());
    assert_eq!(&cursor.snapshot(), live.last().expect("last"));
}

#[test]
fn an_actuation_sequence_goes_on_from_the_counts_the_store_kept() {
    let dir = temp("actuate");
    let store = dir.join("bench.sqlite");
    let trace = dir.join("trace");
    let profile = root().join("profiles/fabricated-6x6.toml");
    let fire = || {
        let out = dmfb(
            &[
                "actuate",
                "--profile",
                profile.to_str().expect("utf-8"),
                "--electrode",
                "3,4",
                "--times",
                "40",
                "--store",
                store.to_str().expect("utf-8"),
                "--json",
            ],
            &trace,
        );
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let r: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
        (r["before"][0].as_u64(), r["after"][0].as_u64())
    };
    assert_eq!(fire(), (Some(0), Some(40)));
    assert_eq!(
        fire(),
        (Some(40), Some(80)),
        "the second sequence starts where the first ended"
    );
    let (counts, logged, _) = counts_and_log(&store);
    assert_eq!(counts[3 * 6 + 4], 80);
    assert_eq!(counts, logged);
}

#[test]
fn a_chips_task_history_spans_its_runs() {
    let dir = temp("history");
    let store_path = dir.join("bench.sqlite");
    let trace = dir.join("trace");
    let profile = root().join("profiles/fabricated-6x6.toml");
    let mut tasks = Vec::new();
    for seed in ["1", "2"] {
        let args = [
            "sim",
            "--tasks",
            "4",
            "--seed",
            seed,
            "--profile",
            profile.to_str().expect("utf-8"),
            "--store",
            store_path.to_str().expect("utf-8"),
            "--json",
        ];
        let out = dmfb(&args, &trace);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
        tasks.push(v.clone());
    }
    let mut store = Store::open(&store_path).expect("open");
    let chip = store
        .open_chip(&ChipSpec::new(None, "sim", &fabricated()), ProfileChange::Refuse)
        .expect("chip");
    let history = store.task_history(&chip).expect("history");
    assert_eq!(history.len(), 8, "{tasks:?}");
    assert!(history.iter().all(|&c| c >= 1), "{history:?}");
}

/// NuIP on the fabricated chip through the console's worker with the store attached: run to
/// the end (`abort_at` none) or aborted after that many cycles, the router switched to
/// `switch` first when given.
fn assay_run(store: &Path, mut abort_at: Option<usize>, switch: Option<RouterKind>) {
    use dmfb::assay::{Executor, Plan, Protocol};
    use dmfb::engine::worker::{self, Command};
    let p = fabricated();
    let plan = Plan::new(&Protocol::load(&root().join("protocols/nuip.toml")).expect("nuip"), &p).expect("plan");
    let router = RouterKind::Adaptive.build(None, 6, 6, false).expect("router");
    let engine = backend::simulated(p.clone(), &p.simulator, 1, router)
        .expect("engine")
        .0;
    let info = RunInfo {
        command: "tui".into(),
        router: Some("adaptive".into()),
        seed: Some(p.simulator.seed),
        ..RunInfo::default()
    };
    let (engine, _) = dmfb::store::attach(&choice(store), "sim", &info, engine).expect("attach");
    let driver = Box::new(Executor::new(&plan, &engine, Some(1)));
    let mut handle = worker::spawn_with(engine, 1, Some(driver));
    if let Some(kind) = switch {
        handle.send(Command::SetRouter(kind, None)).expect("send");
    }
    handle.send(Command::DriveStart).expect("send");
    let mut log: Vec<String> = Vec::new();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let mut cycles = 0;
    loop {
        assert!(std::time::Instant::now() < deadline, "assay never ended: {log:?}");
        match handle.telemetry.try_recv() {
            Ok(dmfb::engine::telemetry::Telemetry::Log(l)) => log.extend(l),
            Ok(dmfb::engine::telemetry::Telemetry::Update(u)) => cycles = u.stats.cycles,
            _ => std::thread::sleep(std::time::Duration::from_millis(1)),
        }
        if abort_at.is_some_and(|n| cycles as usize >= n) && !log.iter().any(|l| l.contains("aborted")) {
            handle.send(Command::DriveAbort).expect("send");
            abort_at = None;
        }
        if log.iter().any(|l| l.contains("assay aborted")) {
            break;
        }
        if log.iter().any(|l| l.contains("complete in")) {
            break;
        }
    }
    handle.shutdown();
}

#[test]
fn runs_lists_a_header_the_date_the_seed_every_router_and_how_each_assay_ended() {
    let dir = temp("outcomes");
    let store = dir.join("bench.sqlite");
    assay_run(&store, None, Some(RouterKind::Static));
    assay_run(&store, Some(20), None);
    let out = Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["runs", "--store", store.to_str().expect("utf-8")])
        .output()
        .expect("dmfb runs");
    let listing = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = listing.lines().collect();
    assert_eq!(lines.len(), 3, "{listing}");
    for column in ["run", "chip", "started (UTC)", "routers", "seed", "end"] {
        assert!(lines[0].contains(column), "header: {listing}");
    }
    let year = |l: &str| {
        l.split_whitespace()
            .any(|w| w.len() == 10 && w.starts_with("20") && w.as_bytes()[4] == b'-')
    };
    assert!(lines[1..].iter().all(|l| year(l)), "a date on every run: {listing}");
    assert!(
        lines[1].contains("adaptive→static") && lines[1].ends_with("completed"),
        "{listing}"
    );
    assert!(
        lines[2].contains("adaptive ") && lines[2].ends_with("aborted"),
        "{listing}"
    );
    let seed = fabricated().simulator.seed.to_string();
    assert!(lines[1].split_whitespace().any(|w| w == seed), "the seed: {listing}");
}
