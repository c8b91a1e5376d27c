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
//!
//! [`Manifold`]: sextant_manifolds::Manifold
//! [`Manifold::minus_jacobian`]: sextant_manifolds::Manifold::minus_jacobian
//! [`LieGroup`]: sextant_manifolds::LieGroup

mod between;
mod camera;
mod chart;
mod landmark;
mod prior;

pub use between::Between;
pub use camera::{Pinhole, Snavely, SnavelyCamera, SnavelyFactor, snavely_jacobians};
pub use chart::{Chart, G2oChart, LogChart};
pub use landmark::{Bearing, Range, RelativePosition};
pub use prior::Prior;
