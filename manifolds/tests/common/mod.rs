//! Proptest samplers for the groups the suites run on; the checks themselves are the public
//! kit, `sextant_manifolds::testing`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design
#![allow(dead_code)]

use proptest::prelude::*;
use sextant_manifolds::testing::Testable;
use sextant_manifolds::{Se2, Se3, So2, So3, TangentVector};

/// A group the suites run on, with the per-coordinate ranges of its sampled tangent vectors.
/// Rotation coordinates stay below π in norm, so Log ∘ Exp is the identity on the samples.
pub trait Case: Testable {
    /// Half-widths of the sampling box, one per tangent coordinate.
    const RANGES: &'static [f64];
    /// Indices of the rotation coordinates in the tangent vector.
    const ROTATION: &'static [usize];
}

impl Case for So2 {
    const RANGES: &'static [f64] = &[3.1];
    const ROTATION: &'static [usize] = &[0];
}
impl Case for Se2 {
    const RANGES: &'static [f64] = &[10.0, 10.0, 3.1];
    const ROTATION: &'static [usize] = &[2];
}
impl Case for So3 {
    const RANGES: &'static [f64] = &[1.75, 1.75, 1.75];
    const ROTATION: &'static [usize] = &[0, 1, 2];
}
impl Case for Se3 {
    const RANGES: &'static [f64] = &[10.0, 10.0, 10.0, 1.75, 1.75, 1.75];
    const ROTATION: &'static [usize] = &[3, 4, 5];
}
impl Case for nalgebra::Vector3<f64> {
    const RANGES: &'static [f64] = &[10.0, 10.0, 10.0];
    const ROTATION: &'static [usize] = &[];
}

/// A tangent vector uniformly in the sampling box of `G`, scaled by `scale`.
pub fn tangent<G: Case>(scale: f64) -> impl Strategy<Value = G::Tangent> {
    let ranges = G::RANGES;
    proptest::collection::vec(-1.0..1.0_f64, ranges.len()).prop_map(move |u| {
        let v: Vec<f64> = u.iter().zip(ranges).map(|(a, r)| a * r * scale).collect();
        G::Tangent::from_slice(&v)
    })
}

/// A group element Exp(τ) with τ sampled as in [`tangent`].
pub fn element<G: Case>() -> impl Strategy<Value = G> {
    tangent::<G>(1.0).prop_map(|t| G::exp(&t))
}

/// A point with coordinates in [−5, 5].
pub fn point<G: Case>() -> impl Strategy<Value = G::Point> {
    proptest::collection::vec(-5.0..5.0_f64, G::point_dim()).prop_map(|v| G::point(&v))
}
