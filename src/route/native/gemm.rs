//! The one matrix product the native policy network needs, `C = A·B`, with `B` (a layer's
//! weights) packed once at load into column panels two SIMD vectors wide, and a register-blocked
//! kernel of `MR` rows by one panel written against `pulp`'s portable SIMD (AVX-512, AVX2 + FMA,
//! NEON or scalar, chosen when the program runs).

use pulp::Simd;

/// Rows of `A` per kernel call; callers give a row count that is a multiple of it.
pub const MR: usize = 6;

/// SIMD vectors per panel (the kernel keeps `MR × VECTORS` accumulators in registers).
const VECTORS: usize = 2;

/// A right operand `B` `[k × n]` packed into panels of `nr` columns, each panel `k` rows of `nr`
/// consecutive floats, so the kernel reads it front to back.
#[derive(Debug, Clone)]
pub struct PackedB {
    /// Rows of `B` (the inner dimension of the product).
    pub k: usize,
    /// Columns of `B`, a multiple of `nr`.
    pub n: usize,
    nr: usize,
    data: Vec<f32>,
}

impl PackedB {
    /// Packs the row-major `b` `[k × n]` for SIMD vectors of `lanes` floats; `None` when `n` is
    /// not a multiple of the panel width (`2 × lanes`) or `b` is not `k × n` long.
    pub fn pack(b: &[f32], k: usize, n: usize, lanes: usize) -> Option<Self> {
        let nr = VECTORS * lanes;
        if nr == 0 || !n.is_multiple_of(nr) || b.len() != k * n {
            return None;
        }
        let mut data = Vec::with_capacity(k * n);
        for panel in 0..n / nr {
            for row in b.chunks_exact(n) {
                data.extend_from_slice(&row[panel * nr..(panel + 1) * nr]);
            }
        }
        Some(Self { k, n, nr, data })
    }
}

/// `c[i·ldc + j] = Σ_k a[i·lda + k] · b[k][j]` for `i < m`, `j < b.n`. `m` must be a multiple of
/// `MR`, the vectors of `simd` as wide as `b` was packed for, and `a`, `c` long enough; a call that
/// breaks these panics on a slice bound (the callers size their buffers from the same numbers).
#[inline(always)]
pub fn gemm<S: Simd>(simd: S, a: &[f32], lda: usize, m: usize, b: &PackedB, c: &mut [f32], ldc: usize) {
    let k = b.k;
    debug_assert!(ldc >= b.n && lda >= k, "the product's strides fit its operands");
    let (vectors, _) = S::as_simd_f32s(&b.data);
    for (p, panel) in vectors.chunks_exact(k * VECTORS).enumerate() {
        for i in (0..m).step_by(MR) {
            let rows: [&[f32]; MR] = std::array::from_fn(|r| &a[(i + r) * lda..(i + r) * lda + k]);
            let mut acc = [[simd.splat_f32s(0.0); VECTORS]; MR];
            for (kk, pair) in panel.chunks_exact(VECTORS).enumerate() {
                for (r, row) in rows.iter().enumerate() {
                    let av = simd.splat_f32s(row[kk]);
                    acc[r][0] = simd.mul_add_e_f32s(av, pair[0], acc[r][0]);
                    acc[r][1] = simd.mul_add_e_f32s(av, pair[1], acc[r][1]);
                }
            }
            for (r, sums) in acc.iter().enumerate() {
                let start = (i + r) * ldc + p * b.nr;
                let (out, _) = S::as_mut_simd_f32s(&mut c[start..start + b.nr]);
                out.copy_from_slice(sums);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Product<'a>(&'a [f32], usize, &'a PackedB, &'a mut [f32]);

    impl pulp::WithSimd for Product<'_> {
        type Output = ();
        fn with_simd<S: Simd>(self, simd: S) {
            let Product(a, m, b, c) = self;
            gemm(simd, a, b.k, m, b, c, b.n);
        }
    }

    #[test]
    fn the_packed_product_is_the_plain_one() {
        let lanes = super::super::lanes();
        let (m, k, n) = (2 * MR, 37, 4 * VECTORS * lanes);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 37 % 101) as f32 - 50.0) / 50.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 53 % 97) as f32 - 48.0) / 48.0).collect();
        let packed = PackedB::pack(&b, k, n, lanes).expect("packs");
        let mut c = vec![f32::NAN; m * n];
        pulp::Arch::new().dispatch(Product(&a, m, &packed, &mut c));
        for i in 0..m {
            for j in 0..n {
                let want: f32 = (0..k).map(|kk| a[i * k + kk] * b[kk * n + j]).sum();
                assert!(
                    (c[i * n + j] - want).abs() < 1e-4,
                    "c[{i}][{j}] = {} not {want}",
                    c[i * n + j]
                );
            }
        }
        assert!(
            PackedB::pack(&b, k, n - 1, lanes).is_none(),
            "a width off the panels is refused"
        );
    }
}
