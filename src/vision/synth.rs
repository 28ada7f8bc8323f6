//! Synthetic camera frames of the simulated chip: PCB, electrode pads, dyed or clear droplets,
//! seen through the camera's perspective, with uneven light, glare and sensor noise.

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

const PCB: [f32; 3] = [28.0, 74.0, 42.0];
const PAD: [f32; 3] = [196.0, 152.0, 84.0];
const DYE: [f32; 3] = [30.0, 70.0, 210.0];
/// Fraction of the pitch taken by the gap between pads.
const GAP: f32 = 0.12;
/// Droplet radius in electrode pitches.
const RADIUS: f32 = 0.42;

/// Renders a camera frame of the array with droplets at `droplets`.
pub fn render(
    reg: &Registration,
    resolution: [u32; 2],
    droplets: &[(Coord, DropletLook)],
    cond: &Conditions,
) -> RgbImage {
    let [w, h] = resolution;
    let (rows, cols) = reg.size();
    let mut rng = Pcg64Mcg::seed_from_u64(cond.seed);
    let mut img = RgbImage::new(w, h);
    let px = CELL_PX as f32;
    for y in 0..h {
        for x in 0..w {
            let (cx, cy) = reg.image_to_chip(x as f32 + 0.5, y as f32 + 0.5);
            let (u, v) = (cx / px, cy / px); // electrode units
            let mut c = PCB;
            if u >= 0.0 && v >= 0.0 && u < cols as f32 && v < rows as f32 {
                let (fu, fv) = (u.fract(), v.fract());
                let pad = fu > GAP / 2.0 && fu < 1.0 - GAP / 2.0 && fv > GAP / 2.0 && fv < 1.0 - GAP / 2.0;
                if pad {
                    // A faint etched texture so pads are not flat.
                    let t = ((u * 9.0).sin() * (v * 7.0).cos()) * 6.0;
                    c = [PAD[0] + t, PAD[1] + t, PAD[2] + t];
                }
            }
            for (d, look) in droplets {
                let (du, dv) = (u - (d.col as f32 + 0.5), v - (d.row as f32 + 0.5));
                let r = (du * du + dv * dv).sqrt() / RADIUS;
                if r < 1.0 {
                    c = match look {
                        DropletLook::Dyed => {
                            let a = 0.75;
                            [
                                c[0] * (1.0 - a) + DYE[0] * a,
                                c[1] * (1.0 - a) + DYE[1] * a,
                                c[2] * (1.0 - a) + DYE[2] * a,
                            ]
                        }
                        DropletLook::Clear => {
                            let k = if r > 0.8 { 0.45 } else { 0.82 };
                            [c[0] * k, c[1] * k, c[2] * k * 1.05]
                        }
                    };
                    // Specular highlight, up-left of centre.
                    let (hu, hv) = (du + 0.15, dv + 0.15);
                    if (hu * hu + hv * hv).sqrt() < 0.08 {
                        c = [245.0, 245.0, 245.0];
                    }
                }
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

fn gaussian(rng: &mut impl Rng) -> f32 {
    // Box–Muller.
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}
