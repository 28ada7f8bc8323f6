//! Synthetic camera frames: the simulator's green chip or a fabricated gold PCB board
//! (interdigitated electrodes, fiducials), dyed, clear or tinted droplets of one or several
//! electrodes, seen through the camera's perspective, with uneven light, glare, sensor noise and
//! optionally JPEG compression.

use super::register::{CELL_PX, Registration};
use crate::chip::Coord;
use image::{Rgb, RgbImage};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// How a droplet looks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropletLook {
    /// Dyed (food colouring): strongly coloured.
    Dyed,
    /// Clear (buffer): a faint darkening, a dark rim and a highlight.
    Clear,
    /// Clear on a gold PCB board, as photographed: the electrode's colour shifts (about −7%
    /// red, −10% green, −27% blue) with a faint rim, hardly darker overall.
    Tinted,
}

/// Imaging conditions of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conditions {
    /// Overall light level (1 = nominal).
    pub gain: f32,
    /// Light gradient across the image in x and y (fraction per image width/height).
    pub gradient: (f32, f32),
    /// Vignetting strength at the image corners (fraction).
    pub vignette: f32,
    /// Glare spot: centre in image pixels, radius in pixels, peak intensity (0–255).
    pub glare: Option<((f32, f32), f32, f32)>,
    /// Gaussian sensor noise σ (0–255 scale).
    pub noise: f32,
    /// Noise seed.
    pub seed: u64,
}

impl Default for Conditions {
    fn default() -> Self {
        Self {
            gain: 1.0,
            gradient: (0.0, 0.0),
            vignette: 0.0,
            glare: None,
            noise: 0.0,
            seed: 0,
        }
    }
}

impl Conditions {
    /// Random conditions for tests and training sets: light 0.75–1.25, gradients up to ±25%,
    /// vignette up to 20%, glare in half the frames, noise σ 2–8.
    pub fn random(rng: &mut impl Rng, width: u32, height: u32) -> Self {
        let glare = rng.random_bool(0.5).then(|| {
            let c = (
                rng.random_range(0.0..width as f32),
                rng.random_range(0.0..height as f32),
            );
            (c, rng.random_range(15.0..45.0), rng.random_range(40.0..140.0))
        });
        Self {
            gain: rng.random_range(0.75..1.25),
            gradient: (rng.random_range(-0.25..0.25), rng.random_range(-0.25..0.25)),
            vignette: rng.random_range(0.0..0.2),
            glare,
            noise: rng.random_range(2.0..8.0),
            seed: rng.random(),
        }
    }
}

/// What the board under the camera looks like.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoardLook {
    /// Green solder mask with plain square copper pads (the simulator's chip).
    Green,
    /// A fabricated PCB electrode board: yellowish substrate, gold interdigitated electrodes
    /// (fingers reaching into the neighbours' gaps, etched lines across each pad) and round
    /// fiducial marks printed beside the array's corners.
    Gold,
}

impl BoardLook {
    fn colours(self) -> ([f32; 3], [f32; 3]) {
        match self {
            BoardLook::Green => ([28.0, 74.0, 42.0], [196.0, 152.0, 84.0]),
            BoardLook::Gold => ([96.0, 84.0, 40.0], [214.0, 178.0, 96.0]),
        }
    }
}

/// A droplet in a rendered scene: the electrodes it covers and how it looks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneDroplet {
    /// The top-left electrode of its footprint.
    pub at: Coord,
    /// Footprint rows and columns (1×1 for a unit droplet).
    pub size: [usize; 2],
    /// How it looks.
    pub look: DropletLook,
}

impl SceneDroplet {
    /// A unit droplet on `at`.
    pub fn unit(at: Coord, look: DropletLook) -> Self {
        Self { at, size: [1, 1], look }
    }

    /// Its centre electrode: the middle of the footprint (the upper-left of the middle four
    /// when a side is even).
    pub fn centre(&self) -> Coord {
        Coord::new(
            self.at.row + (self.size[0] - 1) / 2,
            self.at.col + (self.size[1] - 1) / 2,
        )
    }

    /// Its distance from its outline in footprint half-sizes: < 1 inside (a circle for a unit
    /// droplet, a rounded rectangle for a larger one).
    fn radius(&self, u: f32, v: f32) -> f32 {
        let (h, w) = (self.size[0] as f32, self.size[1] as f32);
        let (du, dv) = (u - (self.at.col as f32 + w / 2.0), v - (self.at.row as f32 + h / 2.0));
        let (a, b) = (w / 2.0 - (0.5 - RADIUS), h / 2.0 - (0.5 - RADIUS));
        if self.size == [1, 1] {
            ((du / a).powi(2) + (dv / b).powi(2)).sqrt()
        } else {
            ((du / a).powi(4) + (dv / b).powi(4)).powf(0.25)
        }
    }
}

/// What a frame shows: the board and the droplets on it.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The board's look.
    pub board: BoardLook,
    /// The droplets.
    pub droplets: Vec<SceneDroplet>,
}

impl Scene {
    /// The board without droplets.
    pub fn empty(board: BoardLook) -> Self {
        Self {
            board,
            droplets: Vec::new(),
        }
    }
}

const DYE: [f32; 3] = [30.0, 70.0, 210.0];
/// Fraction of the pitch taken by the gap between pads.
const GAP: f32 = 0.12;
/// Droplet radius in electrode pitches.
const RADIUS: f32 = 0.42;

/// Renders a camera frame of the simulator's green chip with unit droplets at `droplets`.
pub fn render(
    reg: &Registration,
    resolution: [u32; 2],
    droplets: &[(Coord, DropletLook)],
    cond: &Conditions,
) -> RgbImage {
    let scene = Scene {
        board: BoardLook::Green,
        droplets: droplets.iter().map(|(c, l)| SceneDroplet::unit(*c, *l)).collect(),
    };
    render_scene(reg, resolution, &scene, cond)
}

/// Renders a camera frame of `scene`.
pub fn render_scene(reg: &Registration, resolution: [u32; 2], scene: &Scene, cond: &Conditions) -> RgbImage {
    let [w, h] = resolution;
    let (rows, cols) = reg.size();
    let mut rng = Pcg64Mcg::seed_from_u64(cond.seed);
    let mut img = RgbImage::new(w, h);
    let px = CELL_PX as f32;
    for y in 0..h {
        for x in 0..w {
            let (cx, cy) = reg.image_to_chip(x as f32 + 0.5, y as f32 + 0.5);
            let (u, v) = (cx / px, cy / px); // electrode units
            let mut c = board_colour(scene.board, u, v, rows, cols);
            for d in &scene.droplets {
                c = droplet_colour(d, u, v, c);
            }
            let (nx, ny) = (x as f32 / w as f32 - 0.5, y as f32 / h as f32 - 0.5);
            let light = cond.gain
                * (1.0 + cond.gradient.0 * nx * 2.0 + cond.gradient.1 * ny * 2.0)
                * (1.0 - cond.vignette * (nx * nx + ny * ny) * 2.0);
            let glare = cond.glare.map_or(0.0, |((gx, gy), radius, peak)| {
                let d2 = ((x as f32 - gx).powi(2) + (y as f32 - gy).powi(2)) / (radius * radius);
                peak * (-d2).exp()
            });
            let mut out = [0u8; 3];
            for k in 0..3 {
                let n = if cond.noise > 0.0 {
                    gaussian(&mut rng) * cond.noise
                } else {
                    0.0
                };
                out[k] = (c[k] * light + glare + n).clamp(0.0, 255.0) as u8;
            }
            img.put_pixel(x, y, Rgb(out));
        }
    }
    img
}

/// The board's colour at chip position (`u`, `v`) in electrode units.
fn board_colour(board: BoardLook, u: f32, v: f32, rows: usize, cols: usize) -> [f32; 3] {
    let (pcb, pad) = board.colours();
    if board == BoardLook::Gold && near_fiducial(u, v, rows, cols) {
        return [24.0, 22.0, 20.0];
    }
    if u < 0.0 || v < 0.0 || u >= cols as f32 || v >= rows as f32 {
        return pcb;
    }
    let (fu, fv) = (u.fract(), v.fract());
    let inside = |f: f32| f > GAP / 2.0 && f < 1.0 - GAP / 2.0;
    let on_pad = match board {
        BoardLook::Green => inside(fu) && inside(fv),
        // Fingers reach across the vertical gaps; etched lines cross each pad.
        BoardLook::Gold => {
            let finger = !inside(fu) && inside(fv) && (fv * 6.0).fract() < 0.4;
            let etched = (fv * 5.0).fract() < 0.06 && fu > 0.25 && fu < 0.75;
            (inside(fu) && inside(fv) && !etched) || finger
        }
    };
    if !on_pad {
        return pcb;
    }
    // A faint texture so pads are not flat.
    let t = ((u * 9.0).sin() * (v * 7.0).cos()) * 6.0;
    [pad[0] + t, pad[1] + t, pad[2] + t]
}

/// Whether (`u`, `v`) is on one of the four fiducial dots printed diagonally off the array's corners.
fn near_fiducial(u: f32, v: f32, rows: usize, cols: usize) -> bool {
    let (r, c) = (rows as f32, cols as f32);
    [(-0.9, -0.9), (c + 0.9, -0.9), (c + 0.9, r + 0.9), (-0.9, r + 0.9)]
        .iter()
        .any(|(fu, fv)| (u - fu).powi(2) + (v - fv).powi(2) < 0.3 * 0.3)
}

/// `c` as seen through droplet `d` at (`u`, `v`).
fn droplet_colour(d: &SceneDroplet, u: f32, v: f32, c: [f32; 3]) -> [f32; 3] {
    let r = d.radius(u, v);
    if r >= 1.0 {
        return c;
    }
    let mut c = match d.look {
        DropletLook::Dyed => {
            let a = 0.75;
            [0, 1, 2].map(|k| c[k] * (1.0 - a) + DYE[k] * a)
        }
        DropletLook::Clear => {
            let k = if r > 0.8 { 0.45 } else { 0.82 };
            [c[0] * k, c[1] * k, c[2] * k * 1.05]
        }
        DropletLook::Tinted => {
            let rim = if r > 0.88 { 0.85 } else { 1.0 };
            [c[0] * 0.93 * rim, c[1] * 0.90 * rim, c[2] * 0.73 * rim]
        }
    };
    // Specular highlight, up-left of the footprint's centre.
    let (h, w) = (d.size[0] as f32, d.size[1] as f32);
    let (hu, hv) = (
        u - (d.at.col as f32 + w / 2.0) + 0.15,
        v - (d.at.row as f32 + h / 2.0) + 0.15,
    );
    if (hu * hu + hv * hv).sqrt() < 0.08 {
        c = [245.0, 245.0, 245.0];
    }
    c
}

/// `frame` as a camera's JPEG encoder at `quality` (1–100) would deliver it.
pub fn jpeg_round_trip(frame: &RgbImage, quality: u8) -> Result<RgbImage, image::ImageError> {
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100)).encode_image(frame)?;
    Ok(image::load_from_memory(&bytes)?.to_rgb8())
}

fn gaussian(rng: &mut impl Rng) -> f32 {
    // Box–Muller.
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}
