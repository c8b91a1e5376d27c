//! Reprojection residuals: Snavely's camera of the bundle-adjustment-in-the-large (BAL) data
//! sets and a pinhole camera with fixed intrinsics.
//!
//! Both are plain residuals (not whitened, no kernel), so any noise model and any robust kernel
//! of [`Problem::add_robust_factor`](sextant_core::Problem::add_robust_factor) applies to them
//! unchanged, as Ceres' `bundle_adjuster` puts a Huber or Cauchy loss on its Snavely residual.

use nalgebra::{Matrix2x3, Matrix3, SMatrix, SVector, Vector2, Vector3};
use sextant_core::{Error, Factor, Key, Residual, Variable, downcast};
use sextant_manifolds::{LieGroup, Real, Se3, So3, lit};

/// The nine parameters of a BAL camera: angle-axis rotation ω (3), translation t (3), focal
/// length f, radial distortion k1, k2.
pub type SnavelyCamera = SVector<f64, 9>;

/// Snavely's reprojection residual, as the BAL data sets define it (Agarwal, Snavely, Seitz &
/// Szeliski 2010, "Bundle adjustment in the large", and the BAL project page):
///
/// P = R(ω) X + t, p = −P_xy / P_z, r = f · (1 + k1‖p‖² + k2‖p‖⁴) · p − observed,
///
/// over the camera's nine parameters (added as a vector, as Ceres' `bundle_adjuster` does)
/// and the point X. The minus sign is the BAL convention: the camera looks down its −z axis.
///
/// As a [`Residual`] it is differentiated by dual numbers when wrapped in
/// [`AutoDiff`](sextant_core::AutoDiff); [`SnavelyFactor`] is the same residual with the
/// Jacobian by hand, about the cost of the residual alone.
#[derive(Clone, Debug)]
pub struct Snavely {
    observed: Vector2<f64>,
}

impl Snavely {
    /// The residual of an observation at pixel `observed` (origin at the image centre, as in
    /// BAL files).
    pub fn new(observed: Vector2<f64>) -> Self {
        Self { observed }
    }
}

impl Residual<12, 2> for Snavely {
    type Vars = (SnavelyCamera, Vector3<f64>);

    fn residual<T: Real>(&self, (camera, point): (SVector<T, 9>, Vector3<T>)) -> SVector<T, 2> {
        let omega = Vector3::new(camera[0], camera[1], camera[2]);
        let translation = Vector3::new(camera[3], camera[4], camera[5]);
        let p = So3::exp(&omega).rotate(&point) + translation;
        let (x, y) = (-p.x / p.z, -p.y / p.z);
        let r2 = x * x + y * y;
        let scale = camera[6] * (T::one() + r2 * (camera[7] + camera[8] * r2));
        Vector2::new(
            scale * x - lit(self.observed.x),
            scale * y - lit(self.observed.y),
        )
    }
}

/// The Snavely residual and its Jacobians with respect to the camera (2 × 9) and the point
/// (2 × 3), by the chain rule through P = R X + t, p = −P_xy / P_z and the distortion.
///
/// The rotation term is ∂(R(ω) X)/∂ω = −R \[X\]× J_r(ω), with J_r the right Jacobian of SO(3)
/// (Solà, Deray & Atchuthan 2018, eqs. 143 and 67), because the camera's ω is perturbed
/// additively.
pub fn snavely_jacobians(
    camera: &SnavelyCamera,
    point: &Vector3<f64>,
    observed: &Vector2<f64>,
) -> (Vector2<f64>, SMatrix<f64, 2, 9>, Matrix2x3<f64>) {
    let omega = Vector3::new(camera[0], camera[1], camera[2]);
    let rotation = So3::exp(&omega).matrix();
    let p = rotation * point + Vector3::new(camera[3], camera[4], camera[5]);
    let (f, k1, k2) = (camera[6], camera[7], camera[8]);
    let iz = 1.0 / p.z;
    let proj = Vector2::new(-p.x * iz, -p.y * iz);
    let r2 = proj.norm_squared();
    let distortion = 1.0 + r2 * (k1 + k2 * r2);
    let residual = proj * (f * distortion) - observed;
    // ∂p/∂P for p = −P_xy / P_z.
    let dproj_dp = Matrix2x3::new(-iz, 0.0, p.x * iz * iz, 0.0, -iz, p.y * iz * iz);
    // ∂(f d p)/∂p = f (d I + 2 (k1 + 2 k2 ‖p‖²) p pᵀ).
    let du_dproj = (nalgebra::Matrix2::identity() * distortion
        + proj * proj.transpose() * (2.0 * (k1 + 2.0 * k2 * r2)))
        * f;
    let du_dp = du_dproj * dproj_dp;
    let drot = -rotation * skew(point) * So3::right_jacobian(&omega);
    let mut camera_jacobian = SMatrix::<f64, 2, 9>::zeros();
    camera_jacobian
        .fixed_view_mut::<2, 3>(0, 0)
        .copy_from(&(du_dp * drot));
    camera_jacobian
        .fixed_view_mut::<2, 3>(0, 3)
        .copy_from(&du_dp);
    camera_jacobian
        .column_mut(6)
        .copy_from(&(proj * distortion));
    camera_jacobian.column_mut(7).copy_from(&(proj * (f * r2)));
    camera_jacobian
        .column_mut(8)
        .copy_from(&(proj * (f * r2 * r2)));
    (residual, camera_jacobian, du_dp * rotation)
}

/// [u]×, the matrix of the cross product u × ·.
fn skew(u: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -u.z, u.y, u.z, 0.0, -u.x, -u.y, u.x, 0.0)
}

/// [`Snavely`]'s residual on the keys of a camera ([`SnavelyCamera`]) and a point
/// (`Vector3<f64>`), with the analytic Jacobians of [`snavely_jacobians`].
#[derive(Clone, Debug)]
pub struct SnavelyFactor {
    keys: [Key; 2],
    observed: Vector2<f64>,
}

impl SnavelyFactor {
    /// The observation of `point` by `camera` at pixel `observed`.
    pub fn new(camera: Key, point: Key, observed: Vector2<f64>) -> Self {
        Self {
            keys: [camera, point],
            observed,
        }
    }
}

impl Factor for SnavelyFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }

    fn residual_dim(&self) -> usize {
        2
    }

    fn evaluate(
        &self,
        vars: &[&dyn Variable],
        residual: &mut [f64],
        jacobian: Option<&mut [f64]>,
    ) -> Result<(), Error> {
        let camera = downcast::<SnavelyCamera>(self.keys[0], vars[0])?;
        let point = downcast::<Vector3<f64>>(self.keys[1], vars[1])?;
        let (r, jc, jp) = snavely_jacobians(camera, point, &self.observed);
        residual.copy_from_slice(r.as_slice());
        if let Some(j) = jacobian {
            // Column-major 2 × 12: the camera's 9 columns, then the point's 3.
            j[..18].copy_from_slice(jc.as_slice());
            j[18..].copy_from_slice(jp.as_slice());
        }
        Ok(())
    }
}

/// A pinhole camera with fixed intrinsics on a camera pose `Se3` (camera to world, camera
/// looking down its +z axis) and a world point `Vector3<f64>`:
///
/// P = T⁻¹ X, r = (f_x P_x / P_z + c_x, f_y P_y / P_z + c_y) − observed
///
/// (Hartley & Zisserman 2004, "Multiple View Geometry", §6.1). The Jacobian is analytic:
/// with the pose perturbed on the right, T ⊕ τ = T Exp(τ), τ = (ρ, φ), to first order
/// P(τ) = P − ρ − φ × P, so ∂P/∂ρ = −I, ∂P/∂φ = \[P\]×, and ∂P/∂X = Rᵀ.
#[derive(Clone, Debug)]
pub struct Pinhole {
    /// f_x, f_y, c_x, c_y in pixels.
    intrinsics: [f64; 4],
    observed: Vector2<f64>,
}

impl Pinhole {
    /// The observation at pixel `observed` by a camera of focal lengths `fx`, `fy` and
    /// principal point (`cx`, `cy`), all in pixels.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, observed: Vector2<f64>) -> Self {
        Self {
            intrinsics: [fx, fy, cx, cy],
            observed,
        }
    }
}

impl Residual<9, 2> for Pinhole {
    type Vars = (Se3, Vector3<f64>);

    fn residual<T: Real>(&self, (pose, point): (Se3<T>, Vector3<T>)) -> SVector<T, 2> {
        let [fx, fy, cx, cy] = self.intrinsics;
        let p = pose.inverse().act(&point);
        Vector2::new(
            lit::<T>(fx) * p.x / p.z + lit(cx - self.observed.x),
            lit::<T>(fy) * p.y / p.z + lit(cy - self.observed.y),
        )
    }

    fn analytic(
        &self,
        (pose, point): &Self::Vars,
    ) -> Option<(SVector<f64, 2>, SMatrix<f64, 2, 9>)> {
        let [fx, fy, cx, cy] = self.intrinsics;
        let rt = pose.rotation().matrix().transpose();
        let p = rt * (point - pose.translation());
        let iz = 1.0 / p.z;
        let residual = Vector2::new(
            fx * p.x * iz + cx - self.observed.x,
            fy * p.y * iz + cy - self.observed.y,
        );
        let dpi = Matrix2x3::new(
            fx * iz,
            0.0,
            -fx * p.x * iz * iz,
            0.0,
            fy * iz,
            -fy * p.y * iz * iz,
        );
        let mut j = SMatrix::<f64, 2, 9>::zeros();
        j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-dpi));
        j.fixed_view_mut::<2, 3>(0, 3).copy_from(&(dpi * skew(&p)));
        j.fixed_view_mut::<2, 3>(0, 6).copy_from(&(dpi * rt));
        Some((residual, j))
    }
}
