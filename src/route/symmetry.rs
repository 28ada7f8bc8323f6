//! The eight symmetries of a square chip image, and a policy's logits averaged over them: the
//! network asked the same question turned and mirrored, its answers turned back.

use super::RouteError;
use super::rl::Policy;
use crate::chip::Dir;
use crate::rl::encode::ObsShape;

/// One symmetry of a square grid: an optional transpose, then optional flips of rows and columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Symmetry {
    transpose: bool,
    flip_rows: bool,
    flip_cols: bool,
}

impl Symmetry {
    /// All eight, the identity first.
    pub const ALL: [Symmetry; 8] = {
        let mut all = [Symmetry {
            transpose: false,
            flip_rows: false,
            flip_cols: false,
        }; 8];
        let mut k = 0;
        while k < 8 {
            all[k] = Symmetry {
                transpose: k & 4 != 0,
                flip_rows: k & 2 != 0,
                flip_cols: k & 1 != 0,
            };
            k += 1;
        }
        all
    };

    /// Where cell (`row`, `col`) of an `n`×`n` image goes.
    fn cell(self, n: usize, row: usize, col: usize) -> (usize, usize) {
        let (r, c) = if self.transpose { (col, row) } else { (row, col) };
        (
            if self.flip_rows { n - 1 - r } else { r },
            if self.flip_cols { n - 1 - c } else { c },
        )
    }

    /// The action (index into [`Dir::ALL`]) that action `a` becomes in the turned image.
    pub fn action(self, a: usize) -> usize {
        let (dr, dc) = Dir::ALL[a].delta();
        let (dr, dc) = if self.transpose { (dc, dr) } else { (dr, dc) };
        let (dr, dc) = (
            if self.flip_rows { -dr } else { dr },
            if self.flip_cols { -dc } else { dc },
        );
        Dir::ALL.iter().position(|d| d.delta() == (dr, dc)).unwrap_or(a)
    }

    /// Writes `obs` (channels-first, square) turned by this symmetry into `out`.
    pub fn apply(self, shape: ObsShape, obs: &[f32], out: &mut [f32]) {
        let n = shape.height;
        let plane = n * n;
        for ch in 0..shape.channels {
            let (src, dst) = (
                &obs[ch * plane..(ch + 1) * plane],
                &mut out[ch * plane..(ch + 1) * plane],
            );
            for row in 0..n {
                for col in 0..n {
                    let (r, c) = self.cell(n, row, col);
                    dst[r * n + c] = src[row * n + col];
                }
            }
        }
    }
}

/// The policy's four move logits for `obs`, each the mean over the eight symmetries of the logit
/// the network gives that move in the turned image (a fifth, stay, is averaged unturned). The
/// whole image is turned, so the chip should fill it, as the held-out tasks of the model's size do;
/// a policy of non-square input is an error.
pub fn symmetric_logits(policy: &Policy, obs: &[f32]) -> Result<Vec<f32>, RouteError> {
    let shape = policy.shape;
    if shape.height != shape.width || obs.len() != shape.len() {
        return Err(RouteError::Model {
            path: policy.path.display().to_string(),
            reason: format!(
                "takes {}x{} images: only a square one has eight symmetries (an observation of {} values)",
                shape.height,
                shape.width,
                obs.len()
            ),
        });
    }
    let mut turned = vec![0f32; obs.len()];
    let mut sum: Vec<f32> = Vec::new();
    for sym in Symmetry::ALL {
        sym.apply(shape, obs, &mut turned);
        let logits = policy.logits(&turned)?;
        if sum.is_empty() {
            sum = vec![0.0; logits.len()];
        }
        for (a, total) in sum.iter_mut().enumerate() {
            *total += logits[if a < 4 { sym.action(a) } else { a }];
        }
    }
    Ok(sum.into_iter().map(|x| x / 8.0).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_symmetry_moves_a_cell_as_it_moves_the_step_to_it() {
        let n = 5;
        for sym in Symmetry::ALL {
            for (a, dir) in Dir::ALL.iter().enumerate() {
                let (dr, dc) = dir.delta();
                let (from, to) = ((2, 2), ((2 + dr) as usize, (2 + dc) as usize));
                let (f, t) = (sym.cell(n, from.0, from.1), sym.cell(n, to.0, to.1));
                let moved = (t.0 as isize - f.0 as isize, t.1 as isize - f.1 as isize);
                assert_eq!(Dir::ALL[sym.action(a)].delta(), moved, "{sym:?} action {a}");
            }
        }
    }

    #[test]
    fn the_eight_symmetries_are_distinct_and_each_is_a_permutation() {
        let shape = ObsShape {
            channels: 2,
            height: 4,
            width: 4,
        };
        let obs: Vec<f32> = (0..shape.len()).map(|i| i as f32).collect();
        let mut seen = Vec::new();
        for sym in Symmetry::ALL {
            let mut out = vec![-1.0; obs.len()];
            sym.apply(shape, &obs, &mut out);
            let mut sorted = out.clone();
            sorted.sort_by(f32::total_cmp);
            assert_eq!(sorted, obs, "{sym:?} loses or repeats a value");
            assert!(!seen.contains(&out), "{sym:?} repeats another symmetry");
            seen.push(out);
        }
    }
}
