//! The policy network of the paper's Table 1 (burn): conv32, conv32, maxpool, conv64, conv64,
//! maxpool, conv128, conv128, maxpool (3×3 kernels, padding 1, ReLU; pools 2×2 in ceil mode so a
//! 5×5 chip works), then linear heads for 4 action logits and a state value.

use super::conv::conv_block;
use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Initializer, Linear, LinearConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::TensorData;
use burn::tensor::activation::relu;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// Number of actions (N, S, E, W).
pub const ACTIONS: usize = 4;

/// The greedy action for `logits`: the index of the largest (the last of exact ties; 0 for none).
pub fn greedy_action(logits: &[f32]) -> usize {
    (0..logits.len())
        .max_by(|x, y| logits[*x].total_cmp(&logits[*y]))
        .unwrap_or(0)
}

/// Whether the greedy choice of `logits` is one the teacher's distribution allows.
pub fn greedy_agrees(logits: &[f32], teacher: &[f32; ACTIONS]) -> bool {
    teacher.get(greedy_action(logits)).is_some_and(|&p| p > 0.0)
}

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
    /// The fully connected ReLU layer between the last pool and the heads, if any.
    hidden: Option<Linear>,
    logits: Linear,
    value: Linear,
}

/// Seeded draws for the initial weights, so a run's network depends on its seed alone (burn's
/// own generator is one process-wide stream that parallel runs and tests share).
struct Draws(Pcg64Mcg);

impl Draws {
    /// `n` normal values with standard deviation `std` (Box–Muller).
    fn normal(&mut self, n: usize, std: f64) -> Vec<f32> {
        (0..n)
            .map(|_| {
                let u: f64 = 1.0 - self.0.random::<f64>();
                let v: f64 = self.0.random();
                (std * (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()) as f32
            })
            .collect()
    }

    /// `n` values uniform on ±`bound`.
    fn uniform(&mut self, n: usize, bound: f64) -> Vec<f32> {
        (0..n)
            .map(|_| (bound * (2.0 * self.0.random::<f64>() - 1.0)) as f32)
            .collect()
    }
}

/// A parameter tensor of `shape` holding `values`.
fn param<const D: usize>(values: Vec<f32>, shape: [usize; D], device: &Device) -> Param<Tensor<D>> {
    Param::from_tensor(Tensor::from_data(TensorData::new(values, shape), device))
}

/// A 3×3 convolution initialised as stable-baselines initialises its CNN: He-scaled weights
/// (normal, gain √2 over the fan-in, so the signal keeps its size through the ReLUs) and zero
/// biases. burn's default (PyTorch's: gain 1/√3, biases drawn like weights) shrinks the sparse
/// one-hot input's signal under the biases' constant pattern layer by layer, and training then sat
/// at the uniform policy for hundreds of updates before it moved.
fn conv(cin: usize, cout: usize, draws: &mut Draws, device: &Device) -> Conv2d {
    let mut c = Conv2dConfig::new([cin, cout], [3, 3])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .with_initializer(Initializer::Zeros)
        .init(device);
    let fan_in = cin * 9;
    let std = std::f64::consts::SQRT_2 / (fan_in as f64).sqrt();
    c.weight = param(draws.normal(cout * fan_in, std), [cout, cin, 3, 3], device);
    c.bias = Some(param(vec![0.0; cout], [cout], device));
    c
}

/// A linear layer `d_in → d_out` whose weights and bias come from `draw(count)`.
fn linear(d_in: usize, d_out: usize, mut draw: impl FnMut(usize) -> Vec<f32>, device: &Device) -> Linear {
    let mut l = LinearConfig::new(d_in, d_out)
        .with_initializer(Initializer::Zeros)
        .init(device);
    l.weight = param(draw(d_in * d_out), [d_in, d_out], device);
    l.bias = Some(param(draw(d_out), [d_out], device));
    l
}

impl PolicyNet {
    /// A freshly initialised network for `channels`×`size`×`size` observations, its weights drawn
    /// from `seed`.
    pub fn new(channels: usize, size: usize, seed: u64, device: &Device) -> Self {
        Self::with_action_count(channels, size, ACTIONS, seed, device)
    }

    /// A freshly initialised network with `actions` action logits (a team's policies have a
    /// fifth, stay).
    pub fn with_action_count(channels: usize, size: usize, actions: usize, seed: u64, device: &Device) -> Self {
        Self::with_layout(channels, size, actions, 0, seed, device)
    }

    /// A freshly initialised network with a fully connected ReLU layer of `hidden` units
    /// between the last pool and the heads (0: none, the same network as [`Self::new`]).
    pub fn with_hidden(channels: usize, size: usize, hidden: usize, seed: u64, device: &Device) -> Self {
        Self::with_layout(channels, size, ACTIONS, hidden, seed, device)
    }

    /// A freshly initialised network with `actions` action logits and a hidden layer of
    /// `hidden` units (0: none).
    pub fn with_layout(
        channels: usize,
        size: usize,
        actions: usize,
        hidden: usize,
        seed: u64,
        device: &Device,
    ) -> Self {
        let flat = 128 * pooled_side(size) * pooled_side(size);
        let mut draws = Draws(Pcg64Mcg::seed_from_u64(seed));
        let c1 = conv(channels, 32, &mut draws, device);
        let c2 = conv(32, 32, &mut draws, device);
        let c3 = conv(32, 64, &mut draws, device);
        let c4 = conv(64, 64, &mut draws, device);
        let c5 = conv(64, 128, &mut draws, device);
        let c6 = conv(128, 128, &mut draws, device);
        // Drawn after the convolutions and only when asked for, so a network without it draws
        // what it always drew. He-scaled like the convolutions, zero biases.
        let hidden_layer = (hidden > 0).then(|| {
            let std = std::f64::consts::SQRT_2 / (flat as f64).sqrt();
            let mut layer = linear(flat, hidden, |n| vec![0.0; n], device);
            layer.weight = param(draws.normal(flat * hidden, std), [flat, hidden], device);
            layer
        });
        let flat = if hidden > 0 { hidden } else { flat };
        // As stable-baselines: a policy head with tiny weights, so the first policy is near
        // uniform and explores (normal weights and bias rather than SB3's orthogonal ones).
        let logits = linear(flat, actions, |n| draws.normal(n, 0.01), device);
        // The value head as PyTorch's default: uniform on ±1/√fan-in.
        let bound = 1.0 / (flat as f64).sqrt();
        let value = linear(flat, 1, |n| draws.uniform(n, bound), device);
        Self {
            c1,
            c2,
            c3,
            c4,
            c5,
            c6,
            pool: MaxPool2dConfig::new([2, 2])
                .with_strides([2, 2])
                .with_ceil_mode(true)
                .init(),
            hidden: hidden_layer,
            logits,
            value,
        }
    }

    /// Action logits `[batch, 4]` and values `[batch, 1]` for observations `[batch, C, H, W]`.
    pub fn forward(&self, x: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        self.run(x)
    }

    /// The same as [`Self::forward`], each block through [`conv_block`] so that training on
    /// libtorch takes libtorch's gradients; export and inference use `forward`.
    pub fn forward_train(&self, x: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        let block = |a: &Conv2d, b: &Conv2d, x: Tensor<4>| match (&a.bias, &b.bias) {
            (Some(ab), Some(bb)) => conv_block(x, a.weight.val(), ab.val(), b.weight.val(), bb.val()),
            _ => self.pool.forward(relu(b.forward(relu(a.forward(x))))),
        };
        let x = block(&self.c1, &self.c2, x);
        let x = block(&self.c3, &self.c4, x);
        self.heads(block(&self.c5, &self.c6, x))
    }

    /// The network's layers in burn.
    fn run(&self, x: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        let layer = |c: &Conv2d, x: Tensor<4>| relu(c.forward(x));
        let x = self.pool.forward(layer(&self.c2, layer(&self.c1, x)));
        let x = self.pool.forward(layer(&self.c4, layer(&self.c3, x)));
        self.heads(self.pool.forward(layer(&self.c6, layer(&self.c5, x))))
    }

    /// The logit and value heads on the last block's features `[batch, 128, h, w]`.
    fn heads(&self, x: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        let [b, c, h, w] = x.dims();
        let x = x.reshape([b, c * h * w]);
        let x = match &self.hidden {
            Some(layer) => relu(layer.forward(x)),
            None => x,
        };
        (self.logits.forward(x.clone()), self.value.forward(x))
    }

    /// Units of the fully connected layer before the heads (0: none).
    pub fn hidden_units(&self) -> usize {
        self.hidden.as_ref().map_or(0, |l| l.weight.val().dims()[1])
    }

    /// Action logits the network gives.
    pub fn actions(&self) -> usize {
        self.logits.weight.val().dims()[1]
    }

    /// The same network with `actions` action logits: the logits it had, and new ones with zero
    /// weights and bias (how a team's policies gain the stay action on a warm start).
    pub fn with_more_actions(mut self, actions: usize) -> Self {
        let [d_in, old] = self.logits.weight.val().dims();
        let device = self.logits.weight.val().device();
        let w: Vec<f32> = self
            .logits
            .weight
            .val()
            .into_data()
            .try_into_vec::<f32>()
            .unwrap_or_default();
        let mut new = vec![0f32; d_in * actions];
        for r in 0..d_in {
            for c in 0..old.min(actions) {
                new[r * actions + c] = w[r * old + c];
            }
        }
        self.logits.weight = param(new, [d_in, actions], &device);
        if let Some(b) = self.logits.bias.take() {
            let mut bias: Vec<f32> = b.val().into_data().try_into_vec::<f32>().unwrap_or_default();
            bias.resize(actions, 0.0);
            self.logits.bias = Some(param(bias, [actions], &device));
        }
        self
    }

    /// The same network taking `channels` input channels: input channel `k` of this network
    /// becomes channel `map[k]`, the new channels start with zero weights, so the widened network
    /// computes exactly what this one did until training moves those weights (how a team's
    /// policies start from a single-droplet policy).
    pub fn widened(mut self, channels: usize, map: &[usize]) -> Self {
        let [cout, cin, kh, kw] = self.c1.weight.val().dims();
        let device = self.c1.weight.val().device();
        let old: Vec<f32> = self
            .c1
            .weight
            .val()
            .into_data()
            .try_into_vec::<f32>()
            .unwrap_or_default();
        let taps = kh * kw;
        let mut new = vec![0f32; cout * channels * taps];
        for o in 0..cout {
            for (k, &to) in map.iter().enumerate().take(cin) {
                if to < channels {
                    let src = (o * cin + k) * taps;
                    let dst = (o * channels + to) * taps;
                    new[dst..dst + taps].copy_from_slice(&old[src..src + taps]);
                }
            }
        }
        self.c1.weight = param(new, [cout, channels, kh, kw], &device);
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_greedy_move_agrees_with_the_teacher_only_when_the_teacher_allows_it() {
        assert!(greedy_agrees(&[0.1, 2.0, 0.3, 0.0], &[0.5, 0.5, 0.0, 0.0]));
        assert!(!greedy_agrees(&[0.1, 2.0, 0.3, 0.0], &[0.5, 0.0, 0.5, 0.0]));
    }

    #[test]
    fn a_widened_network_computes_what_the_original_did() {
        let device = Device::flex();
        let net = PolicyNet::new(3, 6, 4, &device);
        let obs: Vec<f32> = (0..3 * 36).map(|i| ((i * 7) % 5) as f32 / 4.0).collect();
        let x = Tensor::<4>::from_data(TensorData::new(obs.clone(), [1, 3, 6, 6]), &device);
        let (want, _) = net.forward(x);
        let wide = net.widened(5, &[0, 1, 2]);
        // The new channels hold anything: their weights start at zero.
        let mut obs5 = obs;
        obs5.extend((0..2 * 36).map(|i| (i % 3) as f32));
        let x = Tensor::<4>::from_data(TensorData::new(obs5, [1, 5, 6, 6]), &device);
        let (got, _) = wide.forward(x);
        let (want, got): (Vec<f32>, Vec<f32>) = (
            want.into_data().try_into_vec().unwrap_or_default(),
            got.into_data().try_into_vec().unwrap_or_default(),
        );
        assert_eq!(want.len(), 4);
        for (a, b) in want.iter().zip(&got) {
            assert!((a - b).abs() < 1e-5, "{want:?} vs {got:?}");
        }
    }

    #[test]
    fn the_greedy_action_is_the_largest_logit_the_last_of_ties_and_0_for_none() {
        assert_eq!(greedy_action(&[0.1, 2.0, 0.3, -1.0]), 1);
        assert_eq!(greedy_action(&[1.0, 0.0, 1.0, 0.0]), 2);
        assert_eq!(greedy_action(&[]), 0);
    }

    #[test]
    fn no_hidden_layer_is_the_table_1_network_and_a_hidden_one_changes_only_the_heads_input() {
        let device = Device::flex();
        let obs: Vec<f32> = (0..3 * 36).map(|i| ((i * 5) % 7) as f32 / 6.0).collect();
        let run = |net: &PolicyNet| -> Vec<f32> {
            let x = Tensor::<4>::from_data(TensorData::new(obs.clone(), [1, 3, 6, 6]), &device);
            net.forward(x).0.into_data().try_into_vec().unwrap_or_default()
        };
        let plain = PolicyNet::new(3, 6, 4, &device);
        assert_eq!(run(&PolicyNet::with_hidden(3, 6, 0, 4, &device)), run(&plain));
        let wide = PolicyNet::with_hidden(3, 6, 16, 4, &device);
        assert_eq!((plain.hidden_units(), wide.hidden_units()), (0, 16));
        assert_eq!(wide.c1.weight.val().into_data(), plain.c1.weight.val().into_data());
        assert_eq!(wide.logits.weight.val().dims(), [16, ACTIONS]);
        let logits = run(&wide);
        assert_eq!(logits.len(), ACTIONS);
        assert!(
            logits.iter().all(|l| l.is_finite()) && logits != run(&plain),
            "{logits:?}"
        );
    }
}
