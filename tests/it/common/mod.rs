//! Helpers shared by the learning tests.

use burn::prelude::*;
use dmfb::rl::env::RoutingEnv;
use dmfb::rl::policy::PolicyNet;

/// Over `states` fresh episodes of `env`, the network's mean cross-entropy to the teacher
/// (−Σ teacher·log π) and mean KL(teacher ‖ π) (the same less the teacher's own entropy, which
/// ties between equally good moves give).
pub fn distance_to_teacher(net: &PolicyNet, env: &mut RoutingEnv, states: usize) -> (f64, f64) {
    let shape = env.shape();
    let (mut ce, mut kl) = (0f64, 0f64);
    for _ in 0..states {
        env.reset();
        let obs = Tensor::<4>::from_data(
            burn::tensor::TensorData::new(
                env.observation().to_vec(),
                [1, shape.channels, shape.height, shape.width],
            ),
            &Device::flex(),
        );
        let l: Vec<f32> = net.forward(obs).0.into_data().try_into_vec().expect("logits");
        let max = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let z = l.iter().map(|x| (x - max).exp()).sum::<f32>().ln() + max;
        for (p, x) in env.teacher().iter().zip(&l).filter(|(p, _)| **p > 0.0) {
            ce -= f64::from(p * (x - z));
            kl -= f64::from(p * (x - z - p.ln()));
        }
    }
    (ce / states as f64, kl / states as f64)
}
