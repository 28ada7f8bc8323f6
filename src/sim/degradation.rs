//! Electrode wear: actuation counts and the paper's degradation curves d = τ^⌊n/250⌋ or τ^(2n/c).

use crate::profile::{DegradationModel, SimulatorSpec};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// Per-electrode wear state: which electrodes degrade, their τ and c, counts and cached d.
#[derive(Debug, Clone)]
pub struct Wear {
    model: DegradationModel,
    step: u64,
    degrading: Vec<bool>,
    tau: Vec<f64>,
    c: Vec<f64>,
    counts: Vec<u64>,
    d: Vec<f64>,
}

impl Wear {
    /// Draws which electrodes degrade (`spec.degrade_frac` of them, exactly rounded) and their τ, c.
    pub fn draw(cells: usize, spec: &SimulatorSpec, seed: u64) -> Self {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let k = (spec.degrade_frac * cells as f64).round() as usize;
        // Partial Fisher–Yates: the first k of a shuffled index list degrade.
        let mut idx: Vec<usize> = (0..cells).collect();
        for i in 0..k.min(cells) {
            let j = rng.random_range(i..cells);
            idx.swap(i, j);
        }
        let mut degrading = vec![false; cells];
        for &i in &idx[..k.min(cells)] {
            degrading[i] = true;
        }
        let [tlo, thi] = spec.tau_range;
        let [clo, chi] = spec.c_range;
        let tau = (0..cells)
            .map(|_| if thi > tlo { rng.random_range(tlo..=thi) } else { tlo })
            .collect();
        let c = (0..cells)
            .map(|_| if chi > clo { rng.random_range(clo..=chi) } else { clo })
            .collect();
        Self {
            model: spec.degradation,
            step: u64::from(spec.actuations_per_step.max(1)),
            degrading,
            tau,
            c,
            counts: vec![0; cells],
            d: vec![1.0; cells],
        }
    }

    /// Relative EWOD force of electrode `i` now (1 = healthy).
    pub fn d(&self, i: usize) -> f64 {
        self.d[i]
    }

    /// Whether electrode `i` degrades at all.
    pub fn is_degrading(&self, i: usize) -> bool {
        self.degrading[i]
    }

    /// Actuation counts, row-major.
    pub fn counts(&self) -> &[u64] {
        &self.counts
    }

    /// Records one actuation of electrode `i` and updates its d (under the discrete law only
    /// when the count reaches a new step: d is unchanged in between).
    pub fn actuate(&mut self, i: usize) {
        self.counts[i] += 1;
        if self.model == DegradationModel::Continuous || self.counts[i].is_multiple_of(self.step) {
            self.refresh(i);
        }
    }

    /// Sets electrode `i`'s count to `n` (a chip reopened from the store) and its d to match.
    pub fn set_count(&mut self, i: usize, n: u64) {
        self.counts[i] = n;
        self.refresh(i);
    }

    /// d of electrode `i` at its count.
    fn refresh(&mut self, i: usize) {
        if !self.degrading[i] {
            return;
        }
        let n = self.counts[i];
        match self.model {
            DegradationModel::Discrete => self.d[i] = self.tau[i].powi((n / self.step) as i32),
            DegradationModel::Continuous => self.d[i] = self.tau[i].powf(2.0 * n as f64 / self.c[i]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discrete_wear_steps_down_every_250_actuations() {
        let spec = SimulatorSpec {
            degrade_frac: 1.0,
            tau_range: [0.5, 0.5],
            ..SimulatorSpec::default()
        };
        let mut w = Wear::draw(1, &spec, 7);
        for _ in 0..249 {
            w.actuate(0);
        }
        assert_eq!(w.d(0), 1.0);
        w.actuate(0);
        assert_eq!(w.d(0), 0.5);
        for _ in 0..250 {
            w.actuate(0);
        }
        assert_eq!(w.d(0), 0.25);
    }

    #[test]
    fn continuous_wear_follows_tau_to_the_2n_over_c() {
        let spec = SimulatorSpec {
            degrade_frac: 1.0,
            tau_range: [0.6, 0.6],
            c_range: [500.0, 500.0],
            degradation: DegradationModel::Continuous,
            ..SimulatorSpec::default()
        };
        let mut w = Wear::draw(1, &spec, 7);
        for _ in 0..125 {
            w.actuate(0);
        }
        assert!((w.d(0) - 0.6f64.powf(0.5)).abs() < 1e-12);
    }

    #[test]
    fn the_requested_fraction_of_electrodes_degrades() {
        let spec = SimulatorSpec {
            degrade_frac: 0.5,
            ..SimulatorSpec::default()
        };
        let w = Wear::draw(100, &spec, 3);
        assert_eq!((0..100).filter(|i| w.is_degrading(*i)).count(), 50);
    }
}
