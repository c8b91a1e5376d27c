//! Charts: the local coordinates in which a relative-pose error is measured.

use core::fmt::Debug;

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use sextant_manifolds::{LieGroup, Se2, Se3, So3};

/// Local coordinates of a group element Δ near the identity, and their Jacobian.
///
/// [`Between`](crate::Between) measures its error e = C(z⁻¹ ∘ xᵢ⁻¹ ∘ xⱼ) in a chart C: the
/// information matrix of a measurement is only meaningful in the chart it was estimated in.
pub trait Chart<G: LieGroup<Scalar = f64>>: Debug + Default + Send + Sync + 'static {
    /// A short name for messages ("lie", "g2o").
    const NAME: &'static str;
    /// The coordinates of Δ.
    fn coordinates(delta: &G) -> G::Tangent;
    /// ∂ coordinates(Δ ⊕ τ)/∂τ at τ = 0.
    fn jacobian(delta: &G) -> G::Jacobian;
}

/// The logarithm, e = Log(Δ), as GTSAM's `BetweenFactor` uses; its Jacobian is J_r⁻¹(Log Δ).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LogChart;

impl<G: LieGroup<Scalar = f64>> Chart<G> for LogChart {
    const NAME: &'static str = "lie";
    fn coordinates(delta: &G) -> G::Tangent {
        delta.log()
    }
    fn jacobian(delta: &G) -> G::Jacobian {
        G::right_jacobian_inverse(&delta.log())
    }
}

/// g2o's own error coordinates, for which the information matrices in g2o files are written:
/// on SE(2) (Δx, Δy, Δθ) of Δ with the angle wrapped to (−π, π] (g2o `EdgeSE2::computeError`);
/// on SE(3) the translation and the vector part (qx, qy, qz) of Δ's quaternion taken with
/// qw ≥ 0 (g2o `internal::toVectorMQT`, used by `EdgeSE3::computeError`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct G2oChart;

impl Chart<Se2> for G2oChart {
    const NAME: &'static str = "g2o";
    fn coordinates(delta: &Se2) -> Vector3<f64> {
        let [x, y, theta] = delta.to_xyt();
        Vector3::new(x, y, theta)
    }
    /// Δ ⊕ τ = (R Exp(τ_θ), t + R V(τ_θ) τ_ρ), whose coordinates move by (R τ_ρ, τ_θ) to
    /// first order.
    fn jacobian(delta: &Se2) -> Matrix3<f64> {
        let r = delta.rotation().matrix();
        Matrix3::new(r.m11, r.m12, 0.0, r.m21, r.m22, 0.0, 0.0, 0.0, 1.0)
    }
}

impl Chart<Se3> for G2oChart {
    const NAME: &'static str = "g2o";
    fn coordinates(delta: &Se3) -> Vector6<f64> {
        let t = delta.translation();
        let [qx, qy, qz, qw] = delta.rotation().to_xyzw();
        let s = if qw < 0.0 { -1.0 } else { 1.0 };
        Vector6::new(t.x, t.y, t.z, s * qx, s * qy, s * qz)
    }
    /// The translation moves by R τ_ρ; the quaternion q ⊗ (1, τ_φ/2) has vector part
    /// v + (w τ_φ + v × τ_φ)/2, so its Jacobian is (w I + v^)/2 on the hemisphere w ≥ 0.
    fn jacobian(delta: &Se3) -> Matrix6<f64> {
        let [qx, qy, qz, qw] = delta.rotation().to_xyzw();
        let s = if qw < 0.0 { -1.0 } else { 1.0 };
        let (w, v) = (s * qw, Vector3::new(s * qx, s * qy, s * qz));
        let q = (Matrix3::identity() * w + So3::hat(&v)) * 0.5;
        let mut j = Matrix6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&delta.rotation().matrix());
        j.fixed_view_mut::<3, 3>(3, 3).copy_from(&q);
        j
    }
}
