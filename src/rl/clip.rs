//! Gradient clipping by the global norm over every parameter, as PyTorch's `clip_grad_norm_`
//! (what stable-baselines3 applies before each PPO step). burn's own `GradientClipping::Norm`
//! clips each parameter tensor on its own, which changes the direction of the whole step.

use burn::module::{ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;

/// Sum of the squares of every float gradient held for the visited parameters.
struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    sum: f64,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.sum += f64::from(g.square().sum().into_scalar::<f32>());
        }
    }
}

/// Multiplies every visited parameter's gradient by `factor`.
struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}

/// Scales all of `module`'s gradients by one factor so that their global L2 norm is at most
/// `max`; returns the norm before clipping.
pub fn clip_global_norm<M: Module>(grads: &mut GradientsParams, module: &M, max: f32) -> f32 {
    let mut norm = SquaredNorm { grads, sum: 0.0 };
    module.visit(&mut norm);
    let total = norm.sum.sqrt() as f32;
    if total > max && total.is_finite() {
        module.visit(&mut Scale {
            grads,
            factor: max / (total + 1e-6),
        });
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};

    #[test]
    fn every_gradient_shrinks_by_one_factor_to_the_global_limit() {
        let device = Device::flex().autodiff();
        let layer: Linear = LinearConfig::new(3, 2).init(&device);
        let x = Tensor::<2>::from_data([[10.0f32, -20.0, 30.0]], &device);
        let loss = layer.forward(x).sum();
        let mut grads = GradientsParams::from_grads(loss.backward(), &layer);
        let before_w = grads
            .get::<2>(layer.weight.id)
            .map(|t| t.into_data().try_to_vec::<f32>());
        let norm = clip_global_norm(&mut grads, &layer, 0.5);
        // d(sum)/dW = x per output; d/db = 1 per output: norm = sqrt(2·(100+400+900) + 2).
        assert!((norm - (2.0f32 * 1400.0 + 2.0).sqrt()).abs() < 1e-3, "{norm}");
        let after = SquaredNorm {
            grads: &grads,
            sum: 0.0,
        };
        let mut after = after;
        layer.visit(&mut after);
        assert!((after.sum.sqrt() - 0.5).abs() < 1e-4, "{}", after.sum.sqrt());
        let after_w = grads
            .get::<2>(layer.weight.id)
            .map(|t| t.into_data().try_to_vec::<f32>());
        if let (Some(Ok(b)), Some(Ok(a))) = (before_w, after_w) {
            let ratio = a[0] / b[0];
            assert!(b.iter().zip(&a).all(|(b, a)| (a / b - ratio).abs() < 1e-5));
        } else {
            panic!("no weight gradient");
        }
    }
}
