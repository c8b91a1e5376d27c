//! SO(3), rotations in space, stored as unit quaternions.

use nalgebra::{
    Matrix3, Matrix4, Matrix4x3, Quaternion, Rotation3, SMatrix, UnitQuaternion, Vector3, Vector4,
};

use crate::lie::{LieGroup, lie_manifold};
use crate::manifold::{Manifold, cast_scalar};
use crate::real::{Real, RotationCoeffs, lit, reals};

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
        if T::FIRST_ORDER {
            return self.rotate_first_order(p);
        }
        self.q * p
    }

    /// Rotates a vector by the inverse rotation.
    #[inline]
    pub fn inverse_rotate(&self, p: &Vector3<T>) -> Vector3<T> {
        if T::FIRST_ORDER {
            return self.inverse().rotate_first_order(p);
        }
        self.q.inverse_transform_vector(p)
    }
}

/// G(q) = ∂(q ⊗ Exp(φ))/∂φ at φ = 0, rows in the storage order (x, y, z, w):
/// q ⊗ Exp(φ) = q ⊗ (1, φ/2) + O(φ²) (Solà et al. 2018, eq. 101), whose derivative is
/// ½ q ⊗ (0, eₖ) for φₖ: ∂v/∂φ = (w I + v^)/2 and ∂w/∂φ = −vᵀ/2. For a unit q,
/// 4 G(q)ᵀ is its left inverse: dφ = 4 G(q)ᵀ dq = 2 vec(q* ⊗ dq).
#[inline]
pub(crate) fn tangent_rows<T: Real>(c: &Vector4<T>) -> Matrix4x3<T> {
    let h = lit::<T>(0.5);
    let (x, y, z, w) = (c.x * h, c.y * h, c.z * h, c.w * h);
    Matrix4x3::new(w, -z, y, z, w, -x, -y, x, w, -x, -y, -z)
}

/// The Hamilton product a ⊗ b in storage order (x, y, z, w) and its Jacobians with respect to
/// a and to b (the right- and left-multiplication matrices; Solà et al. 2018, eq. 98).
#[inline]
fn product_with_jacobians(
    a: &Vector4<f64>,
    b: &Vector4<f64>,
) -> (Vector4<f64>, Matrix4<f64>, Matrix4<f64>) {
    let value = (Quaternion::from(*a) * Quaternion::from(*b)).coords;
    #[rustfmt::skip]
    let ja = Matrix4::new(
        b.w, b.z, -b.y, b.x,
        -b.z, b.w, b.x, b.y,
        b.y, -b.x, b.w, b.z,
        -b.x, -b.y, -b.z, b.w,
    );
    #[rustfmt::skip]
    let jb = Matrix4::new(
        a.w, -a.z, a.y, a.x,
        a.z, a.w, -a.x, a.y,
        -a.y, a.x, a.w, a.z,
        -a.x, -a.y, -a.z, a.w,
    );
    (value, ja, jb)
}

impl<T: Real> So3<T> {
    /// The quaternion of self ⊕ φ to first order in φ, lifted coordinate by coordinate with
    /// the rows of G(q) (`tangent_rows`), each padded with `offset` zeros before and
    /// `N − offset − 3` after, for SE(3)'s tangent.
    #[inline]
    pub(crate) fn lift_quaternion<U: Real, const N: usize>(
        &self,
        offset: usize,
        lift: &mut impl FnMut(T, &[T]) -> U,
    ) -> So3<U> {
        let c = &self.q.as_ref().coords;
        let g = tangent_rows(c);
        let mut coordinate = |k: usize| {
            let mut row = [T::zero(); N];
            for (j, r) in row[offset..offset + 3].iter_mut().enumerate() {
                *r = g[(k, j)];
            }
            lift(c[k], &row)
        };
        let (x, y, z, w) = (coordinate(0), coordinate(1), coordinate(2), coordinate(3));
        So3 {
            q: UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z)),
        }
    }

    /// The quaternion's coordinates in storage order (x, y, z, w).
    #[inline]
    pub(crate) fn coords(&self) -> [&T; 4] {
        let c = &self.q.as_ref().coords;
        [&c.x, &c.y, &c.z, &c.w]
    }

    /// The rotation stored as the coordinates (x, y, z, w), taken as unit.
    #[inline]
    pub(crate) fn from_coords(c: [T; 4]) -> Self {
        Self {
            q: UnitQuaternion::new_unchecked(Quaternion::from(Vector4::from(c))),
        }
    }

    /// Exp over first-order duals: q = Exp(φ) in f64, and Exp(φ + dφ) = Exp(φ) Exp(J_r(φ) dφ)
    /// (Solà et al. 2018, eq. 143) gives ∂q/∂φ = G(q) J_r(φ).
    #[inline(never)]
    fn exp_first_order(phi: &Vector3<T>) -> Self {
        let x = [&phi.x, &phi.y, &phi.z];
        let p = Vector3::from(reals(x));
        let q = So3::<f64>::exp(&p).q.into_inner().coords;
        let j = tangent_rows(&q) * So3::<f64>::right_jacobian(&p);
        Self::from_coords(T::push_forward::<_, _, [T; 4]>(x, q.into(), &j))
    }

    /// Log over first-order duals: the storage derivative dq moves the rotation by
    /// dφ = 4 G(q)ᵀ dq (`tangent_rows`), and ∂Log(q ⊕ dφ)/∂dφ = J_r⁻¹(Log q).
    #[inline(never)]
    fn log_first_order(&self) -> Vector3<T> {
        let c = self.coords();
        let q = Vector4::from(reals(c));
        let tau = So3::<f64>::from_coords(q.into()).log();
        let j = So3::<f64>::right_jacobian_inverse(&tau) * tangent_rows(&q).transpose() * 4.0;
        T::push_forward(c, tau.into(), &j)
    }

    /// The Hamilton product over first-order duals.
    #[inline(never)]
    fn compose_first_order(&self, o: &Self) -> Self {
        let (a, b) = (self.coords(), o.coords());
        let (value, ja, jb) =
            product_with_jacobians(&Vector4::from(reals(a)), &Vector4::from(reals(b)));
        let mut j = SMatrix::<f64, 4, 8>::zeros();
        j.fixed_view_mut::<4, 4>(0, 0).copy_from(&ja);
        j.fixed_view_mut::<4, 4>(0, 4).copy_from(&jb);
        let x = [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]];
        Self::from_coords(T::push_forward::<_, _, [T; 4]>(x, value.into(), &j))
    }

    /// R(q) p over first-order duals, R(q) p = p + 2w u×p + 2u×(u×p) for q = (u, w) (the
    /// formula nalgebra evaluates), whose Jacobians are
    /// ∂/∂u = −2w p^ + 2((u·p) I + u pᵀ − 2 p uᵀ), ∂/∂w = 2 u×p and
    /// ∂/∂p = I + 2w u^ + 2u^² = I + 2w u^ + 2(u uᵀ − |u|² I), the rotation matrix (so the
    /// value is that matrix times p). The entries are written out: from nalgebra's products
    /// of skew matrices and outer products the SE(3) between factor (g2o chart) took 81 more
    /// instructions per evaluation.
    #[inline(never)]
    fn rotate_first_order(&self, p: &Vector3<T>) -> Vector3<T> {
        let c = self.coords();
        let [x, y, z, w] = reals(c);
        let [a, b, cz] = reals([&p.x, &p.y, &p.z]);
        let (x2, y2, z2) = (x + x, y + y, z + z);
        let (w2, d2) = (w + w, 2.0 * (x * a + y * b + z * cz));
        // ∂p: the rotation matrix, row by row.
        let r = [
            [1.0 - y2 * y - z2 * z, x2 * y - w2 * z, x2 * z + w2 * y],
            [x2 * y + w2 * z, 1.0 - x2 * x - z2 * z, y2 * z - w2 * x],
            [x2 * z - w2 * y, y2 * z + w2 * x, 1.0 - x2 * x - y2 * y],
        ];
        let value = r.map(|row| row[0] * a + row[1] * b + row[2] * cz);
        let (u, pv) = ([x, y, z], [a, b, cz]);
        // ∂w: 2 u×p.
        let jw = [
            2.0 * (y * cz - z * b),
            2.0 * (z * a - x * cz),
            2.0 * (x * b - y * a),
        ];
        // (p^)ᵣₛ, for the −2w p^ term of ∂u.
        let ph = [[0.0, -cz, b], [cz, 0.0, -a], [-b, a, 0.0]];
        let j = SMatrix::<f64, 3, 7>::from_fn(|row, col| match col {
            0..3 => {
                let diagonal = if row == col { d2 } else { 0.0 };
                diagonal + 2.0 * (u[row] * pv[col] - 2.0 * pv[row] * u[col]) - w2 * ph[row][col]
            }
            3 => jw[row],
            _ => r[row][col - 4],
        });
        let x = [c[0], c[1], c[2], c[3], &p.x, &p.y, &p.z];
        T::push_forward(x, value, &j)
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
        if T::FIRST_ORDER {
            return self.compose_first_order(o);
        }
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
        if T::FIRST_ORDER {
            return Self::exp_first_order(phi);
        }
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
        if T::FIRST_ORDER {
            return self.log_first_order();
        }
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
