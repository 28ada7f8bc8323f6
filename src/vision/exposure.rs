//! Whether a camera frame can show droplets at all: a frame that is nearly black (lights off, lens
//! covered) or mostly clipped white (overexposed) would read as an empty chip, so it is named
//! for what it is instead.

use image::RgbImage;

/// Mean grey level (0–255) under which a frame counts as dark.
const DARK_MEAN: f64 = 12.0;
/// Share of pixels clipped white in all three channels over which a frame counts as overexposed.
const CLIPPED_SHARE: f64 = 0.6;
/// A channel at or above this level is clipped.
const CLIPPED_LEVEL: u8 = 250;
/// Every how many pixels, along each axis, the frame is sampled.
const STRIDE: u32 = 4;

/// What is wrong with `frame`'s exposure, if anything: "the frame is dark (mean level 3 of
/// 255; …)" or "the frame is overexposed (80% of pixels clipped white; …)".
pub fn problem(frame: &RgbImage) -> Option<String> {
    let (mut sum, mut clipped, mut n) = (0u64, 0u64, 0u64);
    for y in (0..frame.height()).step_by(STRIDE as usize) {
        for x in (0..frame.width()).step_by(STRIDE as usize) {
            let [r, g, b] = frame.get_pixel(x, y).0;
            sum += u64::from(r) + u64::from(g) + u64::from(b);
            clipped += u64::from(r.min(g).min(b) >= CLIPPED_LEVEL);
            n += 1;
        }
    }
    if n == 0 {
        return Some("an empty frame".into());
    }
    let mean = sum as f64 / (3 * n) as f64;
    let share = clipped as f64 / n as f64;
    if mean < DARK_MEAN {
        Some(format!(
            "the frame is dark (mean level {mean:.0} of 255; lights off or the lens covered?)"
        ))
    } else if share > CLIPPED_SHARE {
        Some(format!(
            "the frame is overexposed ({:.0}% of pixels clipped white; lower the exposure or the light)",
            share * 100.0
        ))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn black_and_white_frames_are_named_and_a_rendered_chip_is_not() {
        let black = RgbImage::new(64, 48);
        assert!(problem(&black).is_some_and(|p| p.contains("dark")));
        let white = RgbImage::from_pixel(64, 48, image::Rgb([255, 255, 255]));
        assert!(problem(&white).is_some_and(|p| p.contains("overexposed")));
        let board = RgbImage::from_fn(64, 48, |x, _| {
            if x % 8 < 6 {
                image::Rgb([200, 170, 90])
            } else {
                image::Rgb([40, 50, 30])
            }
        });
        assert_eq!(problem(&board), None);
    }
}
