//! Rotation averaging on a graph: estimate N rotations R₀ … R_{N−1} from noisy measurements of
//! some of their relative rotations, Rᵢⱼ = Rᵢ⁻¹ Rⱼ Exp(n), n ~ N(0, σ² I₃), by minimising
//! ½ Σ ‖Log(Rᵢⱼ⁻¹ Rᵢ⁻¹ Rⱼ)‖²/σ² with Levenberg-Marquardt (multiple rotation averaging in
//! Hartley, Trumpf, Dai & Li 2013, "Rotation averaging", IJCV 103; the rotation half of
//! pose-graph SLAM).
//!
//! The graph is an odometry chain 0 → 1 → … → N−1 plus random extra edges. Rotation 0 is held
//! at its true value (the gauge); the initial guess chains the noisy odometry, so its error
//! grows like a random walk; the optimum spreads the error over every cycle. The residual is a
//! [`Residual`] written once over any scalar and differentiated by dual numbers
//! (`sextant_factors::Between<So3>` is the same factor with analytic Jacobians). The marginal
//! covariances predict the error left after optimisation, which the example prints beside it.
//! (`rotation_mean` averages many measurements of *one* rotation with ⊕ and ⊖ alone.)
//!
//! `cargo run --release -p sextant-examples --bin rotation_averaging`

use sextant_core::Optimizer as _;
use std::collections::HashSet;
use std::error::Error;

use nalgebra::{SVector, Vector3};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal, StandardNormal};
use sextant_core::Summary;
use sextant_core::symbols::X;
use sextant_core::{AutoDiff, LevenbergMarquardt, Marginals, NoiseModel, Problem, Residual};
use sextant_manifolds::{LieGroup, Manifold, Real, So3};

/// e = Log(z⁻¹ Rᵢ⁻¹ Rⱼ) = Rⱼ ⊖ (Rᵢ ∘ z) for the measurement z of Rᵢ⁻¹ Rⱼ.
struct RelativeRotation {
    z: So3,
}

impl Residual<6, 3> for RelativeRotation {
    type Vars = (So3, So3);
    fn residual<T: Real>(&self, (ri, rj): (So3<T>, So3<T>)) -> SVector<T, 3> {
        rj.minus(&ri.compose(&self.z.cast()))
    }
}

/// True rotations and measured relative rotations (i, j, Rᵢⱼ); the first N − 1 edges are the
/// odometry chain in order.
struct Graph {
    truth: Vec<So3>,
    edges: Vec<(usize, usize, So3)>,
    sigma: f64,
}

/// A rotation uniformly distributed on SO(3): a normalised 4-D Gaussian quaternion.
fn random_rotation(rng: &mut StdRng) -> So3 {
    let mut g = || -> f64 { StandardNormal.sample(rng) };
    So3::try_from_xyzw(g(), g(), g(), g()).unwrap_or_else(So3::identity)
}

/// `n` random rotations, the chain and `extra` distinct random edges (as many as there are
/// pairs at most), measured with noise σ.
fn simulate(n: usize, extra: usize, sigma: f64, seed: u64) -> Result<Graph, Box<dyn Error>> {
    let extra = extra.min(n * n.saturating_sub(1) / 2 - n.saturating_sub(1));
    let mut rng = StdRng::seed_from_u64(seed);
    let truth: Vec<So3> = (0..n).map(|_| random_rotation(&mut rng)).collect();
    let mut pairs: Vec<(usize, usize)> = (1..n).map(|j| (j - 1, j)).collect();
    let mut seen: HashSet<(usize, usize)> = pairs.iter().copied().collect();
    while pairs.len() < n - 1 + extra {
        let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
        if a != b && seen.insert((a.min(b), a.max(b))) {
            pairs.push((a, b));
        }
    }
    let noise = Normal::new(0.0, sigma)?;
    let edges = pairs
        .into_iter()
        .map(|(i, j)| {
            let n = Vector3::from_fn(|_, _| noise.sample(&mut rng));
            (i, j, truth[i].inverse().compose(&truth[j]).plus(&n))
        })
        .collect();
    Ok(Graph {
        truth,
        edges,
        sigma,
    })
}

/// R̂₀ = R₀ and R̂ᵢ₊₁ = R̂ᵢ ∘ Rᵢ,ᵢ₊₁: the noisy odometry chained.
fn chained_odometry(graph: &Graph) -> Vec<So3> {
    let mut out = vec![graph.truth[0]];
    for (_, _, z) in &graph.edges[..graph.truth.len() - 1] {
        let next = out[out.len() - 1].compose(z);
        out.push(next);
    }
    out
}

/// √(mean ‖Log(Rᵢ⁻¹ R̂ᵢ)‖²) over the free rotations, in radians.
fn rms_error(estimate: &[So3], truth: &[So3]) -> f64 {
    let sum: f64 = (1..truth.len())
        .map(|i| estimate[i].minus(&truth[i]).norm_squared())
        .sum();
    (sum / (truth.len() - 1) as f64).sqrt()
}

/// The optimised rotations, the summary, and the RMS error the marginal covariances predict,
/// √(mean tr Σᵢ).
fn solve(graph: &Graph, initial: &[So3]) -> Result<(Vec<So3>, Summary, f64), Box<dyn Error>> {
    let mut problem = Problem::new();
    for (i, r) in initial.iter().enumerate() {
        problem.add_variable(X(i as u64), *r);
    }
    for &(i, j, z) in &graph.edges {
        let factor = AutoDiff::new([X(i as u64), X(j as u64)], RelativeRotation { z });
        problem.add_factor(factor, NoiseModel::isotropic(3, graph.sigma)?)?;
    }
    problem.set_constant(X(0), true)?;
    let summary = LevenbergMarquardt::default().optimize(&mut problem)?;
    let estimate = (0..initial.len())
        .map(|i| problem.values().get::<So3>(X(i as u64)).copied())
        .collect::<Result<Vec<_>, _>>()?;
    let mut marginals = Marginals::new(&problem)?;
    let mut trace = 0.0;
    for i in 1..initial.len() {
        trace += marginals.covariance(X(i as u64))?.trace();
    }
    let predicted = (trace / (initial.len() - 1) as f64).sqrt();
    Ok((estimate, summary, predicted))
}

#[allow(clippy::print_stdout)]
fn main() -> Result<(), Box<dyn Error>> {
    let graph = simulate(100, 150, 0.05, 1)?;
    let deg = |r: f64| r.to_degrees();
    println!(
        "{} rotations, {} relative measurements, σ = {:.2}° per axis",
        graph.truth.len(),
        graph.edges.len(),
        deg(graph.sigma)
    );
    let initial = chained_odometry(&graph);
    let (estimate, summary, predicted) = solve(&graph, &initial)?;
    println!("RMS angular error of rotations 1..N relative to the truth:");
    println!(
        "  chained odometry  {:7.3}°",
        deg(rms_error(&initial, &graph.truth))
    );
    println!(
        "  after LM          {:7.3}°",
        deg(rms_error(&estimate, &graph.truth))
    );
    println!(
        "  marginals predict {:7.3}°  (√ mean tr Σᵢ)",
        deg(predicted)
    );
    println!(
        "LM: {} iterations ({} accepted), cost {:.4e} -> {:.4e}, {:?}, {:.1} ms",
        summary.iterations.len(),
        summary.accepted_steps(),
        summary.initial_cost,
        summary.final_cost,
        summary.termination,
        summary.total_seconds * 1e3
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use sextant_core::Factor;
    use sextant_factors::Between;

    /// The dual-number Jacobian of the residual is the analytic one of `Between<So3>`.
    #[test]
    fn autodiff_matches_between() {
        let graph = simulate(5, 3, 0.1, 4).unwrap();
        for &(i, j, z) in &graph.edges {
            let (a, b) = (
                graph.truth[i].plus(&Vector3::new(0.3, -0.2, 0.1)),
                graph.truth[j],
            );
            let auto = AutoDiff::new([X(0), X(1)], RelativeRotation { z });
            let (mut r0, mut j0) = ([0.0; 3], [0.0; 18]);
            let (mut r1, mut j1) = ([0.0; 3], [0.0; 18]);
            auto.evaluate(&[&a, &b], &mut r0, Some(&mut j0)).unwrap();
            Between::<So3>::new(X(0), X(1), z)
                .evaluate(&[&a, &b], &mut r1, Some(&mut j1))
                .unwrap();
            for (x, y) in r0.iter().chain(&j0).zip(r1.iter().chain(&j1)) {
                assert!((x - y).abs() < 1e-12, "{r0:?} {j0:?} vs {r1:?} {j1:?}");
            }
        }
    }

    /// On five random graphs of the example's size: LM converges in a few iterations, and the
    /// RMS error falls to below a fifth of the chained odometry's and below twice the RMS the
    /// marginal covariances predict, √(mean tr Σᵢ) (1.2σ to 2.3σ here, σ per axis). Under the
    /// Gaussian model RMS² is a weighted sum of χ²₁ variables with mean mean tr Σᵢ; the errors
    /// are strongly correlated (every rotation shares the error of the anchor's few edges, a
    /// 3-dof common rotation) but that leaves about 3 or more effective degrees of freedom, so
    /// exceeding twice the prediction has a probability of about P(χ²₃ > 12) < 1% or less. On
    /// 45 graphs the ratio was 0.65 to 1.5, and the RMS error 0.9σ to 3σ.
    #[test]
    fn optimisation_averages_the_noise_out() {
        for seed in 1..=5 {
            let graph = simulate(100, 150, 0.05, seed).unwrap();
            let initial = chained_odometry(&graph);
            let (estimate, summary, predicted) = solve(&graph, &initial).unwrap();
            assert!(summary.termination.converged(), "{summary}");
            assert!(summary.iterations.len() < 20, "{summary}");
            let before = rms_error(&initial, &graph.truth);
            let after = rms_error(&estimate, &graph.truth);
            assert!(after < before / 5.0, "seed {seed}: {after} vs {before}");
            assert!(
                after < 2.0 * predicted,
                "seed {seed}: {after} vs predicted {predicted}"
            );
        }
    }
}
