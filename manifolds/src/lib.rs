//! # sextant-manifolds
//!
//! Manifolds and matrix Lie groups for nonlinear least squares, generic over the scalar so
//! that one implementation serves `f64` evaluation and dual-number differentiation.
//!
//! | item | what |
//! | --- | --- |
//! | [`Manifold`] | ⊕ and ⊖ in the tangent space, the tangent dimension |
//! | [`LieGroup`] | compose, inverse, Exp/Log, hat/vee, adjoint, action, and every Jacobian |
//! | [`So2`], [`Se2`], [`So3`], [`Se3`] | the rotation and rigid-motion groups |
//! | `SVector<T, N>`, `DVector<T>` | Rⁿ (static: a Lie group; dynamic: a manifold) |
//! | [`Real`] | the scalar bound generic code writes: `T: Real` |
//! | [`Jet`] | the first-order dual number automatic differentiation runs on |
//! | `testing` (feature `testing`) | a test kit: group axioms and Jacobians against numeric and dual differentiation |
//!
//! Conventions (Solà, Deray & Atchuthan 2018, "A micro Lie theory for state estimation in
//! robotics"): right perturbations, x ⊕ τ = x ∘ Exp(τ) and y ⊖ x = Log(x⁻¹ ∘ y); tangent
//! vectors of SE(n) order the translation before the rotation.
//!
//! ```
//! use sextant_manifolds::{LieGroup, Manifold, Se3};
//! use nalgebra::Vector6;
//!
//! let x = Se3::exp(&Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.5));
//! let y = x.plus(&Vector6::new(0.0, 0.1, 0.0, 0.2, 0.0, 0.0));
//! let tau = y.minus(&x);
//! assert!((tau - Vector6::new(0.0, 0.1, 0.0, 0.2, 0.0, 0.0)).norm() < 1e-12);
//! ```

mod jet;
mod lie;
mod manifold;
mod real;
mod se2;
mod se3;
mod so2;
mod so3;
#[cfg(feature = "testing")]
pub mod testing;

pub use jet::Jet;
pub use lie::LieGroup;
pub use manifold::{Manifold, TangentVector};
pub use real::{Real, lit, real_part};
pub use se2::Se2;
pub use se3::Se3;
pub use so2::So2;
pub use so3::So3;
