//! The policy network of the paper's Table 1 (burn): conv32, conv32, maxpool, conv64, conv64,
//! maxpool, conv128, conv128, maxpool (3×3 kernels, padding 1, ReLU; pools 2×2 in ceil mode so a
//! 5×5 chip works), then linear heads for 4 action logits and a state value.

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Initializer, Linear, LinearConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::relu;

/// Number of actions (N, S, E, W).
pub const ACTIONS: usize = 4;

/// Side of the feature map after the three ceil-mode pools.
pub fn pooled_side(size: usize) -> usize {
    size.div_ceil(2).div_ceil(2).div_ceil(2)
}

/// The actor-critic network.
#[derive(Module, Debug)]
pub struct PolicyNet {
    c1: Conv2d,
    c2: Conv2d,
    c3: Conv2d,
    c4: Conv2d,
    c5: Conv2d,
    c6: Conv2d,
    pool: MaxPool2d,
    logits: Linear,
    value: Linear,
}

/// A 3×3 convolution initialised as stable-baselines initialises its CNN: He-scaled weights
/// (gain √2, so the signal keeps its size through the ReLUs) and zero biases. burn's default
/// (PyTorch's: gain 1/√3, biases drawn like weights) shrinks the sparse one-hot input's signal
/// under the biases' constant pattern layer by layer, and training then sat at the uniform
/// policy for hundreds of updates before it moved.
fn conv(cin: usize, cout: usize, device: &Device) -> Conv2d {
    let mut c = Conv2dConfig::new([cin, cout], [3, 3])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .with_initializer(Initializer::KaimingNormal {
            gain: std::f64::consts::SQRT_2,
            fan_out_only: false,
        })
        .init(device);
    c.bias = c.bias.map(|b| Param::from_tensor(b.val().zeros_like()));
    c
}

impl PolicyNet {
    /// A freshly initialised network for `channels`×`size`×`size` observations.
    pub fn new(channels: usize, size: usize, device: &Device) -> Self {
        let flat = 128 * pooled_side(size) * pooled_side(size);
        Self {
            c1: conv(channels, 32, device),
            c2: conv(32, 32, device),
            c3: conv(32, 64, device),
            c4: conv(64, 64, device),
            c5: conv(64, 128, device),
            c6: conv(128, 128, device),
            pool: MaxPool2dConfig::new([2, 2])
                .with_strides([2, 2])
                .with_ceil_mode(true)
                .init(),
            // As stable-baselines: a policy head with tiny weights, so the first policy is near
            // uniform and explores (burn applies the initializer to the bias too, so a normal
            // distribution rather than SB3's orthogonal one).
            logits: LinearConfig::new(flat, ACTIONS)
                .with_initializer(Initializer::Normal { mean: 0.0, std: 0.01 })
                .init(device),
            value: LinearConfig::new(flat, 1).init(device),
        }
    }

    /// Action logits `[batch, 4]` and values `[batch, 1]` for observations `[batch, C, H, W]`.
    pub fn forward(&self, x: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        let x = self.pool.forward(relu(self.c2.forward(relu(self.c1.forward(x)))));
        let x = self.pool.forward(relu(self.c4.forward(relu(self.c3.forward(x)))));
        let x = self.pool.forward(relu(self.c6.forward(relu(self.c5.forward(x)))));
        let [b, c, h, w] = x.dims();
        let x = x.reshape([b, c * h * w]);
        (self.logits.forward(x.clone()), self.value.forward(x))
    }
}
