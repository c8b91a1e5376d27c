//! SE(3), rigid motions in space.

use nalgebra::{
    Isometry3, Matrix3, Matrix3x6, Matrix4, Matrix6, SMatrix, Translation3, Vector3, Vector4,
    Vector6,
};

use crate::lie::{LieGroup, lie_manifold, rigid_motion_ops};
use crate::manifold::{Manifold, cast_scalar};
use crate::real::{Real, RotationCoeffs, lit, reals};
use crate::so3::{So3, skew, tangent_rows};

/// A rigid motion in space x = (R, t): p ↦ R p + t, with R stored as a unit quaternion.
///
/// Tangent ordering: τ = (ρ, φ) ∈ R⁶, translation first, then the rotation vector (as the seed
/// survey's ξ = (s, θ), Barfoot 2017 §7.1 and Solà et al. 2018, App. D).
/// Exp(τ) = (Exp(φ), J_l(φ) ρ), where J_l is the left Jacobian of SO(3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3<T: Real = f64> {
    rotation: So3<T>,
    translation: Vector3<T>,
}

impl<T: Real> Se3<T> {
    /// The motion with the given rotation and translation.
    #[inline]
    pub fn from_parts(rotation: So3<T>, translation: Vector3<T>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// The pose of g2o's `VERTEX_SE3:QUAT` and `EDGE_SE3:QUAT`: translation (x, y, z) and the
    /// quaternion (qx, qy, qz, qw), normalised; `None` when the quaternion is zero or any
    /// number is not finite.
    pub fn try_from_translation_quaternion(t: [T; 3], q: [T; 4]) -> Option<Self> {
        let translation = Vector3::new(t[0], t[1], t[2]);
        if !translation.iter().all(|v| v.is_finite()) {
            return None;
        }
        So3::try_from_xyzw(q[0], q[1], q[2], q[3]).map(|rotation| Self {
            rotation,
            translation,
        })
    }

    /// (x, y, z, qx, qy, qz, qw), as g2o writes a 3D pose.
    pub fn to_translation_quaternion(&self) -> [T; 7] {
        let t = &self.translation;
        let [qx, qy, qz, qw] = self.rotation.to_xyzw();
        [t.x, t.y, t.z, qx, qy, qz, qw]
    }

    /// The rotation R.
    #[inline]
    pub fn rotation(&self) -> &So3<T> {
        &self.rotation
    }

    /// The translation t.
    #[inline]
    pub fn translation(&self) -> &Vector3<T> {
        &self.translation
    }

    /// The 4×4 homogeneous matrix [[R, t], [0, 1]].
    pub fn matrix(&self) -> Matrix4<T> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&self.rotation.matrix());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }
}

/// Barfoot's Q(ρ, φ), the off-diagonal block of the left Jacobian of SE(3)
/// (Barfoot 2017, "State Estimation for Robotics", eq. 7.86b).
fn q_block<T: Real>(rho: &Vector3<T>, phi: &Vector3<T>, k: &RotationCoeffs<T>) -> Matrix3<T> {
    let (c2, c3) = k.q_coeffs();
    let r = skew(rho);
    let p = skew(phi);
    let pr = p * r;
    let rp = r * p;
    let prp = pr * p;
    r * lit::<T>(0.5)
        + (pr + rp + prp) * k.c
        + (p * pr + rp * p - prp * lit::<T>(3.0)) * c2
        + (prp * p + p * prp) * c3
}

/// The 6×6 matrix [[a, b], [0, a]] from 3×3 blocks.
fn block_upper<T: Real>(a: &Matrix3<T>, b: &Matrix3<T>) -> Matrix6<T> {
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(a);
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(b);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(a);
    m
}

impl<T: Real> Se3<T> {
    /// Log over first-order duals. The storage derivative (dq, dt) moves x by the tangent
    /// dξ = (Rᵀ dt, 4 G(q)ᵀ dq) (the inverse of [`Manifold::lift_linearised`]'s rows), and
    /// ∂Log(x ⊕ dξ)/∂dξ = J_r⁻¹(Log x) (Solà et al. 2018, eq. 179).
    #[inline(never)]
    fn log_first_order(&self) -> Vector6<T> {
        let [qx, qy, qz, qw] = self.rotation.coords();
        let t = &self.translation;
        let x = [qx, qy, qz, qw, &t.x, &t.y, &t.z];
        let v = reals(x);
        let rotation = So3::<f64>::from_coords([v[0], v[1], v[2], v[3]]);
        let real = Se3::from_parts(rotation, Vector3::new(v[4], v[5], v[6]));
        let tau = real.log();
        let mut d = SMatrix::<f64, 6, 7>::zeros();
        d.fixed_view_mut::<3, 3>(0, 4)
            .copy_from(&rotation.matrix().transpose());
        d.fixed_view_mut::<3, 4>(3, 0)
            .copy_from(&(tangent_rows(&Vector4::new(v[0], v[1], v[2], v[3])).transpose() * 4.0));
        let j = Se3::<f64>::right_jacobian_inverse(&tau) * d;
        T::push_forward(x, tau.into(), &j)
    }
}

impl<T: Real> Manifold for Se3<T> {
    lie_manifold!(Se3, 6);

    fn cast<U: Real>(&self) -> Se3<U> {
        Se3 {
            rotation: self.rotation.cast(),
            translation: self.translation.map(cast_scalar),
        }
    }
    fn renormalised(self) -> Self {
        Self {
            rotation: self.rotation.renormalised(),
            translation: self.translation,
        }
    }
    /// x ⊕ (ρ, φ) = (R Exp(φ), t + R J_l(φ) ρ) and J_l(0) = I: the translation moves by R ρ,
    /// the quaternion as on SO(3) (`So3::lift_quaternion`, private).
    #[inline]
    fn lift_linearised<U: Real>(&self, mut lift: impl FnMut(T, &[T]) -> U) -> Se3<U> {
        let r = self.rotation.matrix();
        let z = T::zero();
        let t = &self.translation;
        let translation = Vector3::new(
            lift(t.x, &[r.m11, r.m12, r.m13, z, z, z]),
            lift(t.y, &[r.m21, r.m22, r.m23, z, z, z]),
            lift(t.z, &[r.m31, r.m32, r.m33, z, z, z]),
        );
        Se3 {
            rotation: self.rotation.lift_quaternion::<U, 6>(3, &mut lift),
            translation,
        }
    }
}

impl<T: Real> LieGroup for Se3<T> {
    type Jacobian = Matrix6<T>;
    type Point = Vector3<T>;
    type ActionJacobian = Matrix3x6<T>;
    type PointJacobian = Matrix3<T>;
    type Algebra = Matrix4<T>;

    rigid_motion_ops!(So3, Vector3);
    fn exp(tau: &Vector6<T>) -> Self {
        let rho = tau.fixed_rows::<3>(0).into_owned();
        let phi = tau.fixed_rows::<3>(3).into_owned();
        let k = RotationCoeffs::new(phi.norm_squared());
        // J_l(φ) ρ = ρ + b φ×ρ + c φ×(φ×ρ)
        let pr = phi.cross(&rho);
        Self {
            rotation: So3::exp(&phi),
            translation: rho + pr * k.b + phi.cross(&pr) * k.c,
        }
    }
    fn log(&self) -> Vector6<T> {
        if T::FIRST_ORDER {
            return self.log_first_order();
        }
        let phi = self.rotation.log();
        let k = RotationCoeffs::new(phi.norm_squared());
        // ρ = J_l⁻¹(φ) t = t − φ×t/2 + d φ×(φ×t)
        let t = &self.translation;
        let pt = phi.cross(t);
        let rho = t - pt * lit::<T>(0.5) + phi.cross(&pt) * k.d();
        Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z)
    }
    fn hat(tau: &Vector6<T>) -> Matrix4<T> {
        let mut m = Matrix4::zeros();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&skew(&tau.fixed_rows::<3>(3).into_owned()));
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&tau.fixed_rows::<3>(0));
        m
    }
    fn vee(m: &Matrix4<T>) -> Vector6<T> {
        Vector6::new(m.m14, m.m24, m.m34, m.m32, m.m13, m.m21)
    }
    /// Ad = [[R, t^ R], [0, R]] (Solà eq. 173).
    fn adjoint(&self) -> Matrix6<T> {
        let r = self.rotation.matrix();
        block_upper(&r, &(skew(&self.translation) * r))
    }
    fn act(&self, p: &Vector3<T>) -> Vector3<T> {
        self.rotation.rotate(p) + self.translation
    }
    /// ∂(R p + t)/∂τ = [R, −R p^] (Solà eq. 176).
    fn act_with_jacobians(&self, p: &Vector3<T>) -> (Vector3<T>, Matrix3x6<T>, Matrix3<T>) {
        let r = self.rotation.matrix();
        let mut j = Matrix3x6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        j.fixed_view_mut::<3, 3>(0, 3).copy_from(&-(r * skew(p)));
        (r * p + self.translation, j, r)
    }
    /// J_r(ρ, φ) = [[J_r(φ), Q(−ρ, −φ)], [0, J_r(φ)]] (Solà eq. 179; Barfoot eq. 7.86).
    fn right_jacobian(tau: &Vector6<T>) -> Matrix6<T> {
        let rho = tau.fixed_rows::<3>(0).into_owned();
        let phi = tau.fixed_rows::<3>(3).into_owned();
        let k = RotationCoeffs::new(phi.norm_squared());
        let s = skew(&phi);
        let jr = Matrix3::identity() - s * k.b + s * s * k.c;
        block_upper(&jr, &q_block(&-rho, &-phi, &k))
    }
    /// [[J⁻¹, −J⁻¹ Q J⁻¹], [0, J⁻¹]] with J = J_r(φ), Q = Q(−ρ, −φ) (Barfoot eq. 7.95).
    fn right_jacobian_inverse(tau: &Vector6<T>) -> Matrix6<T> {
        let rho = tau.fixed_rows::<3>(0).into_owned();
        let phi = tau.fixed_rows::<3>(3).into_owned();
        let k = RotationCoeffs::new(phi.norm_squared());
        let s = skew(&phi);
        let ji = Matrix3::identity() + s * lit::<T>(0.5) + s * s * k.d();
        let q = q_block(&-rho, &-phi, &k);
        block_upper(&ji, &-(ji * q * ji))
    }
}

impl<T: Real> From<Isometry3<T>> for Se3<T> {
    fn from(iso: Isometry3<T>) -> Self {
        Self {
            rotation: iso.rotation.into(),
            translation: iso.translation.vector,
        }
    }
}

impl<T: Real> From<Se3<T>> for Isometry3<T> {
    fn from(x: Se3<T>) -> Self {
        Isometry3::from_parts(Translation3::from(x.translation), x.rotation.into())
    }
}
