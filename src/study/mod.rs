//! Degradation studies (the paper's Section 3): the relative EWOD force of an electrode falls as
//! F(n) = τ^(2n/c) with its actuation count n. From data only the rate k = −2 ln τ / c can be
//! told (τ and c trade off exactly), so a study fits k with its confidence interval and gives
//! the τ that goes with a chosen c.

pub mod droplet;
pub mod measure;
pub mod plot;

use serde::Serialize;

/// z of a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// Why a study cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StudyError {
    /// Too few observations to fit.
    #[error("{got} observed moves are too few to fit (at least {need})")]
    TooFew {
        /// Observations given.
        got: usize,
        /// The least needed.
        need: usize,
    },
    /// No move failed, so the data say only that k is small.
    #[error("no move failed in {0} observations: the wear rate cannot be told from zero")]
    NoFailure(usize),
    /// The drive factor is not a fraction.
    #[error("the drive factor (V/Va)^2 = {0} must be in (0, 1]")]
    Force(f64),
}

/// A fitted wear rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DecayFit {
    /// The rate k = −2 ln τ / c, per actuation.
    pub k: f64,
    /// Its 95 % interval.
    pub k_ci: [f64; 2],
    /// The c the τ below is given for.
    pub c: f64,
    /// τ = exp(−k c / 2) at that c.
    pub tau: f64,
    /// τ's 95 % interval at that c (from k's).
    pub tau_ci: [f64; 2],
    /// Observations used.
    pub observations: usize,
}

impl DecayFit {
    /// The fit of rate `k` with standard error `se`, its interval `quantile` errors wide.
    fn new(k: f64, se: f64, quantile: f64, c: f64, observations: usize) -> Self {
        let k_ci = [(k - quantile * se).max(0.0), k + quantile * se];
        let tau = |k: f64| (-k * c / 2.0).exp();
        DecayFit {
            k,
            k_ci,
            c,
            tau: tau(k),
            tau_ci: [tau(k_ci[1]), tau(k_ci[0])],
            observations,
        }
    }

    /// The fitted F at count `n` and its 95 % band, times the drive factor `force`.
    pub fn curve(&self, n: f64, force: f64) -> [f64; 3] {
        let f = |k: f64| force * (-k * n).exp();
        [f(self.k), f(self.k_ci[1]), f(self.k_ci[0])]
    }
}

/// Maximum-likelihood fit of k from move outcomes `(n, moved)` governed by one electrode driven
/// at `force` = (V/Va)²: each move succeeds with probability force · e^(−k n). The
/// log-likelihood is concave in k, so a golden-section search finds its maximum; the interval is
/// Wald's, from the observed information. τ is given at `c`.
pub fn fit_moves(obs: &[(u64, bool)], force: f64, c: f64) -> Result<DecayFit, StudyError> {
    const NEED: usize = 20;
    if obs.len() < NEED {
        return Err(StudyError::TooFew {
            got: obs.len(),
            need: NEED,
        });
    }
    if !(force > 0.0 && force <= 1.0) {
        return Err(StudyError::Force(force));
    }
    if obs.iter().all(|o| o.1) {
        return Err(StudyError::NoFailure(obs.len()));
    }
    let top = obs.iter().map(|o| o.0).max().unwrap_or(0).max(1) as f64;
    let k = golden_max(|k| log_likelihood(obs, force, k), 0.0, 40.0 / top);
    let info: f64 = obs
        .iter()
        .filter(|o| !o.1)
        .map(|&(n, _)| {
            let u = (force * (-k * n as f64).exp()).min(1.0 - 1e-12);
            (n as f64).powi(2) * u / (1.0 - u).powi(2)
        })
        .sum();
    let se = if info > 0.0 { info.sqrt().recip() } else { f64::INFINITY };
    Ok(DecayFit::new(k, se, Z95, c, obs.len()))
}

/// Least-squares fit of k from relative forces: `series` holds each electrode's readings
/// `(n, F)`, modelled as F = A e^(−k n) with one k for all and a scale A per electrode (its
/// healthy reading is a measurement too, with its own error, so F(0) = 1 is not imposed): the
/// paper's fit of its Fig. 5. For a k the best scales are closed-form, so k is searched alone;
/// the interval is the linearised one (the scales profiled out), Student's t on the residual
/// variance.
pub fn fit_forces(series: &[Vec<(u64, f64)>], c: f64) -> Result<DecayFit, StudyError> {
    let m: usize = series.iter().map(Vec::len).sum();
    let need = series.len() + 2;
    if m < need {
        return Err(StudyError::TooFew { got: m, need });
    }
    if let Some(&(_, f)) = series.iter().flatten().find(|p| !(p.1.is_finite() && p.1 > 0.0)) {
        return Err(StudyError::Force(f));
    }
    let top = series.iter().flatten().map(|p| p.0 as f64).fold(1.0, f64::max);
    let sse = |k: f64| series.iter().map(|s| scaled_fit(s, k).0).sum::<f64>();
    let k = golden_max(|k| -sse(k), 0.0, 40.0 / top);
    let info: f64 = series.iter().map(|s| scaled_fit(s, k).2).sum();
    let dof = m - series.len() - 1;
    let se = (sse(k) / dof as f64 / info).sqrt();
    Ok(DecayFit::new(k, se, t975(dof), c, m))
}

/// For one electrode's readings at rate `k`: the residual sum of squares with its best scale,
/// that scale, and the information the readings carry about k once the scale is profiled out.
fn scaled_fit(points: &[(u64, f64)], k: f64) -> (f64, f64, f64) {
    let e = |n: u64| (-k * n as f64).exp();
    let (mut ee, mut fe, mut ne, mut nn) = (0.0, 0.0, 0.0, 0.0);
    for &(n, f) in points {
        let (x, nf) = (e(n), n as f64);
        ee += x * x;
        fe += f * x;
        ne += nf * x * x;
        nn += nf * nf * x * x;
    }
    let a = fe / ee;
    let sse = points.iter().map(|&(n, f)| (f - a * e(n)).powi(2)).sum();
    (sse, a, a * a * (nn - ne * ne / ee))
}

/// The 97.5 % quantile of Student's t with `dof` degrees of freedom (exact to 3 decimals below
/// 5, Cornish–Fisher's expansion about the normal's above).
fn t975(dof: usize) -> f64 {
    const SMALL: [f64; 4] = [12.706, 4.303, 3.182, 2.776];
    if (1..=4).contains(&dof) {
        return SMALL[dof - 1];
    }
    let (z, v) = (Z95, dof as f64);
    let g1 = (z.powi(3) + z) / 4.0;
    let g2 = (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / 96.0;
    let g3 = (3.0 * z.powi(7) + 19.0 * z.powi(5) + 17.0 * z.powi(3) - 15.0 * z) / 384.0;
    z + g1 / v + g2 / v.powi(2) + g3 / v.powi(3)
}

fn log_likelihood(obs: &[(u64, bool)], force: f64, k: f64) -> f64 {
    obs.iter()
        .map(|&(n, moved)| {
            let p = (force * (-k * n as f64).exp()).clamp(1e-12, 1.0 - 1e-12);
            if moved { p.ln() } else { (1.0 - p).ln() }
        })
        .sum()
}

/// The maximum of a concave `f` on [lo, hi] by golden-section search.
fn golden_max(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (hi - r * (hi - lo), lo + r * (hi - lo));
    let (mut fa, mut fb) = (f(a), f(b));
    for _ in 0..200 {
        if fa < fb {
            lo = a;
            a = b;
            fa = fb;
            b = lo + r * (hi - lo);
            fb = f(b);
        } else {
            hi = b;
            b = a;
            fb = fa;
            a = hi - r * (hi - lo);
            fa = f(a);
        }
    }
    (lo + hi) / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rate_of_noiseless_expected_outcomes_is_found() {
        // Outcomes drawn at their expected frequencies: 1000 moves per count, k = 0.002.
        let mut obs = Vec::new();
        for n in (0..2000).step_by(100) {
            let p = (-0.002 * n as f64).exp();
            let ok = (p * 1000.0).round() as usize;
            obs.extend((0..1000).map(|j| (n, j < ok)));
        }
        let fit = fit_moves(&obs, 1.0, 500.0).expect("fit");
        assert!((fit.k - 0.002).abs() < 2e-5, "{fit:?}");
        assert!(fit.k_ci[0] < 0.002 && 0.002 < fit.k_ci[1]);
        assert!((fit.tau - (-0.002f64 * 250.0).exp()).abs() < 0.01);
    }

    #[test]
    fn least_squares_finds_the_rate_of_noiseless_forces() {
        let series = |a: f64| -> Vec<(u64, f64)> {
            (0..=10)
                .map(|i| (i * 100, a * (-0.0017 * (i * 100) as f64).exp()))
                .collect()
        };
        let fit = fit_forces(&[series(1.0), series(0.97)], 600.0).expect("fit");
        assert!((fit.k - 0.0017).abs() < 1e-7, "{fit:?}");
        assert_eq!(fit.observations, 22);
        assert!(fit.k_ci[1] - fit.k_ci[0] < 1e-6);
        let few = vec![series(1.0)[..2].to_vec()];
        assert!(matches!(
            fit_forces(&few, 600.0),
            Err(StudyError::TooFew { got: 2, need: 3 })
        ));
    }

    #[test]
    fn the_t_quantile_meets_its_table() {
        assert_eq!(t975(2), 4.303);
        assert!((t975(5) - 2.571).abs() < 0.005, "{}", t975(5));
        assert!((t975(10) - 2.228).abs() < 0.002, "{}", t975(10));
        assert!((t975(30) - 2.042).abs() < 0.001, "{}", t975(30));
        assert!((t975(100_000) - Z95).abs() < 1e-4);
    }

    #[test]
    fn data_without_a_failure_or_too_few_are_refused() {
        let all_ok: Vec<(u64, bool)> = (0..50).map(|n| (n, true)).collect();
        assert_eq!(fit_moves(&all_ok, 1.0, 500.0), Err(StudyError::NoFailure(50)));
        assert!(matches!(
            fit_moves(&all_ok[..5], 1.0, 500.0),
            Err(StudyError::TooFew { .. })
        ));
        assert!(matches!(fit_moves(&all_ok, 1.5, 500.0), Err(StudyError::Force(_))));
    }
}
