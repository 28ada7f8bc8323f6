//! The training network's convolution blocks, as a burn backend extension so that on libtorch
//! their gradients come from libtorch's own backward kernels. burn's generic weight gradient (what
//! burn-tch inherits) is a convolution whose kernel is the whole output gradient, 1.7–2.8× slower
//! per layer than libtorch's at 30×30 (`scripts/conv_weight_grad.py`); `cargo bench --bench
//! train --features train-tch` compares one minibatch both ways. A whole block (two convolutions, their
//! ReLUs, the pool) is one operation, so burn's generic ReLU backward (a mask and a fill) and
//! the per-operation bookkeeping are not paid either. Everywhere else (burn-flex, inference) it
//! is burn's own layers.

// burn-tch, which runs libtorch, is deprecated upstream (as the train-tch feature's notes say);
// the extension's generated dispatch names its backend type.
#![cfg_attr(feature = "train-tch", allow(deprecated))]

use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::ops::ConvOptions;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension};
use burn::prelude::*;

/// Stride 1, padding 1, no dilation, one group: every convolution of the Table 1 network.
pub fn same_3x3() -> ConvOptions<2> {
    ConvOptions::new([1, 1], [1, 1], [1, 1], 1)
}

/// The Table 1 network's 2×2 max pool: stride 2, no padding, ceil mode (so a 5×5 chip works).
pub const POOL: ([usize; 2], [usize; 2], [usize; 2], [usize; 2], bool) = ([2, 2], [2, 2], [0, 0], [1, 1], true);

/// One block of the Table 1 network (two 3×3 "same" convolutions with biases, each followed by
/// a ReLU, then the 2×2 pool), on the backends training runs on.
#[backend_extension(Flex, LibTorch: cfg(feature = "train-tch"), Autodiff)]
pub trait TrainBlock: Backend {
    /// `x` `[B, C, H, W]` through `w1` `[K, C, 3, 3]` + `b1`, ReLU, `w2` `[K, K, 3, 3]` + `b2`,
    /// ReLU, max pool.
    fn conv_block(
        x: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        w2: FloatTensor<Self>,
        b2: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let h = Self::relu(Self::conv2d(x, w1, Some(b1), same_3x3()));
        let h = Self::relu(Self::conv2d(h, w2, Some(b2), same_3x3()));
        let (kernel, stride, padding, dilation, ceil) = POOL;
        Self::max_pool2d(h, kernel, stride, padding, dilation, ceil)
    }
}

impl TrainBlock for Flex {}

impl<C: CheckpointStrategy> TrainBlock for Autodiff<Flex, C> {}

/// The block through the extension: the same values as burn's layers, and on libtorch with
/// autodiff, libtorch's gradients for the whole block.
pub fn conv_block(x: Tensor<4>, w1: Tensor<4>, b1: Tensor<1>, w2: Tensor<4>, b2: Tensor<1>) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as TrainBlock>::conv_block(
        x.into_dispatch(),
        w1.into_dispatch(),
        b1.into_dispatch(),
        w2.into_dispatch(),
        b2.into_dispatch(),
    ))
}

#[cfg(feature = "train-tch")]
mod libtorch {
    //! The libtorch side: the block's forward runs under torch's autograd on leaves that share
    //! the tensors' storage, and the backward asks torch for all five gradients at once, so the
    //! ReLUs, the pool and the convolutions take torch's own backward kernels.

    use super::{POOL, TrainBlock};
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
    use burn::backend::libtorch::TchTensor;
    use burn::backend::tensor::FloatTensor;
    use burn::backend::{Autodiff, LibTorch};

    impl TrainBlock for LibTorch {}

    /// What the backward needs: the block's output in torch's graph and its leaves
    /// (input, then each convolution's weight and bias).
    struct TorchGraph {
        out: tch::Tensor,
        leaves: [tch::Tensor; 5],
    }

    impl Clone for TorchGraph {
        fn clone(&self) -> Self {
            Self {
                out: self.out.shallow_clone(),
                leaves: self.leaves.each_ref().map(|t| t.shallow_clone()),
            }
        }
    }

    impl std::fmt::Debug for TorchGraph {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "TorchGraph({:?})", self.out.size())
        }
    }

    /// The backward step: torch's gradients of Σ out·grad with respect to the leaves.
    #[derive(Debug)]
    struct TorchBlockBackward;

    impl Backward<LibTorch, 5> for TorchBlockBackward {
        type State = TorchGraph;

        fn backward(self, ops: Ops<TorchGraph, 5>, grads: &mut Gradients, _: &mut Checkpointer) {
            let grad = grads.consume::<LibTorch>(&ops.node);
            let TorchGraph { out, leaves } = ops.state;
            let loss = (out * &grad.tensor).sum(tch::Kind::Float);
            let got = tch::Tensor::run_backward(&[loss], &leaves, false, false);
            for (parent, g) in ops.parents.iter().zip(got) {
                if let Some(node) = parent {
                    grads.register::<LibTorch>(node.id, TchTensor::new(g));
                }
            }
        }
    }

    /// A leaf of torch's graph sharing `t`'s storage.
    fn leaf<C: CheckpointStrategy>(t: &FloatTensor<Autodiff<LibTorch, C>>) -> tch::Tensor {
        t.primitive().tensor.detach().set_requires_grad(true)
    }

    /// The block in torch: conv, ReLU, conv, ReLU, pool. The input is laid out channels-last
    /// inside the block (libtorch's CPU convolutions run 1.2–1.4× faster so at 30×30, one
    /// thread) and the output goes back to burn's contiguous layout.
    fn block(l: &[tch::Tensor; 5]) -> tch::Tensor {
        let conv =
            |x: &tch::Tensor, w: &tch::Tensor, b: &tch::Tensor| x.conv2d(w, Some(b), [1, 1], [1, 1], [1, 1], 1).relu();
        let (kernel, stride, padding, dilation, ceil) = POOL;
        let to_i64 = |a: [usize; 2]| a.map(|v| v as i64);
        let x = l[0].permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2]);
        conv(&conv(&x, &l[1], &l[2]), &l[3], &l[4])
            .max_pool2d(to_i64(kernel), to_i64(stride), to_i64(padding), to_i64(dilation), ceil)
            .contiguous()
    }

    impl<C: CheckpointStrategy> TrainBlock for Autodiff<LibTorch, C> {
        fn conv_block(
            x: FloatTensor<Self>,
            w1: FloatTensor<Self>,
            b1: FloatTensor<Self>,
            w2: FloatTensor<Self>,
            b2: FloatTensor<Self>,
        ) -> FloatTensor<Self> {
            match TorchBlockBackward
                .prepare::<C>([x.node(), w1.node(), b1.node(), w2.node(), b2.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(prep) => {
                    let leaves = [&x, &w1, &b1, &w2, &b2].map(leaf::<C>);
                    let out = block(&leaves);
                    let value = TchTensor::new(out.detach());
                    prep.finish(TorchGraph { out, leaves }, value)
                }
                OpsKind::UnTracked(prep) => prep.finish(<LibTorch as TrainBlock>::conv_block(
                    x.into_primitive(),
                    w1.into_primitive(),
                    b1.into_primitive(),
                    w2.into_primitive(),
                    b2.into_primitive(),
                )),
            }
        }
    }
}
