//! The bench commands and the closed loop: `dmfb actuate` adds exactly N counts, `dmfb detect`
//! finds rendered droplets, `dmfb calibrate` recovers the corners, and the simulated closed loop
//! (simulator board + rendered frames → detector → engine) routes with the outcomes of truth.

use dmfb::engine::backend;
use dmfb::profile::Profile;
use dmfb::route::RouterKind;
use dmfb::sim::tasks::TaskGenerator;
use dmfb::vision::camera_or_default;
use dmfb::vision::sensor::CameraSensor;
use dmfb::vision::synth::Conditions;
use std::process::Command;

/// `dmfb` with `args`, its default bench store in a data directory of this test run's own.
fn dmfb(args: &[&str]) -> std::process::Output {
    dmfb_in(
        args,
        &std::env::temp_dir().join(format!("dmfb-bench-data-{}", std::process::id())),
    )
}

fn dmfb_in(args: &[&str], data: &std::path::Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(args)
        .env("XDG_DATA_HOME", data)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run")
}

fn temp(name: &str) -> String {
    let dir = std::env::temp_dir().join(format!("dmfb-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    dir.join(name).display().to_string()
}

#[test]
fn actuate_adds_exactly_n_counts() {
    let out = dmfb(&[
        "actuate",
        "--profile",
        "profiles/sim-10x10.toml",
        "--electrode",
        "3,4",
        "--electrode",
        "7,1",
        "--times",
        "37",
        "--no-store",
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["before"], serde_json::json!([0, 0]));
    assert_eq!(v["after"], serde_json::json!([37, 37]));
    let module = dmfb(&["actuate", "--electrode", "8,8", "--times", "1"]);
    assert_eq!(module.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&module.stderr).contains("module"));
    let off = dmfb(&["actuate", "--electrode", "12,0"]);
    assert_eq!(off.status.code(), Some(2));
}

/// `actuate` drives a chip, so it keeps the chip's wear by default (issue 48: two runs of 200
/// both said `0 -> 200`); `--no-store` keeps nothing. The period and the lowered drive are said.
#[test]
fn actuate_keeps_the_chips_wear_by_default_and_says_its_period() {
    let data = std::env::temp_dir().join(format!("dmfb-actuate-default-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    let fire = |extra: &[&str]| {
        let mut args = vec![
            "actuate",
            "--profile",
            "profiles/fabricated-6x6.toml",
            "--electrode",
            "3,4",
            "--times",
            "20",
        ];
        args.extend(extra);
        let out = dmfb_in(&args, &data);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    assert!(fire(&[]).contains("electrode (3,4): 0 -> 20 actuations"));
    let second = fire(&["--period-ms", "1", "--lower", "3,4:150"]);
    assert!(second.contains("electrode (3,4): 20 -> 40 actuations"), "{second}");
    assert!(
        second.contains("every 1 ms") && second.contains("driven at 150 Vpp"),
        "{second}"
    );
    assert!(fire(&["--no-store"]).contains("0 -> 20"), "--no-store starts unworn");
    assert!(fire(&["--no-store"]).contains("back to back"));
    let refused = dmfb_in(
        &[
            "actuate",
            "--profile",
            "profiles/fabricated-6x6.toml",
            "--electrode",
            "0,0",
            "--lower",
            "0,0:150",
        ],
        &data,
    );
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("no rail relay"));
}

/// The droplets `dmfb detect --json` found in `image` on the fabricated chip, as (row, col).
fn detected(image: &str) -> Vec<(u64, u64)> {
    let out = dmfb(&[
        "detect",
        "--profile",
        "profiles/fabricated-6x6.toml",
        "--image",
        image,
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let cell = |d: &serde_json::Value| {
        (
            d["pos"]["row"].as_u64().unwrap_or(99),
            d["pos"]["col"].as_u64().unwrap_or(99),
        )
    };
    v["droplets"].as_array().expect("droplets").iter().map(cell).collect()
}

#[test]
fn detect_reads_jpeg_frames_as_cameras_deliver_them() {
    let frame = temp("frame.jpg");
    let args = ["render", "--profile", "profiles/fabricated-6x6.toml", "--out", &frame];
    let out = dmfb(&[&args[..], &["--droplet", "1,1", "--droplet", "4,3", "--seed", "4"]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bytes = std::fs::read(&frame).expect("frame");
    assert_eq!(&bytes[..3], &[0xFF, 0xD8, 0xFF], "a JPEG file (SOI marker)");
    assert_eq!(detected(&frame), vec![(1, 1), (4, 3)]);
}

#[test]
fn detect_finds_rendered_droplets_and_calibrate_recovers_the_corners() {
    let frame = temp("frame.png");
    let out = dmfb(&[
        "render",
        "--profile",
        "profiles/fabricated-6x6.toml",
        "--droplet",
        "1,1",
        "--droplet",
        "4,3",
        "--out",
        &frame,
        "--seed",
        "4",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(detected(&frame), vec![(1, 1), (4, 3)]);

    let plain = temp("plain.png");
    assert!(
        dmfb(&[
            "render",
            "--profile",
            "profiles/fabricated-6x6.toml",
            "--out",
            &plain,
            "--plain"
        ])
        .status
        .success()
    );
    let updated = temp("calibrated.toml");
    let out = dmfb(&[
        "calibrate",
        "--profile",
        "profiles/fabricated-6x6.toml",
        "--image",
        &plain,
        "--out",
        &updated,
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let p = Profile::load(std::path::Path::new(&updated)).expect("calibrated profile is valid");
    let want = [[170.0, 90.0], [470.0, 90.0], [470.0, 390.0], [170.0, 390.0]];
    for (got, want) in p.camera.expect("camera").corners.iter().zip(want) {
        // The pads stop short of the array's outer edge by half the inter-pad gap (~1.5 px).
        assert!(
            (got[0] - want[0]).abs() <= 4.0 && (got[1] - want[1]).abs() <= 4.0,
            "{got:?} vs {want:?}"
        );
    }
    let out = dmfb(&[
        "detect",
        "--profile",
        "profiles/sim-35x35.toml",
        "--image",
        "no/such.png",
    ]);
    assert_eq!(out.status.code(), Some(2));
}

/// Routes `tasks` seeded tasks with the given sensor kind; returns per-task cycles.
fn route_tasks(closed_loop: bool, tasks: usize) -> Vec<u64> {
    let mut profile = Profile::default_embedded();
    profile.simulator.actuations_per_step = 5; // wear within a short test, so moves fail too
    let router = RouterKind::Adaptive.build(None, 10, 10, true).expect("r");
    let spec = profile.simulator.clone();
    let (mut engine, chip) = if closed_loop {
        let cond = Conditions {
            gain: 1.1,
            gradient: (0.15, -0.1),
            vignette: 0.1,
            glare: Some(((420.0, 200.0), 30.0, 90.0)),
            noise: 5.0,
            seed: 3,
        };
        backend::simulated_camera(profile.clone(), &spec, 9, router, cond).expect("engine")
    } else {
        backend::simulated(profile.clone(), &spec, 9, router).expect("engine")
    };
    let fixed = engine.blocked().to_vec();
    let mut generator = TaskGenerator::new(profile.grid(), fixed, 5);
    let mut out = Vec::new();
    for _ in 0..tasks {
        let task = generator.next_task();
        chip.lock().clear_droplets();
        chip.lock().place(task.start).expect("place");
        engine.set_task_modules(task.modules.clone());
        engine.resync().expect("resync");
        let id = engine.droplets()[0].id;
        engine.route(id, task.dest).expect("route");
        let mut cycles = 0;
        while cycles < 400 {
            let r = engine.step().expect("cycle");
            cycles += 1;
            if r.arrived.contains(&id) {
                break;
            }
        }
        assert_eq!(chip.lock().droplets()[0].pos, task.dest, "the droplet really is there");
        out.push(cycles);
    }
    out
}

#[test]
fn the_simulated_closed_loop_matches_simulator_truth() {
    let truth = route_tasks(false, 25);
    let camera = route_tasks(true, 25);
    assert_eq!(
        truth, camera,
        "same outcomes through the camera as from the simulator's truth"
    );
    assert!(truth.iter().sum::<u64>() > 25 * 5, "the tasks did something");
}

#[test]
fn an_unreadable_camera_pauses_with_a_reason() {
    use dmfb::board::{DropletSensor, SensorError};
    use dmfb::vision::source::ImageFiles;
    let dir = temp("frames");
    std::fs::create_dir_all(&dir).expect("dir");
    std::fs::write(format!("{dir}/a.png"), b"not an image").expect("write");
    let profile = Profile::default_embedded();
    let cam = camera_or_default(&profile);
    let source = ImageFiles::open(std::path::Path::new(&dir)).expect("source");
    let mut sensor = CameraSensor::new(source, cam.corners, (10, 10), None, None).expect("sensor");
    assert!(matches!(sensor.observe(), Err(SensorError::Lost(_))));
}

/// Found feeding `dmfb detect` a black frame: it read as an empty chip, so a camera whose light
/// failed would have reported every droplet lost. A frame too dark or too bright to show a
/// droplet is a sensor error (the engine pauses, board all-off), named for what it is.
#[test]
fn a_dark_or_overexposed_frame_pauses_with_a_reason_not_lost_droplets() {
    use dmfb::board::{DropletSensor, SensorError};
    use dmfb::vision::source::ImageFiles;
    let profile = Profile::default_embedded();
    let cam = camera_or_default(&profile);
    let [w, h] = cam.resolution;
    for (name, level, said) in [("dark", 3u8, "the frame is dark"), ("white", 255, "overexposed")] {
        let dir = temp(&format!("frames-{name}"));
        std::fs::create_dir_all(&dir).expect("dir");
        image::RgbImage::from_pixel(w, h, image::Rgb([level; 3]))
            .save(format!("{dir}/a.png"))
            .expect("save");
        let source = ImageFiles::open(std::path::Path::new(&dir)).expect("source");
        let mut sensor = CameraSensor::new(source, cam.corners, (10, 10), None, None).expect("sensor");
        match sensor.observe() {
            Err(SensorError::Blind(why)) => assert!(why.contains(said), "{name}: {why}"),
            other => panic!("{name}: {other:?}"),
        }
    }
}
