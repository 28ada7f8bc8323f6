//! Assays (issue 10): malformed protocols exit 2 naming the step and key; the shipped protocols
//! complete with every router; the camera path gives the truth run's cycles; random protocols on
//! random chips keep the fluidic rules and finish; MFSim graphs import and run.

use dmfb::assay::{Executor, Plan, Protocol};
use dmfb::board::SimChip;
use dmfb::chip::rules;
use dmfb::engine::{Engine, backend};
use dmfb::profile::Profile;
use dmfb::route::RouterKind;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn dmfb(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run dmfb");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn every_malformed_protocol_exits_2_with_its_message() {
    let dir = root().join("tests/protocols/bad");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("fixtures")
        .map(|e| e.expect("entry").path())
        .collect();
    files.sort();
    assert!(files.len() >= 15, "{} fixtures", files.len());
    for f in files {
        let text = std::fs::read(&f).expect("read");
        let first = String::from_utf8_lossy(&text).lines().next().unwrap_or("").to_string();
        let expect = first
            .strip_prefix("# expect: ")
            .unwrap_or_else(|| panic!("{}: no '# expect:' line", f.display()));
        let path = f.to_string_lossy().into_owned();
        let (code, _, err) = dmfb(&["assay", "check", &path, "--profile", "profiles/fabricated-6x6.toml"]);
        assert_eq!(code, Some(2), "{}: {err}", f.display());
        assert!(err.contains(expect), "{}: expected {expect:?} in {err:?}", f.display());
        assert!(
            err.contains(&path),
            "{}: the message names the file: {err}",
            f.display()
        );
    }
}

/// A simulated engine on `profile` (healthy unless `frac`), with the router's default model.
fn engine(profile: &Profile, router: RouterKind, frac: f64, seed: u64) -> (Engine, SimChip) {
    let mut spec = profile.simulator.clone();
    spec.degrade_frac = frac;
    let r = router
        .build(None, profile.grid.rows, profile.grid.cols, true)
        .expect("router");
    backend::simulated(profile.clone(), &spec, seed, r).expect("engine")
}

fn load(profile: &str, protocol: &str) -> (Profile, Plan) {
    let p = Profile::load(&root().join(profile)).expect("profile");
    let plan = Plan::new(&Protocol::load(&root().join(protocol)).expect("protocol"), &p).expect("plan");
    (p, plan)
}

#[test]
fn nuip_completes_with_every_router_on_the_healthy_chip() {
    let (p, plan) = load("profiles/fabricated-6x6.toml", "protocols/nuip.toml");
    for router in RouterKind::ALL {
        let (mut e, _) = engine(&p, router, 0.0, 1);
        let report = Executor::new(&plan, &e, Some(1)).run(&mut e).expect("run");
        assert!(report.completed, "{router}: {:?}", report.failure);
        assert_eq!(report.steps.len(), 18);
        assert_eq!(report.readings.len(), 1, "{router}");
        assert_eq!(
            report.readings[0].at,
            dmfb::chip::Coord::new(1, 4),
            "read on the detection spot"
        );
        assert!(
            report.droplets.is_empty(),
            "{router}: everything went to waste: {:?}",
            report.droplets
        );
    }
}

#[test]
fn the_larger_protocols_complete_on_the_lab_chip() {
    for protocol in ["protocols/pcr.toml", "protocols/ivd.toml"] {
        let (p, plan) = load("profiles/lab-12x12.toml", protocol);
        for router in [RouterKind::Static, RouterKind::Adaptive, RouterKind::RlHealth] {
            let (mut e, _) = engine(&p, router, 0.0, 2);
            let report = Executor::new(&plan, &e, Some(2)).run(&mut e).expect("run");
            assert!(report.completed, "{protocol} {router}: {:?}", report.failure);
        }
    }
}

fn json(args: &[&str]) -> serde_json::Value {
    let (code, out, err) = dmfb(args);
    assert_eq!(code, Some(0), "{args:?}: {err}");
    serde_json::from_str(&out).expect("json")
}

#[test]
fn nuip_seen_through_the_camera_takes_the_truth_runs_cycles() {
    for router in ["static", "adaptive"] {
        let base = [
            "assay",
            "run",
            "protocols/nuip.toml",
            "--profile",
            "profiles/fabricated-6x6.toml",
            "--router",
            router,
            "--lower",
            "3,4:150",
            "--seed",
            "3",
            "--json",
        ];
        let truth = json(&base);
        let mut with_camera = base.to_vec();
        with_camera.push("--camera");
        let camera = json(&with_camera);
        assert_eq!(truth["completed"], true);
        for key in ["total_cycles", "steps", "failed_moves", "readings"] {
            assert_eq!(truth[key], camera[key], "{router}: {key}");
        }
    }
}

/// A random chip: 4 source reservoirs, a sink, a mixer, a magnet and a detector.
fn random_chip(rng: &mut Pcg64Mcg) -> Profile {
    let n = rng.random_range(8..=11usize);
    let edge: Vec<[usize; 2]> = (0..n).flat_map(|i| [[0, i], [n - 1, i], [i, 0], [i, n - 1]]).collect();
    let mut ports: Vec<[usize; 2]> = Vec::new();
    let mut tries = 0;
    while ports.len() < 5 {
        tries += 1;
        if tries % 200 == 0 {
            ports.clear(); // placed into a corner: start again
        }
        let p = edge[rng.random_range(0..edge.len())];
        if ports.iter().all(|q| q[0].abs_diff(p[0]).max(q[1].abs_diff(p[1])) >= 3) {
            ports.push(p);
        }
    }
    let mut modules: Vec<([usize; 2], [usize; 2], &str)> = Vec::new();
    for (size, kind) in [([2, 2], "mixer"), ([1, 1], "magnet"), ([1, 1], "detector")] {
        loop {
            let o = [
                rng.random_range(1..n - 1 - size[0]),
                rng.random_range(1..n - 1 - size[1]),
            ];
            let far = |a: [usize; 2], sa: [usize; 2], b: [usize; 2], sb: [usize; 2]| {
                a[0] + sa[0] < b[0] || b[0] + sb[0] < a[0] || a[1] + sa[1] < b[1] || b[1] + sb[1] < a[1]
            };
            if modules.iter().all(|(q, s, _)| far(o, size, *q, *s)) {
                modules.push((o, size, kind));
                break;
            }
        }
    }
    let mut t = format!("name = \"random-{n}\"\n[grid]\nrows = {n}\ncols = {n}\n");
    for (k, p) in ports.iter().enumerate() {
        let kind = if k == 4 { "kind = \"sink\"\n" } else { "" };
        t += &format!(
            "[[reservoirs]]\nid = \"R{k}\"\nreagent = \"r{k}\"\nport = [{}, {}]\n{kind}",
            p[0], p[1]
        );
    }
    for (o, s, kind) in &modules {
        t += &format!(
            "[[modules]]\nname = \"{kind}\"\nkind = \"{kind}\"\norigin = [{}, {}]\nsize = [{}, {}]\n",
            o[0], o[1], s[0], s[1]
        );
    }
    t += "[drive]\nvpp = 200.0\nfrequency_hz = 1000.0\ncycle_ms = 1000\nvpp_min = 100.0\nvpp_max = 200.0\n";
    let mut p = Profile::from_toml(&t, "<random chip>").expect("random chip is valid");
    p.description = t;
    p
}

/// A random valid protocol: dispenses, merges, mixes, splits, washes, incubations, detections,
/// and waste for every droplet but at most one.
fn random_protocol(rng: &mut Pcg64Mcg) -> String {
    let mut t = String::from("name = \"random\"\nwaste = \"R4\"\n");
    let mut live: Vec<(String, u32)> = Vec::new();
    let mut k = 0;
    let steps = rng.random_range(3..12);
    for _ in 0..steps {
        k += 1;
        let name = format!("d{k}");
        let pick = rng.random_range(0..live.len().max(1));
        match rng.random_range(0..8) {
            _ if live.is_empty() || (live.len() < 2 && rng.random_bool(0.5)) => {
                t += &format!(
                    "[[steps]]\nop = \"dispense\"\nreagent = \"r{}\"\nas = \"{name}\"\n",
                    rng.random_range(0..4)
                );
                live.push((name, 1));
            }
            0 | 1 if live.len() >= 2 => {
                let (a, va) = live.remove(0);
                let (b, vb) = live.remove(0);
                t += &format!("[[steps]]\nop = \"merge\"\ndroplets = [\"{a}\", \"{b}\"]\nas = \"{name}\"\n");
                live.push((name, va + vb));
            }
            2 => {
                t += &format!(
                    "[[steps]]\nop = \"mix\"\ndroplet = \"{}\"\ncycles = {}\n",
                    live[pick].0,
                    rng.random_range(1..6)
                )
            }
            3 => {
                t += &format!(
                    "[[steps]]\nop = \"incubate\"\ndroplet = \"{}\"\ncycles = 2\n",
                    live[pick].0
                )
            }
            4 => {
                t += &format!(
                    "[[steps]]\nop = \"detect\"\ndroplet = \"{}\"\ncycles = 2\n",
                    live[pick].0
                )
            }
            5 if live[pick].1 == 2 && live.len() < 3 => {
                let (d, _) = live.remove(pick);
                t += &format!("[[steps]]\nop = \"split\"\ndroplet = \"{d}\"\nas = [\"{name}a\", \"{name}b\"]\n");
                live.push((format!("{name}a"), 1));
                live.push((format!("{name}b"), 1));
            }
            6 if live[pick].1 == 2 => {
                let (d, _) = live.remove(pick);
                t += &format!("[[steps]]\nop = \"wash\"\ndroplet = \"{d}\"\nas = \"{name}\"\n");
                live.push((name, 1));
            }
            _ => {
                let (d, _) = live.remove(pick);
                t += &format!("[[steps]]\nop = \"waste\"\ndroplet = \"{d}\"\n");
            }
        }
    }
    while live.len() > 1 {
        let (d, _) = live.remove(0);
        t += &format!("[[steps]]\nop = \"waste\"\ndroplet = \"{d}\"\n");
    }
    t
}

/// Runs `plan`, checking on the simulator's own positions after every cycle that no two
/// droplets break the static rule, and that no routed droplet waits past three stall periods.
fn run_checked(p: &Profile, plan: &Plan, seed: u64) -> Result<usize, String> {
    let (mut e, chip) = engine(p, RouterKind::Adaptive, 0.0, seed);
    let k = p.routing.stall_cycles;
    let mut ex = Executor::new(plan, &e, None);
    while !ex.finished() {
        ex.step(&mut e).map_err(|x| x.to_string())?;
        let now: Vec<_> = chip.lock().droplets().iter().map(|d| d.pos).collect();
        for (i, a) in now.iter().enumerate() {
            if let Some(b) = now[i + 1..].iter().find(|b| !rules::static_ok(*a, **b)) {
                return Err(format!("cycle {}: droplets at {a} and {b} touch", ex.cycle()));
            }
        }
        if let Some(d) = e.droplets().iter().find(|d| d.waiting > 3 * k) {
            return Err(format!("droplet #{} waited {} cycles", d.id, d.waiting));
        }
    }
    let report = ex.report(&e);
    if !report.completed {
        return Err(format!("not completed: {:?}", report.failure));
    }
    let on_chip = chip.lock().droplets().len();
    Ok(on_chip)
}

#[test]
fn random_protocols_on_random_chips_keep_the_rules_and_finish() {
    let cases: u64 = std::env::var("DMFB_ASSAY_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    let seed: u64 = std::env::var("DMFB_ASSAY_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut unfinished = Vec::new();
    for case in 0..cases {
        let chip = random_chip(&mut rng);
        let text = random_protocol(&mut rng);
        let protocol = Protocol::from_toml(&text, "<random>").expect("parse");
        let plan = Plan::new(&protocol, &chip).unwrap_or_else(|e| panic!("case {case}: {e}\n{text}"));
        let expected = plan.droplets.iter().filter(|d| d.ended_by.is_none()).count();
        match run_checked(&chip, &plan, case) {
            Ok(left) => assert_eq!(left, expected, "case {case}: droplets left on the chip\n{text}"),
            Err(why) if why.starts_with("not completed") => {
                unfinished.push((case, why, text, chip.description.clone()))
            }
            Err(why) => panic!(
                "case {case} on {}: {why}\n{text}\n--- chip:\n{}",
                chip.name, chip.description
            ),
        }
    }
    eprintln!(
        "{} of {cases} random protocols did not finish (each stopped with its reason)",
        unfinished.len()
    );
    for (case, why, text, chip) in &unfinished {
        eprintln!("  case {case}: {why}");
        if let Ok(dir) = std::env::var("DMFB_ASSAY_DUMP") {
            let _ = std::fs::write(Path::new(&dir).join(format!("case-{case}.toml")), text);
            let _ = std::fs::write(Path::new(&dir).join(format!("chip-{case}.toml")), chip);
        }
    }
    if let Some((case, why, text, chip)) = unfinished.first() {
        panic!(
            "{} unfinished; first, case {case}: {why}\n{text}\n--- chip:\n{chip}",
            unfinished.len()
        );
    }
}

#[test]
fn an_mfsim_graph_imports_and_runs() {
    let dir = std::env::temp_dir().join(format!("dmfb-mfsim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let out = dir.join("pcr.toml");
    let out_s = out.to_string_lossy().into_owned();
    let src = "tests/protocols/mfsim/pcr-mix.txt";
    let (code, _, err) = dmfb(&[
        "assay",
        "import",
        src,
        "--profile",
        "profiles/lab-12x12.toml",
        "--out",
        &out_s,
    ]);
    assert_eq!(code, Some(0), "{err}");
    let (p, plan) = (
        Profile::load(&root().join("profiles/lab-12x12.toml")).expect("profile"),
        Plan::new(
            &Protocol::load(&out).expect("imported protocol"),
            &Profile::load(&root().join("profiles/lab-12x12.toml")).expect("p"),
        )
        .expect("plan"),
    );
    assert_eq!(
        plan.steps.iter().filter(|s| s.op.name() == "merge").count(),
        7,
        "8 fluids mixed pairwise"
    );
    let (mut e, _) = engine(&p, RouterKind::Adaptive, 0.0, 1);
    let report = Executor::new(&plan, &e, Some(1)).run(&mut e).expect("run");
    assert!(report.completed, "{:?}", report.failure);
    let bad = "tests/protocols/mfsim/cycle.txt";
    let (code, _, err) = dmfb(&[
        "assay",
        "import",
        bad,
        "--profile",
        "profiles/lab-12x12.toml",
        "--out",
        &out_s,
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("cycle through nodes"), "{err}");
    assert!(Path::new(&out).exists());
}

/// The bench path without a bench: the 74HC595 driver shifts each frame into a virtual chain,
/// and while the relays hold, the simulated chip is given what the latched relays energise
/// (decoded from the chain's outputs, not from the frame), so the chip sees only the bits.
mod bench_path {
    use dmfb::board::chain::ChainMap;
    use dmfb::board::shift_register::{ChainConfig, ShiftRegisterBoard};
    use dmfb::board::virtual_chain::{Role, VirtualChain, VirtualPin, VirtualSpi};
    use dmfb::board::{Board, BoardError, SimChip};
    use dmfb::chip::Coord;
    use dmfb::interlock::CheckedFrame;
    use dmfb::profile::Profile;
    use embedded_hal::delay::DelayNs;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    /// The driver's delay: at the first wait of a cycle (the hold), the chip gets the relays.
    struct ChipUnderRelays {
        chain: VirtualChain,
        map: ChainMap,
        chip: SimChip,
        armed: Arc<AtomicBool>,
    }

    impl DelayNs for ChipUnderRelays {
        fn delay_ns(&mut self, _ns: u32) {
            if self.armed.swap(false, Ordering::SeqCst) {
                let frame = self.map.decode(&self.chain.relays());
                self.chip.lock().apply(&frame);
            }
        }
    }

    /// The shift-register board over a virtual chain, with the simulated chip under its relays.
    pub struct VirtualBench {
        driver: ShiftRegisterBoard<VirtualSpi, VirtualPin, VirtualPin, ChipUnderRelays>,
        chip: SimChip,
        armed: Arc<AtomicBool>,
    }

    impl VirtualBench {
        pub fn new(p: &Profile, chip: SimChip) -> Self {
            let chain = VirtualChain::new(p.wiring_or_default().registers);
            let armed = Arc::new(AtomicBool::new(false));
            let delay = ChipUnderRelays {
                chain: chain.clone(),
                map: ChainMap::from_profile(p),
                chip: chip.clone(),
                armed: Arc::clone(&armed),
            };
            let cfg = ChainConfig::from_profile(p);
            let driver = ShiftRegisterBoard::new(
                chain.spi(),
                chain.pin(Role::Latch),
                chain.pin(Role::OutputEnable),
                delay,
                cfg,
                "virtual 74HC595 chain".into(),
            )
            .expect("driver");
            Self { driver, chip, armed }
        }
    }

    impl Board for VirtualBench {
        fn apply(&mut self, frame: &CheckedFrame) -> Result<(), BoardError> {
            self.armed.store(true, Ordering::SeqCst);
            self.driver.apply(frame)
        }

        fn all_off(&mut self) -> Result<(), BoardError> {
            self.driver.all_off()
        }

        fn set_voltage_ratio(&mut self, c: Coord, ratio: f64) -> Result<(), BoardError> {
            self.driver.set_voltage_ratio(c, ratio)?;
            self.chip.lock().set_voltage_ratio(c, ratio);
            Ok(())
        }

        fn describe(&self) -> String {
            self.driver.describe()
        }
    }
}

#[test]
fn nuip_through_the_shift_register_chain_and_the_camera_takes_the_truth_runs_cycles() {
    use dmfb::sim::Simulator;
    use dmfb::vision::register::Registration;
    use dmfb::vision::sensor::CameraSensor;
    use dmfb::vision::source::SimFrames;
    let (p, plan) = load("profiles/fabricated-6x6.toml", "protocols/nuip.toml");
    let mut spec = p.simulator.clone();
    spec.degrade_frac = 0.0;
    let lowered = dmfb::chip::Coord::new(3, 4);
    for router in [RouterKind::Static, RouterKind::Adaptive, RouterKind::RlHealth] {
        let (mut truth, _) = engine(&p, router, 0.0, 3);
        truth.set_voltage(lowered, 150.0).expect("rail");
        let want = Executor::new(&plan, &truth, Some(3))
            .run(&mut truth)
            .expect("truth run");
        let chip = SimChip::new(Simulator::with_spec(&p, &spec, 3));
        let cam = dmfb::vision::camera_or_default(&p);
        let reg = Registration::from_corners(cam.corners, p.grid.rows, p.grid.cols).expect("corners");
        let frames = SimFrames::new(chip.clone(), reg, cam.resolution, Default::default());
        let size = (p.grid.rows, p.grid.cols);
        let sensor =
            CameraSensor::new(frames.clone(), cam.corners, size, Some(frames.reference()), None).expect("sensor");
        let r = router.build(None, p.grid.rows, p.grid.cols, true).expect("router");
        let board = bench_path::VirtualBench::new(&p, chip.clone());
        let mut bench = Engine::new(p.clone(), Box::new(board), Box::new(sensor), r).expect("bench engine");
        bench.set_voltage(lowered, 150.0).expect("rail relay");
        let got = Executor::new(&plan, &bench, Some(3))
            .run(&mut bench)
            .expect("bench run");
        assert!(got.completed, "{router}: {:?}", got.failure);
        assert_eq!(got.total_cycles, want.total_cycles, "{router}");
        assert_eq!(got.steps, want.steps, "{router}");
        assert_eq!(got.failed_moves, want.failed_moves, "{router}");
        assert_eq!(got.readings, want.readings, "{router}");
    }
}

/// An in-vitro diagnostic of `samples` × `reagents` in MFSim's graph format (each pair
/// dispensed, mixed, detected and put out), as MFSim's in-vitro benchmarks are built.
fn in_vitro_graph(samples: usize, reagents: usize) -> String {
    let mut text = format!("DAGNAME (in-vitro {samples}x{reagents})\n");
    let mut edges = String::new();
    let mut id = 1;
    for i in 1..=samples {
        for j in 1..=reagents {
            let (a, b, m, d, o) = (id, id + 1, id + 2, id + 3, id + 4);
            id += 5;
            text += &format!(
                "NODE ({a}, DISPENSE, sample{i}, 10, S{i}_{j})\nNODE ({b}, DISPENSE, reagent{j}, 10, R{i}_{j})\n\
                 NODE ({m}, MIX, 2, 5, MIX{i}_{j})\nNODE ({d}, DETECT, 1, 5, DET{i}_{j})\nNODE ({o}, OUTPUT, waste, OUT{i}_{j})\n"
            );
            edges += &format!("EDGE ({a}, {m})\nEDGE ({b}, {m})\nEDGE ({m}, {d})\nEDGE ({d}, {o})\n");
        }
    }
    text + &edges
}

/// The 12×12 lab chip with four samples and four reagents in its reservoirs.
fn in_vitro_chip() -> Profile {
    let text = std::fs::read_to_string(root().join("profiles/lab-12x12.toml")).expect("profile");
    let renamed = [
        ("tris-hcl", "sample1"),
        ("kcl", "sample2"),
        ("bovine serum albumin", "sample3"),
        ("gelatin", "sample4"),
        ("primer", "reagent1"),
        ("dntp", "reagent2"),
        ("amplitaq", "reagent3"),
        ("lambda dna", "reagent4"),
    ]
    .iter()
    .fold(text, |t, (from, to)| {
        t.replace(&format!("reagent = \"{from}\""), &format!("reagent = \"{to}\""))
    });
    Profile::from_toml(&renamed, "in-vitro 12x12").expect("the renamed chip loads")
}

/// The executor admits dispenses by the chip's room (issue 46 §4: a 4 × 4 in-vitro assay on
/// the 12×12 chip failed on every seed, "no free site (Approach) for 481 cycles" with 22
/// droplets on it): 3 × 3, 4 × 3 and 4 × 4 all complete, and the volumes are named as not mapped.
#[test]
fn in_vitro_assays_up_to_4_by_4_complete_on_the_12x12_chip() {
    let chip = in_vitro_chip();
    for (samples, reagents) in [(3, 3), (4, 3), (4, 4)] {
        let imported =
            dmfb::assay::mfsim::import(&in_vitro_graph(samples, reagents), "in-vitro.txt", &chip).expect("imports");
        assert_eq!(
            imported.notes,
            vec!["DISPENSE volumes (10): each dispense makes one unit droplet".to_string()]
        );
        let protocol = Protocol::from_toml(&imported.toml, "in-vitro.toml").expect("protocol");
        let plan = Plan::new(&protocol, &chip).expect("plan");
        for seed in [1, 2] {
            let (mut e, _) = engine(&chip, RouterKind::Adaptive, 0.0, seed);
            let report = Executor::new(&plan, &e, Some(seed)).run(&mut e).expect("run");
            assert!(
                report.completed,
                "{samples}x{reagents} seed {seed}: {:?}",
                report.failure
            );
        }
    }
}

/// Each line of a headless run's log once: the assay's lines noted to the engine (for the
/// store) came back through its events and were logged again, each cycle nesting the last
/// ("cycle 3: cycle 2: cycle 0: step 1 … started"), found trying `assay run --log`.
#[test]
fn a_headless_runs_log_says_each_line_once() {
    let (p, plan) = load("profiles/fabricated-6x6.toml", "protocols/nuip.toml");
    let (mut e, _) = engine(&p, RouterKind::Adaptive, 0.0, 1);
    let mut ex = Executor::new(&plan, &e, Some(1));
    let mut log = Vec::new();
    while !ex.finished() {
        ex.step(&mut e).expect("cycle");
        log.extend(ex.take_log());
    }
    assert!(
        log.iter().all(|l| !l.contains(": cycle ")),
        "nested: {:?}",
        &log[..log.len().min(8)]
    );
    let started = log
        .iter()
        .filter(|l| l.contains("step 1 (") && l.ends_with("started"))
        .count();
    assert_eq!(started, 1, "{log:?}");
}
