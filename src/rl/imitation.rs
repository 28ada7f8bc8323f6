//! Imitation of a teacher (DAgger): the loss of a minibatch against the teacher's labels
//! (cross-entropy, or with `Ties::Any` the log of the probability the good moves get together),
//! its states turned by the chip's symmetries when asked, and the annealed learning rate. The
//! epochs are the PPO update's (`rl::update`).

use super::config::Ties;
use super::device::{tensor2, tensor4};
use super::encode::ObsShape;
use super::ppo::Trainer;
use super::rollout::Rollout;
use super::symmetry::Symmetry;
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use rand::Rng;

/// The imitation loss of a batch of action `logits` against the teacher's `labels` (each row
/// sums to the state's weight): the cross-entropy to the labels, or with [`Ties::Any`] minus the
/// log of the probability the labelled actions get together, times the state's weight.
pub(super) fn imitation_loss(logits: Tensor<2>, labels: Tensor<2>, ties: Ties) -> Tensor<1> {
    let log_p = log_softmax(logits, 1);
    if ties != Ties::Any {
        return (log_p * labels).sum_dim(1).mean().neg();
    }
    let weight = labels.clone().sum_dim(1);
    let good = log_p.mask_fill(labels.lower_equal_elem(0.0), -1e4);
    let top = good.clone().max_dim(1);
    let log_good = (good - top.clone()).exp().sum_dim(1).log() + top;
    (log_good * weight).mean().neg()
}

impl Trainer {
    /// One minibatch of imitation: cross-entropy to the teacher's distribution (each row scaled
    /// by its state's weight) plus the value loss on the rollout's returns (so PPO starts from a
    /// fitted critic).
    pub(super) fn imitate(&mut self, idx: &[usize], r: &Rollout, shape: ObsShape) {
        let (b, na) = (idx.len(), self.model.actions());
        let (o, t) = self.imitation_batch(idx, &r.obs, shape, &r.targets);
        let d = &self.device;
        let ret: Vec<f32> = idx.iter().map(|&i| r.ret[i]).collect();
        let x = tensor4(o, [b, shape.channels, shape.height, shape.width], d);
        let (logits, value) = self.model.forward_train(x);
        let ce = imitation_loss(logits, tensor2(t, [b, na], d), self.cfg.ties);
        let value_loss = (value - tensor2(ret, [b, 1], d)).powf_scalar(2.0).mean();
        let loss = ce + value_loss.mul_scalar(self.cfg.value_coef);
        let grads = self.gradients(loss);
        self.model = self.optim.step(self.imitation_lr(), self.model.clone(), grads);
    }

    /// The observations and teacher labels of transitions `idx` for one imitation minibatch,
    /// each turned by a symmetry drawn at random when `symmetries` is set.
    pub(super) fn imitation_batch(
        &mut self,
        idx: &[usize],
        obs: &[f32],
        shape: ObsShape,
        targets: &[f32],
    ) -> (Vec<f32>, Vec<f32>) {
        let (obs_len, na) = (shape.len(), self.model.actions());
        let (mut o, mut t) = (vec![0f32; idx.len() * obs_len], vec![0f32; idx.len() * na]);
        let rows = o.chunks_exact_mut(obs_len).zip(t.chunks_exact_mut(na));
        for (&i, (dst_o, dst_t)) in idx.iter().zip(rows) {
            let (src_o, src_t) = (&obs[i * obs_len..(i + 1) * obs_len], &targets[i * na..(i + 1) * na]);
            if self.cfg.symmetries {
                let sym = Symmetry::ALL[self.rng.random_range(0..Symmetry::ALL.len())];
                sym.apply(shape, src_o, dst_o);
                sym.turn_label(src_t, dst_t);
            } else {
                dst_o.copy_from_slice(src_o);
                dst_t.copy_from_slice(src_t);
            }
        }
        (o, t)
    }

    /// The imitation learning rate now: `imitate_lr`, or on the line from it to `imitate_lr_end`
    /// by the share of the imitation phase done.
    pub(super) fn imitation_lr(&self) -> f64 {
        let start = self.cfg.imitate_lr;
        match self.cfg.imitate_lr_end {
            Some(end) if self.spec.imitate_steps > 0 => {
                let done = (self.steps_done as f64 / self.spec.imitate_steps as f64).min(1.0);
                start + (end - start) * done
            }
            _ => start,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::device::{infer_device, to_vec};
    use crate::rl::policy::ACTIONS;
    use crate::rl::ppo::test_trainer;

    #[test]
    fn an_imitation_batch_shows_each_state_in_all_eight_orientations_only_when_asked() {
        let mut t = test_trainer(None);
        let shape = t.obs_shape();
        let obs = t.envs[0].observation().to_vec();
        let label = t.envs[0].teacher();
        let idx = vec![0; 64];
        let (plain_o, plain_t) = t.imitation_batch(&idx, &obs, shape, &label);
        assert!(plain_o.chunks(obs.len()).all(|row| row == obs.as_slice()));
        assert!(plain_t.chunks(label.len()).all(|row| row == label.as_slice()));
        t.cfg.symmetries = true;
        let (o, l) = t.imitation_batch(&idx, &obs, shape, &label);
        let mut seen = [false; 8];
        for (row, row_label) in o.chunks(obs.len()).zip(l.chunks(label.len())) {
            let k = Symmetry::ALL
                .iter()
                .position(|sym| {
                    let (mut turned, mut turned_label) = (vec![0f32; obs.len()], [0f32; ACTIONS]);
                    sym.apply(shape, &obs, &mut turned);
                    sym.turn_label(&label, &mut turned_label);
                    turned == row && turned_label == row_label
                })
                .expect("a row is the state turned by one symmetry, its label alike");
            seen[k] = true;
        }
        assert_eq!(seen, [true; 8], "64 draws leave out an orientation");
    }
    #[test]
    fn the_imitation_rate_anneals_linearly_over_the_imitation_phase_only_when_asked() {
        let mut t = test_trainer(Some(1e-5));
        let mut constant = test_trainer(None);
        for (done, want) in [(0, 1e-3), (500, 5.05e-4), (1000, 1e-5), (3000, 1e-5)] {
            t.steps_done = done;
            constant.steps_done = done;
            assert!((t.imitation_lr() - want).abs() < 1e-12, "{done}: {}", t.imitation_lr());
            assert_eq!(constant.imitation_lr(), 1e-3);
        }
    }
    #[test]
    fn first_ties_put_the_whole_label_on_the_first_good_move_and_uniform_ties_keep_the_teacher() {
        assert_eq!(Ties::First.label([0.5, 0.0, 0.5, 0.0]), [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(Ties::First.label([0.0, 0.0, 0.5, 0.5]), [0.0, 0.0, 1.0, 0.0]);
        assert_eq!(Ties::First.label([0.0, 1.0, 0.0, 0.0]), [0.0, 1.0, 0.0, 0.0]);
        assert_eq!(Ties::Uniform.label([0.0, 0.0, 0.5, 0.5]), [0.0, 0.0, 0.5, 0.5]);
    }
    #[test]
    fn any_ties_cost_nothing_for_a_sure_good_move_where_uniform_ties_cost_the_split() {
        let d = infer_device();
        let logits = || tensor2(vec![20.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [2, 4], &d);
        let labels = || tensor2(vec![0.5, 0.5, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0], [2, 4], &d);
        let loss = |ties| to_vec(imitation_loss(logits(), labels(), ties))[0];
        // Row 1: all on a good move. Row 2 (weight 2): uniform over four, one of them good.
        let any = (0.0 + 2.0 * 4f32.ln()) / 2.0;
        assert!(
            (loss(Ties::Any) - any).abs() < 1e-4,
            "{} against {any}",
            loss(Ties::Any)
        );
        let uniform = (0.5 * 20.0 + 2.0 * 4f32.ln()) / 2.0;
        assert!((loss(Ties::Uniform) - uniform).abs() < 1e-3, "{}", loss(Ties::Uniform));
    }
}
