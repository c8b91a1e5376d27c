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
//! The README's "A robust problem with its uncertainty" solves three poses with these factors,
//! a Cauchy kernel from `sextant-robust`, and reads a marginal covariance (it runs as a doc
//! test of `sextant-slam`).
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
