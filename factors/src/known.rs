//! Range and bearing from a pose to a *known* point (a surveyed beacon, a map landmark): unary
//! factors on the pose alone, so the point is no variable and nothing differentiates it.
//!
//! Each is a [`Residual`] with an analytic Jacobian (the dual-number one stays available
//! through [`AutoDiff::dual_jacobian`](sextant_core::AutoDiff::dual_jacobian)); wrap it in
//! [`AutoDiff`](sextant_core::AutoDiff) with the pose's key, or call `factor`.
//!
//! Both are undefined with the point at the pose's origin (a NaN residual, which the problem
//! reports as [`Error::NonFinite`](sextant_core::Error::NonFinite)).

use nalgebra::{Matrix1x3, Matrix1x6, SVector, Vector1, Vector2, Vector3};
use sextant_core::{AutoDiff, Key, Residual};
use sextant_manifolds::{LieGroup, Real, Se2, Se3, lit};

/// The distance from the pose's origin to the known point l, e = ‖l − t‖ − z, on SE(2)
/// (`KnownRange<Vector2<f64>>`) or SE(3) (`KnownRange<Vector3<f64>>`); the point's type picks
/// the pose's group, so `KnownRange::new(Vector2::new(4.0, 1.0), 3.2)` needs no annotation.
///
/// With x ⊕ τ moving t by R ρ (ρ the tangent's translation part, Solà et al. 2018, eq. 156 and
/// its 3D form), ∂e/∂ρ = −uᵀR with u = (l − t)/‖l − t‖, and ∂e/∂θ = 0.
#[derive(Clone, Debug, PartialEq)]
pub struct KnownRange<P> {
    point: P,
    measured: f64,
}

impl<P> KnownRange<P> {
    /// The range `measured` (in the point's units) to the known `point` (world frame).
    pub fn new(point: P, measured: f64) -> Self {
        Self { point, measured }
    }

    /// The known point.
    pub fn point(&self) -> &P {
        &self.point
    }

    /// The measured range z.
    pub fn measured(&self) -> f64 {
        self.measured
    }
}

impl KnownRange<Vector2<f64>> {
    /// The factor on the SE(2) pose `pose`.
    pub fn factor(self, pose: Key) -> AutoDiff<Self, 3, 1> {
        AutoDiff::new([pose], self)
    }
}

impl KnownRange<Vector3<f64>> {
    /// The factor on the SE(3) pose `pose`.
    pub fn factor(self, pose: Key) -> AutoDiff<Self, 6, 1> {
        AutoDiff::new([pose], self)
    }
}

impl Residual<3, 1> for KnownRange<Vector2<f64>> {
    type Vars = (Se2,);
    fn residual<T: Real>(&self, (x,): (Se2<T>,)) -> SVector<T, 1> {
        let l = self.point.map(lit::<T>);
        Vector1::new((l - x.translation()).norm() - lit::<T>(self.measured))
    }
    fn analytic(&self, (x,): &(Se2,)) -> Option<(SVector<f64, 1>, nalgebra::SMatrix<f64, 1, 3>)> {
        let d = self.point - x.translation();
        let n = d.norm();
        let g = -(d / n).transpose() * x.rotation().matrix();
        Some((
            Vector1::new(n - self.measured),
            Matrix1x3::new(g[0], g[1], 0.0),
        ))
    }
}

impl Residual<6, 1> for KnownRange<Vector3<f64>> {
    type Vars = (Se3,);
    fn residual<T: Real>(&self, (x,): (Se3<T>,)) -> SVector<T, 1> {
        let l = self.point.map(lit::<T>);
        Vector1::new((l - x.translation()).norm() - lit::<T>(self.measured))
    }
    fn analytic(&self, (x,): &(Se3,)) -> Option<(SVector<f64, 1>, nalgebra::SMatrix<f64, 1, 6>)> {
        let d = self.point - x.translation();
        let n = d.norm();
        let g = -(d / n).transpose() * x.rotation().matrix();
        let j = Matrix1x6::new(g[0], g[1], g[2], 0.0, 0.0, 0.0);
        Some((Vector1::new(n - self.measured), j))
    }
}

/// The bearing of the known point l seen from an SE(2) pose: with p = x⁻¹ · l, the angle
/// e = atan2(z × p, z · p) between p and the measured direction z, wrapped to (−π, π].
///
/// With (x ⊕ τ)⁻¹ · l = Exp(τ)⁻¹ · p ≈ p − ρ − θ 1^p to first order and
/// ∂ angle(p)/∂p = (−p_y, p_x)/‖p‖², ∂e/∂ρ = (p_y, −p_x)/‖p‖² and ∂e/∂θ = −1.
#[derive(Clone, Debug, PartialEq)]
pub struct KnownBearing {
    point: Vector2<f64>,
    measured: Vector2<f64>,
}

impl KnownBearing {
    /// The bearing `angle` (radians, from the pose's x axis, counter-clockwise) of the known
    /// `point` (world frame).
    pub fn new(point: Vector2<f64>, angle: f64) -> Self {
        Self {
            point,
            measured: Vector2::new(angle.cos(), angle.sin()),
        }
    }

    /// The known point.
    pub fn point(&self) -> &Vector2<f64> {
        &self.point
    }

    /// The factor on the SE(2) pose `pose`.
    pub fn factor(self, pose: Key) -> AutoDiff<Self, 3, 1> {
        AutoDiff::new([pose], self)
    }
}

impl Residual<3, 1> for KnownBearing {
    type Vars = (Se2,);
    fn residual<T: Real>(&self, (x,): (Se2<T>,)) -> SVector<T, 1> {
        let p = x.inverse().act(&self.point.map(lit::<T>));
        let z = self.measured.map(lit::<T>);
        Vector1::new((z.x * p.y - z.y * p.x).atan2(z.x * p.x + z.y * p.y))
    }
    fn analytic(&self, (x,): &(Se2,)) -> Option<(SVector<f64, 1>, nalgebra::SMatrix<f64, 1, 3>)> {
        let p = x.inverse().act(&self.point);
        let z = self.measured;
        let e = (z.x * p.y - z.y * p.x).atan2(z.x * p.x + z.y * p.y);
        let n2 = p.norm_squared();
        Some((Vector1::new(e), Matrix1x3::new(p.y / n2, -p.x / n2, -1.0)))
    }
}
