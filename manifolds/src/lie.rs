//! The [`LieGroup`] trait, with default Jacobians derived from the adjoint and the right
//! Jacobian, and its implementation for the additive group Rⁿ.

use core::fmt::Debug;
use core::ops::{Index, Mul, Neg};

use nalgebra::{SMatrix, SVector};
use num_traits::One;

use crate::manifold::Manifold;
use crate::real::Real;

/// A matrix Lie group, with the operations and Jacobians of Solà, Deray & Atchuthan (2018),
/// "A micro Lie theory for state estimation in robotics" (cited below as *Solà*).
///
/// All Jacobians are *right* Jacobians: for f: G → H, J = ∂(f(x ⊕ τ) ⊖ f(x))/∂τ at τ = 0, with
/// the ⊕/⊖ of [`Manifold`] (Solà eq. 41). The tangent vector τ and the Lie algebra are related by
/// `hat`/`vee`; Exp = exp ∘ hat.
///
/// An implementation provides the group operations, `adjoint`, the action on points and the
/// right Jacobian and its inverse; every other Jacobian has a default from them:
///
/// | operation | Jacobian(s) | Solà |
/// | --- | --- | --- |
/// | x ∘ y | Ad(y)⁻¹ = Ad(y⁻¹), I | (91), (92) |
/// | x⁻¹ | −Ad(x) | (86) |
/// | Exp(τ) | J_r(τ) | (67) |
/// | Log(x) | J_r⁻¹(Log x) | from (67) |
/// | x ⊕ τ | Ad(Exp τ)⁻¹, J_r(τ) | (179) |
/// | y ⊖ x | J_r⁻¹(τ), −J_l⁻¹(τ) with τ = y ⊖ x | (180) |
///
/// and J_l(τ) = J_r(−τ) (Solà eq. 76).
pub trait LieGroup: Manifold {
    /// The square matrix on the tangent space (DIM × DIM).
    type Jacobian: Copy
        + Debug
        + PartialEq
        + One
        + Mul<Output = Self::Jacobian>
        + Neg<Output = Self::Jacobian>
        + Index<(usize, usize), Output = Self::Scalar>;
    /// A point the group acts on (for Rⁿ, SE(n) and SO(n): a vector of n coordinates).
    type Point: Copy + Debug + PartialEq;
    /// The Jacobian of the action with respect to the group element (point dim × DIM).
    type ActionJacobian: Copy + Debug;
    /// The Jacobian of the action with respect to the point (point dim × point dim).
    type PointJacobian: Copy + Debug;
    /// An element of the Lie algebra in its matrix form.
    type Algebra: Copy + Debug + PartialEq;

    /// The identity element e.
    fn identity() -> Self;
    /// The group product `self ∘ other`.
    fn compose(&self, other: &Self) -> Self;
    /// The inverse element.
    fn inverse(&self) -> Self;
    /// The exponential map Exp: Rᵐ → G.
    fn exp(tau: &Self::Tangent) -> Self;
    /// The logarithmic map Log: G → Rᵐ, the inverse of Exp on its injectivity domain.
    fn log(&self) -> Self::Tangent;
    /// τ ↦ τ^, the tangent vector as an element of the Lie algebra.
    fn hat(tau: &Self::Tangent) -> Self::Algebra;
    /// τ^ ↦ τ, the inverse of [`hat`](LieGroup::hat).
    fn vee(algebra: &Self::Algebra) -> Self::Tangent;
    /// The adjoint matrix Ad(x), with Exp(Ad(x) τ) = x Exp(τ) x⁻¹ (Solà eq. 29).
    fn adjoint(&self) -> Self::Jacobian;
    /// The action `x · p` on a point.
    fn act(&self, point: &Self::Point) -> Self::Point;
    /// The action with its Jacobians with respect to the element and to the point.
    fn act_with_jacobians(
        &self,
        point: &Self::Point,
    ) -> (Self::Point, Self::ActionJacobian, Self::PointJacobian);
    /// The right Jacobian J_r(τ) of Exp (Solà eq. 67).
    fn right_jacobian(tau: &Self::Tangent) -> Self::Jacobian;
    /// The inverse of the right Jacobian, J_r⁻¹(τ).
    fn right_jacobian_inverse(tau: &Self::Tangent) -> Self::Jacobian;

    /// The left Jacobian J_l(τ) = J_r(−τ).
    fn left_jacobian(tau: &Self::Tangent) -> Self::Jacobian {
        Self::right_jacobian(&-tau.clone())
    }
    /// The inverse of the left Jacobian, J_l⁻¹(τ) = J_r⁻¹(−τ).
    fn left_jacobian_inverse(tau: &Self::Tangent) -> Self::Jacobian {
        Self::right_jacobian_inverse(&-tau.clone())
    }
    /// `self ∘ other` with its Jacobians with respect to `self` and to `other`.
    fn compose_with_jacobians(&self, other: &Self) -> (Self, Self::Jacobian, Self::Jacobian) {
        (
            self.compose(other),
            other.inverse().adjoint(),
            Self::Jacobian::one(),
        )
    }
    /// The inverse with its Jacobian.
    fn inverse_with_jacobian(&self) -> (Self, Self::Jacobian) {
        (self.inverse(), -self.adjoint())
    }
    /// Exp(τ) with its Jacobian J_r(τ).
    fn exp_with_jacobian(tau: &Self::Tangent) -> (Self, Self::Jacobian) {
        (Self::exp(tau), Self::right_jacobian(tau))
    }
    /// Log(x) with its Jacobian J_r⁻¹(Log x).
    fn log_with_jacobian(&self) -> (Self::Tangent, Self::Jacobian) {
        let tau = self.log();
        let jac = Self::right_jacobian_inverse(&tau);
        (tau, jac)
    }
    /// x ⊕ τ with its Jacobians with respect to x and to τ.
    fn plus_with_jacobians(&self, tau: &Self::Tangent) -> (Self, Self::Jacobian, Self::Jacobian) {
        let step = Self::exp(tau);
        (
            self.compose(&step),
            step.inverse().adjoint(),
            Self::right_jacobian(tau),
        )
    }
    /// `self ⊖ other` with its Jacobians with respect to `self` and to `other`.
    fn minus_with_jacobians(
        &self,
        other: &Self,
    ) -> (Self::Tangent, Self::Jacobian, Self::Jacobian) {
        let tau = self.minus(other);
        let j_self = Self::right_jacobian_inverse(&tau);
        let j_other = -Self::left_jacobian_inverse(&tau);
        (tau, j_self, j_other)
    }
}

/// The additive group (Rⁿ, +): compose is `+`, Exp and Log are the identity, and the action
/// on a point is translation.
impl<T: Real, const N: usize> LieGroup for SVector<T, N> {
    type Jacobian = SMatrix<T, N, N>;
    type Point = SVector<T, N>;
    type ActionJacobian = SMatrix<T, N, N>;
    type PointJacobian = SMatrix<T, N, N>;
    type Algebra = SVector<T, N>;

    fn identity() -> Self {
        SVector::zeros()
    }
    fn compose(&self, other: &Self) -> Self {
        self + other
    }
    fn inverse(&self) -> Self {
        -self
    }
    fn exp(tau: &Self::Tangent) -> Self {
        *tau
    }
    fn log(&self) -> Self::Tangent {
        *self
    }
    fn hat(tau: &Self::Tangent) -> Self::Algebra {
        *tau
    }
    fn vee(algebra: &Self::Algebra) -> Self::Tangent {
        *algebra
    }
    fn adjoint(&self) -> Self::Jacobian {
        SMatrix::identity()
    }
    fn act(&self, point: &Self::Point) -> Self::Point {
        point + self
    }
    fn act_with_jacobians(
        &self,
        point: &Self::Point,
    ) -> (Self::Point, Self::Jacobian, Self::Jacobian) {
        (point + self, SMatrix::identity(), SMatrix::identity())
    }
    fn right_jacobian(_tau: &Self::Tangent) -> Self::Jacobian {
        SMatrix::identity()
    }
    fn right_jacobian_inverse(_tau: &Self::Tangent) -> Self::Jacobian {
        SMatrix::identity()
    }
}

/// The [`Manifold`] items every matrix Lie group here shares, expanded inside its `impl`: the
/// tangent space R^N, the right-perturbation x ⊕ τ = x ∘ Exp(τ), y ⊖ x = Log(x⁻¹ ∘ y) (Solà et al.
/// 2018, eqs. 25-26) and the minus Jacobian J_r⁻¹(y ⊖ x).
macro_rules! lie_manifold {
    ($group:ident, $dim:literal) => {
        type Scalar = T;
        type Tangent = nalgebra::SVector<T, $dim>;
        type Alias<U: Real> = $group<U>;
        const DIM: Option<usize> = Some($dim);

        fn dim(&self) -> usize {
            $dim
        }
        fn plus(&self, delta: &Self::Tangent) -> Self {
            self.compose(&<Self as LieGroup>::exp(delta))
        }
        fn minus(&self, other: &Self) -> Self::Tangent {
            other.inverse().compose(self).log()
        }
        fn minus_jacobian(&self, other: &Self, out: &mut [T]) {
            let j = <Self as LieGroup>::right_jacobian_inverse(&self.minus(other));
            out.copy_from_slice(j.as_slice());
        }
    };
}
pub(crate) use lie_manifold;

/// The group operations of a rigid motion (R, t), the semidirect product SO(n) ⋉ Rⁿ, expanded
/// inside its `LieGroup` impl: e = (I, 0), (R₁, t₁)(R₂, t₂) = (R₁R₂, t₁ + R₁t₂) and
/// (R, t)⁻¹ = (Rᵀ, −Rᵀt) (Solà et al. 2018, App. C for SE(2), App. D for SE(3)).
macro_rules! rigid_motion_ops {
    ($rotation:ident, $vector:ident) => {
        fn identity() -> Self {
            Self {
                rotation: $rotation::identity(),
                translation: $vector::zeros(),
            }
        }
        #[inline]
        fn compose(&self, o: &Self) -> Self {
            Self {
                rotation: self.rotation.compose(&o.rotation),
                translation: self.translation + self.rotation.rotate(&o.translation),
            }
        }
        #[inline]
        fn inverse(&self) -> Self {
            Self {
                rotation: self.rotation.inverse(),
                translation: -self.rotation.inverse_rotate(&self.translation),
            }
        }
    };
}
pub(crate) use rigid_motion_ops;
