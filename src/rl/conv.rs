//! The training network's 3×3 convolution, as a burn backend extension so that on libtorch its
//! gradients come from libtorch's own convolution backward. burn's generic weight gradient (what
//! burn-tch inherits) is a convolution whose kernel is the whole output gradient, 1.7–2.8× slower
//! per layer than libtorch's at 30×30 (`scripts/conv_weight_grad.py`); `cargo bench --bench
//! train --features train-tch` compares one minibatch both ways. Everywhere else (burn-flex,
//! inference) it is burn's `conv2d`.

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

/// A 3×3 "same" convolution with a bias, on the backends training runs on.
#[backend_extension(Flex, LibTorch: cfg(feature = "train-tch"), Autodiff)]
pub trait TrainConv: Backend {
    /// `x` `[B, C, H, W]` convolved by `weight` `[K, C, 3, 3]`, plus `bias` `[K]`.
    fn conv3x3(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::conv2d(x, weight, Some(bias), same_3x3())
    }
}

impl TrainConv for Flex {}

impl<C: CheckpointStrategy> TrainConv for Autodiff<Flex, C> {}

/// The convolution through the extension: the same values as burn's `conv2d` with
/// [`same_3x3`], and on libtorch with autodiff, libtorch's gradients.
pub fn conv3x3(x: Tensor<4>, weight: Tensor<4>, bias: Tensor<1>) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as TrainConv>::conv3x3(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
    ))
}

#[cfg(feature = "train-tch")]
mod libtorch {
    //! The libtorch side: the forward runs under torch's autograd on leaves that share the
    //! tensors' storage, and the backward asks torch for all three gradients at once.

    use super::{TrainConv, same_3x3};
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
    use burn::backend::libtorch::TchTensor;
    use burn::backend::ops::ModuleOps;
    use burn::backend::tensor::FloatTensor;
    use burn::backend::{Autodiff, LibTorch};

    impl TrainConv for LibTorch {}

    /// What the backward needs: the convolution's output in torch's graph and its leaves
    /// (input, weight, bias).
    struct TorchGraph {
        out: tch::Tensor,
        leaves: [tch::Tensor; 3],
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
    struct TorchConvBackward;

    impl Backward<LibTorch, 3> for TorchConvBackward {
        type State = TorchGraph;

        fn backward(self, ops: Ops<TorchGraph, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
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

    impl<C: CheckpointStrategy> TrainConv for Autodiff<LibTorch, C> {
        fn conv3x3(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>) -> FloatTensor<Self> {
            match TorchConvBackward
                .prepare::<C>([x.node(), weight.node(), bias.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(prep) => {
                    let leaves = [leaf::<C>(&x), leaf::<C>(&weight), leaf::<C>(&bias)];
                    let out = leaves[0].conv2d(&leaves[1], Some(&leaves[2]), [1, 1], [1, 1], [1, 1], 1);
                    let value = TchTensor::new(out.detach());
                    prep.finish(TorchGraph { out, leaves }, value)
                }
                OpsKind::UnTracked(prep) => prep.finish(LibTorch::conv2d(
                    x.into_primitive(),
                    weight.into_primitive(),
                    Some(bias.into_primitive()),
                    same_3x3(),
                )),
            }
        }
    }
}
