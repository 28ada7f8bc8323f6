//! Headless bench commands: `dmfb actuate` (repeated actuation for degradation studies),
//! `dmfb detect` (droplet detection on one image), `dmfb render` (a synthetic camera frame)
//! and `dmfb calibrate` (find or set the array's corners in a frame and write them back).

use crate::board::SimChip;
use crate::chip::{Coord, Frame};
use crate::engine::Engine;
use crate::profile::Profile;
use crate::route::make_router;
use crate::sim::Simulator;
use crate::vision::camera_or_default;
use crate::vision::detect::{Detection, Detector};
use crate::vision::register::Registration;
use crate::vision::source::load_image;
use crate::vision::synth::{Conditions, DropletLook, render};
use image::RgbImage;
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, Instant};

/// Parses `R,C`.
pub fn parse_coord(s: &str) -> Result<Coord, String> {
    let (r, c) = s.split_once(',').ok_or_else(|| format!("'{s}' is not ROW,COL"))?;
    let r = r
        .trim()
        .parse()
        .map_err(|_| format!("'{s}': row '{r}' is not a number"))?;
    let c = c
        .trim()
        .parse()
        .map_err(|_| format!("'{s}': column '{c}' is not a number"))?;
    Ok(Coord::new(r, c))
}

/// Parses a list of `R,C` arguments.
pub fn parse_coords(list: &[String]) -> Result<Vec<Coord>, String> {
    list.iter().map(|s| parse_coord(s)).collect()
}

/// What `dmfb actuate` did.
#[derive(Debug, Clone, Serialize)]
pub struct ActuateReport {
    /// The electrodes of the frame.
    pub electrodes: Vec<Coord>,
    /// Times the frame was fired.
    pub times: u32,
    /// Actuation count of each electrode before.
    pub before: Vec<u64>,
    /// And after.
    pub after: Vec<u64>,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Fires `electrodes` `times` times through the engine (interlock included) on the simulator,
/// one cycle every `period`.
pub fn actuate(profile: &Profile, electrodes: &[Coord], times: u32, period: Duration) -> Result<ActuateReport, String> {
    let grid = profile.grid();
    for c in electrodes {
        if !grid.is_electrode(*c) {
            return Err(format!("--electrode {c} is not an electrode of {}", profile.name));
        }
    }
    let chip = SimChip::new(Simulator::new(profile, profile.simulator.seed));
    let router = make_router("static").map_err(|e| e.to_string())?;
    let mut engine = Engine::new(profile.clone(), Box::new(chip.clone()), Box::new(chip.clone()), router)
        .map_err(|e| e.to_string())?;
    let count = |chip: &SimChip| -> Vec<u64> {
        electrodes
            .iter()
            .map(|c| chip.lock().counts()[grid.index(*c)])
            .collect()
    };
    let before = count(&chip);
    let frame = Frame::of(electrodes.iter().copied());
    let start = Instant::now();
    for k in 0..times {
        let next = start + period * k;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let r = engine.actuate(frame.clone()).map_err(|e| e.to_string())?;
        if let Some(refusal) = r.refused {
            return Err(format!("interlock refused the frame: {refusal}"));
        }
    }
    engine.all_off().map_err(|e| e.to_string())?;
    Ok(ActuateReport {
        electrodes: electrodes.to_vec(),
        times,
        before,
        after: count(&chip),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The detector for `profile`'s camera, against `reference` when given.
pub fn detector(profile: &Profile, reference: Option<&RgbImage>) -> Result<Detector, String> {
    let cam = camera_or_default(profile);
    let reg =
        Registration::from_corners(cam.corners, profile.grid.rows, profile.grid.cols).map_err(|e| e.to_string())?;
    Ok(match reference {
        Some(r) => Detector::with_reference(reg, r),
        None => Detector::single_frame(reg),
    })
}

/// Runs detection on an image file.
pub fn detect(profile: &Profile, image: &Path, reference: Option<&Path>) -> Result<Detection, String> {
    let frame = load_image(image).map_err(|e| e.to_string())?;
    let reference = reference.map(load_image).transpose().map_err(|e| e.to_string())?;
    let cam = camera_or_default(profile);
    if frame.dimensions() != (cam.resolution[0], cam.resolution[1]) {
        return Err(format!(
            "{}: image is {}x{}, the profile's camera is {}x{} (camera.resolution)",
            image.display(),
            frame.width(),
            frame.height(),
            cam.resolution[0],
            cam.resolution[1]
        ));
    }
    Ok(detector(profile, reference.as_ref())?.detect(&frame))
}

/// A text picture of a detection: `#` occupied, `?` ambiguous, `.` empty.
pub fn picture(d: &Detection) -> String {
    let mut s = String::new();
    for r in 0..d.rows {
        for c in 0..d.cols {
            let i = r * d.cols + c;
            let ch = if d.ambiguous.contains(&Coord::new(r, c)) {
                '?'
            } else if d.occupied[i] {
                '#'
            } else {
                '.'
            };
            s.push(ch);
            s.push(' ');
        }
        s.push('\n');
    }
    s
}

/// Renders a synthetic frame of `profile`'s chip with droplets (dyed first, then alternating).
pub fn render_frame(profile: &Profile, droplets: &[Coord], seed: u64, plain: bool) -> Result<RgbImage, String> {
    let cam = camera_or_default(profile);
    let reg =
        Registration::from_corners(cam.corners, profile.grid.rows, profile.grid.cols).map_err(|e| e.to_string())?;
    let looks: Vec<(Coord, DropletLook)> = droplets
        .iter()
        .enumerate()
        .map(|(k, c)| {
            (
                *c,
                if k % 2 == 0 {
                    DropletLook::Dyed
                } else {
                    DropletLook::Clear
                },
            )
        })
        .collect();
    let cond = if plain {
        Conditions {
            noise: 3.0,
            seed,
            ..Conditions::default()
        }
    } else {
        use rand::SeedableRng;
        Conditions::random(
            &mut rand_pcg::Pcg64Mcg::seed_from_u64(seed),
            cam.resolution[0],
            cam.resolution[1],
        )
    };
    Ok(render(&reg, cam.resolution, &looks, &cond))
}

/// Finds the array's four corners in a frame: the electrode pads are the brightest large
/// region, and its extreme points along the diagonals are the corners (TL, TR, BR, BL).
pub fn find_corners(frame: &RgbImage) -> Result<[[f64; 2]; 4], String> {
    let lum: Vec<u8> = frame
        .pixels()
        .map(|p| ((u16::from(p[0]) + u16::from(p[1]) + u16::from(p[2])) / 3) as u8)
        .collect();
    let gray = image::GrayImage::from_raw(frame.width(), frame.height(), lum).ok_or("bad frame")?;
    let t = imageproc::contrast::otsu_level(&gray);
    let mut best = [
        (f64::INFINITY, [0.0, 0.0]),
        (f64::NEG_INFINITY, [0.0, 0.0]),
        (f64::NEG_INFINITY, [0.0, 0.0]),
        (f64::INFINITY, [0.0, 0.0]),
    ];
    let mut n = 0usize;
    for (x, y, p) in gray.enumerate_pixels() {
        if p[0] <= t {
            continue;
        }
        n += 1;
        let (fx, fy) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
        let (s, d) = (fx + fy, fx - fy);
        if s < best[0].0 {
            best[0] = (s, [fx, fy]);
        }
        if d > best[1].0 {
            best[1] = (d, [fx, fy]);
        }
        if s > best[2].0 {
            best[2] = (s, [fx, fy]);
        }
        if d < best[3].0 {
            best[3] = (d, [fx, fy]);
        }
    }
    if n < 100 {
        return Err("no electrode pads found in the frame (too dark or out of view)".into());
    }
    Ok(best.map(|b| b.1))
}

/// Draws the registered grid over a frame (for checking a calibration by eye).
pub fn overlay(frame: &RgbImage, reg: &Registration) -> RgbImage {
    let mut out = frame.clone();
    let (rows, cols) = reg.size();
    let px = crate::vision::register::CELL_PX as f32;
    let mut line = |a: (f32, f32), b: (f32, f32)| {
        let (p, q) = (reg.chip_to_image(a.0, a.1), reg.chip_to_image(b.0, b.1));
        imageproc::drawing::draw_line_segment_mut(&mut out, p, q, image::Rgb([255, 0, 255]));
    };
    for r in 0..=rows {
        line((0.0, r as f32 * px), (cols as f32 * px, r as f32 * px));
    }
    for c in 0..=cols {
        line((c as f32 * px, 0.0), (c as f32 * px, rows as f32 * px));
    }
    out
}

/// Rewrites `[camera].corners` (creating `[camera]` if needed) in the profile text, keeping
/// everything else as written.
pub fn with_corners(text: &str, corners: [[f64; 2]; 4], resolution: [u32; 2]) -> Result<String, String> {
    let mut doc: toml::Table = text.parse().map_err(|e: toml::de::Error| e.to_string())?;
    let camera = doc.entry("camera").or_insert_with(|| {
        let mut t = toml::Table::new();
        t.insert("device".into(), toml::Value::String("/dev/video0".into()));
        toml::Value::Table(t)
    });
    let table = camera.as_table_mut().ok_or("[camera] is not a table")?;
    let pts: Vec<toml::Value> = corners
        .iter()
        .map(|c| {
            toml::Value::Array(vec![
                toml::Value::Float((c[0] * 10.0).round() / 10.0),
                toml::Value::Float((c[1] * 10.0).round() / 10.0),
            ])
        })
        .collect();
    table.insert("corners".into(), toml::Value::Array(pts));
    table.insert(
        "resolution".into(),
        toml::Value::Array(vec![
            toml::Value::Integer(i64::from(resolution[0])),
            toml::Value::Integer(i64::from(resolution[1])),
        ]),
    );
    toml::to_string(&doc).map_err(|e| e.to_string())
}
