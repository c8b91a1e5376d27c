//! A lower bound on the individual compatibility of a loop closure from a spanning tree of
//! the edges kept, in time proportional to the tree path per closure, so that
//! [`super::readmitted`] solves with the whole factorisation only for the closures the bound
//! cannot rule out.
//!
//! Leaving factors out removes information, so the covariance a spanning tree alone predicts
//! for the relative pose of two poses is at least the whole graph's (in the order of positive
//! semi-definite matrices), and the compatibility D² = rᵀ (I + J Σ Jᵀ)⁻¹ r that it gives is at
//! most the whole graph's ([`sextant_core::Marginals::compatibility`]). A closure whose
//! bound already fails the test fails it.
//!
//! In the tree, each pose c is its parent's pose times a step perturbed on the right by δ_c
//! with covariance Σ_c = (J_cᵀ J_c)⁻¹ (J_c the whitened Jacobian of the tree edge's factor with
//! respect to c). Given pose i, moving c by δ_c moves pose j by Ad(xⱼ⁻¹ x_c) δ_c (Solà et al.
//! 2018, "A micro Lie theory", eq. 31), whichever side of the path c lies on, so with
//! Q(c) = Σ Ad(x_b) Σ_b Ad(x_b)ᵀ over the poses b from the root to c,
//!
//! Σⱼ|ᵢ = Ad(xⱼ)⁻¹ (Q(i) + Q(j) − 2 Q(a)) Ad(xⱼ)⁻ᵀ, a the deepest common ancestor of i and j.
//! The tree is breadth-first, so that its paths are short where the graph has loops.

use std::collections::{BTreeMap, VecDeque};

use nalgebra::DMatrix;
use sextant_core::{FactorId, Key, Problem, mahalanobis};
use sextant_manifolds::{LieGroup, Se2, Se3};

use crate::SlamError;
use crate::graph::PoseGraph;
use crate::posegraph::pose_key;

/// The spanning tree's sums: per pose id its parent, depth, Q and Ad(x)⁻¹.
pub(super) struct TreeBound {
    poses: BTreeMap<u64, Node>,
}

struct Node {
    parent: Option<u64>,
    depth: usize,
    q: DMatrix<f64>,
    ad_inv: DMatrix<f64>,
}

/// Ad(x) and Ad(x⁻¹) of pose `key` of `problem`, `None` if it is not a pose.
fn adjoints(problem: &Problem, key: Key) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
    let values = problem.values();
    if let Ok(x) = values.get::<Se2>(key) {
        let dyn3 = |m: nalgebra::Matrix3<f64>| DMatrix::from_column_slice(3, 3, m.as_slice());
        return Some((dyn3(x.adjoint()), dyn3(x.inverse().adjoint())));
    }
    let x = values.get::<Se3>(key).ok()?;
    let dyn6 = |m: nalgebra::Matrix6<f64>| DMatrix::from_column_slice(6, 6, m.as_slice());
    Some((dyn6(x.adjoint()), dyn6(x.inverse().adjoint())))
}

impl TreeBound {
    /// The breadth-first spanning tree of the pose-to-pose edges of `graph` that `problem`
    /// (built from `graph`, `edge_of` its factors' edges) weighs in full (`weight` 1, or no
    /// kernel).
    pub(super) fn new(
        graph: &PoseGraph,
        problem: &Problem,
        edge_of: &BTreeMap<FactorId, usize>,
        weight: &BTreeMap<FactorId, f64>,
    ) -> Result<Self, SlamError> {
        let mut adjacent: BTreeMap<u64, Vec<(u64, FactorId)>> = BTreeMap::new();
        for (&id, &index) in edge_of {
            let e = &graph.edges[index];
            if !e.measurement.is_between_poses()
                || e.from == e.to
                || weight.get(&id).is_some_and(|w| *w < 1.0)
            {
                continue;
            }
            adjacent.entry(e.from).or_default().push((e.to, id));
            adjacent.entry(e.to).or_default().push((e.from, id));
        }
        let mut poses: BTreeMap<u64, Node> = BTreeMap::new();
        for root in graph.pose_ids() {
            if poses.contains_key(&root) {
                continue;
            }
            let Some((ad, ad_inv)) = adjoints(problem, pose_key(root)) else {
                continue;
            };
            let dim = ad.nrows();
            poses.insert(
                root,
                Node {
                    parent: None,
                    depth: 0,
                    q: DMatrix::zeros(dim, dim),
                    ad_inv,
                },
            );
            let mut queue = VecDeque::from([root]);
            while let Some(p) = queue.pop_front() {
                for &(c, factor) in adjacent.get(&p).map_or(&[][..], Vec::as_slice) {
                    if poses.contains_key(&c) {
                        continue;
                    }
                    let Some((ad, ad_inv)) = adjoints(problem, pose_key(c)) else {
                        continue;
                    };
                    let (_, jac, dims) = problem.whitened_linearization(factor)?;
                    let first = problem
                        .factor(factor)
                        .and_then(|f| f.keys().first().copied());
                    let (start, d) = if first == Some(pose_key(c)) {
                        (0, dims[0])
                    } else {
                        (dims[0], dims[1])
                    };
                    let jc = jac.columns(start, d);
                    let Some(cov) = (jc.transpose() * jc).try_inverse() else {
                        continue;
                    };
                    let parent = &poses[&p];
                    if cov.nrows() != ad.nrows() || parent.q.nrows() != ad.nrows() {
                        continue;
                    }
                    let node = Node {
                        parent: Some(p),
                        depth: parent.depth + 1,
                        q: &parent.q + &ad * cov * ad.transpose(),
                        ad_inv,
                    };
                    poses.insert(c, node);
                    queue.push_back(c);
                }
            }
        }
        Ok(Self { poses })
    }

    /// The deepest common ancestor of `a` and `b`, `None` in different trees.
    fn ancestor(&self, mut a: u64, mut b: u64) -> Option<u64> {
        let depth = |x: u64| self.poses.get(&x).map(|n| n.depth);
        let up = |x: u64| self.poses.get(&x).and_then(|n| n.parent);
        while depth(a)? > depth(b)? {
            a = up(a)?;
        }
        while depth(b)? > depth(a)? {
            b = up(b)?;
        }
        while a != b {
            (a, b) = (up(a)?, up(b)?);
        }
        Some(a)
    }

    /// The lower bound on the compatibility of factor `id`, whose keys are the poses `from`
    /// and `to`, or `None` when the tree does not join them.
    pub(super) fn bound(
        &self,
        problem: &Problem,
        id: FactorId,
        (from, to): (u64, u64),
    ) -> Result<Option<f64>, SlamError> {
        let Some(top) = self.ancestor(from, to) else {
            return Ok(None);
        };
        let (i, j, a) = (&self.poses[&from], &self.poses[&to], &self.poses[&top]);
        // pose `to` moves given pose `from`
        let sigma = &j.ad_inv * (&i.q + &j.q - &a.q * 2.0) * j.ad_inv.transpose();
        let (r, jac, dims) = problem.whitened_linearization(id)?;
        let jj = jac.columns(dims[0], dims[1]);
        let s = DMatrix::identity(r.len(), r.len()) + jj * sigma * jj.transpose();
        Ok(Some(mahalanobis(&r, s)?))
    }
}
