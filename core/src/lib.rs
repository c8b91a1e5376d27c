//! # sextant-core
//!
//! The domain-agnostic engine of sextant: nonlinear least squares on manifolds,
//!
//! minimise ½ Σᵢ ρᵢ(‖Rᵢ rᵢ(x)‖²) over x = (x₁, …, xₙ), each xⱼ on a [`Manifold`],
//!
//! with residuals rᵢ written once and differentiated by dual numbers, noise models Rᵢ (the
//! square-root information), robust kernels ρᵢ, sparse linear solvers and three optimisers.
//!
//! | item | what |
//! | --- | --- |
//! | [`Key`], [`symbols`] | names of variables: `X(3)`, `L(7)` |
//! | [`Values`], [`Variable`] | a heterogeneous container of variables of any manifold |
//! | [`Residual`], [`AutoDiff`] | a generic residual and its dual-number Jacobian |
//! | [`Factor`] | the object-safe residual-with-Jacobian the problem stores |
//! | [`NoiseModel`] | Gaussian noise: unit, isotropic, diagonal, full |
//! | [`RobustKernel`], [`RobustMode`] | the robust-loss hook (kernels are in `sextant-robust`) |
//! | [`Problem`] | variables, factors, constants; components and gauge checks |
//! | [`GaussNewton`], [`LevenbergMarquardt`], [`Dogleg`] | the optimisers, [`Options`], [`Summary`] |
//! | [`linear`] | [`LinearSolver`](linear::LinearSolver) and the sparse and dense solvers |
//! | [`Marginals`] | marginal covariances from the factorisation |
//! | [`check_jacobians`], [`NumericDiff`] | Jacobian debugging aids |
//! | [`prelude`] | what a program needs in one `use` (nalgebra, the groups, the traits, the main types) |
//! | `testing` (feature `testing`) | test kits: factor Jacobians against numeric differences, and `sextant_manifolds::testing` |
//!
//! [`Manifold`]: sextant_manifolds::Manifold

mod autodiff;
mod error;
mod factor;
mod key;
pub mod linear;
mod linearize;
mod marginals;
mod noise;
mod numeric;
mod optimizer;
mod problem;
mod robust;
mod values;

pub mod prelude;
#[cfg(feature = "testing")]
pub mod testing;

/// nalgebra, the linear algebra every value, residual and Jacobian here is written in: the
/// version sextant is built with, so that a program need not pin its own.
pub use nalgebra;

pub use autodiff::{AutoDiff, Dual, Residual, VarTuple};
pub use error::Error;
pub use factor::Factor;
pub use key::{Key, KeyAllocator, KeyRange, symbols};
pub use linearize::Evaluation;
pub use marginals::{Marginals, mahalanobis};
pub use noise::{NoiseError, NoiseModel};
pub use numeric::{JacobianCheck, NumericDiff, check_jacobians, numeric_jacobian};
pub use optimizer::{
    Dogleg, GaussNewton, IterationRecord, LevenbergMarquardt, Observer, Optimizer, OptimizerKind,
    OptimizerSpec, Options, Summary, Termination,
};
pub use problem::{FactorId, GaugeWarning, Problem, WhitenedLinearization};
pub use robust::{RobustKernel, RobustMode};
pub use values::{Values, Variable, downcast};
