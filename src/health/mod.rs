//! Per-electrode health estimate: actuation counts and a posterior of the move success rate,
//! learned only from observed move outcomes (the chip cannot report its wear).
//!
//! The posterior is a mixture over wear hypotheses for each electrode: "healthy" (success
//! ≈ 1 at any count), "degrading with factor τ" for τ on a grid over the paper's fitted range,
//! following the charge-trapping law d(n) = τ^(2n/c) with c = 500 (Dong et al., fitted in the
//! paper), or — with a small prior — "weak from the start" at a constant success rate (a lowered
//! drive voltage, a fabrication defect), so two quick failures on a fresh electrode mark it weak
//! instead of being blamed on chance. Each observed move reweights the hypotheses by the likelihood of its outcome at the
//! electrode's count at that time, so the estimate both learns from failures and anticipates
//! wear from the counts the console itself caused.

use serde::{Deserialize, Serialize};

/// τ values of the degrading hypotheses.
pub const TAU_GRID: [f64; 5] = [0.5, 0.55, 0.6, 0.65, 0.7];
/// c of the wear law d = τ^(2n/c).
pub const WEAR_C: f64 = 500.0;
/// Prior probability that an electrode degrades at all.
pub const PRIOR_DEGRADING: f64 = 0.5;
/// Constant success rates of the "weak from the start" hypotheses.
pub const WEAK_GRID: [f64; 4] = [0.2, 0.4, 0.6, 0.8];
/// Prior probability that an electrode is weak from the start (small: it must take more than
/// one failure to believe it).
pub const PRIOR_WEAK: f64 = 0.004;
/// Success probability is clamped into [SLIP, 1 − SLIP]: real moves fail now and then for other
/// reasons, and no single outcome may rule a hypothesis out for good.
pub const SLIP: f64 = 0.01;

/// Number of wear hypotheses weighed per electrode.
pub const HYPOTHESES: usize = 1 + TAU_GRID.len() + WEAK_GRID.len();

/// What the estimate knows of one electrode, for a store to keep and give back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ElectrodeState {
    /// Times it was energised.
    pub count: u64,
    /// Moves observed from it.
    pub observed: u64,
    /// Of those, the ones that failed.
    pub failed: u64,
    /// Log posterior weights of the [`HYPOTHESES`] hypotheses, "healthy" first.
    pub log_w: Vec<f64>,
}

/// Why a stored electrode state cannot be restored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RestoreError {
    /// The electrode index is off the chip.
    #[error("electrode index {index} is off a chip of {cells} electrodes")]
    Index {
        /// The index.
        index: usize,
        /// Electrodes of the chip.
        cells: usize,
    },
    /// The posterior has the wrong number of weights or a weight that is not a number.
    #[error("electrode {index}: the posterior has {got} weights (expected {HYPOTHESES}) or one is NaN")]
    Posterior {
        /// The electrode.
        index: usize,
        /// Weights found.
        got: usize,
    },
}

/// Health estimate of every electrode of one chip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HealthEstimate {
    counts: Vec<u64>,
    /// Log posterior weights, `HYPOTHESES` per electrode; index 0 is "healthy".
    log_w: Vec<f64>,
    mean: Vec<f64>,
    observed: Vec<u64>,
    failed: Vec<u64>,
}

fn success_prob(h: usize, n: u64) -> f64 {
    let p = if h == 0 {
        1.0
    } else if h <= TAU_GRID.len() {
        TAU_GRID[h - 1].powf(2.0 * n as f64 / WEAR_C)
    } else {
        WEAK_GRID[h - 1 - TAU_GRID.len()]
    };
    p.clamp(SLIP, 1.0 - SLIP)
}

impl HealthEstimate {
    /// A fresh estimate for `cells` electrodes: every electrode at the prior, count 0.
    pub fn new(cells: usize) -> Self {
        let prior: Vec<f64> = (0..HYPOTHESES)
            .map(|h| {
                if h == 0 {
                    (1.0 - PRIOR_DEGRADING - PRIOR_WEAK).ln()
                } else if h <= TAU_GRID.len() {
                    (PRIOR_DEGRADING / TAU_GRID.len() as f64).ln()
                } else {
                    (PRIOR_WEAK / WEAK_GRID.len() as f64).ln()
                }
            })
            .collect();
        let mut est = Self {
            counts: vec![0; cells],
            log_w: prior.iter().copied().cycle().take(cells * HYPOTHESES).collect(),
            mean: vec![0.0; cells],
            observed: vec![0; cells],
            failed: vec![0; cells],
        };
        for i in 0..cells {
            est.refresh(i);
        }
        est
    }

    fn refresh(&mut self, i: usize) {
        let n = self.counts[i];
        self.mean[i] = self.expected(i, n);
    }

    /// The posterior mean of electrode `i`'s success rate at count `n`.
    fn expected(&self, i: usize, n: u64) -> f64 {
        let lw = &self.log_w[i * HYPOTHESES..(i + 1) * HYPOTHESES];
        let top = lw.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let w: Vec<f64> = lw.iter().map(|l| (l - top).exp()).collect();
        let total: f64 = w.iter().sum();
        let mut m = 0.0;
        for (h, wh) in w.iter().enumerate() {
            m += wh / total * success_prob(h, n);
        }
        m
    }

    /// Whether electrode `i` has failed more often than chance explains (more than twice the
    /// [`SLIP`] rate of its observed moves, and at least once): one failure on a little-used
    /// electrode makes it a suspect, one in a hundred moves does not. Routers keep off suspects
    /// when a route of the same length does.
    pub fn suspect(&self, i: usize) -> bool {
        let (observed, failed) = (self.observed[i], self.failed[i]);
        failed > 0 && failed as f64 > 2.0 * SLIP * observed as f64
    }

    /// What the estimate now expects of electrode `i`'s success rate once its count is `n`
    /// (the posterior as it stands, carried to another count): the console's health-vs-count
    /// chart.
    pub fn forecast(&self, i: usize, n: u64) -> f64 {
        self.expected(i, n)
    }

    /// Records that electrode `i` was energised for one cycle.
    pub fn record_actuation(&mut self, i: usize) {
        self.counts[i] += 1;
        self.refresh(i);
    }

    /// Records the outcome of a move governed by electrode `i`.
    pub fn record_move(&mut self, i: usize, success: bool) {
        let n = self.counts[i];
        for h in 0..HYPOTHESES {
            let p = success_prob(h, n);
            self.log_w[i * HYPOTHESES + h] += if success { p.ln() } else { (1.0 - p).ln() };
        }
        self.observed[i] += 1;
        if !success {
            self.failed[i] += 1;
        }
        self.refresh(i);
    }

    /// Posterior mean of electrode `i`'s move success rate at its current count.
    pub fn mean(&self, i: usize) -> f64 {
        self.mean[i]
    }

    /// Times electrode `i` has been energised.
    pub fn count(&self, i: usize) -> u64 {
        self.counts[i]
    }

    /// Actuation counts, row-major.
    pub fn counts(&self) -> &[u64] {
        &self.counts
    }

    /// Moves observed from electrode `i` and how many of them failed.
    pub fn observations(&self, i: usize) -> (u64, u64) {
        (self.observed[i], self.failed[i])
    }

    /// Everything the estimate knows of electrode `i`.
    pub fn state(&self, i: usize) -> ElectrodeState {
        ElectrodeState {
            count: self.counts[i],
            observed: self.observed[i],
            failed: self.failed[i],
            log_w: self.log_w[i * HYPOTHESES..(i + 1) * HYPOTHESES].to_vec(),
        }
    }

    /// Puts back what a store kept of electrode `i` (the inverse of [`Self::state`]).
    pub fn restore(&mut self, i: usize, state: &ElectrodeState) -> Result<(), RestoreError> {
        if i >= self.len() {
            return Err(RestoreError::Index {
                index: i,
                cells: self.len(),
            });
        }
        if state.log_w.len() != HYPOTHESES || state.log_w.iter().any(|w| w.is_nan()) {
            return Err(RestoreError::Posterior {
                index: i,
                got: state.log_w.len(),
            });
        }
        self.counts[i] = state.count;
        self.observed[i] = state.observed;
        self.failed[i] = state.failed;
        self.log_w[i * HYPOTHESES..(i + 1) * HYPOTHESES].copy_from_slice(&state.log_w);
        self.refresh(i);
        Ok(())
    }

    /// Number of electrodes covered.
    pub fn len(&self) -> usize {
        self.counts.len()
    }

    /// Whether the estimate covers no electrodes.
    pub fn is_empty(&self) -> bool {
        self.counts.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fresh_electrode_is_believed_healthy() {
        let h = HealthEstimate::new(1);
        let weak: f64 = WEAK_GRID.iter().sum::<f64>() / WEAK_GRID.len() as f64;
        let expected = (1.0 - PRIOR_WEAK) * (1.0 - SLIP) + PRIOR_WEAK * weak;
        assert!((h.mean(0) - expected).abs() < 1e-12, "{}", h.mean(0));
        assert!(h.mean(0) > 0.985);
    }

    #[test]
    fn the_forecast_at_the_current_count_is_the_mean_and_falls_with_wear() {
        let mut h = HealthEstimate::new(1);
        for _ in 0..300 {
            h.record_actuation(0);
        }
        assert!((h.forecast(0, 300) - h.mean(0)).abs() < 1e-12);
        assert!(h.forecast(0, 0) > h.forecast(0, 300));
        assert!(h.forecast(0, 300) > h.forecast(0, 3000));
        let weak: f64 = WEAK_GRID.iter().sum::<f64>() / WEAK_GRID.len() as f64;
        let floor = (1.0 - PRIOR_DEGRADING - PRIOR_WEAK) * (1.0 - SLIP) + PRIOR_WEAK * weak;
        assert!(
            h.forecast(0, 100_000) < floor + PRIOR_DEGRADING * 0.02,
            "only the healthy stay"
        );
    }

    #[test]
    fn a_failure_makes_a_suspect_until_moves_show_it_was_chance() {
        let mut h = HealthEstimate::new(1);
        assert!(!h.suspect(0));
        h.record_move(0, false);
        assert!(h.suspect(0));
        for _ in 0..48 {
            h.record_move(0, true);
        }
        assert!(h.suspect(0), "1 in 49 is still above twice the slip rate");
        for _ in 0..51 {
            h.record_move(0, true);
        }
        assert!(!h.suspect(0), "1 in 100 is chance");
    }

    #[test]
    fn two_quick_failures_on_a_fresh_electrode_mark_it_weak_one_does_not() {
        let mut h = HealthEstimate::new(1);
        h.record_move(0, false);
        assert!(h.mean(0) > 0.85, "one failure may be chance: {}", h.mean(0));
        h.record_move(0, false);
        assert!(h.mean(0) < 0.6, "two failures at count 0: weak: {}", h.mean(0));
        for _ in 0..20 {
            h.record_move(0, true);
        }
        assert!(h.mean(0) > 0.9, "20 successes restore it: {}", h.mean(0));
    }

    #[test]
    fn failures_pull_the_mean_down_and_successes_back_up() {
        let mut h = HealthEstimate::new(1);
        for _ in 0..500 {
            h.record_actuation(0);
        }
        let worn_prior = h.mean(0);
        assert!(worn_prior < 0.8, "wear is expected from the count alone: {worn_prior}");
        for _ in 0..3 {
            h.record_move(0, false);
        }
        let after_failures = h.mean(0);
        assert!(after_failures < worn_prior);
        for _ in 0..30 {
            h.record_move(0, true);
        }
        assert!(
            h.mean(0) > 0.95,
            "30 successes at n=500 outweigh 3 failures: {}",
            h.mean(0)
        );
        assert_eq!(h.observations(0), (33, 3));
    }

    #[test]
    fn a_restored_electrode_is_the_one_that_was_saved() {
        let mut h = HealthEstimate::new(2);
        for _ in 0..40 {
            h.record_actuation(1);
        }
        h.record_move(1, false);
        h.record_move(1, false);
        let mut fresh = HealthEstimate::new(2);
        fresh.restore(1, &h.state(1)).expect("restore");
        assert_eq!(fresh, h);
        let mut bad = h.state(1);
        bad.log_w.pop();
        assert!(fresh.restore(1, &bad).is_err());
        assert!(fresh.restore(2, &h.state(1)).is_err());
    }
}
