//! The Karcher (Fréchet) mean of noisy rotations, computed with nothing but ⊕ and ⊖:
//! m ← m ⊕ (1/N) Σᵢ (Rᵢ ⊖ m), the Gauss-Newton iteration for argmin Σ ‖Rᵢ ⊖ m‖²
//! (Hartley, Trumpf, Dai & Li 2013, "Rotation averaging", IJCV 103, §5.2).
//!
//! `cargo run --release -p sextant-examples --bin rotation_mean`

use nalgebra::Vector3;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use sextant_manifolds::{LieGroup, Manifold, So3};

/// The Karcher mean of `rotations` starting from the first one; returns it with the number of
/// iterations taken until the step fell below `tol` radians.
fn karcher_mean(rotations: &[So3], tol: f64) -> (So3, usize) {
    let mut mean = rotations[0];
    for iteration in 1..=100 {
        let sum = rotations
            .iter()
            .fold(Vector3::zeros(), |acc, r| acc + r.minus(&mean));
        let step = sum / rotations.len() as f64;
        mean = mean.plus(&step);
        if step.norm() < tol {
            return (mean, iteration);
        }
    }
    (mean, 100)
}

/// `n` samples Rᵢ = R ∘ Exp(nᵢ), nᵢ ~ N(0, σ² I₃).
fn noisy_samples(truth: &So3, n: usize, sigma: f64, seed: u64) -> Vec<So3> {
    let mut rng = StdRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, sigma).unwrap_or_else(|_| unreachable!("σ is positive"));
    (0..n)
        .map(|_| {
            let noise = Vector3::from_fn(|_, _| normal.sample(&mut rng));
            truth.plus(&noise)
        })
        .collect()
}

#[allow(clippy::print_stdout)]
fn main() {
    let truth = So3::exp(&Vector3::new(0.4, -1.1, 2.0));
    println!("samples  sigma[deg]  iterations  error of first sample[deg]  error of mean[deg]");
    for (n, sigma_deg) in [(10, 5.0), (100, 5.0), (1000, 5.0), (1000, 30.0)] {
        let samples = noisy_samples(&truth, n, f64::to_radians(sigma_deg), 7);
        let (mean, iterations) = karcher_mean(&samples, 1e-12);
        let first = samples[0].minus(&truth).norm().to_degrees();
        let err = mean.minus(&truth).norm().to_degrees();
        println!("{n:7}  {sigma_deg:10.1}  {iterations:10}  {first:26.3}  {err:18.4}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mean is a stationary point of Σ‖Rᵢ ⊖ m‖², and its error shrinks like σ/√N.
    #[test]
    fn mean_is_stationary_and_consistent() {
        let truth = So3::exp(&Vector3::new(0.4, -1.1, 2.0));
        let samples = noisy_samples(&truth, 2000, 0.1, 3);
        let (mean, iterations) = karcher_mean(&samples, 1e-13);
        assert!(iterations < 20);
        let gradient: Vector3<f64> = samples.iter().map(|r| r.minus(&mean)).sum();
        assert!(gradient.norm() < 1e-9 * samples.len() as f64);
        // 4 standard errors of a 3-dof mean: 4 · 0.1 · √3 / √2000
        assert!(mean.minus(&truth).norm() < 4.0 * 0.1 * 3f64.sqrt() / 2000f64.sqrt());
    }
}
