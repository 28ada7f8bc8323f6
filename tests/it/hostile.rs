//! Hostile input (issue 14, section 3): arguments and files that used to hang, crash or run
//! without bound now exit 2 within seconds with a message naming the argument or key.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn temp_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dmfb-hostile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// Runs dmfb with `args` (and `env`), killing it after 10 s; returns (exit code, stderr).
fn run(args: &[&str], env: &[(&str, &str)]) -> (Option<i32>, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(args)
        .envs(env.iter().copied())
        // Commands that keep wear by default keep it here, not in the user's store.
        .env(
            "XDG_DATA_HOME",
            std::env::temp_dir().join(format!("dmfb-hostile-data-{}", std::process::id())),
        )
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run dmfb");
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            let out = child.wait_with_output().expect("output");
            return (status.code(), String::from_utf8_lossy(&out.stderr).into_owned());
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("dmfb {args:?} hung (killed after 10 s)");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Renders the fabricated 6x6 chip's frame to `dir/name` with `dmfb render`; its path.
fn fabricated_frame(dir: &Path, name: &str) -> String {
    let frame = dir.join(name).display().to_string();
    let args = ["render", "--profile", "profiles/fabricated-6x6.toml", "--out", &frame];
    assert_eq!(run(&args, &[]).0, Some(0), "render {frame}");
    frame
}

fn refused(args: &[&str], expect: &str) {
    refused_with(args, &[], expect);
}

fn refused_with(args: &[&str], env: &[(&str, &str)], expect: &str) {
    let (code, stderr) = run(args, env);
    assert_eq!(code, Some(2), "dmfb {args:?}: {stderr}");
    assert!(
        stderr.contains(expect),
        "dmfb {args:?}: expected '{expect}' in:\n{stderr}"
    );
    assert!(!stderr.contains("panicked"), "dmfb {args:?} panicked:\n{stderr}");
}

#[test]
fn counts_without_bound_are_refused() {
    refused(
        &["sim", "--tasks", "18446744073709551615"],
        "--tasks '18446744073709551615' must be between 1 and",
    );
    refused(&["sim", "--tasks", "1000000000000"], "--tasks");
    refused(&["sim", "--tasks", "0"], "--tasks '0' must be between 1");
    // Found trying `dmfb tui --period-ms 99999999`: a 27-hour cycle, the console looking frozen
    // (and 0 ran at 1 ms), where `+`/`-` keep it within 10 ms to 60 s.
    for period in ["0", "9", "60001", "99999999"] {
        refused(&["tui", "--period-ms", period], "is not in 10..=60000");
    }
    refused(&["tui", "--period-ms", "-5"], "invalid value '-5' for '--period-ms");
    refused(&["eval", "--tasks", "1000000000000"], "--tasks");
    refused(
        &["eval", "--routers", "static,static"],
        "--routers names 'static' twice",
    );
    refused(
        &["actuate", "--electrode", "1,1", "--period-ms", "18446744073709551615"],
        "--period-ms",
    );
    refused(&["sim", "--tasks", "-1"], "invalid value '-1' for '--tasks");
}

/// Found trying `dmfb train` as a user: `--lr nan` (or a negative rate) trained for as long as
/// asked and exported a network of NaNs.
#[test]
fn learning_rates_that_are_not_positive_numbers_are_refused_before_training() {
    let out = temp_dir().join("lr.onnx");
    let out = out.to_str().unwrap_or_default();
    for (flag, value) in [
        ("--lr", "nan"),
        ("--lr", "-0.001"),
        ("--imitate-lr", "0"),
        ("--imitate-lr-end", "inf"),
        ("--target-kl", "-1"),
    ] {
        let args = ["train", "--size", "5", "--steps", "2048", flag, value, "--out", out];
        refused(&args, &format!("{flag} '"));
        refused(&args, "must be a number above 0 and at most 1");
    }
    for value in ["nan", "-1", "101"] {
        let args = [
            "train",
            "--size",
            "5",
            "--steps",
            "2048",
            "--imitate-hard-weight",
            value,
            "--out",
            out,
        ];
        refused(&args, "--imitate-hard-weight '");
        refused(&args, "': must be a number from 0 to 100");
    }
    // Found trying it as a user: each of these did nothing, silently, without an imitation phase.
    let imitation_only: [&[&str]; 5] = [
        &["--imitate-lr-end", "1e-5"],
        &["--imitate-hard-weight", "4"],
        &["--imitate-replay", "0.5"],
        &["--imitate-symmetries"],
        &["--teacher-ties", "any"],
    ];
    for flag in imitation_only {
        let args = [&["train", "--size", "5", "--steps", "2048", "--out", out], flag].concat();
        refused(
            &args,
            &format!("--imitate-steps '0': {} acts only while imitating", flag[0]),
        );
    }
    for value in ["nan", "-0.5", "1.5"] {
        let args = ["train", "--size", "5", "--imitate-replay", value, "--out", out];
        refused(&args, "--imitate-replay '");
        refused(&args, "': must be a chance from 0 to 1");
    }
    let args = ["train", "--size", "5", "--hidden", "5000", "--out", out];
    refused(&args, "--hidden '5000': must be at most 4096");
    assert!(!Path::new(out).exists(), "nothing trained, nothing written");
}

/// Found trying `dmfb train --out m.txt` as a user: it trained and wrote the model there, and
/// `--out m.json` would have had its model overwritten by its own sidecar. A single policy's
/// `--out` names an .onnx file, checked before training starts.
#[test]
fn a_model_output_that_is_not_onnx_is_refused_before_training() {
    let dir = temp_dir();
    for name in ["policy.json", "policy.txt", "policy"] {
        let out = dir.join(name);
        let out_arg = out.display().to_string();
        let args = ["train", "--size", "5", "--steps", "1024", "--out", &out_arg];
        refused(&args, &format!("--out '{out_arg}': names the ONNX model"));
        assert!(!out.exists(), "{name}: a refused run wrote its model");
        assert!(
            !dir.join("policy.ckpt.safetensors").exists(),
            "{name}: a refused run wrote a checkpoint"
        );
    }
}

#[test]
fn scoring_refuses_a_team_policy_a_missing_model_and_zero_tasks() {
    let team = "models/marl-10x10-2.agent0.onnx";
    refused(
        &["score", "--model", team],
        "scoring is for single-droplet policies (3 or 4 channels",
    );
    refused(&["score", "--model", "nope.onnx"], "model nope.onnx: no such file");
    // Found trying `dmfb score --model models/rl-10x10.json` (the sidecar) as a user: it said
    // "not a readable ONNX model: Reading proto model". A JSON file is named as one.
    for json in ["models/rl-10x10.json", "models/marl-10x10-2.json"] {
        refused(
            &["score", "--model", json],
            "is JSON (a model's sidecar or a team's manifest?)",
        );
        refused(
            &["sim", "--router", "rl", "--model", json],
            "pass the policy's .onnx file",
        );
    }
    let args = ["score", "--model", "models/rl-10x10.onnx", "--tasks", "0"];
    refused(&args, "--tasks '0': must be between 1 and");
    refused(&["score", "--model", "models/rl-10x10.onnx", "--seed", "-1"], "--seed");
}

#[test]
fn more_buckets_than_tasks_give_one_bucket_per_task_and_say_so() {
    for buckets in ["100", "18446744073709551615"] {
        let out = Command::new(env!("CARGO_BIN_EXE_dmfb"))
            .args(["eval", "--tasks", "3", "--seeds", "1", "--buckets", buckets, "--json"])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("run dmfb");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        assert!(stderr.contains("one bucket per task"), "{stderr}");
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
        assert_eq!(v["buckets"], serde_json::json!([[0, 0], [1, 1], [2, 2]]));
    }
    // Found trying `dmfb eval --tasks 3 --agents 9`: the bucket warning came first, as if the
    // run were going ahead, then the refusal. A refused evaluation says only why.
    let args = ["eval", "--tasks", "3", "--seeds", "1", "--agents", "9"];
    let (code, stderr) = run(&args, &[]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("--agents '9' must be between 1 and 8"), "{stderr}");
    assert!(!stderr.contains("one bucket per task"), "{stderr}");
}

#[test]
fn a_chip_without_a_routing_task_is_refused_not_looped_on() {
    let dir = temp_dir();
    let drive = "[drive]\nvpp = 200.0\nfrequency_hz = 1000.0\ncycle_ms = 1000\nvpp_min = 100.0\nvpp_max = 200.0\n";
    // A 2x2 chip whose free electrodes touch only diagonally, and one with a module over all but one.
    let shapes = [
        ("diagonal", "[grid]\nrows = 2\ncols = 2\nmissing = [[0, 1], [1, 0]]\n"),
        (
            "covered",
            "[grid]\nrows = 3\ncols = 3\n\n[[modules]]\nname = \"m\"\norigin = [0, 0]\nsize = [3, 2]\n\n[[modules]]\nname = \"n\"\norigin = [0, 2]\nsize = [2, 1]\n",
        ),
    ];
    for (name, grid) in shapes {
        let p = dir.join(format!("{name}.toml"));
        std::fs::write(&p, format!("name = \"{name}\"\n{grid}\n{drive}")).expect("write");
        let path = p.display().to_string();
        let (code, stderr) = run(&["profile", "check", &path], &[]);
        assert_eq!(code, Some(0), "{name} is a valid profile: {stderr}");
        refused(
            &["sim", "--profile", &path, "--tasks", "3"],
            "no routing task exists on this chip",
        );
    }
}

#[test]
fn corners_that_are_not_finite_are_refused() {
    for corners in ["nan,nan;1,1;2,2;3,3", "inf,1;1,1;2,2;3,3", "1e308,1;1,1;2,2;3,3"] {
        let args = [
            "calibrate",
            "--profile",
            "profiles/fabricated-6x6.toml",
            "--image",
            "x.png",
        ];
        refused(
            &[&args[..], &["--corners", corners]].concat(),
            "is not a pixel coordinate",
        );
    }
}

#[test]
fn corners_that_are_not_a_clockwise_quadrilateral_are_refused() {
    let dir = temp_dir();
    let frame = fabricated_frame(&dir, "corners-frame.png");
    // A bow-tie (TR and BR swapped), three corners in a line, and the order reversed.
    for corners in [
        "0,0;100,100;100,0;0,100",
        "0,0;50,0;100,0;0,100",
        "0,0;0,100;100,100;100,0",
    ] {
        let args = [
            "calibrate",
            "--profile",
            "profiles/fabricated-6x6.toml",
            "--image",
            &frame,
        ];
        refused(
            &[&args[..], &["--corners", corners]].concat(),
            "do not define a perspective mapping",
        );
    }
}

/// Found trying `dmfb render --out frame.bmp` as a user: it rendered, then failed to save with
/// exit 1. An image output in a format dmfb does not write is bad input, refused before any work.
#[test]
fn an_image_output_that_is_not_png_or_jpeg_is_refused_before_anything_is_written() {
    let dir = temp_dir();
    let frame = fabricated_frame(&dir, "formats-frame.png");
    let bmp = dir.join("frame.bmp");
    let bmp = bmp.display().to_string();
    refused(&["render", "--droplet", "1,1", "--out", &bmp], "--out '");
    refused(&["render", "--out", "no-extension"], "must end in .png, .jpg or .jpeg");
    let calibrate = [
        "calibrate",
        "--profile",
        "profiles/fabricated-6x6.toml",
        "--image",
        &frame,
        "--overlay",
        &bmp,
    ];
    refused(&calibrate, "--overlay '");
    assert!(!dir.join("frame.bmp").exists(), "a refused output was written");
    // Upper-case names are the formats they name.
    let upper = dir.join("FRAME.JPG").display().to_string();
    assert_eq!(run(&["render", "--out", &upper], &[]).0, Some(0));
}

/// Found trying `dmfb actuate --electrode 0,0 --electrode 0,0` as a user: the frame fired and
/// the electrode was listed twice, and `render` counted "2 droplets" where it drew one. A repeated
/// electrode is refused before the chip (or its store) is touched.
#[test]
fn an_electrode_named_twice_is_refused_before_anything_fires() {
    let dir = temp_dir();
    let store = dir.join("twice.sqlite");
    let store_arg = store.display().to_string();
    let actuate = [
        "actuate",
        "--electrode",
        "2,2",
        "--electrode",
        "2,3",
        "--electrode",
        "2,2",
    ];
    let with_store = [&actuate[..], &["--store", &store_arg]].concat();
    refused(&with_store, "--electrode '(2,2)': named twice");
    assert!(!store.exists(), "a refused frame opened the store");
    let out = dir.join("twice.png");
    let out_arg = out.display().to_string();
    let render = ["render", "--droplet", "1,1", "--droplet", "1,1", "--out", &out_arg];
    refused(&render, "--droplet '(1,1)': named twice");
    assert!(!out.exists(), "a refused frame was written");
    // Distinct electrodes, adjacent or not, are still one frame.
    let distinct = ["actuate", "--electrode", "2,2", "--electrode", "2,3", "--times", "2"];
    assert_eq!(run(&distinct, &[]).0, Some(0));
}

#[test]
fn files_that_are_not_what_they_claim_are_clear_errors() {
    refused(&["profile", "check", "/dev/zero"], "larger than 1048576 bytes");
    refused(&["sim", "--router", "rl", "--model", "models"], "is a directory");
    let dir = temp_dir();
    let nested = dir.join("nested.toml");
    std::fs::write(&nested, format!("name = {}", "[".repeat(100_000))).expect("write");
    let path = nested.display().to_string();
    let (code, stderr) = run(&["profile", "check", &path], &[]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.len() < 2000, "the message quotes {} bytes", stderr.len());
}

/// A PNG of only a header claiming `w` × `h` RGB pixels (no pixel data).
fn png_header_only(w: u32, h: u32) -> Vec<u8> {
    fn crc(bytes: &[u8]) -> u32 {
        let mut c = !0u32;
        for &b in bytes {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 == 1 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    }
    let chunk = |kind: &[u8], data: &[u8]| {
        let body = [kind, data].concat();
        [&(data.len() as u32).to_be_bytes()[..], &body, &crc(&body).to_be_bytes()].concat()
    };
    let ihdr = [&w.to_be_bytes()[..], &h.to_be_bytes(), &[8, 2, 0, 0, 0]].concat();
    [&b"\x89PNG\r\n\x1a\n"[..], &chunk(b"IHDR", &ihdr), &chunk(b"IEND", &[])].concat()
}

#[test]
fn images_and_models_without_bound_are_refused_before_they_are_read_whole() {
    refused(
        &["sim", "--router", "rl", "--model", "/dev/zero"],
        "larger than 67108864 bytes",
    );
    let profile = ["--profile", "profiles/sim-10x10.toml"];
    refused(
        &["detect", profile[0], profile[1], "--image", "/dev/zero"],
        "larger than 67108864 bytes",
    );
    let huge = temp_dir().join("huge.png");
    std::fs::write(&huge, png_header_only(9000, 9000)).expect("write");
    let path = huge.display().to_string();
    refused(&["detect", profile[0], profile[1], "--image", &path], "huge.png");
    let (_, stderr) = run(&["detect", profile[0], profile[1], "--image", &path], &[]);
    assert!(stderr.to_lowercase().contains("limit"), "{stderr}");
}

#[test]
fn a_missing_health_model_names_the_health_model_flag() {
    let empty = temp_dir().join("no-models");
    std::fs::create_dir_all(&empty).expect("dir");
    let env = [("DMFB_MODELS", empty.to_str().expect("utf-8"))];
    refused_with(
        &["sim", "--router", "rl-health", "--tasks", "1"],
        &env,
        "--health-model",
    );
    refused_with(&["sim", "--router", "rl", "--tasks", "1"], &env, "pass --model");
}

/// Found feeding `dmfb detect` a black frame: it printed an empty chip and nothing else. A frame
/// too dark or too bright to show a droplet is said to be so (the detection still printed).
#[test]
fn a_dark_or_overexposed_image_is_named_beside_its_detection() {
    let dir = temp_dir();
    for (name, level, said) in [("black", 0u8, "the frame is dark"), ("white", 255, "overexposed")] {
        let path = dir.join(format!("{name}.png"));
        image::RgbImage::from_pixel(640, 480, image::Rgb([level; 3]))
            .save(&path)
            .expect("save");
        let (code, stderr) = run(&["detect", "--image", &path.display().to_string()], &[]);
        assert_eq!(code, Some(0), "{stderr}");
        assert!(stderr.contains("warning") && stderr.contains(said), "{name}: {stderr}");
    }
    let frame = fabricated_frame(&dir, "exposed-ok.png");
    let args = ["detect", "--profile", "profiles/fabricated-6x6.toml", "--image", &frame];
    let (code, stderr) = run(&args, &[]);
    assert_eq!(
        (code, stderr.as_str()),
        (Some(0), ""),
        "a rendered chip is well exposed"
    );
}

#[test]
fn a_reference_of_another_size_than_the_frame_is_refused() {
    let dir = temp_dir();
    let f = fabricated_frame(&dir, "frame.png");
    let small = dir.join("small.png");
    image::RgbImage::new(10, 10).save(&small).expect("save");
    let s = small.display().to_string();
    let args = [
        "detect",
        "--profile",
        "profiles/fabricated-6x6.toml",
        "--image",
        &f,
        "--reference",
        &s,
    ];
    refused(&args, "the reference is 10x10, the frame is 640x480");
    assert!(Path::new(&s).exists());
}

#[test]
fn a_model_tract_panics_on_is_refused_with_a_message() {
    // Found by the model fuzz target: one changed byte in tests/fixtures' 8x8 policy makes
    // tract's shape inference overflow a multiplication: a panic in a debug build (caught and
    // reported), a wrapped value and a failed evaluation in a release build (reported too).
    let model = "fuzz/corpus/model/tract-shape-overflow.onnx";
    let sim = ["sim", "--router", "rl", "--model", model, "--tasks", "1"];
    let why = if cfg!(debug_assertions) {
        "tract could not analyse it"
    } else {
        "cannot run the model"
    };
    refused(&sim, why);
    refused(&sim, "tract-shape-overflow.onnx");
    // Also found by it: a convolution's `pads` renamed, so two shapes no longer broadcast; tract's
    // optimiser spent a second on it before failing. The model is run as written first.
    let slow = [
        "sim",
        "--router",
        "rl",
        "--model",
        "fuzz/corpus/model/tract-slow-optimiser.onnx",
    ];
    refused(&slow, "cannot run the model");
}

#[test]
fn a_model_whose_logits_are_not_finite_is_refused() {
    // tests/models/nan-logits.onnx (scripts/make_nan_model.py): the routers' input and outputs,
    // NaN weights. tract runs it; the router refuses it before anything moves.
    let model = "tests/models/nan-logits.onnx";
    let sim = [
        "sim",
        "--profile",
        "profiles/sim-5x5.toml",
        "--router",
        "rl",
        "--model",
        model,
        "--tasks",
        "3",
    ];
    refused(&sim, "its action logits are not finite");
    let assay = [
        "assay",
        "run",
        "protocols/nuip.toml",
        "--profile",
        "profiles/fabricated-6x6.toml",
        "--router",
        "rl-health",
        "--health-model",
        model,
    ];
    refused(&assay, "nan-logits.onnx");
}

#[test]
fn a_closed_stdout_ends_the_command_quietly() {
    // Found trying `dmfb detect --json | head` as a user: the standard library's print panicked
    // ("failed printing to stdout: Broken pipe", a backtrace, exit 101).
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(["profile", "check", "profiles/sim-10x10.toml"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::null())
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .expect("run dmfb");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(141), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
