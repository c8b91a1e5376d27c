//! Simulated pose graphs with ground truth, for demos and tests.

use nalgebra::{DMatrix, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use sextant_manifolds::{LieGroup, Manifold, Se2};

use crate::graph::{Edge, Measurement, PoseGraph, Vertex};

/// Noise and size of a simulated Manhattan world.
#[derive(Clone, Debug, PartialEq)]
pub struct ManhattanOptions {
    /// Number of poses.
    pub poses: usize,
    /// Standard deviations of each relative measurement: x, y [m], θ [rad].
    pub sigmas: [f64; 3],
    /// Probability of a loop closure to each earlier pose on the same grid cell.
    pub closure_probability: f64,
    /// Seed of the random numbers.
    pub seed: u64,
}

impl Default for ManhattanOptions {
    fn default() -> Self {
        Self {
            poses: 1000,
            sigmas: [0.03, 0.03, 0.01],
            closure_probability: 0.3,
            seed: 1,
        }
    }
}

/// A robot on a 1 m grid (Olson, Leonard & Teller 2006, "Fast iterative alignment of pose
/// graphs with poor initial estimates": the Manhattan world): it steps forward and turns by
/// ±90° at random; odometry and loop closures to earlier visits of the same cell are the true
/// relative poses perturbed by x ⊕ N(0, diag(σ²)), with the matching information matrix. The
/// graph's vertices are the odometry chained from the origin; returns it and the true poses.
pub fn manhattan(options: &ManhattanOptions) -> (PoseGraph, Vec<Se2>) {
    let mut rng = StdRng::seed_from_u64(options.seed);
    let unit = |s: f64| Normal::new(0.0, s).unwrap_or_else(|_| unreachable!("σ ≥ 0"));
    let noise: Vec<Normal<f64>> = options.sigmas.iter().map(|&s| unit(s.abs())).collect();
    let info = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        3,
        options.sigmas.iter().map(|s| 1.0 / (s * s).max(1e-12)),
    ));
    let mut truth = vec![Se2::identity()];
    let mut cell = (0i64, 0i64, 0u8);
    for _ in 1..options.poses {
        let turn: f64 = rand::RngExt::random(&mut rng);
        cell.2 = if turn < 0.15 {
            (cell.2 + 1) % 4
        } else if turn < 0.3 {
            (cell.2 + 3) % 4
        } else {
            cell.2
        };
        let (dx, dy) = [(1, 0), (0, 1), (-1, 0), (0, -1)][cell.2 as usize];
        // Stay within a 20 × 20 block, so the robot keeps coming back.
        if (cell.0 + dx).abs() > 10 || (cell.1 + dy).abs() > 10 {
            cell.2 = (cell.2 + 2) % 4;
        }
        let (dx, dy) = [(1, 0), (0, 1), (-1, 0), (0, -1)][cell.2 as usize];
        cell = (cell.0 + dx, cell.1 + dy, cell.2);
        truth.push(Se2::new(
            cell.0 as f64,
            cell.1 as f64,
            f64::from(cell.2) * std::f64::consts::FRAC_PI_2,
        ));
    }
    let mut graph = PoseGraph::new();
    let measure = |i: usize, j: usize, rng: &mut StdRng| {
        let z = truth[i].inverse().compose(&truth[j]);
        let n = Vector3::from_fn(|k, _| noise[k].sample(rng));
        Edge::new(
            i as u64,
            j as u64,
            Measurement::Se2(z.plus(&n)),
            info.clone(),
        )
    };
    let mut chained = vec![Se2::identity()];
    for j in 1..truth.len() {
        let e = measure(j - 1, j, &mut rng);
        if let Measurement::Se2(z) = e.measurement {
            chained.push(chained[j - 1].compose(&z));
        }
        graph.edges.push(e);
        for i in 0..j.saturating_sub(10) {
            let same = truth[i].translation() == truth[j].translation();
            let draw: f64 = rand::RngExt::random(&mut rng);
            if same && draw < options.closure_probability {
                graph.edges.push(measure(i, j, &mut rng));
            }
        }
    }
    for (id, x) in chained.into_iter().enumerate() {
        graph.vertices.insert(id as u64, Vertex::Se2(x));
    }
    (graph, truth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_world_has_loops_and_the_noise_it_claims() {
        let (graph, truth) = manhattan(&ManhattanOptions::default());
        assert_eq!(truth.len(), 1000);
        assert_eq!(graph.vertices.len(), 1000);
        let loops = graph.loop_closures().count();
        assert!(loops > 100, "{loops} loop closures");
        // residual θ of the odometry against the truth has about the claimed σ
        let errs: Vec<f64> = graph
            .odometry()
            .map(|e| match e.measurement {
                Measurement::Se2(z) => {
                    let t = truth[e.from as usize]
                        .inverse()
                        .compose(&truth[e.to as usize]);
                    z.minus(&t).z
                }
                _ => 0.0,
            })
            .collect();
        let sd = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        assert!((sd - 0.01).abs() < 0.0015, "σ_θ = {sd}");
        let (again, _) = manhattan(&ManhattanOptions::default());
        assert_eq!(again.edges.len(), graph.edges.len());
    }
}
