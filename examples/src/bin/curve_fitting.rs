//! Robust curve fitting: sextant-core on a problem with no geometry in it.
//!
//! Fit y = exp(m x + c) to 100 points with Gaussian noise (σ = 0.2), 10 of which are gross
//! outliers (y pushed up by 2 to 6, as spurious echoes of a sensor would be), once with the
//! plain least-squares cost ½Σ r²/σ² and once with a Cauchy kernel, ½Σ ρ(r²/σ²). The unknown
//! (m, c) is one `Vector2` variable; each point is a [`Residual`] of it, differentiated by dual
//! numbers; [`Marginals`] gives the covariance of the estimate (the Laplace approximation at the
//! optimum, σ taken as known; with the kernel, each point's information is weighted by ρ′, so
//! the outliers hardly count and the inliers count a little less). The problem follows Ceres'
//! `curve_fitting.cc` and `robust_curve_fitting.cc`.
//!
//! `cargo run --release -p sextant-examples --bin curve_fitting`

use sextant_core::Optimizer as _;
use std::error::Error;
use std::sync::Arc;

use nalgebra::{SVector, Vector2};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use sextant_core::symbols::P;
use sextant_core::{AutoDiff, LevenbergMarquardt, Marginals, NoiseModel, Problem, Residual};
use sextant_core::{RobustKernel, Summary};
use sextant_manifolds::{Real, lit};

/// The true (m, c).
const TRUTH: [f64; 2] = [0.3, 0.1];
/// The standard deviation of the inliers' noise.
const SIGMA: f64 = 0.2;
/// The Cauchy scale c, in units of σ: 2.3849 gives 95% of least squares' efficiency on outlier-free Gaussian data.
const CAUCHY_SCALE: f64 = 2.3849;

/// One observation: r(m, c) = y − exp(m x + c).
#[derive(Clone)]
struct ExpPoint {
    x: f64,
    y: f64,
}

impl Residual<2, 1> for ExpPoint {
    type Vars = (Vector2<f64>,);
    fn residual<T: Real>(&self, (p,): (Vector2<T>,)) -> SVector<T, 1> {
        SVector::from([lit::<T>(self.y) - (p.x * lit::<T>(self.x) + p.y).exp()])
    }
}

/// Cauchy's loss ρ(s) = c² log(1 + s/c²) of the squared whitened residual s, with
/// ρ′ = 1/(1 + s/c²) and ρ″ = −1/(c² (1 + s/c²)²). Deliberately tiny, to show the hook: the
/// library's own kernels are to come in a separate crate (`sextant-robust`).
#[derive(Debug)]
struct Cauchy {
    c2: f64,
}

impl RobustKernel for Cauchy {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let u = 1.0 + s / self.c2;
        [self.c2 * u.ln(), 1.0 / u, -1.0 / (self.c2 * u * u)]
    }
}

/// `n` points on x ∈ [0, 5) with N(0, σ²) noise, `outliers` of them (chosen at random)
/// pushed up by 2 to 6.
fn data(n: usize, outliers: usize, seed: u64) -> Result<Vec<ExpPoint>, Box<dyn Error>> {
    let mut rng = StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, SIGMA)?;
    let mut points: Vec<ExpPoint> = (0..n)
        .map(|i| {
            let x = 5.0 * i as f64 / n as f64;
            let y = (TRUTH[0] * x + TRUTH[1]).exp() + noise.sample(&mut rng);
            ExpPoint { x, y }
        })
        .collect();
    for i in rand::seq::index::sample(&mut rng, n, outliers) {
        points[i].y += rng.random_range(2.0..6.0);
    }
    Ok(points)
}

/// An estimate of (m, c).
struct Fit {
    /// (m̂, ĉ).
    estimate: Vector2<f64>,
    /// Their marginal standard deviations.
    sd: Vector2<f64>,
    /// How the optimiser went.
    summary: Summary,
}

/// Fits (m, c) from (0, 0), with `kernel` on every point if given.
fn fit(points: &[ExpPoint], kernel: Option<Arc<dyn RobustKernel>>) -> Result<Fit, Box<dyn Error>> {
    let mut problem = Problem::new();
    problem.add_variable(P(0), Vector2::new(0.0, 0.0));
    for point in points {
        let factor = Box::new(AutoDiff::new([P(0)], point.clone()));
        problem.add_entry(factor, NoiseModel::isotropic(1, SIGMA)?, kernel.clone())?;
    }
    let summary = LevenbergMarquardt::default().optimize(&mut problem)?;
    let estimate = *problem.values().get::<Vector2<f64>>(P(0))?;
    let covariance = Marginals::new(&problem)?.covariance(P(0))?;
    let sd = Vector2::new(covariance[(0, 0)].sqrt(), covariance[(1, 1)].sqrt());
    Ok(Fit {
        estimate,
        sd,
        summary,
    })
}

#[allow(clippy::print_stdout)]
fn main() -> Result<(), Box<dyn Error>> {
    let points = data(100, 10, 1)?;
    println!("{} points, 10 of them outliers, σ = {SIGMA}", points.len());
    println!("fit        m          c          sd(m)     sd(c)     iterations");
    println!("truth    {:9.5}  {:9.5}", TRUTH[0], TRUTH[1]);
    let cauchy: Arc<dyn RobustKernel> = Arc::new(Cauchy {
        c2: CAUCHY_SCALE * CAUCHY_SCALE,
    });
    for (name, kernel) in [("L2", None), ("Cauchy", Some(cauchy))] {
        let Fit {
            estimate: p,
            sd,
            summary,
        } = fit(&points, kernel)?;
        let iterations = summary.iterations.len();
        println!(
            "{name:7}  {:9.5}  {:9.5}  {:8.5}  {:8.5}  {iterations:4} ({:?})",
            p.x, p.y, sd.x, sd.y, summary.termination
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cauchy() -> Option<Arc<dyn RobustKernel>> {
        Some(Arc::new(Cauchy {
            c2: CAUCHY_SCALE * CAUCHY_SCALE,
        }))
    }

    /// ρ′ and ρ″ are the derivatives of ρ (central differences), and ρ(0) = 0, ρ′(0) = 1.
    #[test]
    fn kernel_derivatives() {
        let k = Cauchy { c2: 2.0 };
        assert_eq!(k.evaluate(0.0)[..2], [0.0, 1.0]);
        for s in [0.1, 1.0, 7.0, 50.0] {
            let h = 1e-5 * s;
            let [_, d1, d2] = k.evaluate(s);
            let fd1 = (k.evaluate(s + h)[0] - k.evaluate(s - h)[0]) / (2.0 * h);
            let fd2 = (k.evaluate(s + h)[1] - k.evaluate(s - h)[1]) / (2.0 * h);
            assert!(
                (d1 - fd1).abs() < 1e-8 && (d2 - fd2).abs() < 1e-8,
                "s = {s}"
            );
        }
    }

    /// The Cauchy fit is within 4 of its marginal standard deviations of the truth in both m
    /// and c (a 6e-5 two-sided Gaussian tail each, if the inliers alone determined it), and the
    /// L2 fit, dragged up by the one-sided outliers, is outside that box and at least 3 times
    /// as far out. How far L2 is dragged depends on where the outliers fall: on 30 seeds the
    /// Cauchy fit was at most 2.3 sd off and L2 3.3 to 17.6 sd (8.6 to 15.6 on these five).
    #[test]
    fn robust_fit_recovers_the_curve_and_l2_does_not() {
        // the larger of |m̂ − m|/sd(m) and |ĉ − c|/sd(c), in the robust fit's standard
        // deviations (the L2 fit's own are smaller: it takes the outliers for information)
        let z = |p: Vector2<f64>, sd: Vector2<f64>| {
            let e = p - Vector2::from(TRUTH);
            (e.x / sd.x).abs().max((e.y / sd.y).abs())
        };
        for seed in 1..=5 {
            let points = data(100, 10, seed).unwrap();
            let robust = fit(&points, cauchy()).unwrap();
            assert!(robust.summary.termination.converged(), "{}", robust.summary);
            let (sd, robust) = (robust.sd, robust.estimate);
            let l2 = fit(&points, None).unwrap().estimate;
            let (z_robust, z_l2) = (z(robust, sd), z(l2, sd));
            assert!(z_robust < 4.0, "seed {seed}: {robust} is {z_robust} sd off");
            assert!(
                z_l2 > 4.0 && z_l2 > 3.0 * z_robust,
                "seed {seed}: L2 {z_l2} sd vs robust {z_robust} sd"
            );
        }
    }

    /// On clean data both fits agree with the truth, and the kernel costs little accuracy.
    #[test]
    fn clean_data() {
        let points = data(100, 0, 9).unwrap();
        let Fit {
            estimate: l2, sd, ..
        } = fit(&points, None).unwrap();
        let robust = fit(&points, cauchy()).unwrap().estimate;
        for p in [l2, robust] {
            assert!((p.x - TRUTH[0]).abs() < 4.0 * sd.x && (p.y - TRUTH[1]).abs() < 4.0 * sd.y);
        }
        let d = (l2 - robust).abs();
        assert!(d.x < sd.x && d.y < sd.y, "{d} vs {sd}");
    }
}
