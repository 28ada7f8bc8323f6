//! Backends assembled in one place, the board and the sensor chosen apart: the simulator seen
//! through recorded frames (real image files through the real detector), the simulator driven
//! open loop as the relay board alone is, and the combinations that make no sense refused.

use dmfb::chip::{Coord, Frame};
use dmfb::engine::RequestError;
use dmfb::engine::backend::{BackendError, BackendKind, BackendSpec, SensorKind, build};
use dmfb::profile::Profile;
use dmfb::route::RouterKind;
use dmfb::vision::camera_or_default;
use dmfb::vision::register::Registration;
use dmfb::vision::synth::{Conditions, DropletLook, render};
use std::path::PathBuf;

fn profile() -> Profile {
    Profile::default_embedded()
}

fn router(p: &Profile) -> Box<dyn dmfb::route::Router> {
    RouterKind::Adaptive
        .build(None, p.grid.rows, p.grid.cols, true)
        .expect("router")
}

fn spec(board: BackendKind, sensor: SensorKind, frames: Option<PathBuf>) -> BackendSpec {
    BackendSpec { board, sensor, frames }
}

#[test]
fn the_simulator_seen_through_recorded_frames_finds_the_droplet_they_show() {
    let p = profile();
    let cam = camera_or_default(&p);
    let reg = Registration::from_corners(cam.corners, p.grid.rows, p.grid.cols).expect("registration");
    let dir = std::env::temp_dir().join(format!("dmfb-frames-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let at = Coord::new(3, 6);
    let frame = render(&reg, cam.resolution, &[(at, DropletLook::Dyed)], &Conditions::default());
    frame.save(dir.join("frame-0001.png")).expect("write a frame");
    let built = build(
        p.clone(),
        &spec(BackendKind::Sim, SensorKind::Frames, Some(dir.clone())),
        router(&p),
    )
    .expect("the simulator with recorded frames");
    let mut engine = built.engine;
    let seen: Vec<Coord> = engine.droplets().iter().map(|d| d.pos).collect();
    assert_eq!(
        seen,
        vec![at],
        "the droplet the recorded frame shows, not the simulator's (none)"
    );
    assert!(built.chip.is_some(), "the simulator is still the board");
    assert!(
        engine.camera_view(None).is_some(),
        "recorded frames are a camera to the console"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn without_a_sensor_the_engine_runs_open_loop_fires_frames_and_refuses_routes() {
    let p = profile();
    let built = build(p.clone(), &spec(BackendKind::Sim, SensorKind::None, None), router(&p)).expect("open loop");
    let mut engine = built.engine;
    assert!(engine.is_open_loop());
    assert!(engine.board_name().contains("open loop"), "{}", engine.board_name());
    built.chip.expect("chip").lock().place(Coord::new(2, 2)).expect("place");
    engine.resync().expect("resync");
    assert!(engine.droplets().is_empty(), "nothing sees the droplet");
    let frame = Frame::of([Coord::new(4, 4)]);
    engine.actuate(frame).expect("a manual frame still fires");
    assert_eq!(engine.health().count(engine.grid().index(Coord::new(4, 4))), 1);
    assert_eq!(engine.route(1, Coord::new(5, 5)), Err(RequestError::OpenLoop));
    assert!(RequestError::OpenLoop.to_string().contains("routing is refused"));
    // Trying the console: `d` and `t` in open loop said nothing at all.
    engine.take_events();
    engine.dispense(0).expect("a reservoir fires");
    let said: Vec<String> = engine.take_events().iter().map(|e| e.to_string()).collect();
    assert!(
        said.iter()
            .any(|l| l.contains("open loop") && l.contains("none is tracked")),
        "{said:?}"
    );
    let told = dmfb::tui::session::random_task(1).run(&mut engine);
    let text = format!("{told:?}");
    assert!(text.contains("random task refused: open loop"), "{text}");
}

#[test]
fn a_simulator_sensor_on_the_relay_board_and_frames_without_files_are_refused() {
    let p = profile();
    for sensor in [SensorKind::Sim, SensorKind::Rendered] {
        let e = build(p.clone(), &spec(BackendKind::Pi, sensor, None), router(&p)).err();
        assert!(
            matches!(e, Some(BackendError::SimulatorSensor { .. })),
            "{sensor}: {:?}",
            e.map(|e| e.to_string())
        );
    }
    let e = build(p.clone(), &spec(BackendKind::Sim, SensorKind::Frames, None), router(&p)).err();
    assert!(
        matches!(e, Some(BackendError::Frames)),
        "{:?}",
        e.map(|e| e.to_string())
    );
    let stray = Some(PathBuf::from("frames"));
    let e = build(p.clone(), &spec(BackendKind::Sim, SensorKind::Sim, stray), router(&p)).err();
    assert!(matches!(e, Some(BackendError::Frames)), "--frames with another sensor");
    let missing = Some(PathBuf::from("/nonexistent/frames"));
    let e = build(
        p.clone(),
        &spec(BackendKind::Sim, SensorKind::Frames, missing),
        router(&p),
    )
    .err();
    assert!(
        e.as_ref()
            .is_some_and(|e| e.to_string().contains("/nonexistent/frames")),
        "{:?}",
        e.map(|e| e.to_string())
    );
}

#[cfg(not(feature = "pi"))]
#[test]
fn the_relay_board_in_a_build_without_it_names_the_features() {
    let p = profile();
    let e = build(p.clone(), &BackendSpec::of(BackendKind::Pi), router(&p)).err();
    let text = e.map(|e| e.to_string()).unwrap_or_default();
    assert!(
        text.contains("--features pi,camera"),
        "the bench with its camera: {text}"
    );
    let alone = spec(BackendKind::Pi, SensorKind::None, None);
    let text = build(p.clone(), &alone, router(&p))
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        text.contains("relay board") && text.contains("--features pi:"),
        "the board alone: {text}"
    );
}

#[test]
fn a_sensor_the_board_cannot_use_is_refused_before_the_console_wants_a_terminal() {
    for (args, says) in [
        (&["tui", "--sensor", "frames"][..], "--frames DIR"),
        (&["tui", "--frames", "x.png"][..], "--frames needs --sensor frames"),
        (
            &["tui", "--backend", "pi", "--sensor", "rendered"][..],
            "sees only the simulator's chip",
        ),
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"))
            .args(args)
            .output()
            .expect("run dmfb");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}
