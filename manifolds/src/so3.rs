//! SO(3), rotations in space, stored as unit quaternions.

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

use crate::lie::{LieGroup, lie_manifold};
use crate::manifold::{Manifold, cast_scalar};
use crate::real::{Real, RotationCoeffs, lit};

/// Below this squared norm Exp and Log use their Taylor series, which keeps them (and their
/// dual-number derivatives) exact at the identity, where √(φᵀφ) has no derivative.
const SERIES_NORM2: f64 = 1e-6;

/// A rotation in space, stored as a unit quaternion q (q and −q are the same rotation).
///
/// Tangent space: R³, the rotation vector φ = θ u (axis u, angle θ); Log returns θ ∈ [0, π].
/// Exp and every constructor return a normalised quaternion; `compose` and `plus` do not
/// renormalise (the product of unit quaternions drifts from unit norm only by rounding, about
/// 1e-16 per product), which keeps them as fast as nalgebra's `UnitQuaternion` product and keeps
/// dual-number differentiation through ⊕ cheap; [`Manifold::renormalised`] projects back, and
/// the optimiser calls it after every step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct So3<T: Real = f64> {
    q: UnitQuaternion<T>,
}

/// φ^, the skew-symmetric matrix with φ^ p = φ × p.
#[inline]
pub(crate) fn skew<T: Real>(v: &Vector3<T>) -> Matrix3<T> {
    let z = T::zero();
    Matrix3::new(z, -v.z, v.y, v.z, z, -v.x, -v.y, v.x, z)
}

impl<T: Real> So3<T> {
    /// The rotation of the unit quaternion `q`.
    #[inline]
    pub fn from_unit_quaternion(q: UnitQuaternion<T>) -> Self {
        Self { q }
    }

    /// The rotation of the quaternion x i + y j + z k + w (g2o's order: x, y, z, w), normalised;
    /// `None` when it is zero or not finite.
    pub fn try_from_xyzw(x: T, y: T, z: T, w: T) -> Option<Self> {
        let q = Quaternion::new(w, x, y, z);
        let norm = q.norm();
        (norm > T::zero() && norm.is_finite()).then(|| Self {
            q: UnitQuaternion::new_unchecked(q / norm),
        })
    }

    /// The rotation about `axis_angle`'s direction by its norm in radians (= Exp).
    #[inline]
    pub fn from_scaled_axis(axis_angle: &Vector3<T>) -> Self {
        Self::exp(axis_angle)
    }

    /// The unit quaternion.
    #[inline]
    pub fn quaternion(&self) -> &UnitQuaternion<T> {
        &self.q
    }

    /// The quaternion's coordinates in g2o's order (x, y, z, w).
    #[inline]
    pub fn to_xyzw(&self) -> [T; 4] {
        let c = &self.q.as_ref().coords;
        [c.x, c.y, c.z, c.w]
    }

    /// The 3×3 rotation matrix.
    #[inline]
    pub fn matrix(&self) -> Matrix3<T> {
        self.q.to_rotation_matrix().into_inner()
    }

    /// Rotates a vector.
    #[inline]
    pub fn rotate(&self, p: &Vector3<T>) -> Vector3<T> {
        self.q * p
    }

    /// Rotates a vector by the inverse rotation.
    #[inline]
    pub fn inverse_rotate(&self, p: &Vector3<T>) -> Vector3<T> {
        self.q.inverse_transform_vector(p)
    }
}

impl<T: Real> So3<T> {
    /// The quaternion of self ⊕ φ to first order in φ, lifted coordinate by coordinate:
    /// q ⊗ Exp(φ) = q ⊗ (1, φ/2) + O(φ²) (Solà et al. 2018, eq. 101), whose derivative is
    /// ½ q ⊗ (0, eₖ) for φₖ, that is ∂w/∂φ = −vᵀ/2 and ∂v/∂φ = (w I + v^)/2. Each row is
    /// padded with `offset` zeros before and `N − offset − 3` after, for SE(3)'s tangent.
    #[inline]
    pub(crate) fn lift_quaternion<U: Real, const N: usize>(
        &self,
        offset: usize,
        lift: &mut impl FnMut(T, &[T]) -> U,
    ) -> So3<U> {
        let c = &self.q.as_ref().coords;
        let h = lit::<T>(0.5);
        let (x, y, z, w) = (c.x * h, c.y * h, c.z * h, c.w * h);
        let mut coordinate = |value: T, d: [T; 3]| {
            let mut row = [T::zero(); N];
            row[offset..offset + 3].copy_from_slice(&d);
            lift(value, &row)
        };
        let qw = coordinate(c.w, [-x, -y, -z]);
        let qx = coordinate(c.x, [w, -z, y]);
        let qy = coordinate(c.y, [z, w, -x]);
        let qz = coordinate(c.z, [-y, x, w]);
        So3 {
            q: UnitQuaternion::new_unchecked(Quaternion::new(qw, qx, qy, qz)),
        }
    }
}

impl<T: Real> Manifold for So3<T> {
    lie_manifold!(So3, 3);

    fn cast<U: Real>(&self) -> So3<U> {
        So3 {
            q: UnitQuaternion::new_unchecked(Quaternion::from(
                self.q.as_ref().coords.map(cast_scalar),
            )),
        }
    }
    fn renormalised(self) -> Self {
        Self {
            q: UnitQuaternion::new_normalize(self.q.into_inner()),
        }
    }
    #[inline]
    fn lift_linearised<U: Real>(&self, mut lift: impl FnMut(T, &[T]) -> U) -> So3<U> {
        self.lift_quaternion::<U, 3>(0, &mut lift)
    }
}

impl<T: Real> LieGroup for So3<T> {
    type Jacobian = Matrix3<T>;
    type Point = Vector3<T>;
    type ActionJacobian = Matrix3<T>;
    type PointJacobian = Matrix3<T>;
    type Algebra = Matrix3<T>;

    fn identity() -> Self {
        Self {
            q: UnitQuaternion::identity(),
        }
    }
    #[inline]
    fn compose(&self, o: &Self) -> Self {
        Self { q: self.q * o.q }
    }
    #[inline]
    fn inverse(&self) -> Self {
        Self {
            q: self.q.conjugate(),
        }
    }
    /// q = (cos(θ/2), sin(θ/2) φ/θ) (Solà eq. 101).
    fn exp(phi: &Vector3<T>) -> Self {
        let theta2 = phi.norm_squared();
        let (w, k) = if theta2 < lit(SERIES_NORM2) {
            (
                T::one() - theta2 * (lit::<T>(1.0 / 8.0) - theta2 * lit::<T>(1.0 / 384.0)),
                lit::<T>(0.5) - theta2 * (lit::<T>(1.0 / 48.0) - theta2 * lit::<T>(1.0 / 3840.0)),
            )
        } else {
            let theta = theta2.sqrt();
            let (s, c) = (theta * lit::<T>(0.5)).sin_cos();
            (c, s / theta)
        };
        Self {
            q: UnitQuaternion::new_unchecked(Quaternion::new(w, k * phi.x, k * phi.y, k * phi.z)),
        }
    }
    /// φ = 2 atan2(‖v‖, w) v/‖v‖ on the hemisphere w ≥ 0 (Solà eq. 105), which is exact up to
    /// θ = π because atan2 never divides by the vanishing sin(θ/2) or cos(θ/2).
    fn log(&self) -> Vector3<T> {
        let c = &self.q.as_ref().coords;
        let (v, w) = if c.w < T::zero() {
            (-c.xyz(), -c.w)
        } else {
            (c.xyz(), c.w)
        };
        let n2 = v.norm_squared();
        let f = if n2 < lit(SERIES_NORM2) {
            // 2 atan(n/w)/n = (2/w)(1 − x²/3 + x⁴/5), x = n/w.
            let x2 = n2 / (w * w);
            (lit::<T>(2.0) / w) * (T::one() - x2 * (lit::<T>(1.0 / 3.0) - x2 * lit::<T>(0.2)))
        } else {
            let n = n2.sqrt();
            lit::<T>(2.0) * n.atan2(w) / n
        };
        v * f
    }
    fn hat(phi: &Vector3<T>) -> Matrix3<T> {
        skew(phi)
    }
    fn vee(m: &Matrix3<T>) -> Vector3<T> {
        Vector3::new(m.m32, m.m13, m.m21)
    }
    fn adjoint(&self) -> Matrix3<T> {
        self.matrix()
    }
    fn act(&self, p: &Vector3<T>) -> Vector3<T> {
        self.rotate(p)
    }
    /// ∂(R p)/∂φ = −R p^ (Solà eq. 117).
    fn act_with_jacobians(&self, p: &Vector3<T>) -> (Vector3<T>, Matrix3<T>, Matrix3<T>) {
        let r = self.matrix();
        (r * p, -(r * skew(p)), r)
    }
    /// J_r(φ) = I − (1 − cos θ)/θ² φ^ + (θ − sin θ)/θ³ φ^² (Solà eq. 143).
    fn right_jacobian(phi: &Vector3<T>) -> Matrix3<T> {
        let k = RotationCoeffs::new(phi.norm_squared());
        let s = skew(phi);
        Matrix3::identity() - s * k.b + s * s * k.c
    }
    /// J_r⁻¹(φ) = I + φ^/2 + (1/θ² − (1 + cos θ)/(2θ sin θ)) φ^² (Solà eq. 144).
    fn right_jacobian_inverse(phi: &Vector3<T>) -> Matrix3<T> {
        let k = RotationCoeffs::new(phi.norm_squared());
        let s = skew(phi);
        Matrix3::identity() + s * lit::<T>(0.5) + s * s * k.d()
    }
}

impl<T: Real> From<UnitQuaternion<T>> for So3<T> {
    fn from(q: UnitQuaternion<T>) -> Self {
        Self { q }
    }
}

impl<T: Real> From<So3<T>> for UnitQuaternion<T> {
    fn from(r: So3<T>) -> Self {
        r.q
    }
}

impl<T: Real> From<Rotation3<T>> for So3<T> {
    fn from(r: Rotation3<T>) -> Self {
        Self {
            q: UnitQuaternion::from_rotation_matrix(&r),
        }
    }
}

impl<T: Real> From<So3<T>> for Rotation3<T> {
    fn from(r: So3<T>) -> Self {
        r.q.to_rotation_matrix()
    }
}
