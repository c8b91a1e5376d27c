//! What a program needs in one `use sextant_core::prelude::*;`: nalgebra (as `nalgebra`, the
//! version sextant is built with), the manifold traits ([`LieGroup`], [`Manifold`], [`Real`],
//! whose methods `compose`, `plus`, `minus` ... need them in scope) and the groups, the key
//! shorthands `X`, `L`, ..., and the main types of the core: values, residuals, factors, noise
//! models, the problem, the optimisers and their [`Optimizer`] trait, marginals.
//!
//! ```
//! use sextant_core::prelude::*;
//! use nalgebra::Vector3;
//!
//! let x = Se2::new(1.0, 2.0, 0.5);
//! let y = x.plus(&Vector3::new(0.1, 0.0, 0.2));
//! assert!((y.minus(&x) - Vector3::new(0.1, 0.0, 0.2)).norm() < 1e-12);
//! ```

pub use nalgebra;
pub use sextant_manifolds::{LieGroup, Manifold, Real, Se2, Se3, So2, So3, lit};

pub use crate::symbols::*;
pub use crate::{
    AutoDiff, Dogleg, Error, Factor, FactorId, GaussNewton, Key, LevenbergMarquardt, Marginals,
    NoiseModel, Optimizer, Options, Problem, Residual, RobustKernel, RobustMode, Summary, Values,
};
