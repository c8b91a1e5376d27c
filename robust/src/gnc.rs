//! Graduated non-convexity (Yang, Antonante, Tzoumas & Carlone, "Graduated non-convexity for
//! robust spatial perception: from non-minimal solvers to global outlier rejection", RA-L
//! 2020), as a wrapper around any optimiser ([`Gnc`]).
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

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use sextant_core::{Error, FactorId, Optimizer, Problem, RobustKernel, Summary};

use crate::attach::Attached;
use crate::error::RobustError;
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

/// The quantile of χ² with `dof` degrees of freedom whose upper tail has probability `tail`
/// (0 < `tail` < 1): the Wilson-Hilferty cube-root approximation (Wilson & Hilferty 1931, "The
/// distribution of chi-square", PNAS 17(12)), k(1 − 2/(9k) + z√(2/(9k)))³ with z the standard
/// normal's upper-`tail` quantile from Abramowitz & Stegun's rational approximation 26.2.23
/// (absolute error below 4.5·10⁻⁴ in z). Against tables it is within 1 % at tails of 10⁻²
/// and above, and errs high in the far tail, towards a wider threshold: +1 % for k = 6 at
/// 10⁻³, +5 % for k = 3 and +11 % for k = 1 at 10⁻⁵. `tail` = 0.5 gives the median.
pub fn chi2_quantile(dof: usize, tail: f64) -> f64 {
    let k = dof.max(1) as f64;
    let a = 2.0 / (9.0 * k);
    let z = normal_upper_quantile(tail.clamp(1e-300, 1.0 - 1e-16));
    k * (1.0 - a + z * a.sqrt()).max(0.0).powi(3)
}

/// The standard normal's quantile with upper tail `p`: Abramowitz & Stegun 26.2.23, with
/// t = √(−2 ln p) for p ≤ 1/2 and the symmetry z(p) = −z(1 − p) above.
fn normal_upper_quantile(p: f64) -> f64 {
    if p > 0.5 {
        return -normal_upper_quantile(1.0 - p);
    }
    let t = (-2.0 * p.ln()).sqrt();
    let (c0, c1, c2) = (2.515_517, 0.802_853, 0.010_328);
    let (d1, d2, d3) = (1.432_788, 0.189_269, 0.001_308);
    t - (c0 + t * (c1 + t * c2)) / (1.0 + t * (d1 + t * (d2 + t * d3)))
}

/// The weight GNC gives one factor, shared by the kernel the factor carries and the
/// [`Attached`] handle that reports it: a [`Scaled`] kernel whose weight changes between
/// solves.
#[derive(Debug)]
pub(crate) struct GncWeight(AtomicU64);

impl GncWeight {
    pub(crate) fn new(weight: f64) -> Self {
        Self(AtomicU64::new(weight.to_bits()))
    }

    pub(crate) fn get(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }

    fn set(&self, weight: f64) {
        self.0.store(weight.to_bits(), Ordering::Relaxed);
    }
}

impl RobustKernel for GncWeight {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        Scaled { weight: self.get() }.evaluate(s)
    }
}

/// Graduated non-convexity over the factors it is given (the others stay least squares),
/// around the optimiser `O` that solves each weighted problem (warm-started from the
/// previous round).
///
/// As an [`Optimizer`] it returns one summary of all its rounds ([`Summary::merge`]); the
/// rounds' own summaries and the final weights stay readable ([`report`](Self::report)).
/// The factors keep a [`Scaled`] kernel with their final weight, so the problem afterwards
/// is the last weighted problem.
///
/// ```
/// use sextant_core::{LevenbergMarquardt, NoiseModel, Optimizer, Problem, symbols::X};
/// use sextant_factors::Prior;
/// use sextant_robust::{Gnc, GncOptions, Robustify, attach};
/// use nalgebra::Vector1;
///
/// let mut problem = Problem::new();
/// problem.add_variable(X(0), Vector1::new(0.0));
/// let mut attached = Vec::new();
/// for z in [1.0, 1.1, 0.9, 30.0] {
///     let f = Box::new(Prior::new(X(0), Vector1::new(z)));
///     attached.push(attach(&mut problem, &Robustify::Gnc, f, NoiseModel::unit(1)).unwrap());
/// }
/// let mut gnc = Gnc::attached(LevenbergMarquardt::default(), &attached, GncOptions::default())
///     .unwrap();
/// let summary = gnc.optimize(&mut problem).unwrap();
/// assert!(gnc.report().unwrap().converged, "{summary}");
/// assert!(attached[3].rejected(&problem).unwrap());
/// assert!(!attached[0].rejected(&problem).unwrap());
/// ```
#[derive(Debug)]
pub struct Gnc<O> {
    /// The options.
    pub options: GncOptions,
    inner: O,
    factors: Vec<(FactorId, Arc<GncWeight>)>,
    report: Option<GncSummary>,
}

impl<O> Gnc<O> {
    /// GNC over the factors `robust` of a problem, solving with `inner`.
    pub fn new(inner: O, robust: impl IntoIterator<Item = FactorId>, options: GncOptions) -> Self {
        Self {
            options,
            inner,
            factors: robust
                .into_iter()
                .map(|id| (id, Arc::new(GncWeight::new(1.0))))
                .collect(),
            report: None,
        }
    }

    /// GNC over factors attached with [`Robustify::Gnc`](crate::Robustify::Gnc), whose
    /// handles then report the weights ([`Attached::scale`] is √w).
    ///
    /// # Errors
    /// [`RobustError::NotGnc`] for a factor attached with another method.
    pub fn attached<'a>(
        inner: O,
        attached: impl IntoIterator<Item = &'a Attached>,
        options: GncOptions,
    ) -> Result<Self, RobustError> {
        let factors = attached
            .into_iter()
            .map(|a| {
                a.gnc_weight()
                    .map(|w| (a.id(), w))
                    .ok_or(RobustError::NotGnc(a.id()))
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            options,
            inner,
            factors,
            report: None,
        })
    }

    /// What the last run did: every round's summary and the final weights; `None` before
    /// the first run.
    pub fn report(&self) -> Option<&GncSummary> {
        self.report.as_ref()
    }

    /// The summaries of the last run's solves, the least-squares start first (empty before
    /// the first run).
    pub fn rounds(&self) -> &[Summary] {
        self.report.as_ref().map_or(&[], |r| &r.solves)
    }

    /// The current weight of each factor, in the order given (1 before the first run).
    pub fn weights(&self) -> Vec<(FactorId, f64)> {
        self.factors.iter().map(|(id, w)| (*id, w.get())).collect()
    }

    /// The inner optimiser.
    pub fn inner(&self) -> &O {
        &self.inner
    }

    /// The inner optimiser, mutably (to change its options between runs).
    pub fn inner_mut(&mut self) -> &mut O {
        &mut self.inner
    }

    /// Runs GNC solving each weighted problem with `solve` instead of the inner optimiser,
    /// for a solver that is a closure rather than an [`Optimizer`] (`O` may then be `()`).
    pub fn optimize_with(
        &mut self,
        problem: &mut Problem,
        solve: impl FnMut(&mut Problem) -> Result<Summary, Error>,
    ) -> Result<&GncSummary, Error> {
        let report = graduate(&self.options, &self.factors, problem, solve)?;
        Ok(self.report.insert(report))
    }
}

impl<O: Optimizer> Optimizer for Gnc<O> {
    fn optimize(&mut self, problem: &mut Problem) -> Result<Summary, Error> {
        let inner = &mut self.inner;
        let report = graduate(&self.options, &self.factors, problem, |p| inner.optimize(p))?;
        let merged = Summary::merge(&report.solves, report.solves.len().saturating_sub(1))
            .ok_or_else(|| Error::InvalidOption("GNC ran no solve".into()))?;
        self.report = Some(report);
        Ok(merged)
    }

    fn name(&self) -> &'static str {
        "GNC"
    }
}

/// Runs GNC on `factors` of `problem` with `solve`; see [`Gnc`].
fn graduate(
    o: &GncOptions,
    factors: &[(FactorId, Arc<GncWeight>)],
    problem: &mut Problem,
    mut solve: impl FnMut(&mut Problem) -> Result<Summary, Error>,
) -> Result<GncSummary, Error> {
    if o.mu_step.is_nan() || o.mu_step <= 1.0 {
        return Err(Error::InvalidOption(format!(
            "GNC: mu_step {} must exceed 1",
            o.mu_step
        )));
    }
    let robust: Vec<FactorId> = factors.iter().map(|(id, _)| *id).collect();
    let thresholds = robust
        .iter()
        .map(|&id| {
            let f = problem.factor(id).ok_or(Error::MissingFactor(id.0))?;
            Ok(o.threshold
                .unwrap_or_else(|| chi2_quantile_99(f.residual_dim())))
        })
        .collect::<Result<Vec<f64>, Error>>()?;
    let mut weights = vec![1.0; robust.len()];
    set_weights(problem, factors, &weights)?;
    let mut solves = vec![solve(problem)?];
    let mut q = normalised(problem, &robust, &thresholds)?;
    let q_max = q.iter().copied().fold(0.0, f64::max);
    let mut mu = match o.loss {
        GncLoss::TruncatedLeastSquares if q_max <= 1.0 => {
            // Every factor is already inside the threshold: least squares is the answer.
            return Ok(GncSummary {
                solves,
                weights: robust.into_iter().zip(weights).collect(),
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
        set_weights(problem, factors, &weights)?;
        let summary = solve(problem)?;
        let cost = summary.final_cost;
        solves.push(summary);
        q = normalised(problem, &robust, &thresholds)?;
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
        weights: robust.into_iter().zip(weights).collect(),
        mu,
        converged,
    })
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

fn set_weights(
    problem: &mut Problem,
    factors: &[(FactorId, Arc<GncWeight>)],
    weights: &[f64],
) -> Result<(), Error> {
    for ((id, cell), &weight) in factors.iter().zip(weights) {
        cell.set(weight);
        let kernel: Arc<dyn RobustKernel> = cell.clone();
        problem.set_kernel(*id, Some(kernel))?;
    }
    Ok(())
}

fn normalised(
    problem: &Problem,
    robust: &[FactorId],
    thresholds: &[f64],
) -> Result<Vec<f64>, Error> {
    robust
        .iter()
        .zip(thresholds)
        .map(|(&id, t)| Ok(problem.squared_norm(id)? / t))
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
        // Exact values (the closed-form tails of χ² with 1, 3 and 6 degrees of freedom):
        // the approximation is within 1 % near the centre and errs high in the far tail.
        for (k, tail, exact, high) in [
            (3, 1e-2, 11.345, 0.01),
            (6, 0.5, 5.348, 0.01),
            (6, 1e-3, 22.458, 0.02),
            (3, 1e-5, 25.902, 0.06),
            (1, 1e-5, 19.511, 0.12),
        ] {
            let q = chi2_quantile(k, tail);
            assert!(
                q >= exact * 0.995 && q <= exact * (1.0 + high),
                "k {k} tail {tail}: {q} against {exact}"
            );
        }
        // Wilson-Hilferty against the tabulated 30-dof value 50.892.
        assert!((chi2_quantile_99(30) - 50.892).abs() < 0.05);
    }
}
