//! Detection on frames in the look of a photographed PCB electrode board (gold interdigitated
//! electrodes, fiducials, clear droplets that mostly shift the colour, footprints of 1×1 to 3×4
//! electrodes, JPEG quality 70–95, the true corners up to 3 px off the calibrated ones) and in
//! the dark-droplet look, each board's threshold learnt once by the calibration from one frame;
//! and corner finding on those boards.

use dmfb::chip::Coord;
use dmfb::vision::calibrate::learn_threshold;
use dmfb::vision::corners::find_array;
use dmfb::vision::detect::Detector;
use dmfb::vision::register::Registration;
use dmfb::vision::synth::{BoardLook, Conditions, DropletLook, Scene, SceneDroplet, jpeg_round_trip, render_scene};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// A board under the camera: its array, the calibrated corners and its frames' size.
struct Bench {
    rows: usize,
    cols: usize,
    corners: [[f64; 2]; 4],
    resolution: [u32; 2],
}

/// The benches frames are drawn from: the 9×10 board at ≈ 30 px per electrode on
/// 1024×768, and a 10×10 chip at ≈ 35 px on 640×480, both seen a little off-axis.
fn benches() -> [Bench; 2] {
    [
        Bench {
            rows: 9,
            cols: 10,
            corners: [[362.0, 250.0], [664.0, 256.0], [668.0, 526.0], [356.0, 520.0]],
            resolution: [1024, 768],
        },
        Bench {
            rows: 10,
            cols: 10,
            corners: [[150.0, 60.0], [500.0, 75.0], [520.0, 430.0], [130.0, 415.0]],
            resolution: [640, 480],
        },
    ]
}

/// What the frames of one look showed and what detection made of them.
#[derive(Debug, Default)]
struct Tally {
    frames: usize,
    empty_frames: usize,
    droplets: usize,
    /// Droplets found with the right centre electrode.
    centred: usize,
    /// Droplets found on another electrode of their footprint.
    off_centre: usize,
    /// Detected droplets on no droplet's footprint.
    false_droplets: usize,
    /// False droplets on frames with no droplet.
    false_on_empty: usize,
    /// Per footprint size (rows, cols): droplets and those centred.
    by_size: std::collections::BTreeMap<(usize, usize), (usize, usize)>,
}

impl Tally {
    fn print(&self, name: &str) {
        eprintln!(
            "{name}: {} frames ({} empty), {} droplets, {} centred ({:.2}%), {} on another electrode of their footprint, {} false droplets ({} on empty frames)",
            self.frames,
            self.empty_frames,
            self.droplets,
            self.centred,
            100.0 * self.centred as f64 / self.droplets.max(1) as f64,
            self.off_centre,
            self.false_droplets,
            self.false_on_empty
        );
        for ((r, c), (n, ok)) in &self.by_size {
            eprintln!("  {r}x{c}: {ok} of {n} centred");
        }
    }
}

/// Up to three droplets of 1×1 to 3×4 electrodes, a clear electrode between any two.
fn scatter(rng: &mut impl Rng, rows: usize, cols: usize, look: DropletLook) -> Vec<SceneDroplet> {
    let mut out: Vec<SceneDroplet> = Vec::new();
    for _ in 0..rng.random_range(0..=3) {
        let size = [rng.random_range(1..=3), rng.random_range(1..=4)];
        let at = Coord::new(
            rng.random_range(0..=rows - size[0]),
            rng.random_range(0..=cols - size[1]),
        );
        let apart = |o: &SceneDroplet| {
            at.row > o.at.row + o.size[0]
                || o.at.row > at.row + size[0]
                || at.col > o.at.col + o.size[1]
                || o.at.col > at.col + size[1]
        };
        if out.iter().all(apart) {
            out.push(SceneDroplet { at, size, look });
        }
    }
    out
}

fn jittered(corners: [[f64; 2]; 4], rng: &mut impl Rng, px: f64) -> [[f64; 2]; 4] {
    corners.map(|c| [c[0] + rng.random_range(-px..px), c[1] + rng.random_range(-px..px)])
}

/// A frame of `scene` under `cond` as the camera's JPEG encoder at `quality` delivers it.
fn shot(reg: &Registration, b: &Bench, scene: &Scene, cond: &Conditions, quality: u8) -> image::RgbImage {
    let frame = render_scene(reg, b.resolution, scene, cond);
    jpeg_round_trip(&frame, quality).expect("JPEG")
}

/// The camera's JPEG quality for one bench session (its reference and live frames): 70–95.
fn quality(rng: &mut impl Rng) -> u8 {
    rng.random_range(70..=95)
}

/// Live and reference conditions of one bench: the lamp, lens and board stay, so the live
/// frame has the reference's vignette and glare spot; the operator set the exposure so that the
/// brightest pads do not clip (the glare still may), the camera's auto exposure drifts by ±10%
/// (the glare with it), the light's gradient by up to ±5%, and the sensor noise is fresh.
fn lighting(rng: &mut impl Rng, b: &Bench) -> (Conditions, Conditions) {
    let [w, h] = b.resolution;
    let mut reference = Conditions::random(rng, w, h);
    let peak = 1.0 + reference.gradient.0.abs() + reference.gradient.1.abs();
    reference.gain = reference.gain.min(0.95 / peak);
    let exposure = rng.random_range(0.9..1.1);
    let live = Conditions {
        gain: reference.gain * exposure,
        gradient: (
            reference.gradient.0 + rng.random_range(-0.05..0.05),
            reference.gradient.1 + rng.random_range(-0.05..0.05),
        ),
        glare: reference.glare.map(|(c, r, i)| (c, r, i * exposure)),
        noise: rng.random_range(2.0..8.0),
        seed: rng.random(),
        ..reference
    };
    (live, reference)
}

/// The threshold a calibration learns for `board` on bench `b`: one frame with a unit droplet
/// at a known electrode against a frame of the empty chip.
fn calibrate(b: &Bench, board: BoardLook, look: DropletLook, rng: &mut impl Rng) -> f32 {
    let reg = Registration::from_corners(b.corners, b.rows, b.cols).expect("registration");
    let at = Coord::new(b.rows / 2, b.cols / 2);
    let (live, reference) = lighting(rng, b);
    let q = quality(rng);
    let empty = shot(&reg, b, &Scene::empty(board), &reference, q);
    let droplet = Scene {
        board,
        droplets: vec![SceneDroplet::unit(at, look)],
    };
    let with = shot(&reg, b, &droplet, &live, q);
    let learnt = learn_threshold(reg, &empty, &with, at).expect("the calibration droplet stands out");
    eprintln!("{board:?}/{look:?} {}x{}: {learnt:?}", b.rows, b.cols);
    learnt.threshold
}

fn run(board: BoardLook, look: DropletLook, frames: usize, seed: u64) -> Tally {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let benches = benches();
    let thresholds: Vec<f32> = benches.iter().map(|b| calibrate(b, board, look, &mut rng)).collect();
    let mut t = Tally::default();
    for f in 0..frames {
        let (b, threshold) = (&benches[f % benches.len()], thresholds[f % benches.len()]);
        let calibrated = Registration::from_corners(b.corners, b.rows, b.cols).expect("registration");
        let truth = Registration::from_corners(jittered(b.corners, &mut rng, 3.0), b.rows, b.cols).expect("truth");
        let scene = Scene {
            board,
            droplets: scatter(&mut rng, b.rows, b.cols, look),
        };
        let (live, reference) = lighting(&mut rng, b);
        let q = quality(&mut rng);
        let empty = shot(&truth, b, &Scene::empty(board), &reference, q);
        let frame = shot(&truth, b, &scene, &live, q);
        let found = Detector::with_reference(calibrated, &empty)
            .with_threshold(threshold)
            .detect(&frame);
        tally(&mut t, &scene, &found.droplets);
    }
    t
}

fn tally(t: &mut Tally, scene: &Scene, found: &[dmfb::vision::detect::DetectedDroplet]) {
    t.frames += 1;
    t.empty_frames += usize::from(scene.droplets.is_empty());
    let covers = |d: &SceneDroplet, c: Coord| {
        (d.at.row..d.at.row + d.size[0]).contains(&c.row) && (d.at.col..d.at.col + d.size[1]).contains(&c.col)
    };
    for d in &scene.droplets {
        t.droplets += 1;
        let e = t.by_size.entry((d.size[0], d.size[1])).or_default();
        e.0 += 1;
        if found.iter().any(|x| x.pos == d.centre()) {
            t.centred += 1;
            e.1 += 1;
        } else if found.iter().any(|x| covers(d, x.pos)) {
            t.off_centre += 1;
        }
    }
    let stray = found
        .iter()
        .filter(|x| !scene.droplets.iter().any(|d| covers(d, x.pos)))
        .count();
    t.false_droplets += stray;
    if scene.droplets.is_empty() {
        t.false_on_empty += stray;
    }
}

#[test]
fn clear_droplets_on_a_gold_board_are_found_with_their_centre_electrode() {
    meets_the_goal(
        &run(BoardLook::Gold, DropletLook::Tinted, 200, 21),
        "gold board, clear droplets",
    );
}

/// The goal on 200 frames or more: 99% of droplets found on their centre electrode, no
/// false droplet on an empty frame.
fn meets_the_goal(t: &Tally, name: &str) {
    t.print(name);
    assert!(t.frames >= 200 && t.empty_frames > 0);
    assert!(t.centred * 100 >= t.droplets * 99, "{t:?}");
    assert_eq!(t.false_on_empty, 0, "{t:?}");
}

#[test]
fn dyed_droplets_on_the_green_chip_are_found_with_their_centre_electrode() {
    meets_the_goal(
        &run(BoardLook::Green, DropletLook::Dyed, 200, 22),
        "green chip, dyed droplets",
    );
}

#[test]
fn corners_are_found_within_3_px_on_both_boards() {
    let mut rng = Pcg64Mcg::seed_from_u64(23);
    let (mut within, mut n, mut worst) = (0, 0, 0f64);
    for f in 0..200 {
        let b = &benches()[f % 2];
        let board = if f % 4 < 2 { BoardLook::Gold } else { BoardLook::Green };
        let truth = jittered(b.corners, &mut rng, 3.0);
        let reg = Registration::from_corners(truth, b.rows, b.cols).expect("truth");
        let (_, reference) = lighting(&mut rng, b);
        let empty = shot(&reg, b, &Scene::empty(board), &reference, quality(&mut rng));
        n += 1;
        let found = match find_array(&empty, b.rows, b.cols) {
            Ok(found) => found.corners,
            Err(e) => {
                eprintln!("frame {f} ({board:?}): {e}");
                continue;
            }
        };
        let off = found
            .iter()
            .zip(truth)
            .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
            .fold(0.0, f64::max);
        worst = worst.max(off);
        within += usize::from(off <= 3.0);
    }
    eprintln!("corners: {within} of {n} frames with every corner within 3 px (worst {worst:.2} px)");
    assert!(within * 100 >= n * 99, "{within} of {n}, worst {worst:.1} px");
}

#[test]
fn a_frame_without_the_array_is_refused() {
    let mut rng = Pcg64Mcg::seed_from_u64(24);
    let noise = image::RgbImage::from_fn(640, 480, |_, _| {
        let v = rng.random_range(120..136);
        image::Rgb([v, v, v])
    });
    let ramp = image::RgbImage::from_fn(640, 480, |x, y| image::Rgb([(x / 3) as u8, (y / 2) as u8, 90]));
    // The board with its fiducials and the lamp's glare, but the array out of view.
    let b = &benches()[1];
    let away = Registration::from_corners(b.corners.map(|c| [c[0] + 2000.0, c[1]]), b.rows, b.cols).expect("reg");
    let cond = Conditions {
        glare: Some(((320.0, 240.0), 40.0, 120.0)),
        noise: 4.0,
        ..Conditions::default()
    };
    let bare = render_scene(&away, b.resolution, &Scene::empty(BoardLook::Gold), &cond);
    let flat = image::RgbImage::from_pixel(640, 480, image::Rgb([128, 128, 128]));
    for (name, frame) in [("noise", noise), ("ramp", ramp), ("bare board", bare), ("flat", flat)] {
        match find_array(&frame, b.rows, b.cols) {
            Err(dmfb::vision::VisionError::NoArray(why)) => eprintln!("{name}: refused: {why}"),
            other => panic!("{name}: {other:?}"),
        }
    }
}

fn dmfb(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run dmfb")
}

#[test]
fn calibrate_learns_a_gold_boards_threshold_that_detect_then_uses() {
    let dir = std::env::temp_dir().join(format!("dmfb-real-look-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = |name: &str| dir.join(name).display().to_string();
    let (empty, one, two, cal) = (path("empty.jpg"), path("one.jpg"), path("two.jpg"), path("cal.toml"));
    let p = "profiles/sim-10x10.toml";
    let render = |out: &str, seed: &str, droplets: &[&str]| {
        let mut args = vec![
            "render",
            "--profile",
            p,
            "--board",
            "gold",
            "--look",
            "tinted",
            "--plain",
        ];
        args.extend(["--out", out, "--seed", seed]);
        for d in droplets {
            args.extend(["--droplet", d]);
        }
        let out = dmfb(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    };
    render(&empty, "5", &[]);
    render(&one, "6", &["4,5"]);
    render(&two, "7", &["2,2", "7,7"]);
    let calibrate = |droplet: &str, more: &[&str]| {
        let args = [
            "calibrate",
            "--profile",
            p,
            "--image",
            &empty,
            "--droplet",
            droplet,
            "--at",
            "4,5",
        ];
        dmfb(&[&args[..], more].concat())
    };
    let out = calibrate(&one, &["--out", &cal]);
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{said}");
    assert!(
        said.contains("array found") && said.contains("px RMS") && said.contains("threshold"),
        "{said}"
    );
    let profile = dmfb::profile::Profile::load(std::path::Path::new(&cal)).expect("calibrated profile loads");
    let t = profile
        .camera
        .as_ref()
        .and_then(|c| c.threshold)
        .expect("threshold written");
    assert!(
        t < 1.0,
        "a clear droplet on gold needs a threshold under the dyed default: {t}"
    );
    // What it says it wrote is what it wrote (it printed the unrounded f32 corners before).
    let corners = profile.camera.as_ref().map(|c| c.corners).expect("corners written");
    let shown: Vec<String> = corners.iter().map(|c| format!("[{:.1}, {:.1}]", c[0], c[1])).collect();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.starts_with(&format!("corners [{}] written to", shown.join(", "))),
        "{stdout}"
    );
    let out = dmfb(&[
        "detect",
        "--profile",
        &cal,
        "--image",
        &two,
        "--reference",
        &empty,
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let at: Vec<(u64, u64)> = json["droplets"]
        .as_array()
        .expect("droplets")
        .iter()
        .map(|d| {
            (
                d["pos"]["row"].as_u64().expect("row"),
                d["pos"]["col"].as_u64().expect("col"),
            )
        })
        .collect();
    assert_eq!(at, vec![(2, 2), (7, 7)]);
    // Against the dyed default (1.0) they scored at the edge; against the board's own, well clear.
    for d in json["droplets"].as_array().expect("droplets") {
        assert!(d["confidence"].as_f64().expect("confidence") >= 0.5, "{d}");
    }
    assert_eq!(json["threshold_from"], "calibrated", "{json}");
    // The threshold was learnt against a reference, so single-frame detection does not use it
    // (issue 46 §1: it reported four false droplets with it), and says which it used.
    let out = dmfb(&["detect", "--profile", &cal, "--image", &two, "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(json["threshold_from"], "default", "{json}");
    assert_eq!(json["threshold"], 1.0, "{json}");
    // A "droplet" frame without the droplet is refused.
    let out = calibrate(&empty, &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not twice as high"));
}

/// Cells the profile marks missing are never scored or reported: an imported board's heater
/// serpentine between the electrodes (here a dark stripe across cell (5,5)) read as a droplet
/// before (issue 46 §1).
#[test]
fn missing_electrodes_are_never_scored_or_reported() {
    let b = &benches()[0];
    let reg = Registration::from_corners(b.corners, b.rows, b.cols).expect("registration");
    let cond = Conditions {
        noise: 3.0,
        ..Conditions::default()
    };
    let mut frame = render_scene(&reg, b.resolution, &Scene::empty(BoardLook::Gold), &cond);
    // A stripe pattern over every pixel of cell (5,5), found through the registration.
    let cell = dmfb::vision::register::CELL_PX as f32;
    for y in 0..b.resolution[1] {
        for x in 0..b.resolution[0] {
            let (u, v) = reg.image_to_chip(x as f32, y as f32);
            if (u / cell).floor() == 5.0 && (v / cell).floor() == 5.0 && (y / 3) % 2 == 0 {
                frame.put_pixel(x, y, image::Rgb([60, 40, 20]));
            }
        }
    }
    let plain = Detector::single_frame(reg).detect(&frame);
    let i = 5 * b.cols + 5;
    assert!(
        plain.occupied[i] || plain.ambiguous.contains(&Coord::new(5, 5)),
        "the stripe reads as something unmasked"
    );
    let mut missing = vec![false; b.rows * b.cols];
    missing[i] = true;
    let masked = Detector::single_frame(reg).with_missing(&missing).detect(&frame);
    assert!(!masked.occupied[i] && masked.score[i] == 0.0);
    assert!(
        masked.droplets.is_empty() && masked.ambiguous.is_empty(),
        "{:?} {:?}",
        masked.droplets,
        masked.ambiguous
    );
}
