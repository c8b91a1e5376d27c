//! SE(2), planar rigid motions.

use nalgebra::{
    Isometry2, Matrix2, Matrix2x3, Matrix3, Matrix3x4, Matrix4x3, Translation2, Vector2, Vector3,
};

use crate::lie::{LieGroup, lie_manifold, rigid_motion_ops};
use crate::manifold::{Manifold, cast_scalar};
use crate::real::{Real, RotationCoeffs, lit, reals};
use crate::so2::{So2, rotate_perp};

/// A planar rigid motion x = (R, t): p ↦ R p + t.
///
/// Tangent ordering: τ = (ρ_x, ρ_y, θ), translation first, then rotation (as the seed survey's
/// ξ = (s, θ) and Solà et al. 2018, App. C). Exp(τ) = (Exp(θ), V(θ) ρ) with
/// V(θ) = [[sin θ/θ, −(1−cos θ)/θ], [(1−cos θ)/θ, sin θ/θ]] (Solà eq. 156).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se2<T: Real = f64> {
    rotation: So2<T>,
    translation: Vector2<T>,
}

impl<T: Real> Se2<T> {
    /// The pose at (x, y) with heading θ, the form of g2o's `VERTEX_SE2` and `EDGE_SE2`.
    #[inline]
    pub fn new(x: T, y: T, theta: T) -> Self {
        Self {
            rotation: So2::from_angle(theta),
            translation: Vector2::new(x, y),
        }
    }

    /// The motion with the given rotation and translation.
    #[inline]
    pub fn from_parts(rotation: So2<T>, translation: Vector2<T>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// The rotation R.
    #[inline]
    pub fn rotation(&self) -> &So2<T> {
        &self.rotation
    }

    /// The translation t.
    #[inline]
    pub fn translation(&self) -> &Vector2<T> {
        &self.translation
    }

    /// The heading θ ∈ (−π, π].
    #[inline]
    pub fn angle(&self) -> T {
        self.rotation.angle()
    }

    /// (x, y, θ), as g2o writes a pose.
    #[inline]
    pub fn to_xyt(&self) -> [T; 3] {
        [self.translation.x, self.translation.y, self.angle()]
    }

    /// The 3×3 homogeneous matrix [[R, t], [0, 1]].
    pub fn matrix(&self) -> Matrix3<T> {
        let r = self.rotation.matrix();
        let t = self.translation;
        Matrix3::new(
            r.m11,
            r.m12,
            t.x,
            r.m21,
            r.m22,
            t.y,
            T::zero(),
            T::zero(),
            T::one(),
        )
    }
}

/// The 2×2 translation block A of J_r: A = a I − θ b 1^, whose determinant is 2b.
#[inline]
fn jr_block<T: Real>(theta: T, k: &RotationCoeffs<T>) -> Matrix2<T> {
    let tb = theta * k.b;
    Matrix2::new(k.a, tb, -tb, k.a)
}

impl<T: Real> Se2<T> {
    /// Exp over first-order duals: the storage (cos, sin, t) of Exp(τ) in f64, and
    /// Exp(τ + dτ) = Exp(τ) ⊕ J_r(τ) dτ (Solà et al. 2018, eq. 163), so ∂(cos, sin, t)/∂τ is
    /// the ⊕ rows of [`Manifold::lift_linearised`] at Exp(τ) times J_r(τ).
    #[inline(never)]
    fn exp_first_order(tau: &Vector3<T>) -> Self {
        let x = [&tau.x, &tau.y, &tau.z];
        let v = Vector3::from(reals(x));
        let e = Se2::<f64>::exp(&v);
        let (c, s) = (e.rotation.cos(), e.rotation.sin());
        let plus = Matrix4x3::new(0.0, 0.0, -s, 0.0, 0.0, c, c, -s, 0.0, s, c, 0.0);
        let j = plus * Se2::<f64>::right_jacobian(&v);
        let t = &e.translation;
        let [c, s, tx, ty]: [T; 4] = T::push_forward(x, [c, s, t.x, t.y], &j);
        Se2 {
            rotation: So2::from_cos_sin_unchecked(c, s),
            translation: Vector2::new(tx, ty),
        }
    }

    /// Log over first-order duals: the storage derivative (dc, ds, dt) moves x by the tangent
    /// dξ = (Rᵀ dt, (c ds − s dc)/(c² + s²)) (the derivative of atan2), and
    /// ∂Log(x ⊕ dξ)/∂dξ = J_r⁻¹(Log x).
    #[inline(never)]
    fn log_first_order(&self) -> Vector3<T> {
        let t = &self.translation;
        let [c, s] = self.rotation.parts();
        let x = [c, s, &t.x, &t.y];
        let [c, s, tx, ty] = reals(x);
        let tau = Se2::from_parts(So2::from_cos_sin_unchecked(c, s), Vector2::new(tx, ty)).log();
        let r2 = c * c + s * s;
        let d = Matrix3x4::new(0.0, 0.0, c, s, 0.0, 0.0, -s, c, -s / r2, c / r2, 0.0, 0.0);
        let j = Se2::<f64>::right_jacobian_inverse(&tau) * d;
        T::push_forward(x, tau.into(), &j)
    }
}

impl<T: Real> Manifold for Se2<T> {
    lie_manifold!(Se2, 3);

    fn cast<U: Real>(&self) -> Se2<U> {
        Se2 {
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
    /// x ⊕ (ρ, θ) = (R Exp(θ), t + R V(θ) ρ) and V(0) = I, ∂V/∂θ ρ = 0 at ρ = 0 (Solà et al.
    /// 2018, eq. 156): (cos, sin) move by (−sin, cos) θ and t by R ρ.
    #[inline]
    fn lift_linearised<U: Real>(&self, mut lift: impl FnMut(T, &[T]) -> U) -> Se2<U> {
        let (c, s, z) = (self.rotation.cos(), self.rotation.sin(), T::zero());
        let t = &self.translation;
        Se2 {
            rotation: So2::from_cos_sin_unchecked(lift(c, &[z, z, -s]), lift(s, &[z, z, c])),
            translation: Vector2::new(lift(t.x, &[c, -s, z]), lift(t.y, &[s, c, z])),
        }
    }
}

impl<T: Real> LieGroup for Se2<T> {
    type Jacobian = Matrix3<T>;
    type Point = Vector2<T>;
    type ActionJacobian = Matrix2x3<T>;
    type PointJacobian = Matrix2<T>;
    type Algebra = Matrix3<T>;

    rigid_motion_ops!(So2, Vector2);
    fn exp(tau: &Vector3<T>) -> Self {
        if T::FIRST_ORDER {
            return Self::exp_first_order(tau);
        }
        let theta = tau.z;
        let k = RotationCoeffs::new(theta * theta);
        let tb = theta * k.b;
        Self {
            rotation: So2::from_angle(theta),
            translation: Vector2::new(k.a * tau.x - tb * tau.y, tb * tau.x + k.a * tau.y),
        }
    }
    fn log(&self) -> Vector3<T> {
        if T::FIRST_ORDER {
            return self.log_first_order();
        }
        let theta = self.angle();
        let k = RotationCoeffs::new(theta * theta);
        // V⁻¹ = (a I + θ b 1^)ᵀ / (2b): a/(2b) = (θ/2) cot(θ/2), θb/(2b) = θ/2.
        let diag = k.a / (k.b + k.b);
        let half = theta * lit(0.5);
        let t = &self.translation;
        Vector3::new(diag * t.x + half * t.y, -half * t.x + diag * t.y, theta)
    }
    fn hat(tau: &Vector3<T>) -> Matrix3<T> {
        let z = T::zero();
        Matrix3::new(z, -tau.z, tau.x, tau.z, z, tau.y, z, z, z)
    }
    fn vee(m: &Matrix3<T>) -> Vector3<T> {
        Vector3::new(m.m13, m.m23, m.m21)
    }
    fn adjoint(&self) -> Matrix3<T> {
        let r = self.rotation.matrix();
        let t = self.translation;
        let z = T::zero();
        Matrix3::new(r.m11, r.m12, t.y, r.m21, r.m22, -t.x, z, z, T::one())
    }
    fn act(&self, p: &Vector2<T>) -> Vector2<T> {
        self.rotation.rotate(p) + self.translation
    }
    fn act_with_jacobians(&self, p: &Vector2<T>) -> (Vector2<T>, Matrix2x3<T>, Matrix2<T>) {
        let r = self.rotation.matrix();
        let d = rotate_perp(&self.rotation, p);
        let j = Matrix2x3::new(r.m11, r.m12, d.x, r.m21, r.m22, d.y);
        (self.act(p), j, r)
    }
    /// Solà eq. (163).
    fn right_jacobian(tau: &Vector3<T>) -> Matrix3<T> {
        let theta = tau.z;
        let k = RotationCoeffs::new(theta * theta);
        let a = jr_block(theta, &k);
        let tc = theta * k.c;
        let v = Vector2::new(tau.x * tc - tau.y * k.b, tau.x * k.b + tau.y * tc);
        let z = T::zero();
        Matrix3::new(a.m11, a.m12, v.x, a.m21, a.m22, v.y, z, z, T::one())
    }
    /// The inverse of the block-triangular J_r = [[A, v], [0, 1]]: [[A⁻¹, −A⁻¹v], [0, 1]].
    fn right_jacobian_inverse(tau: &Vector3<T>) -> Matrix3<T> {
        let theta = tau.z;
        let k = RotationCoeffs::new(theta * theta);
        let inv_det = (k.b + k.b).recip();
        let tb = theta * k.b;
        let ai = Matrix2::new(k.a, -tb, tb, k.a) * inv_det;
        let tc = theta * k.c;
        let v = Vector2::new(tau.x * tc - tau.y * k.b, tau.x * k.b + tau.y * tc);
        let w = -(ai * v);
        let z = T::zero();
        Matrix3::new(ai.m11, ai.m12, w.x, ai.m21, ai.m22, w.y, z, z, T::one())
    }
}

impl<T: Real> From<Isometry2<T>> for Se2<T> {
    fn from(iso: Isometry2<T>) -> Self {
        Self {
            rotation: iso.rotation.into(),
            translation: iso.translation.vector,
        }
    }
}

impl<T: Real> From<Se2<T>> for Isometry2<T> {
    fn from(x: Se2<T>) -> Self {
        Isometry2::from_parts(Translation2::from(x.translation), x.rotation.into())
    }
}
