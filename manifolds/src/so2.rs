//! SO(2), planar rotations.

use nalgebra::{Matrix1, Matrix2, Rotation2, UnitComplex, Vector1, Vector2};

use crate::lie::{LieGroup, lie_manifold};
use crate::manifold::{Manifold, cast_scalar};
use crate::real::Real;

/// A planar rotation, stored as the unit complex number (cos θ, sin θ).
///
/// Tangent space: R¹, the angle θ in radians; Log returns θ ∈ (−π, π].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct So2<T: Real = f64> {
    cos: T,
    sin: T,
}

impl<T: Real> So2<T> {
    /// The rotation by `angle` radians.
    #[inline]
    pub fn from_angle(angle: T) -> Self {
        let (sin, cos) = angle.sin_cos();
        Self { cos, sin }
    }

    /// The rotation whose unit complex number is (cos, sin) after normalisation; `None` when
    /// both are zero or either is not finite.
    pub fn try_from_cos_sin(cos: T, sin: T) -> Option<Self> {
        let norm = (cos * cos + sin * sin).sqrt();
        (norm > T::zero() && norm.is_finite()).then(|| Self {
            cos: cos / norm,
            sin: sin / norm,
        })
    }

    /// The rotation stored as (cos, sin) as given, for callers that keep it unit.
    #[inline]
    pub(crate) fn from_cos_sin_unchecked(cos: T, sin: T) -> Self {
        Self { cos, sin }
    }

    /// References to the stored (cos, sin).
    #[inline]
    pub(crate) fn parts(&self) -> [&T; 2] {
        [&self.cos, &self.sin]
    }

    /// The angle θ ∈ (−π, π].
    #[inline]
    pub fn angle(&self) -> T {
        self.sin.atan2(self.cos)
    }

    /// cos θ.
    #[inline]
    pub fn cos(&self) -> T {
        self.cos
    }

    /// sin θ.
    #[inline]
    pub fn sin(&self) -> T {
        self.sin
    }

    /// The 2×2 rotation matrix.
    #[inline]
    pub fn matrix(&self) -> Matrix2<T> {
        Matrix2::new(self.cos, -self.sin, self.sin, self.cos)
    }

    /// Rotates a vector.
    #[inline]
    pub fn rotate(&self, p: &Vector2<T>) -> Vector2<T> {
        Vector2::new(
            self.cos * p.x - self.sin * p.y,
            self.sin * p.x + self.cos * p.y,
        )
    }

    /// Rotates a vector by the inverse rotation.
    #[inline]
    pub fn inverse_rotate(&self, p: &Vector2<T>) -> Vector2<T> {
        Vector2::new(
            self.cos * p.x + self.sin * p.y,
            -self.sin * p.x + self.cos * p.y,
        )
    }
}

/// R · (1^) · p = R (−p_y, p_x): the derivative of R(θ) p with respect to θ.
#[inline]
pub(crate) fn rotate_perp<T: Real>(r: &So2<T>, p: &Vector2<T>) -> Vector2<T> {
    r.rotate(&Vector2::new(-p.y, p.x))
}

impl<T: Real> Manifold for So2<T> {
    lie_manifold!(So2, 1);

    fn cast<U: Real>(&self) -> So2<U> {
        So2 {
            cos: cast_scalar(self.cos),
            sin: cast_scalar(self.sin),
        }
    }
    fn renormalised(self) -> Self {
        Self::try_from_cos_sin(self.cos, self.sin).unwrap_or(self)
    }
    /// (cos, sin) of θ + δ moves by (−sin θ, cos θ) δ.
    #[inline]
    fn lift_linearised<U: Real>(&self, mut lift: impl FnMut(T, &[T]) -> U) -> So2<U> {
        So2::from_cos_sin_unchecked(lift(self.cos, &[-self.sin]), lift(self.sin, &[self.cos]))
    }
}

impl<T: Real> LieGroup for So2<T> {
    type Jacobian = Matrix1<T>;
    type Point = Vector2<T>;
    type ActionJacobian = Vector2<T>;
    type PointJacobian = Matrix2<T>;
    type Algebra = Matrix2<T>;

    fn identity() -> Self {
        Self {
            cos: T::one(),
            sin: T::zero(),
        }
    }
    #[inline]
    fn compose(&self, o: &Self) -> Self {
        Self {
            cos: self.cos * o.cos - self.sin * o.sin,
            sin: self.sin * o.cos + self.cos * o.sin,
        }
    }
    #[inline]
    fn inverse(&self) -> Self {
        Self {
            cos: self.cos,
            sin: -self.sin,
        }
    }
    fn exp(tau: &Vector1<T>) -> Self {
        Self::from_angle(tau.x)
    }
    fn log(&self) -> Vector1<T> {
        Vector1::new(self.angle())
    }
    fn hat(tau: &Vector1<T>) -> Matrix2<T> {
        Matrix2::new(T::zero(), -tau.x, tau.x, T::zero())
    }
    fn vee(algebra: &Matrix2<T>) -> Vector1<T> {
        Vector1::new(algebra.m21)
    }
    fn adjoint(&self) -> Matrix1<T> {
        Matrix1::identity()
    }
    fn act(&self, p: &Vector2<T>) -> Vector2<T> {
        self.rotate(p)
    }
    fn act_with_jacobians(&self, p: &Vector2<T>) -> (Vector2<T>, Vector2<T>, Matrix2<T>) {
        (self.rotate(p), rotate_perp(self, p), self.matrix())
    }
    fn right_jacobian(_tau: &Vector1<T>) -> Matrix1<T> {
        Matrix1::identity()
    }
    fn right_jacobian_inverse(_tau: &Vector1<T>) -> Matrix1<T> {
        Matrix1::identity()
    }
}

impl<T: Real> From<UnitComplex<T>> for So2<T> {
    fn from(c: UnitComplex<T>) -> Self {
        Self {
            cos: c.re,
            sin: c.im,
        }
    }
}

impl<T: Real> From<So2<T>> for UnitComplex<T> {
    fn from(r: So2<T>) -> Self {
        UnitComplex::from_cos_sin_unchecked(r.cos, r.sin)
    }
}

impl<T: Real> From<Rotation2<T>> for So2<T> {
    fn from(r: Rotation2<T>) -> Self {
        UnitComplex::from_rotation_matrix(&r).into()
    }
}

impl<T: Real> From<So2<T>> for Rotation2<T> {
    fn from(r: So2<T>) -> Self {
        Rotation2::from_matrix_unchecked(r.matrix())
    }
}
