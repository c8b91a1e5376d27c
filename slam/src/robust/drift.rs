//! Whether the loop closures a robust solution rejects look like the true closures of a
//! drifted stretch rather than outliers: closures whose ends are near each other on both
//! sides agree on where one side is relative to the other when they are true, however far
//! the stretch has drifted, while outliers drawn at random do not.
//!
//! Two pose-to-pose closures k: a → b and j: c → d, oriented so that a ≤ b and c ≤ d, are
//! compared by the cycle a → b → d → c → a that closes them through the solution's own
//! relative poses of the nearby ends (the pairwise consistency of Mangelson, Dominic, Eustice
//! & Vasudevan 2018, "Pairwise consistent measurement set maximization for robust multi-robot
//! map merging", ICRA): k is evaluated with b moved to where j puts it,
//! x_b′ = x_c z_j x_d⁻¹ x_b. A stretch that drifted as a whole keeps the relative poses of
//! nearby poses, so true closures pass; an outlier's measurement is drawn independently of
//! the others, so it fails with any closure but those of its own group.

use std::collections::BTreeMap;

use sextant_manifolds::LieGroup;
use sextant_robust::chi2_quantile_99;

use crate::SlamError;
use crate::graph::{Measurement, PoseGraph, Vertex};
use crate::posegraph::{ErrorConvention, edge_chi2_at};

/// How far apart (in pose ids) the ends of two rejected closures may be to be compared: the
/// relative pose of poses that near is what the odometry says, drifted or not. Wide enough
/// for routes whose closures are sparse (the simulated car route has one per 10 poses at
/// most).
const WINDOW: u64 = 25;

/// The size of the largest set of `rejected` edges (indices into `graph.edges`) that are
/// linked by pairwise consistent closures, at `vertices`. `scale` multiplies the χ² 0.99
/// quantile the cycles are tested against (the variance factor's test scale): each cycle
/// is judged as if its two closures and each odometry step between their nearby ends had a
/// closure's noise, so that closures farther apart are allowed the drift between them.
pub(super) fn largest_consistent_set(
    graph: &PoseGraph,
    vertices: &BTreeMap<u64, Vertex>,
    rejected: &[usize],
    convention: ErrorConvention,
    scale: f64,
) -> Result<usize, SlamError> {
    // (low end, high end, edge index, the measurement from the low end to the high end)
    let mut closures: Vec<(u64, u64, usize, Measurement)> = rejected
        .iter()
        .filter_map(|&index| {
            let e = graph.edges.get(index)?;
            let z = match (e.measurement, e.from <= e.to) {
                (m @ (Measurement::Se2(_) | Measurement::Se3(_)), true) => m,
                (Measurement::Se2(z), false) => Measurement::Se2(z.inverse()),
                (Measurement::Se3(z), false) => Measurement::Se3(z.inverse()),
                _ => return None,
            };
            Some((e.from.min(e.to), e.from.max(e.to), index, z))
        })
        .collect();
    closures.sort_by_key(|c| (c.0, c.1));
    let mut parent: Vec<usize> = (0..closures.len()).collect();
    let mut r = Vec::new();
    for k in 0..closures.len() {
        let (a, b, index, _) = closures[k];
        let edge = &graph.edges[index];
        let (Some(xa), Some(xb)) = (vertices.get(&a), vertices.get(&b)) else {
            continue;
        };
        for (j, &(c, d, other, z)) in closures.iter().enumerate().skip(k + 1) {
            if c > a.saturating_add(WINDOW) {
                break;
            }
            if b.abs_diff(d) > WINDOW || find(&mut parent, j) == find(&mut parent, k) {
                continue;
            }
            let (Some(xc), Some(xd)) = (vertices.get(&c), vertices.get(&d)) else {
                continue;
            };
            let Some(moved) = through(xc, &z, xd, xb) else {
                continue;
            };
            let (chi2, dim) = match edge.from <= edge.to {
                true => edge_chi2_at(edge, xa, &moved, convention, &mut r)?,
                false => edge_chi2_at(edge, &moved, xa, convention, &mut r)?,
            };
            let steps = (c - a + b.abs_diff(d)) as f64;
            let test = (2.0 + steps) * scale * chi2_quantile_99(dim.max(1));
            log::trace!("closures {index} and {other}: cycle χ² {chi2:.3e}, test {test:.3e}");
            if chi2 <= test {
                let (rk, rj) = (find(&mut parent, k), find(&mut parent, j));
                parent[rj] = rk;
            }
        }
    }
    let mut sizes = vec![0usize; closures.len()];
    for k in 0..closures.len() {
        sizes[find(&mut parent, k)] += 1;
    }
    Ok(sizes.into_iter().max().unwrap_or(0))
}

/// x_c z x_d⁻¹ x_b: where the closure c → d with measurement `z` puts pose b, given the
/// relative pose of d and b at the solution. `None` when the kinds do not match.
fn through(xc: &Vertex, z: &Measurement, xd: &Vertex, xb: &Vertex) -> Option<Vertex> {
    Some(match (xc, z, xd, xb) {
        (Vertex::Se2(c), Measurement::Se2(z), Vertex::Se2(d), Vertex::Se2(b)) => {
            Vertex::Se2(c.compose(z).compose(&d.inverse()).compose(b))
        }
        (Vertex::Se3(c), Measurement::Se3(z), Vertex::Se3(d), Vertex::Se3(b)) => {
            Vertex::Se3(c.compose(z).compose(&d.inverse()).compose(b))
        }
        _ => return None,
    })
}

/// The representative of `i`'s set (union-find with path halving).
fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;
    use sextant_manifolds::Se2;

    use super::*;
    use crate::graph::Edge;

    /// A 200-pose S-shaped route at its true poses, then poses 100.. moved as a whole by 8 m
    /// and 0.3 rad, as a drifted stretch is.
    fn drifted_route() -> (BTreeMap<u64, Se2>, BTreeMap<u64, Vertex>) {
        let mut truth = BTreeMap::new();
        let mut x = Se2::new(0.0, 0.0, 0.0);
        for i in 0..200u64 {
            truth.insert(i, x);
            x = x.compose(&Se2::new(1.0, 0.0, 0.05 * ((i / 40) as f64).cos()));
        }
        let shift = Se2::new(8.0, -3.0, 0.3);
        let vertices = truth
            .iter()
            .map(|(&i, x)| {
                let at = if i >= 100 { shift.compose(x) } else { *x };
                (i, Vertex::Se2(at))
            })
            .collect();
        (truth, vertices)
    }

    fn closure(from: u64, to: u64, z: Se2) -> Edge {
        Edge::new(
            from,
            to,
            Measurement::Se2(z),
            DMatrix::identity(3, 3) * 100.0,
        )
    }

    #[test]
    fn the_true_closures_of_a_drifted_stretch_agree_and_random_outliers_do_not() {
        let (truth, vertices) = drifted_route();
        let mut graph = PoseGraph::new();
        // Six true closures from the first half into the drifted one, ends a few poses
        // apart, one of them written from the later pose to the earlier.
        for (a, b) in [(10, 150), (12, 152), (15, 155), (18, 158), (20, 161)] {
            graph
                .edges
                .push(closure(a, b, truth[&a].inverse().compose(&truth[&b])));
        }
        graph
            .edges
            .push(closure(163, 22, truth[&163].inverse().compose(&truth[&22])));
        // Outliers near the same ends, each with its own small measurement (independent
        // draws, as `corrupt` makes them, a metre or more apart).
        for (k, (a, b)) in [(11, 151), (14, 154), (17, 157), (19, 160)]
            .into_iter()
            .enumerate()
        {
            let s = k as f64 - 1.5;
            graph
                .edges
                .push(closure(a, b, Se2::new(s, -0.8 * s, 0.3 * s)));
        }
        let all: Vec<usize> = (0..graph.edges.len()).collect();
        let largest =
            largest_consistent_set(&graph, &vertices, &all, ErrorConvention::G2o, 1.0).unwrap();
        assert_eq!(
            largest, 6,
            "the six true closures, and no outlier with them"
        );
        let outliers: Vec<usize> = (6..10).collect();
        let largest =
            largest_consistent_set(&graph, &vertices, &outliers, ErrorConvention::G2o, 1.0)
                .unwrap();
        assert_eq!(largest, 1, "independent outliers agree with none");
        // Closures whose ends are farther apart than the window are not compared.
        graph
            .edges
            .push(closure(50, 190, truth[&50].inverse().compose(&truth[&190])));
        let far = [0, 10];
        let largest =
            largest_consistent_set(&graph, &vertices, &far, ErrorConvention::G2o, 1.0).unwrap();
        assert_eq!(largest, 1);
    }
}
