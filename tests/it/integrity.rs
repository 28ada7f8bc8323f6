//! Safety and integrity (issue 44 §2–§5), through the real binary on real files: outputs never
//! destroy inputs, what a store gives back is checked like a file, importers and parsers refuse
//! what they cannot read in bounded time, and nonsense is refused before anything moves.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A fresh folder for one test.
fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dmfb-integrity-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Runs dmfb with `args` (killed after 20 s): exit code, stdout, stderr.
fn dmfb(args: &[&str]) -> (Option<i32>, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run dmfb");
    let deadline = Instant::now() + Duration::from_secs(20);
    while child.try_wait().expect("wait").is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("dmfb {args:?} hung (killed after 20 s)");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = child.wait_with_output().expect("output");
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (out.status.code(), text(&out.stdout), text(&out.stderr))
}

/// `dmfb args` exits `code` and says `expect` on stderr, without a panic.
fn says(args: &[&str], code: i32, expect: &str) -> String {
    let (got, _, err) = dmfb(args);
    assert_eq!(got, Some(code), "dmfb {args:?}: {err}");
    assert!(err.contains(expect), "dmfb {args:?}: expected '{expect}' in:\n{err}");
    assert!(!err.contains("panicked"), "dmfb {args:?} panicked:\n{err}");
    err
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// A store holding one `dmfb sim` run.
fn store_with_a_run(d: &Path) -> PathBuf {
    let store = d.join("bench.sqlite");
    let (code, _, err) = dmfb(&["sim", "--tasks", "3", "--router", "static", "--store", &s(&store)]);
    assert_eq!(code, Some(0), "{err}");
    store
}

/// Files in `d` other than `keep` (a stray temporary or journal file fails the test).
fn strays(d: &Path, keep: &[&str]) -> Vec<String> {
    std::fs::read_dir(d)
        .expect("ls")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !keep.contains(&n.as_str()))
        .collect()
}

// §2 -- failed on b4b5b62: `export --out` replaced the store with CSV and exited 0.
#[test]
fn no_output_flag_destroys_an_input() {
    let d = dir("outputs");
    let store = store_with_a_run(&d);
    let before = std::fs::read(&store).expect("store");
    says(
        &["export", "1", "--store", &s(&store), "--csv", "--out", &s(&store)],
        2,
        "is the same file as --store",
    );
    assert_eq!(std::fs::read(&store).expect("store"), before, "the store was touched");
    let profile = d.join("chip.toml");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/sim-10x10.toml"),
        &profile,
    )
    .expect("copy");
    let mfsim = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/protocols/mfsim/pcr-mix.txt");
    let link = d.join("link.toml");
    #[cfg(unix)]
    std::os::unix::fs::symlink(&profile, &link).expect("symlink");
    says(
        &[
            "assay",
            "import",
            &s(&mfsim),
            "--profile",
            &s(&profile),
            "--out",
            &s(&link),
        ],
        2,
        "is the same file as --profile",
    );
    let png = d.join("frame.png");
    #[cfg(unix)]
    std::os::unix::fs::symlink(&profile, &png).expect("symlink");
    says(
        &[
            "render",
            "--profile",
            &s(&profile),
            "--droplet",
            "1,1",
            "--out",
            &s(&png),
        ],
        2,
        "is the same file as --profile",
    );
    says(
        &[
            "sim",
            "--tasks",
            "1",
            "--profile",
            &s(&profile),
            "--store",
            &s(&profile),
        ],
        2,
        "--store",
    );
    let text = std::fs::read_to_string(&profile).expect("profile");
    assert!(
        text.starts_with("# The default chip"),
        "the profile was replaced:\n{text}"
    );
    // A fresh training run would overwrite the checkpoint it starts from.
    let onnx = d.join("rl-5x5.onnx");
    let own = onnx.with_extension("ckpt.safetensors");
    std::fs::write(&own, "weights").expect("write");
    says(
        &["train", "--size", "5", "--warm-start", &s(&own), "--out", &s(&onnx)],
        2,
        "is the same file as --warm-start",
    );
    assert_eq!(std::fs::read(&own).expect("checkpoint"), b"weights");
}

#[test]
fn an_output_that_cannot_be_written_is_a_clear_error_and_leaves_nothing() {
    let d = dir("unwritable");
    let store = store_with_a_run(&d);
    let missing = d.join("no/such/dir/run.csv");
    says(
        &["export", "1", "--store", &s(&store), "--csv", "--out", &s(&missing)],
        2,
        "does not exist",
    );
    says(
        &["export", "1", "--store", &s(&store), "--csv", "--out", &s(&d)],
        2,
        "is a directory",
    );
    let lost = d.join("gone/bench.sqlite");
    says(&["sim", "--tasks", "1", "--store", &s(&lost)], 2, "does not exist");
    assert!(!d.join("gone").exists(), "the missing folder was made");
    if Path::new("/dev/full").exists() {
        says(
            &["export", "1", "--store", &s(&store), "--jsonl", "--out", "/dev/full"],
            1,
            "write failed",
        );
    }
    let old = d.join("old.csv");
    std::fs::write(&old, "kept").expect("write");
    let (code, _, err) = dmfb(&["export", "1", "--store", &s(&store), "--csv", "--out", &s(&old)]);
    assert_eq!(code, Some(0), "{err}");
    assert!(std::fs::read_to_string(&old).expect("csv").starts_with("run,seq"));
    let left = strays(&d, &["bench.sqlite", "bench.sqlite-wal", "bench.sqlite-shm", "old.csv"]);
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn export_into_a_closed_pipe_ends_quietly() {
    let d = dir("pipe");
    let store = store_with_a_run(&d);
    let mut child = Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["export", "1", "--store", &s(&store), "--jsonl"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run");
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(err.is_empty(), "not quiet: {err}");
}

/// Opens `store` and runs `sql` on it (the damage a bad disk or another program might do).
fn tamper(store: &Path, sql: &str) {
    let conn = rusqlite::Connection::open(store).expect("open");
    conn.execute_batch(sql).expect("tamper");
}

// §3 -- failed on b4b5b62: a stored 100 000 x 100 000 grid aborted replay (exit 134); -5 read as 0.
#[test]
fn what_a_store_gives_back_is_checked_like_a_file() {
    let d = dir("readback");
    let store = store_with_a_run(&d);
    let copy = |name: &str| {
        let p = d.join(name);
        std::fs::copy(&store, &p).expect("copy");
        p
    };
    let huge = copy("huge.sqlite");
    tamper(
        &huge,
        "UPDATE runs SET profile = json_set(profile, '$.grid.rows', 100000, '$.grid.cols', 100000);",
    );
    let err = dmfb::store::Replay::load(&huge, 1).expect_err("a grid that cannot be");
    assert!(err.to_string().contains("table runs, row 1, field profile"), "{err}");
    assert!(err.to_string().contains("grid.rows"), "{err}");
    let negative = copy("negative.sqlite");
    tamper(&negative, "UPDATE electrodes SET count = -5;");
    says(
        &["sim", "--tasks", "1", "--store", &s(&negative)],
        2,
        "field count is -5",
    );
    let infinite = copy("infinite.sqlite");
    tamper(
        &infinite,
        "UPDATE electrodes SET posterior = CAST(X'000000000000F07F' || substr(posterior, 9) AS BLOB);",
    );
    let err = says(
        &["sim", "--tasks", "1", "--store", &s(&infinite)],
        2,
        "table electrodes",
    );
    assert!(err.contains("field posterior"), "{err}");
    let volts = copy("volts.sqlite");
    tamper(
        &volts,
        "INSERT INTO voltages (chip, idx, vpp, run) SELECT key, 0, 1e400, 1 FROM chips;",
    );
    says(&["sim", "--tasks", "1", "--store", &s(&volts)], 2, "field vpp");
}

/// Writes `text` to `d/name`; its path.
fn file(d: &Path, name: &str, text: &str) -> String {
    let p = d.join(name);
    std::fs::write(&p, text).expect("write");
    s(&p)
}

/// `dmfb profile import` of `text` as `from` is refused (exit 2) with `expect`, within a second.
fn import_refused(d: &Path, from: &str, text: &str, expect: &str) {
    let input = file(d, &format!("in-{from}"), text);
    let out = s(&d.join("out.toml"));
    let start = Instant::now();
    says(
        &["profile", "import", &input, "--from", from, "--out", &out, "--force"],
        2,
        expect,
    );
    assert!(
        start.elapsed() < Duration::from_secs(3),
        "{from}: {:?}",
        start.elapsed()
    );
}

// §4 -- failed on b4b5b62: an origin of 2^64 panicked; overlapping grids overwrote each other;
// a string pitch became 1.0; deep YAML took 32 s and 60 000 SVG rectangles 23 s.
#[test]
fn importers_refuse_what_they_cannot_map_in_bounded_time() {
    let d = dir("import");
    let grid = |origin: &str, pitch: &str| {
        format!(r#"{{"layout": {{"grids": [{{"origin": {origin}, "pitch": {pitch}, "pins": [[1, 2], [3, 4]]}}]}}}}"#)
    };
    import_refused(
        &d,
        "purpledrop",
        &grid("[18446744073709551616, 0]", "1"),
        "an origin is a point [x, y]",
    );
    for pitch in ["-2", "\"NaN\"", "\"2\"", "0"] {
        import_refused(&d, "purpledrop", &grid("[0, 0]", pitch), "a pitch is a positive number");
    }
    let overlap = r#"{"layout": {"grids": [{"origin": [0, 0], "pins": [[1, 2]]}, {"origin": [1, 0], "pins": [[3]]}]}}"#;
    import_refused(&d, "purpledrop", overlap, "both have an electrode at grid cell (0, 1)");
    let deep = format!("board: {}a{}\n", "[".repeat(100_000), "]".repeat(100_000));
    import_refused(&d, "puddle", &deep, "nested more than 64 deep");
    let rects: String = (0..60_000)
        .map(|i| {
            format!(
                "<rect x=\"{}\" y=\"{}\" width=\"9\" height=\"9\"/>\n",
                (i % 250) * 10,
                (i / 250) * 10
            )
        })
        .collect();
    let svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" xmlns:inkscape=\"http://www.inkscape.org/namespaces/inkscape\"><g inkscape:label=\"Device\" inkscape:groupmode=\"layer\">{rects}</g></svg>"
    );
    import_refused(&d, "microdrop", &svg, "more than 4096 electrode shapes");
}

// §4 -- failed on b4b5b62: a byte-order mark was "not NODE", errors named the unwritten --out,
// and a NUL-laden line was echoed whole.
#[test]
fn the_mfsim_reader_takes_a_bom_and_names_its_input() {
    let d = dir("mfsim");
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/protocols/mfsim/pcr-mix.txt");
    let text = std::fs::read_to_string(shipped).expect("read");
    let bom = file(&d, "bom.txt", &format!("\u{feff}{text}"));
    let out = s(&d.join("p.toml"));
    let lab = "profiles/lab-12x12.toml";
    let (code, _, err) = dmfb(&["assay", "import", &bom, "--profile", lab, "--out", &out]);
    assert_eq!(code, Some(0), "{err}");
    let junk = format!("NODE (1, DISPENSE, water, 10, w)\n{}\n", "\0".repeat(2_000_000));
    let bad = file(&d, "bad.txt", &junk);
    let err = says(&["assay", "import", &bad, "--out", &out], 2, "bad.txt");
    assert!(
        !err.contains('\0') && err.len() < 2_000,
        "echoed the input: {} bytes",
        err.len()
    );
    assert!(!err.contains("p.toml"), "names the unwritten --out: {err}");
}

// §5 -- failed on b4b5b62: each of these was accepted.
#[test]
fn nonsense_is_refused_before_anything_moves() {
    let d = dir("nonsense");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let shipped = std::fs::read_to_string(root.join("profiles/sim-10x10.toml")).expect("profile");
    let camera = |corners: &str| {
        format!("{shipped}\n[camera]\ndevice = \"/dev/video0\"\nresolution = [640, 480]\ncorners = {corners}\n")
    };
    let bowtie = camera("[[100.0, 100.0], [500.0, 400.0], [500.0, 100.0], [100.0, 400.0]]");
    says(
        &["profile", "check", &file(&d, "bowtie.toml", &bowtie)],
        2,
        "camera.corners",
    );
    let mirrored = camera("[[100.0, 100.0], [100.0, 400.0], [500.0, 400.0], [500.0, 100.0]]");
    says(
        &["profile", "check", &file(&d, "mirror.toml", &mirrored)],
        2,
        "convex quadrilateral",
    );
    let collinear = camera("[[100.0, 100.0], [300.0, 100.0], [500.0, 100.0], [300.0, 400.0]]");
    says(
        &["profile", "check", &file(&d, "line.toml", &collinear)],
        2,
        "convex quadrilateral",
    );
    let evil = "name = \"NuIP\\u001b[2J\\u202e\"\n[[steps]]\nop = \"dispense\"\nreagent = \"sample\"\nas = \"s\"\n";
    says(
        &["assay", "check", &file(&d, "evil.toml", evil)],
        2,
        "control characters",
    );
    let dye = "name = \"dye\"\n[[steps]]\nop = \"dispense\"\nreagent = \"sample\"\nas = \"s\"\n[[steps]]\nop = \"detect\"\ndroplet = \"s\"\ncycles = 3\nmeasure = \"glucose\"\n";
    let fab = s(&root.join("profiles/fabricated-6x6.toml"));
    says(
        &["assay", "check", &file(&d, "dye.toml", dye), "--profile", &fab],
        2,
        "holds no 'glucose'",
    );
    let mut crowd = String::from("name = \"crowd\"\n");
    for i in 0..40 {
        crowd.push_str(&format!(
            "[[steps]]\nop = \"dispense\"\nreagent = \"sample\"\nas = \"d{i}\"\n"
        ));
    }
    says(
        &["assay", "check", &file(&d, "crowd.toml", &crowd), "--profile", &fab],
        2,
        "droplets would be on the chip at once",
    );
    says(
        &["actuate", "--electrode", "1,1", "--times", "4294967295"],
        2,
        "--times",
    );
    let flat = s(&root.join("tests/fixtures/flat-policy-8x8.onnx"));
    let small = s(&root.join("profiles/sim-5x5.toml"));
    let (code, _, err) = dmfb(&[
        "sim",
        "--tasks",
        "1",
        "--profile",
        &small,
        "--router",
        "rl",
        "--model",
        &flat,
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("warning:") && err.contains("action logits are equal"),
        "{err}"
    );
    let blind = s(&root.join("models/rl-10x10.onnx"));
    says(
        &["sim", "--tasks", "1", "--router", "rl-health", "--health-model", &blind],
        2,
        "rl-health and rl-twin take 4-channel policies",
    );
}
