//! Detection accuracy on synthetic frames with perspective, corner error, noise, uneven light,
//! glare and dyed and clear droplets, against a reference frame taken under other light, and
//! in single-frame mode.

use dmfb::board::Camera;
use dmfb::chip::{Coord, rules};
use dmfb::profile::Profile;
use dmfb::vision::camera_or_default;
use dmfb::vision::detect::Detector;
use dmfb::vision::register::Registration;
use dmfb::vision::synth::{Conditions, DropletLook, render};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::path::Path;

fn profile(name: &str) -> Profile {
    Profile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles").join(name)).expect("profile")
}

struct Tally {
    cells: usize,
    wrong: usize,
    frames: usize,
    /// Droplets reported where none was rendered.
    false_droplets: usize,
    /// Per profile: droplets rendered, droplets missed.
    droplets: std::collections::BTreeMap<String, (usize, usize)>,
}

impl Tally {
    fn report(&self, mode: &str) -> f64 {
        let acc = 1.0 - self.wrong as f64 / self.cells as f64;
        eprintln!(
            "{mode}: {} frames, {} cells, {} wrong ({:.3}% right)",
            self.frames,
            self.cells,
            self.wrong,
            acc * 100.0
        );
        for (name, (n, missed)) in &self.droplets {
            eprintln!("  {name}: {missed} of {n} droplets missed");
        }
        acc
    }
}

fn run(frames: usize, with_reference: bool, seed: u64) -> Tally {
    let profiles = [
        profile("sim-10x10.toml"),
        profile("fabricated-6x6.toml"),
        profile("sim-20x20.toml"),
    ];
    run_on(&profiles, frames, with_reference, seed)
}

fn run_on(profiles: &[Profile], frames: usize, with_reference: bool, seed: u64) -> Tally {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut t = Tally {
        cells: 0,
        wrong: 0,
        frames: 0,
        false_droplets: 0,
        droplets: Default::default(),
    };
    for f in 0..frames {
        let p = &profiles[f % profiles.len()];
        let cam = camera_or_default(p);
        let (rows, cols) = (p.grid.rows, p.grid.cols);
        let reg = Registration::from_corners(cam.corners, rows, cols).expect("registration");
        // The true corners are a little off the calibrated ones (the camera was bumped).
        let jitter = cam
            .corners
            .map(|c| [c[0] + rng.random_range(-2.0..2.0), c[1] + rng.random_range(-2.0..2.0)]);
        let truth_reg = Registration::from_corners(jitter, rows, cols).expect("registration");
        let mut droplets: Vec<(Coord, DropletLook)> = Vec::new();
        for _ in 0..rng.random_range(0..=6) {
            let c = Coord::new(rng.random_range(0..rows), rng.random_range(0..cols));
            if rules::clear_of(c, droplets.iter().map(|d| d.0)) {
                droplets.push((
                    c,
                    if rng.random_bool(0.5) {
                        DropletLook::Dyed
                    } else {
                        DropletLook::Clear
                    },
                ));
            }
        }
        let [w, h] = cam.resolution;
        let mut cond = Conditions::random(&mut rng, w, h);
        let reference = Conditions::random(&mut rng, w, h);
        if with_reference {
            // Glare comes from the bench lamp: where the reference has it, live frames have it
            // too (brighter or dimmer); ambient light, gradient, vignette and noise all change.
            cond.glare = reference.glare.map(|(c, r, i)| (c, r, i * rng.random_range(0.7..1.3)));
        }
        let live = render(&truth_reg, cam.resolution, &droplets, &cond);
        let detector = if with_reference {
            let empty = render(&truth_reg, cam.resolution, &[], &reference);
            Detector::with_reference(reg, &empty)
        } else {
            Detector::single_frame(reg)
        };
        let d = detector.detect(&live);
        for r in 0..rows {
            for c in 0..cols {
                let truth = droplets.iter().any(|x| x.0 == Coord::new(r, c));
                t.cells += 1;
                if d.occupied[r * cols + c] != truth {
                    t.wrong += 1;
                }
            }
        }
        let found: Vec<Coord> = d.droplets.iter().map(|x| x.pos).collect();
        t.false_droplets += found.iter().filter(|f| !droplets.iter().any(|x| x.0 == **f)).count();
        let e = t.droplets.entry(p.name.clone()).or_default();
        e.0 += droplets.len();
        e.1 += droplets.iter().filter(|x| !found.contains(&x.0)).count();
        t.frames += 1;
    }
    t
}

#[test]
fn detection_against_a_reference_is_at_least_99_percent_right() {
    let t = run(210, true, 11);
    let acc = t.report("reference mode");
    assert!(t.frames >= 200);
    assert!(acc >= 0.99, "accuracy {acc}");
    // At 6x6 and 10x10 on 640x480 (30+ px per electrode) every droplet must be found.
    for chip in ["fabricated-6x6", "sim-10x10"] {
        let (n, missed) = t.droplets[chip];
        assert!(missed * 100 <= n, "{chip}: {missed} of {n} droplets missed");
    }
}

#[test]
fn single_frame_detection_is_at_least_99_percent_right() {
    let t = run(210, false, 12);
    let acc = t.report("single-frame mode");
    assert!(acc >= 0.99, "accuracy {acc}");
}

#[test]
fn a_35x35_array_in_a_640x480_frame_is_read_at_half_density_and_still_right() {
    // 10 px per electrode: every second rectified pixel of the ring (sample_step 2), the patch
    // as a checkerboard. Corners ±2 px off are a fifth of an electrode here.
    let t = run_on(&[profile("sim-35x35.toml")], 60, true, 13);
    let acc = t.report("35x35 reference mode");
    let (n, missed) = t.droplets["sim-35x35"];
    assert!(acc >= 0.999, "accuracy {acc}");
    assert_eq!(t.false_droplets, 0, "false droplets");
    assert!(missed * 100 <= 4 * n, "{missed} of {n} droplets missed");
}

/// The camera sensor over rendered frames of a simulated chip with one droplet at (4,4).
fn camera_on_one_droplet() -> dmfb::vision::sensor::CameraSensor<dmfb::vision::source::SimFrames> {
    use dmfb::board::SimChip;
    use dmfb::sim::Simulator;
    let p = Profile::default_embedded();
    let chip = SimChip::new(Simulator::new(&p, 5));
    chip.lock().place(Coord::new(4, 4)).expect("place");
    let cam = camera_or_default(&p);
    let reg = Registration::from_corners(cam.corners, 10, 10).expect("corners");
    let frames = dmfb::vision::source::SimFrames::new(chip, reg, cam.resolution, Conditions::default());
    let reference = frames.reference();
    dmfb::vision::sensor::CameraSensor::new(frames, cam.corners, (10, 10), Some(reference), None).expect("sensor")
}

#[test]
fn nudged_corners_move_what_the_camera_sees_and_a_bow_tie_is_refused() {
    use dmfb::board::{DropletSensor, SensorError};
    let mut sensor = camera_on_one_droplet();
    assert_eq!(sensor.observe().expect("observe"), vec![Coord::new(4, 4)]);
    // The array's columns are 35 px apart: the grid moved one column right sees the droplet one
    // column further left.
    for corner in 0..4 {
        sensor.nudge_corner(corner, 35.0, 0.0).expect("nudge");
    }
    assert_eq!(sensor.observe().expect("observe"), vec![Coord::new(4, 3)]);
    for corner in 0..4 {
        sensor.nudge_corner(corner, -35.0, 0.0).expect("nudge back");
    }
    let before = sensor.view(None).corners;
    let e = sensor.nudge_corner(0, 600.0, 0.0).expect_err("top-left past top-right");
    assert!(matches!(e, SensorError::Corners(_)), "{e}");
    assert!(sensor.nudge_corner(4, 1.0, 0.0).is_err(), "there is no fifth corner");
    assert!(sensor.nudge_corner(1, f64::NAN, 0.0).is_err(), "a NaN move");
    assert_eq!(sensor.view(None).corners, before, "refusals keep the corners");
    assert_eq!(sensor.observe().expect("observe"), vec![Coord::new(4, 4)]);
}

#[test]
fn the_camera_view_is_the_frame_fitted_into_the_box_with_the_grid_drawn() {
    use dmfb::board::DropletSensor;
    let mut sensor = camera_on_one_droplet();
    assert!(sensor.view(Some((80, 60))).thumbnail.is_none(), "no frame yet");
    sensor.observe().expect("observe");
    let view = sensor.view(Some((100, 60)));
    assert_eq!(view.resolution, [640, 480]);
    let t = view.thumbnail.expect("a thumbnail");
    assert_eq!(
        (t.width, t.height),
        (80, 60),
        "640x480 fitted into 100x60 keeps its aspect"
    );
    // The top edge of the grid runs from (150,60) to (500,75) in the frame: an eighth of that
    // in the thumbnail, drawn magenta; the frame's corner is not on the grid.
    let (x, y) = ((150.0 + 500.0) / 16.0, (60.0 + 75.0) / 16.0);
    let near = (-1..=1).any(|d: i32| t.pixel(x as u32, (y as i32 + d) as u32) == [255, 0, 255]);
    assert!(near, "grid line at ({x}, {y})");
    assert_ne!(t.pixel(1, 1), [255, 0, 255]);
    let sim = dmfb::board::SimChip::new(dmfb::sim::Simulator::new(&Profile::default_embedded(), 1));
    let mut plain: Box<dyn DropletSensor> = Box::new(sim);
    assert!(plain.camera().is_none(), "the simulator has no camera");
}
