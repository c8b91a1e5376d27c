//! Shared test kit: numeric Jacobians, group samplers and matrix conversions.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design
#![allow(dead_code)]

use nalgebra::{DMatrix, DVector, SMatrix, Vector1};
use proptest::prelude::*;
use sextant_manifolds::{LieGroup, Manifold, Se2, Se3, So2, So3, TangentVector};

/// Conversion of the fixed-size matrices the groups return to one comparable type.
pub trait ToD {
    fn to_d(&self) -> DMatrix<f64>;
}

impl<const R: usize, const C: usize> ToD for SMatrix<f64, R, C> {
    fn to_d(&self) -> DMatrix<f64> {
        DMatrix::from_column_slice(R, C, self.as_slice())
    }
}

/// Central differences of `f` at 0: column i is (f(h eᵢ) − f(−h eᵢ)) / 2h.
pub fn numeric_jacobian(n_in: usize, f: impl Fn(&[f64]) -> Vec<f64>) -> DMatrix<f64> {
    let h = 1e-6;
    let cols: Vec<DVector<f64>> = (0..n_in)
        .map(|i| {
            let mut d = vec![0.0; n_in];
            d[i] = h;
            let fp = DVector::from_vec(f(&d));
            d[i] = -h;
            let fm = DVector::from_vec(f(&d));
            (fp - fm) / (2.0 * h)
        })
        .collect();
    DMatrix::from_columns(&cols)
}

/// Asserts two matrices agree to `tol` relative to their size (at least 1).
pub fn assert_close(a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64, what: &str) {
    assert_eq!(a.shape(), b.shape(), "{what}: shapes differ");
    let scale = b.amax().max(1.0);
    let err = (a - b).amax();
    assert!(err <= tol * scale, "{what}: error {err:e}\n{a}\nvs\n{b}");
}

/// The geodesic distance ‖a ⊖ b‖ used to compare group elements.
pub fn dist<G: Manifold<Scalar = f64>>(a: &G, b: &G) -> f64 {
    a.minus(b)
        .as_slice()
        .iter()
        .map(|v| v * v)
        .sum::<f64>()
        .sqrt()
}

/// A group the suites run on, with the per-coordinate ranges of its sampled tangent vectors.
/// Rotation coordinates stay below π in norm, so Log ∘ Exp is the identity on the samples.
pub trait Case: LieGroup<Scalar = f64> + Copy {
    /// Half-widths of the sampling box, one per tangent coordinate.
    const RANGES: &'static [f64];
    /// Indices of the rotation coordinates in the tangent vector.
    const ROTATION: &'static [usize];
    /// A sample point to act on.
    fn point(v: &[f64]) -> Self::Point;
    /// The coordinates of a point.
    fn point_coords(p: &Self::Point) -> Vec<f64>;
    /// The point dimension.
    const POINT_DIM: usize;
}

impl Case for So2 {
    const RANGES: &'static [f64] = &[3.1];
    const ROTATION: &'static [usize] = &[0];
    const POINT_DIM: usize = 2;
    fn point(v: &[f64]) -> Self::Point {
        nalgebra::Vector2::new(v[0], v[1])
    }
    fn point_coords(p: &Self::Point) -> Vec<f64> {
        p.as_slice().to_vec()
    }
}
impl Case for Se2 {
    const RANGES: &'static [f64] = &[10.0, 10.0, 3.1];
    const ROTATION: &'static [usize] = &[2];
    const POINT_DIM: usize = 2;
    fn point(v: &[f64]) -> Self::Point {
        nalgebra::Vector2::new(v[0], v[1])
    }
    fn point_coords(p: &Self::Point) -> Vec<f64> {
        p.as_slice().to_vec()
    }
}
impl Case for So3 {
    const RANGES: &'static [f64] = &[1.75, 1.75, 1.75];
    const ROTATION: &'static [usize] = &[0, 1, 2];
    const POINT_DIM: usize = 3;
    fn point(v: &[f64]) -> Self::Point {
        nalgebra::Vector3::new(v[0], v[1], v[2])
    }
    fn point_coords(p: &Self::Point) -> Vec<f64> {
        p.as_slice().to_vec()
    }
}
impl Case for Se3 {
    const RANGES: &'static [f64] = &[10.0, 10.0, 10.0, 1.75, 1.75, 1.75];
    const ROTATION: &'static [usize] = &[3, 4, 5];
    const POINT_DIM: usize = 3;
    fn point(v: &[f64]) -> Self::Point {
        nalgebra::Vector3::new(v[0], v[1], v[2])
    }
    fn point_coords(p: &Self::Point) -> Vec<f64> {
        p.as_slice().to_vec()
    }
}
impl Case for nalgebra::Vector3<f64> {
    const RANGES: &'static [f64] = &[10.0, 10.0, 10.0];
    const ROTATION: &'static [usize] = &[];
    const POINT_DIM: usize = 3;
    fn point(v: &[f64]) -> Self::Point {
        nalgebra::Vector3::new(v[0], v[1], v[2])
    }
    fn point_coords(p: &Self::Point) -> Vec<f64> {
        p.as_slice().to_vec()
    }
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
    proptest::collection::vec(-5.0..5.0_f64, G::POINT_DIM).prop_map(|v| G::point(&v))
}

/// The tangent vector with the rotation part of angle exactly `angle` about a fixed axis, and
/// translation coordinates (if any) set to `trans`.
pub fn with_rotation_angle<G: Case>(angle: f64, trans: f64) -> G::Tangent {
    let mut v: Vec<f64> = vec![trans; G::RANGES.len()];
    let axis = [0.48, -0.6, 0.64]; // unit norm
    let n = G::ROTATION.len();
    for (k, &i) in G::ROTATION.iter().enumerate() {
        v[i] = if n == 1 { angle } else { angle * axis[k] };
    }
    G::Tangent::from_slice(&v)
}

/// Vector1 is used by the SO(2) suites.
pub type Angle = Vector1<f64>;
