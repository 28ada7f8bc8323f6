//! The Table 1 policy network run natively: when an ONNX policy is exactly that network (three
//! blocks of two 3×3 convolutions with ReLU and a 2×2 pool, then the logits and value heads),
//! its weights are taken out of the file and run here on channels-last maps with weights packed
//! once, Winograd convolutions on the large maps and the pools fused into them, in one SIMD
//! dispatch per decision; after the first, a decision allocates only the logits it returns.
//! Anything else stays with tract, and so does this path unless it agrees with tract on the
//! loaded file (`Policy::parse` checks).

mod conv;
mod gemm;
mod onnx;

use crate::rl::encode::ObsShape;
use conv::{Conv3x3, Map, Scratch, pooled};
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
            conv.run(simd, Map { data: a, h, w }, scratch, b);
            std::mem::swap(a, b);
            if conv.pool {
                (h, w) = (pooled(h), pooled(w));
            }
        }
        let flat: &[f32] = a;
        let logits = net.logits.apply(simd, flat);
        let value = net.value.apply(simd, flat).next().unwrap_or(0.0);
        (logits.collect(), value)
    }
}

impl Head {
    #[inline(always)]
    fn apply<'a, S: Simd>(&'a self, simd: S, flat: &'a [f32]) -> impl Iterator<Item = f32> + 'a {
        let (xs, x_tail) = S::as_simd_f32s(flat);
        self.weight
            .chunks_exact(flat.len())
            .zip(&self.bias)
            .map(move |(row, b)| {
                let (ws, w_tail) = S::as_simd_f32s(row);
                let mut acc = simd.splat_f32s(0.0);
                for (x, w) in xs.iter().zip(ws) {
                    acc = simd.mul_add_e_f32s(*x, *w, acc);
                }
                let tail: f32 = x_tail.iter().zip(w_tail).map(|(x, w)| x * w).sum();
                simd.reduce_sum_f32s(acc) + tail + b
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tract_onnx::prelude::Framework;

    fn outputs<S: Simd>(simd: S, net: &NativeNet, obs: &[f32]) -> (Vec<f32>, f32) {
        let buffers = &mut Buffers::default();
        simd.vectorize(Forward { net, obs, buffers })
    }

    /// The scalar path (a machine without AVX2 or NEON) and each x86 path this machine has give
    /// the same outputs, with the weights packed for each one's width.
    #[test]
    fn every_instruction_set_gives_the_same_outputs() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/models/rl-10x10.onnx");
        let bytes = std::fs::read(path).expect("the shipped 10x10 model");
        let proto = tract_onnx::onnx()
            .proto_model_for_read(&mut &bytes[..])
            .expect("decodes");
        let shape = ObsShape {
            channels: 3,
            height: 10,
            width: 10,
        };
        let obs: Vec<f32> = (0..shape.len()).map(|i| f32::from(u8::from(i % 7 == 0))).collect();
        let scalar = onnx::recognise_for(&proto, shape, 1).expect("recognised");
        let (want, want_value) = outputs(pulp::Scalar::new(), &scalar, &obs);
        let dispatched = recognise(&proto, shape).expect("recognised");
        let mut others = vec![("dispatched", dispatched.evaluate(&obs))];
        #[cfg(target_arch = "x86_64")]
        {
            if let Some(v3) = pulp::x86::V3::try_new() {
                let net = onnx::recognise_for(&proto, shape, 8).expect("recognised");
                others.push(("AVX2", outputs(v3, &net, &obs)));
            }
            if let Some(v4) = pulp::x86::V4::try_new() {
                let net = onnx::recognise_for(&proto, shape, 16).expect("recognised");
                others.push(("AVX-512", outputs(v4, &net, &obs)));
            }
        }
        for (name, (logits, value)) in others {
            let close = |a: f32, b: f32| (a - b).abs() < 1e-4 * (1.0 + b.abs());
            assert!(
                logits.iter().zip(&want).all(|(a, b)| close(*a, *b)) && close(value, want_value),
                "{name}: {logits:?} {value} against scalar {want:?} {want_value}"
            );
        }
    }
}
