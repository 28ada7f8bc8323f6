//! The one PPO update of the learning side, used by `dmfb train`, the team trainer and
//! `rl-online` alike: shuffled epochs of minibatches over a [`Rollout`], the clipped surrogate
//! with the value loss and the entropy bonus, gradients clipped to [`MAX_GRAD_NORM`], and an
//! early stop once the policy's KL from the acting policy passes `target_kl`. Imitation runs
//! through the same epochs with its own minibatch loss (`rl::imitation`).

use super::config::{GradClip, MAX_GRAD_NORM};
use super::device::{infer_device, tensor2, tensor4, to_vec};
use super::encode::ObsShape;
use super::ppo::Trainer;
use super::rollout::Rollout;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::activation::{log_softmax, softmax};
use rand::Rng;

/// The largest |log π_new − log π_old| a PPO ratio is computed from (e^20 ≈ 5·10⁸, far past
/// the clip range, finite in f32).
const MAX_LOG_RATIO: f32 = 20.0;

/// What an update fits the network to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Lesson {
    /// PPO's clipped surrogate on the rollout's advantages.
    Ppo,
    /// Cross-entropy to the rollout's teacher targets.
    Imitation,
}

impl Trainer {
    /// Adam without weight decay, clipping each tensor's gradient to norm 0.5 unless `clip` is global
    /// (then [`Trainer`] clips before the step).
    pub(super) fn optimiser(clip: GradClip) -> burn::optim::ModuleOptimizer {
        let per_tensor =
            (clip == GradClip::PerTensor).then_some(burn::grad_clipping::GradientClippingConfig::Norm(MAX_GRAD_NORM));
        AdamWConfig::new()
            .with_weight_decay(0.0)
            .with_grad_clipping(per_tensor)
            .init()
    }

    /// `epochs` passes of PPO updates over transitions gathered outside the trainer's own
    /// environments (their observations must have the trainer's shape).
    pub fn learn(&mut self, r: &Rollout) {
        self.train_on(r, Lesson::Ppo);
    }

    /// `epochs` passes of imitation over transitions gathered elsewhere: cross-entropy to
    /// `r.targets` (one teacher distribution over the network's actions per transition) and the
    /// value loss on `r.ret`.
    pub fn learn_imitation(&mut self, r: &Rollout) {
        self.train_on(r, Lesson::Imitation);
    }

    /// `epochs` shuffled passes of minibatch updates over `r`; PPO stops early once the policy's
    /// KL passes `target_kl`. A rollout of the wrong shape is ignored.
    fn train_on(&mut self, r: &Rollout, lesson: Lesson) {
        let shape = self.obs_shape();
        let n = r.len();
        let targets_ok = lesson == Lesson::Ppo || r.targets.len() == n * self.model.actions();
        if n == 0 || r.obs.len() != n * shape.len() || !targets_ok {
            return;
        }
        let mut order: Vec<usize> = (0..n).collect();
        for _ in 0..self.cfg.epochs {
            self.shuffle(&mut order);
            for chunk in order.chunks(self.cfg.batch) {
                match lesson {
                    Lesson::Ppo => self.update(chunk, r, shape),
                    Lesson::Imitation => self.imitate(chunk, r, shape),
                }
            }
            let stop = |limit| self.approx_kl(&r.obs, &r.actions, &r.logps, shape) > limit;
            if lesson == Lesson::Ppo && self.cfg.target_kl.is_some_and(stop) {
                break;
            }
        }
        self.steps_done += n as u64;
    }

    /// One PPO minibatch: transitions `idx` of `r`, advantages normalised within the batch.
    fn update(&mut self, idx: &[usize], r: &Rollout, shape: ObsShape) {
        let (b, obs_len) = (idx.len(), shape.len());
        let d = &self.device;
        let na = self.model.actions();
        let mut o = Vec::with_capacity(b * obs_len);
        let mut onehot = vec![0f32; b * na];
        let (mut old, mut a, mut ret) = (Vec::with_capacity(b), Vec::with_capacity(b), Vec::with_capacity(b));
        for (k, &i) in idx.iter().enumerate() {
            o.extend_from_slice(&r.obs[i * obs_len..(i + 1) * obs_len]);
            onehot[k * na + r.actions[i]] = 1.0;
            old.push(r.logps[i]);
            a.push(r.adv[i]);
            ret.push(r.ret[i]);
        }
        let mean = a.iter().sum::<f32>() / b as f32;
        let std = (a.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / b as f32).sqrt() + 1e-8;
        let a: Vec<f32> = a.iter().map(|x| (x - mean) / std).collect();
        let x = tensor4(o, [b, shape.channels, shape.height, shape.width], d);
        let (logits, value) = self.model.forward_train(x);
        let logp_all = log_softmax(logits.clone(), 1);
        let logp = (logp_all.clone() * tensor2(onehot, [b, na], d)).sum_dim(1);
        // The log-ratio is bounded before exp: a move the behaviour policy had all but ruled
        // out (the revisit guard's pick at log-probability −90) must not overflow f32 into an
        // infinite ratio and NaN weights.
        let ratio = (logp - tensor2(old, [b, 1], d))
            .clamp(-MAX_LOG_RATIO, MAX_LOG_RATIO)
            .exp();
        let adv = tensor2(a, [b, 1], d);
        let s1 = ratio.clone() * adv.clone();
        let s2 = ratio.clamp(1.0 - self.cfg.clip, 1.0 + self.cfg.clip) * adv;
        let policy_loss = s1.min_pair(s2).mean().neg();
        let value_loss = (value - tensor2(ret, [b, 1], d)).powf_scalar(2.0).mean();
        let entropy = (softmax(logits, 1) * logp_all).sum_dim(1).mean().neg();
        let loss = policy_loss + value_loss.mul_scalar(self.cfg.value_coef) - entropy.mul_scalar(self.cfg.entropy);
        let grads = self.gradients(loss);
        self.model = self.optim.step(self.cfg.lr, self.model.clone(), grads);
    }

    /// The loss's gradients for the model, clipped globally when so configured (per tensor,
    /// the optimiser clips them).
    pub(super) fn gradients(&self, loss: Tensor<1>) -> GradientsParams {
        let mut grads = GradientsParams::from_grads(loss.backward(), &self.model);
        if self.cfg.grad_clip == GradClip::Global {
            super::clip::clip_global_norm(&mut grads, &self.model, MAX_GRAD_NORM);
        }
        grads
    }

    /// Shuffles minibatch indices in place (Fisher–Yates on the trainer's seeded RNG).
    fn shuffle(&mut self, order: &mut [usize]) {
        for i in (1..order.len()).rev() {
            let j = self.rng.random_range(0..=i);
            order.swap(i, j);
        }
    }

    /// Mean of (old − new) log-probability of the taken actions (approximate KL from the
    /// policy that acted), evaluated in chunks of 256.
    pub fn approx_kl(&self, obs: &[f32], actions: &[usize], logps: &[f32], shape: ObsShape) -> f32 {
        let plain = infer_device();
        let m = self.model.valid();
        let len = shape.len();
        let mut total = 0f32;
        for start in (0..actions.len()).step_by(256) {
            let end = (start + 256).min(actions.len());
            let (logits, _) = m.forward(tensor4(
                obs[start * len..end * len].to_vec(),
                [end - start, shape.channels, shape.height, shape.width],
                &plain,
            ));
            let l = to_vec(logits);
            for (k, i) in (start..end).enumerate() {
                let na = l.len() / (end - start);
                let row = &l[k * na..(k + 1) * na];
                let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let z: f32 = row.iter().map(|x| (x - max).exp()).sum();
                total += logps[i] - (row[actions[i]] - max - z.ln());
            }
        }
        total / actions.len().max(1) as f32
    }
}
