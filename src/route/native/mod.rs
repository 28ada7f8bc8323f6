//! The Table 1 policy network run natively: when an ONNX policy is exactly that network (three
//! blocks of two 3×3 convolutions with ReLU and a 2×2 pool, then the logits and value heads),
//! its weights are taken out of the file and run here on channels-last maps with weights packed
//! once, Winograd convolutions on the large maps and the pools fused into them, in one SIMD
//! dispatch per decision and no allocation after the first. Anything else stays with tract, and
//! so does this path unless it agrees with tract on the loaded file (`Policy::parse` checks).

mod conv;
mod gemm;
mod onnx;

use crate::rl::encode::ObsShape;
use conv::{Conv3x3, Scratch, pooled};
use pulp::{Arch, Simd, WithSimd};
use std::cell::RefCell;

pub use onnx::recognise;

/// A dense head over the flattened last map: `weight` `[outputs][flat]` in channels-last order.
#[derive(Debug, Clone)]
struct Head {
    weight: Vec<f32>,
    bias: Vec<f32>,
}

/// The recognised network, ready to run.
#[derive(Debug, Clone)]
pub struct NativeNet {
    shape: ObsShape,
    convs: Vec<Conv3x3>,
    logits: Head,
    value: Head,
}

/// The floats per SIMD vector on this machine (what the weights are packed for).
pub fn lanes() -> usize {
    struct Lanes;
    impl WithSimd for Lanes {
        type Output = usize;
        #[inline(always)]
        fn with_simd<S: Simd>(self, _: S) -> usize {
            S::F32_LANES
        }
    }
    Arch::new().dispatch(Lanes)
}

/// Per-thread buffers: two activations and a layer's scratch.
#[derive(Debug, Default)]
struct Buffers {
    a: Vec<f32>,
    b: Vec<f32>,
    scratch: Scratch,
}

thread_local! {
    static BUFFERS: RefCell<Buffers> = RefCell::new(Buffers::default());
}

impl NativeNet {
    /// Action logits and the state value for one observation `[C][H][W]` (channels first, as
    /// the ONNX contract has it).
    pub fn evaluate(&self, obs: &[f32]) -> (Vec<f32>, f32) {
        BUFFERS.with(|cell| match cell.try_borrow_mut() {
            Ok(mut buffers) => self.evaluate_in(obs, &mut buffers),
            // Only reachable if a forward pass re-entered itself; fresh buffers keep it correct.
            Err(_) => self.evaluate_in(obs, &mut Buffers::default()),
        })
    }

    fn evaluate_in(&self, obs: &[f32], buffers: &mut Buffers) -> (Vec<f32>, f32) {
        Arch::new().dispatch(Forward {
            net: self,
            obs,
            buffers,
        })
    }
}

/// One forward pass, run under the machine's widest SIMD.
struct Forward<'a> {
    net: &'a NativeNet,
    obs: &'a [f32],
    buffers: &'a mut Buffers,
}

impl WithSimd for Forward<'_> {
    type Output = (Vec<f32>, f32);

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) -> Self::Output {
        let Forward { net, obs, buffers } = self;
        let ObsShape {
            channels,
            height,
            width,
        } = net.shape;
        let Buffers { a, b, scratch } = buffers;
        // Channels first to channels last.
        a.clear();
        a.resize(obs.len(), 0.0);
        for (ch, plane) in obs.chunks_exact(height * width).enumerate() {
            for (i, &v) in plane.iter().enumerate() {
                a[i * channels + ch] = v;
            }
        }
        let (mut h, mut w) = (height, width);
        for conv in &net.convs {
            conv.run(simd, a, h, w, scratch, b);
            std::mem::swap(a, b);
            if conv.pool {
                (h, w) = (pooled(h), pooled(w));
            }
        }
        let flat: &[f32] = a;
        let logits = net.logits.apply(simd, flat);
        let value = net.value.apply(simd, flat).first().copied().unwrap_or(0.0);
        (logits, value)
    }
}

impl Head {
    #[inline(always)]
    fn apply<S: Simd>(&self, simd: S, flat: &[f32]) -> Vec<f32> {
        let (xs, x_tail) = S::as_simd_f32s(flat);
        self.weight
            .chunks_exact(flat.len())
            .zip(&self.bias)
            .map(|(row, b)| {
                let (ws, w_tail) = S::as_simd_f32s(row);
                let mut acc = simd.splat_f32s(0.0);
                for (x, w) in xs.iter().zip(ws) {
                    acc = simd.mul_add_e_f32s(*x, *w, acc);
                }
                let tail: f32 = x_tail.iter().zip(w_tail).map(|(x, w)| x * w).sum();
                simd.reduce_sum_f32s(acc) + tail + b
            })
            .collect()
    }
}
