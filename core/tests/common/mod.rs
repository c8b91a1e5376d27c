//! Residuals shared by the optimiser tests.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design
#![allow(dead_code)]

use nalgebra::{SMatrix, SVector, Vector3};
use sextant_core::{AutoDiff, Key, NoiseModel, Problem, Residual};
use sextant_manifolds::{LieGroup, Manifold, Real, Se2, So3};

/// Log(z⁻¹ ∘ a⁻¹ ∘ b) on SE(2), with the analytic Jacobian from the group's Jacobians.
pub struct BetweenSe2 {
    pub z: Se2,
    pub analytic: bool,
}

impl Residual<6, 3> for BetweenSe2 {
    type Vars = (Se2, Se2);
    fn residual<T: Real>(&self, (a, b): (Se2<T>, Se2<T>)) -> SVector<T, 3> {
        a.inverse().compose(&b).minus(&self.z.cast())
    }
    fn analytic(&self, (a, b): &(Se2, Se2)) -> Option<(SVector<f64, 3>, SMatrix<f64, 3, 6>)> {
        if !self.analytic {
            return None;
        }
        let (ai, j_ai) = a.inverse_with_jacobian();
        let (ab, j_ab_ai, j_ab_b) = ai.compose_with_jacobians(b);
        let (e, j_e, _) = ab.minus_with_jacobians(&self.z);
        let mut j = SMatrix::<f64, 3, 6>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(j_e * j_ab_ai * j_ai));
        j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(j_e * j_ab_b));
        Some((e, j))
    }
}

/// Log(z⁻¹ ∘ a⁻¹ ∘ b) on SO(3), by dual numbers.
pub struct BetweenSo3 {
    pub z: So3,
}

impl Residual<6, 3> for BetweenSo3 {
    type Vars = (So3, So3);
    fn residual<T: Real>(&self, (a, b): (So3<T>, So3<T>)) -> SVector<T, 3> {
        a.inverse().compose(&b).minus(&self.z.cast())
    }
}

/// x ⊖ z on SE(2).
pub struct PriorSe2 {
    pub z: Se2,
}

impl Residual<3, 3> for PriorSe2 {
    type Vars = (Se2,);
    fn residual<T: Real>(&self, (x,): (Se2<T>,)) -> SVector<T, 3> {
        x.minus(&self.z.cast())
    }
}

/// A square-ish loop of SE(2) poses with two diagonals, exact measurements, and a perturbed
/// initial guess; pose 0 is held constant. Returns the problem and the true poses.
pub fn pose_graph(n: usize, analytic: bool) -> (Problem, Vec<Se2>) {
    let truth: Vec<Se2> = (0..n)
        .map(|i| {
            let t = i as f64 / n as f64 * std::f64::consts::TAU;
            Se2::new(5.0 * t.cos(), 3.0 * t.sin(), t + 1.2)
        })
        .collect();
    let mut p = Problem::new();
    for (i, x) in truth.iter().enumerate() {
        let d = i as f64;
        let noise = Vector3::new(
            0.3 * (d * 1.3).sin(),
            -0.2 * (d * 0.7).cos(),
            0.15 * (d * 2.1).sin(),
        );
        p.add_variable(
            Key::new('x', i as u64),
            if i == 0 { *x } else { x.plus(&noise) },
        );
    }
    let mut edge = |i: usize, j: usize| {
        let z = truth[i].inverse().compose(&truth[j]);
        let f = AutoDiff::new(
            [Key::new('x', i as u64), Key::new('x', j as u64)],
            BetweenSe2 { z, analytic },
        );
        let noise = NoiseModel::from_sigmas(&[0.1, 0.1, 0.05]).unwrap();
        p.add_factor(f, noise).unwrap();
    };
    for i in 0..n {
        edge(i, (i + 1) % n);
    }
    edge(0, n / 2);
    edge(n / 4, 3 * n / 4);
    p.set_constant(Key::new('x', 0), true).unwrap();
    (p, truth)
}
