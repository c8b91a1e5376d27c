//! Simulated pose graphs with ground truth, for demos and tests.

use nalgebra::{DMatrix, Vector3, Vector6};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use sextant_manifolds::{LieGroup, Manifold, Se2, Se3, So3};

use crate::graph::{Edge, Measurement, PoseGraph, Vertex};

/// Noise and size of a simulated Manhattan world.
#[derive(Clone, Debug, PartialEq)]
pub struct ManhattanOptions {
    /// Number of poses.
    pub poses: usize,
    /// Standard deviations of each relative measurement: x, y \[m\], θ \[rad\].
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

/// A simulated car route: the long, drifting trajectory a front end hands over.
#[derive(Clone, Debug, PartialEq)]
pub struct CarOptions {
    /// Number of poses, one per metre driven.
    pub poses: usize,
    /// Side of a city block \[m\]; the car drives on a 4 × 4 grid of blocks.
    pub block: f64,
    /// Odometry σ: x, y \[m\], θ \[rad\]. The heading noise is what makes the route drift.
    pub sigmas: [f64; 3],
    /// Loop-closure σ: x, y \[m\], θ \[rad\].
    pub loop_sigmas: [f64; 3],
    /// At most one loop closure per this many poses.
    pub loop_every: usize,
    /// Seed of the random numbers.
    pub seed: u64,
}

impl Default for CarOptions {
    fn default() -> Self {
        Self {
            poses: 4500,
            block: 100.0,
            sigmas: [0.05, 0.02, 0.004],
            loop_sigmas: [0.1, 0.1, 0.01],
            loop_every: 10,
            seed: 1,
        }
    }
}

/// A car driving a KITTI-like route: straight blocks with turns at intersections, odometry
/// whose heading noise makes the chained trajectory drift by metres, and few but strong loop
/// closures (one per `loop_every` poses at most, to a pose more than 200 poses back within
/// 2 m and 0.3 rad). The graph has edges only, so a solver starts from the odometry along
/// its spanning tree; returns it and the true poses.
pub fn car_route(options: &CarOptions) -> (PoseGraph, Vec<Se2>) {
    let mut rng = StdRng::seed_from_u64(options.seed);
    let normals = |s: [f64; 3]| {
        s.map(|v| Normal::new(0.0, v.abs()).unwrap_or_else(|_| unreachable!("σ ≥ 0")))
    };
    let information = |s: [f64; 3]| {
        DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
            3,
            s.iter().map(|v| 1.0 / (v * v).max(1e-12)),
        ))
    };
    let (odo_noise, loop_noise) = (normals(options.sigmas), normals(options.loop_sigmas));
    let (odo_info, loop_info) = (
        information(options.sigmas),
        information(options.loop_sigmas),
    );
    let mut truth = vec![Se2::identity()];
    let (mut x, mut y, mut heading) = (0.0f64, 0.0f64, 0.0f64);
    let extent = 4.0 * options.block;
    let steps = options.block.round().max(1.0) as usize;
    while truth.len() < options.poses {
        for _ in 0..steps {
            x += heading.cos();
            y += heading.sin();
            truth.push(Se2::new(x, y, heading));
            if truth.len() >= options.poses {
                break;
            }
        }
        let mut turns = [
            0.0,
            std::f64::consts::FRAC_PI_2,
            -std::f64::consts::FRAC_PI_2,
        ];
        let pick: f64 = rand::RngExt::random(&mut rng);
        turns.rotate_left((pick * 3.0) as usize % 3);
        let inside = |h: f64| {
            let (nx, ny) = (x + options.block * h.cos(), y + options.block * h.sin());
            (-1e-6..=extent + 1e-6).contains(&nx) && (-1e-6..=extent + 1e-6).contains(&ny)
        };
        heading = match turns.iter().find(|&&d| inside(heading + d)) {
            Some(d) => heading + d,
            None => heading + std::f64::consts::PI,
        };
    }
    let mut graph = PoseGraph::new();
    let measure =
        |i: usize, j: usize, noise: &[Normal<f64>; 3], info: &DMatrix<f64>, rng: &mut StdRng| {
            let z = truth[i].inverse().compose(&truth[j]);
            let n = Vector3::from_fn(|k, _| noise[k].sample(rng));
            Edge::new(
                i as u64,
                j as u64,
                Measurement::Se2(z.plus(&n)),
                info.clone(),
            )
        };
    for j in 1..truth.len() {
        graph
            .edges
            .push(measure(j - 1, j, &odo_noise, &odo_info, &mut rng));
    }
    let cell = |p: &Se2| {
        let t = p.translation();
        ((t.x / 5.0).round() as i64, (t.y / 5.0).round() as i64)
    };
    let mut cells: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
    for (i, p) in truth.iter().enumerate() {
        cells.entry(cell(p)).or_default().push(i);
    }
    let mut last = None;
    for (i, p) in truth.iter().enumerate() {
        if last.is_some_and(|l| i - l < options.loop_every) {
            continue;
        }
        let (cx, cy) = cell(p);
        let near = (-1..=1)
            .flat_map(|dx| (-1..=1).map(move |dy| (cx + dx, cy + dy)))
            .filter_map(|c| cells.get(&c))
            .flatten()
            .filter(|&&j| j + 200 < i)
            .map(|&j| {
                let d = truth[j].inverse().compose(p);
                (d.translation().norm(), d.rotation().angle().abs(), j)
            })
            .filter(|&(d, a, _)| d < 2.0 && a < 0.3)
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((_, _, j)) = near {
            graph
                .edges
                .push(measure(j, i, &loop_noise, &loop_info, &mut rng));
            last = Some(i);
        }
    }
    (graph, truth)
}

/// Size and noise of a simulated grid world ([`grid`]).
#[derive(Clone, Debug, PartialEq)]
pub struct GridOptions {
    /// Number of poses.
    pub poses: usize,
    /// Layers of SE(3) poses stacked 1 m apart instead of one layer of SE(2) poses.
    pub three_d: bool,
    /// The number of layers in 3D (the floors of a building, the altitudes of a survey).
    /// A fixed number keeps the graph's separators, and so the cost of a sparse
    /// factorisation, growing as in 2D; a cube (layers = side) makes them grow as N^(2/3).
    pub layers: usize,
    /// σ of each relative translation coordinate \[m\].
    pub sigma_translation: f64,
    /// σ of each relative rotation coordinate \[rad\].
    pub sigma_rotation: f64,
    /// Seed of the random numbers.
    pub seed: u64,
}

impl Default for GridOptions {
    fn default() -> Self {
        Self {
            poses: 10_000,
            three_d: false,
            layers: 4,
            sigma_translation: 0.05,
            sigma_rotation: 0.01,
            seed: 1,
        }
    }
}

/// A robot sweeping a square lattice of side ⌈√(N/L)⌉ m row by row, back and forth, layer
/// after layer (L = 1 in 2D, [`GridOptions::layers`] in 3D), sized at will for scale
/// benchmarks. Each pose has an odometry edge to its predecessor and a loop closure to each
/// lattice neighbour it has already visited in the next row either way (and, in 3D, one
/// layer down), so a graph has about 2N edges (3D with 4 layers: 2.7N; a cube: 3N) and a
/// sparsity that grows linearly.
///
/// Every measurement is the true relative pose z ⊕ n, n ~ N(0, diag(σ_t², σ_t², σ_r²)) in
/// 2D and N(0, diag(σ_t² I₃, σ_r² I₃)) in 3D. The information is written in g2o's
/// convention: in 3D its rotation block is 4/σ_r², because g2o's error is the quaternion's
/// vector part, θ/2 to first order. The vertices are the odometry chained from the origin
/// (the drifted guess a front end hands over); returns the graph and the true poses (none
/// for N = 0).
pub fn grid(options: &GridOptions) -> (PoseGraph, Vec<Vertex>) {
    let n = options.poses;
    if n == 0 {
        return (PoseGraph::new(), Vec::new());
    }
    let layers = if options.three_d {
        options.layers.max(1)
    } else {
        1
    };
    let mut side = (((n / layers) as f64).sqrt().round() as usize).max(1);
    while side * side * layers < n {
        side += 1;
    }
    let sites: Vec<[usize; 3]> = (0..n).map(|k| grid_site(k, side)).collect();
    let truth: Vec<Vertex> = sites
        .iter()
        .map(|&[x, y, z]| {
            let yaw = if y % 2 == 0 {
                0.0
            } else {
                std::f64::consts::PI
            };
            if options.three_d {
                let t = Vector3::new(x as f64, y as f64, z as f64);
                Vertex::Se3(Se3::from_parts(So3::exp(&Vector3::new(0.0, 0.0, yaw)), t))
            } else {
                Vertex::Se2(Se2::new(x as f64, y as f64, yaw))
            }
        })
        .collect();
    let mut index = vec![usize::MAX; side * side * layers];
    for (k, &[x, y, z]) in sites.iter().enumerate() {
        index[x + side * (y + side * z)] = k;
    }
    let mut rng = StdRng::seed_from_u64(options.seed);
    let (st, sr) = (
        options.sigma_translation.abs(),
        options.sigma_rotation.abs(),
    );
    let normal = |s: f64| Normal::new(0.0, s).unwrap_or_else(|_| unreachable!("σ ≥ 0"));
    let (nt, nr) = (normal(st), normal(sr));
    let (it, ir) = (1.0 / (st * st).max(1e-12), 1.0 / (sr * sr).max(1e-12));
    let information = if options.three_d {
        DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&[
            it,
            it,
            it,
            4.0 * ir,
            4.0 * ir,
            4.0 * ir,
        ]))
    } else {
        DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&[it, it, ir]))
    };
    let mut graph = PoseGraph::new();
    let mut chained = Vec::with_capacity(n);
    chained.push(truth[0]);
    let mut measure = |i: usize, j: usize| {
        // The translation coordinates come first in both tangents.
        let mut noise = |k: usize, translations: usize| {
            if k < translations {
                nt.sample(&mut rng)
            } else {
                nr.sample(&mut rng)
            }
        };
        let measurement = match (&truth[i], &truth[j]) {
            (Vertex::Se3(a), Vertex::Se3(b)) => {
                let n = Vector6::from_fn(|k, _| noise(k, 3));
                Measurement::Se3(a.inverse().compose(b).plus(&n))
            }
            (Vertex::Se2(a), Vertex::Se2(b)) => {
                let n = Vector3::from_fn(|k, _| noise(k, 2));
                Measurement::Se2(a.inverse().compose(b).plus(&n))
            }
            _ => unreachable!("a grid holds poses of one kind"),
        };
        Edge::new(i as u64, j as u64, measurement, information.clone())
    };
    for (k, &[x, y, z]) in sites.iter().enumerate().skip(1) {
        let odometry = measure(k - 1, k);
        let next = match (&chained[k - 1], &odometry.measurement) {
            (Vertex::Se3(p), Measurement::Se3(m)) => Vertex::Se3(p.compose(m)),
            (Vertex::Se2(p), Measurement::Se2(m)) => Vertex::Se2(p.compose(m)),
            _ => unreachable!("a grid holds poses of one kind"),
        };
        chained.push(next);
        graph.edges.push(odometry);
        // The neighbours one row either way (a reversed layer sweeps its rows downwards)
        // and one layer down; those visited before the predecessor get a closure.
        let neighbours = [
            (y > 0).then(|| x + side * (y - 1 + side * z)),
            (y + 1 < side).then(|| x + side * (y + 1 + side * z)),
            (z > 0).then(|| x + side * (y + side * (z - 1))),
        ];
        for site in neighbours.into_iter().flatten() {
            let i = index[site];
            if i < k - 1 {
                graph.edges.push(measure(i, k));
            }
        }
    }
    for (id, x) in chained.into_iter().enumerate() {
        graph.vertices.insert(id as u64, x);
    }
    (graph, truth)
}

/// The lattice site (x, y, z) of the k-th pose of [`grid`]'s sweep: rows back and forth
/// within a layer, and every other layer swept in reverse so that consecutive poses are
/// always 1 m apart.
fn grid_site(k: usize, side: usize) -> [usize; 3] {
    let area = side * side;
    let (layer, mut m) = (k / area, k % area);
    if layer % 2 == 1 {
        m = area - 1 - m;
    }
    let (row, col) = (m / side, m % side);
    let x = if row % 2 == 0 { col } else { side - 1 - col };
    [x, row, layer]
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

    #[test]
    fn a_grid_has_its_lattices_edges_and_one_metre_steps() {
        for (three_d, poses, side) in [(false, 400, 20), (true, 343, 7)] {
            let options = GridOptions {
                poses,
                three_d,
                layers: 7,
                ..GridOptions::default()
            };
            let (graph, truth) = grid(&options);
            assert_eq!((truth.len(), graph.vertices.len()), (poses, poses));
            // One closure per row and per layer neighbour already visited, except where that
            // neighbour is the predecessor (the first pose of a row or a layer).
            let rows = side * (side - 1) - (side - 1);
            let expected = if three_d {
                (poses - 1) + side * rows + (side - 1) * (side * side - 1)
            } else {
                (poses - 1) + rows
            };
            assert_eq!(graph.edges.len(), expected, "3D: {three_d}");
            for e in &graph.edges {
                let (a, b) = (&truth[e.from as usize], &truth[e.to as usize]);
                let d = match (a, b) {
                    (Vertex::Se2(a), Vertex::Se2(b)) => (a.translation() - b.translation()).norm(),
                    (Vertex::Se3(a), Vertex::Se3(b)) => (a.translation() - b.translation()).norm(),
                    _ => panic!("mixed poses"),
                };
                assert!(
                    (d - 1.0).abs() < 1e-9,
                    "edge {}-{} spans {d} m",
                    e.from,
                    e.to
                );
            }
        }
    }
}
