//! The eight symmetries of a square chip image (turns and mirrors), each moving cells and the
//! four moves alike: how a router averages a policy over them and how imitation shows the
//! network each state in every orientation.

use super::encode::ObsShape;
use crate::chip::Dir;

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
    pub(crate) fn cell(self, n: usize, row: usize, col: usize) -> (usize, usize) {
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

    /// Writes `label` (one value per action, the four moves first) turned by this symmetry into
    /// `out`: move `a`'s value becomes that of the move it turns into; any further action (a
    /// team's stay) keeps its own.
    pub fn turn_label(self, label: &[f32], out: &mut [f32]) {
        out.copy_from_slice(label);
        for (a, &v) in label.iter().enumerate().take(Dir::ALL.len()) {
            out[self.action(a)] = v;
        }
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
    fn a_turned_label_follows_the_cell_it_points_at() {
        let shape = ObsShape {
            channels: 2,
            height: 5,
            width: 5,
        };
        for sym in Symmetry::ALL {
            for (a, dir) in Dir::ALL.iter().enumerate() {
                // The droplet at the centre on channel 0, the cell move `a` reaches on channel 1.
                let mut obs = vec![0f32; shape.len()];
                let (dr, dc) = dir.delta();
                obs[2 * 5 + 2] = 1.0;
                obs[25 + (2 + dr) as usize * 5 + (2 + dc) as usize] = 1.0;
                let mut label = [0f32; 5];
                (label[a], label[4]) = (1.0, 0.25);
                let (mut turned, mut turned_label) = (vec![0f32; obs.len()], [0f32; 5]);
                sym.apply(shape, &obs, &mut turned);
                sym.turn_label(&label, &mut turned_label);
                let at = |plane: usize| turned[plane * 25..(plane + 1) * 25].iter().position(|&v| v == 1.0);
                let (from, to) = (at(0).expect("droplet"), at(1).expect("marker"));
                let good = turned_label
                    .iter()
                    .take(4)
                    .position(|&v| v == 1.0)
                    .expect("a labelled move");
                let (gr, gc) = Dir::ALL[good].delta();
                let reached = ((from / 5) as isize + gr) * 5 + (from % 5) as isize + gc;
                assert_eq!(reached, to as isize, "{sym:?} move {a}");
                assert_eq!(turned_label[4], 0.25, "{sym:?}: the stay action is not a move");
                assert_eq!(
                    turned_label.iter().sum::<f32>(),
                    1.25,
                    "{sym:?}: the label is not a permutation"
                );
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
