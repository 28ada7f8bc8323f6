//! What the bench cannot do, the console and the commands refuse with the reason (issue 48): a
//! lowered drive on an electrode with no rail relay in the wiring, a dispense from a reservoir
//! that has drawn a droplet in, and a route onto a taken electrode is warned of.

use dmfb::assay::{Executor, Plan, Protocol};
use dmfb::chip::Coord;
use dmfb::engine::worker::{self, Command};
use dmfb::engine::{Engine, RequestError, backend};
use dmfb::interlock::Refusal;
use dmfb::profile::Profile;
use dmfb::route::RouterKind;
use std::path::Path;
use std::time::{Duration, Instant};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn fabricated() -> Engine {
    let p = Profile::load(&root().join("profiles/fabricated-6x6.toml")).expect("profile");
    let router = RouterKind::Adaptive.build(None, 6, 6, false).expect("router");
    let spec = p.simulator.clone();
    backend::simulated(p, &spec, 1, router).expect("engine").0
}

#[test]
fn a_rail_bench_lowers_only_the_electrodes_wired_to_its_rail() {
    let mut e = fabricated();
    assert_eq!(
        e.set_voltage(Coord::new(0, 0), 150.0),
        Err(RequestError::NoRailRelay(Coord::new(0, 0)))
    );
    assert_eq!(e.voltages()[0], 200.0, "nothing changed");
    e.set_voltage(Coord::new(3, 4), 150.0).expect("(3,4) has a rail relay");
    e.set_voltage(Coord::new(0, 0), 200.0)
        .expect("the nominal drive is always allowed");
}

#[test]
fn sim_lower_on_an_electrode_without_a_rail_relay_exits_2_with_the_reason() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["sim", "--tasks", "2", "--no-store", "--profile"])
        .arg(root().join("profiles/fabricated-6x6.toml"))
        .args(["--lower", "0,0:150"])
        .output()
        .expect("run dmfb");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("(0,0) has no rail relay"), "{err}");
}

#[test]
fn a_reservoir_that_took_waste_is_not_dispensed_from() {
    let mut e = fabricated();
    let p = e.profile().clone();
    let plan = Plan::new(&Protocol::load(&root().join("protocols/nuip.toml")).expect("nuip"), &p).expect("plan");
    let report = Executor::new(&plan, &e, Some(1)).run(&mut e).expect("run");
    assert!(report.completed, "{:?}", report.failure);
    let n = p.reservoir_index("N").expect("N, the protocol's waste");
    let r = e.dispense(n).expect("a refusal, not an error");
    assert_eq!(r.refused, Some(Refusal::TookIn(n)));
    let w = p.reservoir_index("W").expect("W took nothing in");
    assert!(e.dispense(w).expect("dispense").refused.is_none());
}

#[test]
fn routing_onto_a_taken_electrode_is_warned_of() {
    let mut e = fabricated();
    e.dispense(0).expect("dispense N");
    e.dispense(2).expect("dispense S");
    let (a, b) = (e.droplets()[0].clone(), e.droplets()[1].clone());
    let mut handle = worker::spawn(e, 10);
    handle.send(Command::Route(a.id, b.pos)).expect("send");
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut lines = Vec::new();
    while !lines.iter().any(|l: &String| l.starts_with("warning:")) {
        assert!(Instant::now() < deadline, "no warning; log: {lines:?}");
        if let Ok(dmfb::engine::telemetry::Telemetry::Log(l)) = handle.telemetry.try_recv() {
            lines.extend(l);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let warning = lines.iter().find(|l| l.starts_with("warning:")).expect("warning");
    assert!(
        warning.contains(&format!("droplet #{} at {}", b.id, b.pos)) && warning.contains("given up"),
        "{warning}"
    );
}
