//! # sextant-factors
//!
//! Generic factors, and the building blocks other factors reuse.
//!
//! | factor | residual | Jacobians |
//! | --- | --- | --- |
//! | [`Prior<M>`] | x ⊖ z, any [`Manifold`] | analytic ([`Manifold::minus_jacobian`]) |
//! | [`Between<G, C>`] | C(z⁻¹ ∘ xᵢ⁻¹ ∘ xⱼ), any [`LieGroup`], chart C | analytic |
//! | [`RelativePosition<G>`] | xᵢ⁻¹ · l − z (pose–point, 2D and 3D) | dual numbers |
//! | [`Range<G>`] | ‖l − t(x)‖ − z | dual numbers |
//! | [`Bearing<G>`] | direction of x⁻¹ · l against z | dual numbers |
//! | [`Snavely`], [`SnavelyFactor`] | BAL camera reprojection f·(1 + k1‖p‖² + k2‖p‖⁴)·p − z | dual numbers; analytic |
//! | [`Pinhole`] | fixed-intrinsics reprojection on `Se3` × R³ | analytic |
//! | [`KnownRange`] | ‖l − t(x)‖ − z to a known point l (SE(2), SE(3)) | analytic |
//! | [`KnownBearing`] | bearing of a known point from an SE(2) pose against z | analytic |
//!
//! [`prelude`] extends `sextant_core::prelude` with these factors.
//!
//! # A robust problem, solved and its uncertainty read
//! Three poses, odometry, a prior, a wrong loop closure under a Cauchy kernel, and a range to
//! a known beacon; Levenberg-Marquardt, the kernel's verdict, and the marginal covariance of
//! the last pose:
//!
//! ```
//! use std::sync::Arc;
//! use sextant_factors::prelude::*;
//! use sextant_robust::Cauchy;
//!
//! let mut problem = Problem::new();
//! for i in 0..3 {
//!     problem.add_variable(X(i), Se2::new(0.9 * i as f64, 0.1, 0.0));
//! }
//! let odometry = NoiseModel::from_sigmas(&[0.05, 0.05, 0.02])?;
//! problem.add_factor(Prior::new(X(0), Se2::identity()), odometry.clone())?;
//! for i in 0..2 {
//!     problem.add_factor(Between::new(X(i), X(i + 1), Se2::new(1.0, 0.0, 0.0)), odometry.clone())?;
//! }
//! // a loop closure 3 m off: the Cauchy kernel (k = 2.3849 σ) down-weights it
//! let closure = problem.add_robust_factor(
//!     Between::new(X(0), X(2), Se2::new(5.0, 0.0, 0.0)),
//!     odometry.clone(),
//!     Arc::new(Cauchy::default()),
//! )?;
//! // the beacon at (2, 3) is 3 m from pose 2
//! let range = KnownRange::new(nalgebra::Vector2::new(2.0, 3.0), 3.0);
//! problem.add_factor(range.factor(X(2)), NoiseModel::isotropic(1, 0.1)?)?;
//!
//! let summary = LevenbergMarquardt::default().optimize(&mut problem)?;
//! let x2 = problem.values().get::<Se2>(X(2))?;
//! assert!((x2.translation().x - 2.0).abs() < 0.05, "{summary}");
//!
//! let weights = problem.kernel_weights()?;
//! let (_, w) = weights.iter().find(|(id, _)| *id == closure).ok_or("no weight")?;
//! assert!(*w < 0.01, "the closure keeps weight {w}");
//!
//! let mut marginals = Marginals::new(&problem)?;
//! let covariance = marginals.covariance(X(2))?;
//! assert!(covariance[(0, 0)].sqrt() < 0.1);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! [`Manifold`]: sextant_manifolds::Manifold
//! [`Manifold::minus_jacobian`]: sextant_manifolds::Manifold::minus_jacobian
//! [`LieGroup`]: sextant_manifolds::LieGroup

mod between;
mod camera;
mod chart;
mod known;
mod landmark;
mod prior;

/// `sextant_core::prelude` and the factors of this crate, in one `use`.
pub mod prelude {
    pub use sextant_core::prelude::*;

    pub use crate::{
        Bearing, Between, Chart, G2oChart, KnownBearing, KnownRange, LogChart, Pinhole, Prior,
        Range, RelativePosition, Snavely, SnavelyFactor,
    };
}

pub use between::Between;
pub use camera::{Pinhole, Snavely, SnavelyCamera, SnavelyFactor, snavely_jacobians};
pub use chart::{Chart, G2oChart, LogChart};
pub use known::{KnownBearing, KnownRange};
pub use landmark::{Bearing, Range, RelativePosition};
pub use prior::Prior;
