//! Graduated non-convexity (Yang, Antonante, Tzoumas & Carlone, "Graduated non-convexity for
//! robust spatial perception: from non-minimal solvers to global outlier rejection", RA-L
//! 2020), as a wrapper around any optimiser.
//!
//! The robust cost Σᵢ ρ(rᵢ²) is replaced by a surrogate ρ_μ that is convex for one extreme of
//! μ and equals ρ at the other. Starting from the least-squares solution (no guess of which
//! factors are good is needed), GNC alternates the closed-form weights of the Black-Rangarajan
//! duality (the paper's Propositions 3 and 4) with a weighted least-squares solve, moving μ a
//! constant factor each round.
//!
//! Residuals are normalised by each factor's threshold c̄ᵢ², qᵢ = rᵢ²/c̄ᵢ² (by default the
//! 0.99 quantile of χ² with the factor's dimension), so factors of different dimensions share
//! one μ. With q the normalised residual:
//! - truncated least squares: wᵢ = 1 for qᵢ ≤ μ/(μ+1), 0 for qᵢ ≥ (μ+1)/μ, √(μ(μ+1)/qᵢ) − μ
//!   between; μ₀ = 1/(2 q_max − 1), μ ← 1.4 μ until the weights are binary;
//! - Geman-McClure: wᵢ = (μ/(μ + qᵢ))²; μ₀ = 2 q_max, μ ← max(1, μ/1.4), done after μ = 1.

use sextant_core::{Error, FactorId, Problem, RobustKernel, Summary};
use std::sync::Arc;

use crate::kernels::Scaled;

/// The robust loss GNC graduates towards.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum GncLoss {
    /// Truncated least squares: min(r², c̄²).
    #[default]
    TruncatedLeastSquares,
    /// Geman-McClure with width c̄.
    GemanMcClure,
}

/// Options of [`Gnc`].
#[derive(Clone, Debug, PartialEq)]
pub struct GncOptions {
    /// The loss.
    pub loss: GncLoss,
    /// The factor μ moves by each round (the paper's 1.4).
    pub mu_step: f64,
    /// At most this many rounds.
    pub max_rounds: usize,
    /// The threshold c̄² in χ² units for every robust factor; `None` uses the 0.99 quantile
    /// of χ² with each factor's residual dimension, which suits covariances that are right.
    /// Where they are overstated, as in the standard pose-graph datasets (whose inlier loop
    /// closures end at χ² ≪ 1), that threshold lets a bent solution pass for an inlier one;
    /// c̄² = 1 is what the benchmarks in `examples/` use there.
    pub threshold: Option<f64>,
    /// Weights within this of 0 or 1 count as binary (TLS convergence).
    pub weight_tolerance: f64,
    /// Stop when the weighted cost changes by less than this, relatively, between rounds.
    pub cost_tolerance: f64,
}

impl Default for GncOptions {
    fn default() -> Self {
        Self {
            loss: GncLoss::default(),
            mu_step: 1.4,
            max_rounds: 200,
            threshold: None,
            weight_tolerance: 1e-4,
            cost_tolerance: 1e-7,
        }
    }
}

/// What a GNC run did.
#[derive(Clone, Debug)]
pub struct GncSummary {
    /// The summary of every inner solve, the least-squares start first.
    pub solves: Vec<Summary>,
    /// The final weight of each robust factor, in the order given.
    pub weights: Vec<(FactorId, f64)>,
    /// The final μ.
    pub mu: f64,
    /// Whether it stopped by its convergence test rather than by `max_rounds`.
    pub converged: bool,
}

impl GncSummary {
    /// Inner optimiser iterations in all.
    pub fn iterations(&self) -> usize {
        self.solves.iter().map(|s| s.iterations.len()).sum()
    }
}

/// The 0.99 quantile of χ² with `dof` degrees of freedom: tabulated for 1 to 10 (Abramowitz
/// & Stegun, table 26.8), the Wilson-Hilferty approximation beyond.
pub fn chi2_quantile_99(dof: usize) -> f64 {
    const TABLE: [f64; 10] = [
        6.635, 9.210, 11.345, 13.277, 15.086, 16.812, 18.475, 20.090, 21.666, 23.209,
    ];
    match dof {
        1..=10 => TABLE[dof - 1],
        _ => {
            let k = dof.max(1) as f64;
            let z = 2.326_347_874;
            let a = 2.0 / (9.0 * k);
            k * (1.0 - a + z * a.sqrt()).powi(3)
        }
    }
}

/// Graduated non-convexity over the factors it is given (the others stay least squares).
#[derive(Clone, Debug, Default)]
pub struct Gnc {
    /// The options.
    pub options: GncOptions,
}

impl Gnc {
    /// GNC with `options`.
    pub fn new(options: GncOptions) -> Self {
        Self { options }
    }

    /// Runs GNC on the factors `robust` of `problem`, solving each weighted problem with
    /// `solve` (any optimiser, warm-started from the previous round). The factors keep a
    /// [`Scaled`] kernel with their final weight, so the problem afterwards is the last
    /// weighted problem.
    pub fn optimize(
        &self,
        problem: &mut Problem,
        robust: &[FactorId],
        mut solve: impl FnMut(&mut Problem) -> Result<Summary, Error>,
    ) -> Result<GncSummary, Error> {
        let o = &self.options;
        if o.mu_step.is_nan() || o.mu_step <= 1.0 {
            return Err(Error::InvalidOption(format!(
                "GNC: mu_step {} must exceed 1",
                o.mu_step
            )));
        }
        let thresholds = robust
            .iter()
            .map(|&id| {
                let f = problem.factor(id).ok_or(Error::MissingFactor(id.0))?;
                Ok(o.threshold
                    .unwrap_or_else(|| chi2_quantile_99(f.residual_dim())))
            })
            .collect::<Result<Vec<f64>, Error>>()?;
        let mut weights = vec![1.0; robust.len()];
        set_weights(problem, robust, &weights)?;
        let mut solves = vec![solve(problem)?];
        let mut q = normalised(problem, robust, &thresholds)?;
        let q_max = q.iter().copied().fold(0.0, f64::max);
        let mut mu = match o.loss {
            GncLoss::TruncatedLeastSquares if q_max <= 1.0 => {
                // Every factor is already inside the threshold: least squares is the answer.
                return Ok(GncSummary {
                    solves,
                    weights: robust.iter().copied().zip(weights).collect(),
                    mu: f64::INFINITY,
                    converged: true,
                });
            }
            GncLoss::TruncatedLeastSquares => 1.0 / (2.0 * q_max - 1.0),
            GncLoss::GemanMcClure => (2.0 * q_max).max(1.0),
        };
        let mut previous_cost = f64::INFINITY;
        let mut converged = false;
        for _ in 0..o.max_rounds {
            for (w, &qi) in weights.iter_mut().zip(&q) {
                *w = weight(o.loss, mu, qi);
            }
            set_weights(problem, robust, &weights)?;
            let summary = solve(problem)?;
            let cost = summary.final_cost;
            solves.push(summary);
            q = normalised(problem, robust, &thresholds)?;
            let done = match o.loss {
                GncLoss::TruncatedLeastSquares => weights
                    .iter()
                    .all(|w| *w <= o.weight_tolerance || *w >= 1.0 - o.weight_tolerance),
                GncLoss::GemanMcClure => mu <= 1.0,
            };
            let stalled = (previous_cost - cost).abs() <= o.cost_tolerance * cost.max(1e-300);
            if done || (stalled && o.loss == GncLoss::TruncatedLeastSquares) {
                converged = true;
                break;
            }
            previous_cost = cost;
            mu = match o.loss {
                GncLoss::TruncatedLeastSquares => mu * o.mu_step,
                GncLoss::GemanMcClure => (mu / o.mu_step).max(1.0),
            };
        }
        log::info!(
            "GNC ({:?}): {} rounds, mu {mu:.3e}, {} of {} factors kept",
            o.loss,
            solves.len() - 1,
            weights.iter().filter(|w| **w >= 0.5).count(),
            weights.len()
        );
        Ok(GncSummary {
            solves,
            weights: robust.iter().copied().zip(weights).collect(),
            mu,
            converged,
        })
    }
}

/// The closed-form weight of a factor with normalised residual `q` at `mu`.
fn weight(loss: GncLoss, mu: f64, q: f64) -> f64 {
    match loss {
        GncLoss::TruncatedLeastSquares => {
            if q <= mu / (mu + 1.0) {
                1.0
            } else if q >= (mu + 1.0) / mu {
                0.0
            } else {
                ((mu * (mu + 1.0) / q).sqrt() - mu).clamp(0.0, 1.0)
            }
        }
        GncLoss::GemanMcClure => {
            let a = mu / (mu + q);
            a * a
        }
    }
}

fn set_weights(problem: &mut Problem, robust: &[FactorId], weights: &[f64]) -> Result<(), Error> {
    for (&id, &weight) in robust.iter().zip(weights) {
        let kernel: Arc<dyn RobustKernel> = Arc::new(Scaled { weight });
        problem.set_kernel(id, Some(kernel))?;
    }
    Ok(())
}

fn normalised(
    problem: &Problem,
    robust: &[FactorId],
    thresholds: &[f64],
) -> Result<Vec<f64>, Error> {
    let norms: std::collections::HashMap<FactorId, f64> =
        problem.squared_norms()?.into_iter().collect();
    robust
        .iter()
        .zip(thresholds)
        .map(|(id, t)| {
            norms
                .get(id)
                .map(|s| s / t)
                .ok_or(Error::MissingFactor(id.0))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// TLS weights are the minimisers of the paper's eq. (16) surrogate: 1 inside, 0 outside,
    /// continuous between; GM weights decrease with q.
    #[test]
    fn weights_are_continuous_and_monotone() {
        for mu in [0.01, 0.5, 3.0, 100.0] {
            let lo = mu / (mu + 1.0);
            let hi = (mu + 1.0) / mu;
            assert!((weight(GncLoss::TruncatedLeastSquares, mu, lo) - 1.0).abs() < 1e-12);
            assert!(weight(GncLoss::TruncatedLeastSquares, mu, hi).abs() < 1e-12);
            let mut last = 2.0;
            for i in 0..200 {
                let q = i as f64 * 0.05;
                for loss in [GncLoss::TruncatedLeastSquares, GncLoss::GemanMcClure] {
                    let w = weight(loss, mu, q);
                    assert!((0.0..=1.0).contains(&w));
                }
                let w = weight(GncLoss::GemanMcClure, mu, q);
                assert!(w <= last);
                last = w;
            }
        }
    }

    #[test]
    fn chi2_quantiles() {
        assert_eq!(chi2_quantile_99(3), 11.345);
        // Wilson-Hilferty against the tabulated 30-dof value 50.892.
        assert!((chi2_quantile_99(30) - 50.892).abs() < 0.05);
    }
}
