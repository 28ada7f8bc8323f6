//! One 3×3 "same" convolution with bias and ReLU (and, where the network pools next, the 2×2
//! ceil-mode max pool fused in) on a channels-last activation `[h][w][c]`. Large maps go through
//! Winograd's F(2×2, 3×3) (Lavin & Gray, 2015): 16 products of `tiles × cin` by `cin × cout`
//! instead of 36 multiplies per output; a 2×2 output tile is exactly a pool window, so pooling is
//! a max over the tile. Small maps, and inputs with few channels, go through im2col: one product
//! of `positions × 9·cin` by `9·cin × cout`.

use super::gemm::{MR, PackedB, gemm};
use pulp::Simd;

/// Winograd's filter transform `G` (4×3).
const G: [[f32; 3]; 4] = [[1.0, 0.0, 0.0], [0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0.0, 0.0, 1.0]];

/// Smallest map side at which Winograd beats im2col (`cargo bench --bench decide`: of 3 to 11,
/// 5 gave the fastest decisions on an AVX-512 machine; 6 and 8 were 5–9% slower at 10×10 and 20×20).
const WINOGRAD_MIN_SIDE: usize = 5;

/// How a layer computes its product.
#[derive(Debug, Clone)]
enum Method {
    /// The 16 transformed filters `U_p` `[cin × cout]`, p = 4·row + column of the 4×4 tile.
    Winograd(Vec<PackedB>),
    /// The filters as one `[9·cin × cout]` matrix, row `(3·dy + dx)·cin + ci`.
    Im2col(PackedB),
}

/// A 3×3 convolution layer of the Table 1 network, ready to run on `h × w` maps.
#[derive(Debug, Clone)]
pub struct Conv3x3 {
    cin: usize,
    cout: usize,
    bias: Vec<f32>,
    method: Method,
    /// Whether a 2×2 ceil-mode max pool follows (fused here).
    pub pool: bool,
}

/// Buffers a layer writes into, kept between calls so a decision allocates none.
#[derive(Debug, Default)]
pub struct Scratch {
    lhs: Vec<f32>,
    product: Vec<f32>,
}

/// A channels-last activation `[h][w][c]`.
#[derive(Debug, Clone, Copy)]
pub struct Map<'a> {
    /// The values, `h · w · c` of them.
    pub data: &'a [f32],
    /// Rows.
    pub h: usize,
    /// Columns.
    pub w: usize,
}

/// One Winograd tile: its row in the 16 transformed matrices (padded to `rows`) and its tile
/// coordinates on the map.
#[derive(Debug, Clone, Copy)]
struct Tile {
    row: usize,
    rows: usize,
    ty: usize,
    tx: usize,
}

/// The side after the 2×2 ceil-mode pool.
pub fn pooled(side: usize) -> usize {
    side.div_ceil(2)
}

impl Conv3x3 {
    /// The layer for weights `[cout][cin][3][3]` and `bias` `[cout]` on `h × w` maps, for SIMD
    /// vectors of `lanes` floats; `None` if the channel counts do not fit the kernels' panels.
    pub fn new(weight: &[f32], bias: &[f32], cin: usize, h: usize, w: usize, lanes: usize, pool: bool) -> Option<Self> {
        let cout = bias.len();
        if weight.len() != cout * cin * 9 || cin == 0 {
            return None;
        }
        let winograd = h.min(w) >= WINOGRAD_MIN_SIDE && cin.is_multiple_of(lanes) && cout.is_multiple_of(lanes);
        let method = if winograd {
            Method::Winograd(winograd_filters(weight, cin, cout, lanes)?)
        } else {
            let mut rows = vec![0.0; 9 * cin * cout];
            for o in 0..cout {
                for i in 0..cin {
                    for tap in 0..9 {
                        rows[(tap * cin + i) * cout + o] = weight[(o * cin + i) * 9 + tap];
                    }
                }
            }
            Method::Im2col(PackedB::pack(&rows, 9 * cin, cout, lanes)?)
        };
        Some(Self {
            cin,
            cout,
            bias: bias.to_vec(),
            method,
            pool,
        })
    }

    /// Output channels.
    pub fn cout(&self) -> usize {
        self.cout
    }

    /// `x` (`cin` channels) through the layer into `y`: `[h][w][cout]`, or pooled
    /// `[⌈h/2⌉][⌈w/2⌉][cout]` when `pool`.
    #[inline(always)]
    pub fn run<S: Simd>(&self, simd: S, x: Map<'_>, scratch: &mut Scratch, y: &mut Vec<f32>) {
        match &self.method {
            Method::Winograd(filters) => self.winograd(simd, filters, x, scratch, y),
            Method::Im2col(filters) => self.im2col(simd, filters, x, scratch, y),
        }
    }

    #[inline(always)]
    fn winograd<S: Simd>(&self, simd: S, filters: &[PackedB], x: Map<'_>, scratch: &mut Scratch, y: &mut Vec<f32>) {
        let (c, k) = (self.cin, self.cout);
        let (th, tw) = (x.h.div_ceil(2), x.w.div_ceil(2));
        let rows = (th * tw).div_ceil(MR) * MR;
        let tiles = (0..th * tw).map(|row| Tile {
            row,
            rows,
            ty: row / tw,
            tx: row % tw,
        });
        scratch.lhs.resize(16 * rows * c, 0.0);
        scratch.product.resize(16 * rows * k, 0.0);
        for tile in tiles.clone() {
            input_tile(simd, x, c, tile, &mut scratch.lhs);
        }
        for (p, filter) in filters.iter().enumerate() {
            let a = &scratch.lhs[p * rows * c..(p + 1) * rows * c];
            let product = &mut scratch.product[p * rows * k..(p + 1) * rows * k];
            gemm(simd, a, c, rows, filter, product, k);
        }
        let (oh, ow) = if self.pool { (th, tw) } else { (x.h, x.w) };
        y.clear();
        y.resize(oh * ow * k, 0.0);
        for tile in tiles {
            self.output_tile(simd, &scratch.product, tile, (x.h, x.w), y);
        }
    }

    /// The inverse transform of `tile` on an `h × w` map, with bias, ReLU and, when pooling,
    /// the max over the tile's outputs that lie on the map.
    #[inline(always)]
    fn output_tile<S: Simd>(&self, simd: S, product: &[f32], tile: Tile, (h, w): (usize, usize), y: &mut [f32]) {
        let Tile { row: t, rows, ty, tx } = tile;
        let k = self.cout;
        let lanes = S::F32_LANES;
        let zero = simd.splat_f32s(0.0);
        let on_map = |dy: usize, dx: usize| 2 * ty + dy < h && 2 * tx + dx < w;
        for v in 0..k / lanes {
            let at = |p: usize| {
                let start = (p * rows + t) * k + v * lanes;
                S::as_simd_f32s(&product[start..start + lanes]).0[0]
            };
            let m: [S::f32s; 16] = std::array::from_fn(at);
            // Aᵀ = [[1, 1, 1, 0], [0, 1, -1, -1]] on the rows, then on the columns.
            let s: [[S::f32s; 4]; 2] = [
                std::array::from_fn(|j| simd.add_f32s(simd.add_f32s(m[j], m[4 + j]), m[8 + j])),
                std::array::from_fn(|j| simd.sub_f32s(simd.sub_f32s(m[4 + j], m[8 + j]), m[12 + j])),
            ];
            let out: [[S::f32s; 2]; 2] = std::array::from_fn(|i| {
                [
                    simd.add_f32s(simd.add_f32s(s[i][0], s[i][1]), s[i][2]),
                    simd.sub_f32s(simd.sub_f32s(s[i][1], s[i][2]), s[i][3]),
                ]
            });
            let bias = S::as_simd_f32s(&self.bias[v * lanes..(v + 1) * lanes]).0[0];
            let mut store = |r: usize, q: usize, ow: usize, value: S::f32s| {
                let start = (r * ow + q) * k + v * lanes;
                S::as_mut_simd_f32s(&mut y[start..start + lanes]).0[0] =
                    simd.max_f32s(simd.add_f32s(value, bias), zero);
            };
            if self.pool {
                let mut best = out[0][0];
                for (dy, dx) in [(0, 1), (1, 0), (1, 1)] {
                    if on_map(dy, dx) {
                        best = simd.max_f32s(best, out[dy][dx]);
                    }
                }
                store(ty, tx, w.div_ceil(2), best);
            } else {
                for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    if on_map(dy, dx) {
                        store(2 * ty + dy, 2 * tx + dx, w, out[dy][dx]);
                    }
                }
            }
        }
    }

    #[inline(always)]
    fn im2col<S: Simd>(&self, simd: S, filters: &PackedB, x: Map<'_>, scratch: &mut Scratch, y: &mut Vec<f32>) {
        let Map { data: x, h, w } = x;
        let (c, k) = (self.cin, self.cout);
        let width = 9 * c;
        let rows = (h * w).div_ceil(MR) * MR;
        scratch.lhs.clear();
        scratch.lhs.resize(rows * width, 0.0);
        for r in 0..h {
            for q in 0..w {
                let row = &mut scratch.lhs[(r * w + q) * width..(r * w + q + 1) * width];
                for (tap, dst) in row.chunks_exact_mut(c).enumerate() {
                    let (sr, sq) = ((r + tap / 3).wrapping_sub(1), (q + tap % 3).wrapping_sub(1));
                    if sr < h && sq < w {
                        dst.copy_from_slice(&x[(sr * w + sq) * c..(sr * w + sq + 1) * c]);
                    }
                }
            }
        }
        scratch.product.resize(rows * k, 0.0);
        gemm(simd, &scratch.lhs, width, rows, filters, &mut scratch.product, k);
        let (oh, ow) = if self.pool { (pooled(h), pooled(w)) } else { (h, w) };
        y.clear();
        y.resize(oh * ow * k, 0.0);
        for r in 0..h {
            for q in 0..w {
                let src = &scratch.product[(r * w + q) * k..(r * w + q + 1) * k];
                let (or, oq) = if self.pool { (r / 2, q / 2) } else { (r, q) };
                let dst = &mut y[(or * ow + oq) * k..(or * ow + oq + 1) * k];
                let first = !self.pool || (r % 2 == 0 && q % 2 == 0);
                for ((d, s), b) in dst.iter_mut().zip(src).zip(&self.bias) {
                    let v = (s + b).max(0.0);
                    *d = if first { v } else { d.max(v) };
                }
            }
        }
    }
}

/// Gathers `tile`'s 4×4×c input (zero off the map) and writes `Bᵀ d B` into its row of the 16
/// matrices `lhs[p]` `[rows × c]`.
#[inline(always)]
fn input_tile<S: Simd>(simd: S, x: Map<'_>, c: usize, tile: Tile, lhs: &mut [f32]) {
    let Map { data: x, h, w } = x;
    let Tile { row: t, rows, ty, tx } = tile;
    let lanes = S::F32_LANES;
    let zero = simd.splat_f32s(0.0);
    for v in 0..c / lanes {
        let d: [S::f32s; 16] = std::array::from_fn(|p| {
            let (r, q) = ((2 * ty + p / 4).wrapping_sub(1), (2 * tx + p % 4).wrapping_sub(1));
            if r < h && q < w {
                let start = (r * w + q) * c + v * lanes;
                S::as_simd_f32s(&x[start..start + lanes]).0[0]
            } else {
                zero
            }
        });
        // Bᵀ = [[1, 0, -1, 0], [0, 1, 1, 0], [0, -1, 1, 0], [0, 1, 0, -1]] on rows, then columns.
        let rows_t: [S::f32s; 16] = std::array::from_fn(|p| {
            let (i, j) = (p / 4, p % 4);
            let at = |row: usize| d[row * 4 + j];
            match i {
                0 => simd.sub_f32s(at(0), at(2)),
                1 => simd.add_f32s(at(1), at(2)),
                2 => simd.sub_f32s(at(2), at(1)),
                _ => simd.sub_f32s(at(1), at(3)),
            }
        });
        for p in 0..16 {
            let (i, j) = (p / 4, p % 4);
            let at = |col: usize| rows_t[i * 4 + col];
            let value = match j {
                0 => simd.sub_f32s(at(0), at(2)),
                1 => simd.add_f32s(at(1), at(2)),
                2 => simd.sub_f32s(at(2), at(1)),
                _ => simd.sub_f32s(at(1), at(3)),
            };
            let start = (p * rows + t) * c + v * lanes;
            S::as_mut_simd_f32s(&mut lhs[start..start + lanes]).0[0] = value;
        }
    }
}

/// `U_p = G g Gᵀ` for every filter, as 16 packed `[cin × cout]` matrices.
fn winograd_filters(weight: &[f32], cin: usize, cout: usize, lanes: usize) -> Option<Vec<PackedB>> {
    let mut u = vec![0.0f32; 16 * cin * cout];
    for o in 0..cout {
        for i in 0..cin {
            let g = &weight[(o * cin + i) * 9..(o * cin + i + 1) * 9];
            let mut gg = [[0.0f32; 3]; 4];
            for (a, row) in gg.iter_mut().enumerate() {
                for (b, cell) in row.iter_mut().enumerate() {
                    *cell = (0..3).map(|j| G[a][j] * g[j * 3 + b]).sum();
                }
            }
            for a in 0..4 {
                for b in 0..4 {
                    u[((a * 4 + b) * cin + i) * cout + o] = (0..3).map(|j| gg[a][j] * G[b][j]).sum();
                }
            }
        }
    }
    u.chunks_exact(cin * cout)
        .map(|m| PackedB::pack(m, cin, cout, lanes))
        .collect()
}
