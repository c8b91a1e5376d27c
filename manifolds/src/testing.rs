//! A test kit for Lie groups, the built-in ones and your own (compiled with the `testing`
//! feature): the group axioms, and every Jacobian of [`LieGroup`] against central differences
//! and against dual-number differentiation, at sampled points, at and near the identity and
//! near a rotation of π, where the closed forms switch to series or become singular.
//!
//! ```
//! use sextant_manifolds::testing::Suite;
//! use sextant_manifolds::Se2;
//!
//! // SE(2)'s tangent is (ρx, ρy, θ): coordinate 2 is the rotation.
//! let report = Suite::new(&[2]).run::<Se2>().unwrap();
//! assert!(report.checks > 0);
//! ```
//!
//! A failed check is a [`Failure`] naming the property (`"Exp(Log x) = x"`, `"compose / x
//! (dual)"`, ...), its error and the tolerance it exceeded; [`assert_group`] panics with it.
//! The single checks ([`check_axioms`], [`check_numeric_jacobians`], [`check_dual_jacobians`],
//! [`check_at_pi`]) take the points, for property-based tests that sample their own.
//!
//! The dual-number derivatives use [`num_dual::Dual64`], one tangent direction at a time, over
//! the group's own generic code ([`Manifold::Alias`]); for it [`Real::FIRST_ORDER`] holds, so
//! they run through the first-order rules of Exp, Log and the rotations, as
//! `sextant_core::AutoDiff` does.

use nalgebra::{DMatrix, SMatrix, SVector};
use num_dual::Dual64;

use crate::lie::LieGroup;
use crate::manifold::{Manifold, TangentVector};
use crate::real::Real;

/// A check that did not hold.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{check}: error {error:e} exceeds the tolerance {tolerance:e}{detail}")]
pub struct Failure {
    /// The property, e.g. `"x ⊕ (y ⊖ x) = y"` or `"Log (numeric)"`.
    pub check: String,
    /// The error found (an absolute distance, or a relative matrix error for Jacobians).
    pub error: f64,
    /// The tolerance it exceeded.
    pub tolerance: f64,
    /// The matrices compared, or the point, as text (empty when there is nothing to show).
    pub detail: String,
}

/// A matrix the kit reads entry by entry (the fixed-size matrices of nalgebra).
pub trait AsMatrix {
    /// The entries as a dynamic matrix.
    fn as_matrix(&self) -> DMatrix<f64>;
}

impl<const R: usize, const C: usize> AsMatrix for SMatrix<f64, R, C> {
    fn as_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_column_slice(R, C, self.as_slice())
    }
}

/// A point the kit can read and build from its coordinates (`SVector<T, N>`).
pub trait PointCoordinates<T>: Sized {
    /// The number of coordinates.
    const DIM: usize;
    /// The coordinates, in order.
    fn coordinates(&self) -> Vec<T>;
    /// The point with these coordinates (as many as [`coordinates`](Self::coordinates) gives).
    fn from_coordinates(c: &[T]) -> Self;
}

impl<T: Real, const N: usize> PointCoordinates<T> for SVector<T, N> {
    const DIM: usize = N;
    fn coordinates(&self) -> Vec<T> {
        self.as_slice().to_vec()
    }
    fn from_coordinates(c: &[T]) -> Self {
        SVector::from_column_slice(c)
    }
}

/// A Lie group the kit can test: any [`LieGroup`] over `f64` whose action Jacobians are
/// nalgebra matrices, whose points are vectors, and whose generic code also runs over
/// [`Dual64`] (every group of this crate, by the blanket implementation).
pub trait Testable: LieGroup<Scalar = f64> + Copy {
    /// The same group over dual numbers.
    type Dual: LieGroup<Scalar = Dual64>;
    /// This element over dual numbers (zero derivative parts).
    fn to_dual(&self) -> Self::Dual;
    /// ∂(x · p)/∂x as a matrix.
    fn action_matrix(j: &Self::ActionJacobian) -> DMatrix<f64>;
    /// ∂(x · p)/∂p as a matrix.
    fn point_matrix(j: &Self::PointJacobian) -> DMatrix<f64>;
    /// The number of coordinates of a point.
    fn point_dim() -> usize;
    /// A point's coordinates.
    fn point_coordinates(p: &Self::Point) -> Vec<f64>;
    /// The point with coordinates `c`.
    fn point(c: &[f64]) -> Self::Point;
    /// A dual point's coordinates.
    fn dual_point_coordinates(p: &<Self::Dual as LieGroup>::Point) -> Vec<Dual64>;
    /// The dual point with coordinates `c`.
    fn dual_point(c: &[Dual64]) -> <Self::Dual as LieGroup>::Point;
}

impl<G> Testable for G
where
    G: LieGroup<Scalar = f64> + Copy,
    G::Alias<Dual64>: LieGroup,
    G::ActionJacobian: AsMatrix,
    G::PointJacobian: AsMatrix,
    G::Point: PointCoordinates<f64>,
    <G::Alias<Dual64> as LieGroup>::Point: PointCoordinates<Dual64>,
{
    type Dual = G::Alias<Dual64>;
    fn to_dual(&self) -> Self::Dual {
        self.cast::<Dual64>()
    }
    fn action_matrix(j: &Self::ActionJacobian) -> DMatrix<f64> {
        j.as_matrix()
    }
    fn point_matrix(j: &Self::PointJacobian) -> DMatrix<f64> {
        j.as_matrix()
    }
    fn point_dim() -> usize {
        <G::Point as PointCoordinates<f64>>::DIM
    }
    fn point_coordinates(p: &Self::Point) -> Vec<f64> {
        p.coordinates()
    }
    fn point(c: &[f64]) -> Self::Point {
        G::Point::from_coordinates(c)
    }
    fn dual_point_coordinates(p: &<Self::Dual as LieGroup>::Point) -> Vec<Dual64> {
        p.coordinates()
    }
    fn dual_point(c: &[Dual64]) -> <Self::Dual as LieGroup>::Point {
        <<Self::Dual as LieGroup>::Point>::from_coordinates(c)
    }
}

/// The tangent-space square matrix `j` (n × n) as a dynamic matrix.
pub fn jacobian_matrix<G: LieGroup<Scalar = f64>>(j: &G::Jacobian, n: usize) -> DMatrix<f64> {
    DMatrix::from_fn(n, n, |r, c| j[(r, c)])
}

/// Central differences of `f` at 0: column i is (f(h eᵢ) − f(−h eᵢ)) / 2h, h = 1e-6.
pub fn numeric_jacobian(n_in: usize, f: impl Fn(&[f64]) -> Vec<f64>) -> DMatrix<f64> {
    let h = 1e-6;
    let cols: Vec<nalgebra::DVector<f64>> = (0..n_in)
        .map(|i| {
            let mut d = vec![0.0; n_in];
            d[i] = h;
            let fp = nalgebra::DVector::from_vec(f(&d));
            d[i] = -h;
            let fm = nalgebra::DVector::from_vec(f(&d));
            (fp - fm) / (2.0 * h)
        })
        .collect();
    DMatrix::from_columns(&cols)
}

/// max |a − b| / max(1, max |b|): the error measure of every Jacobian comparison here.
pub fn relative_error(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    if a.shape() != b.shape() {
        return f64::INFINITY;
    }
    (a - b).amax() / b.amax().max(1.0)
}

/// `Ok` when `a` and `b` agree to `tolerance` ([`relative_error`]), else a [`Failure`] named
/// `check` showing both.
pub fn compare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    tolerance: f64,
    check: &str,
) -> Result<(), Failure> {
    let error = relative_error(a, b);
    if error <= tolerance {
        return Ok(());
    }
    Err(Failure {
        check: check.to_string(),
        error,
        tolerance,
        detail: format!("\n{a}\nvs\n{b}"),
    })
}

/// `Ok` when `error ≤ tolerance`, else a [`Failure`] named `check`.
fn within(error: f64, tolerance: f64, check: &str) -> Result<(), Failure> {
    if error <= tolerance {
        Ok(())
    } else {
        Err(Failure {
            check: check.to_string(),
            error,
            tolerance,
            detail: String::new(),
        })
    }
}

/// The Euclidean norm of a tangent vector.
fn norm<T: Real>(v: &[T]) -> f64 {
    v.iter()
        .map(|x| crate::real_part(*x).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The geodesic distance ‖a ⊖ b‖.
pub fn distance<M: Manifold<Scalar = f64>>(a: &M, b: &M) -> f64 {
    norm(a.minus(b).as_slice())
}

/// τ + d, coordinate-wise.
fn add<G: LieGroup<Scalar = f64>>(a: &G::Tangent, d: &[f64]) -> G::Tangent {
    let v: Vec<f64> = a.as_slice().iter().zip(d).map(|(x, y)| x + y).collect();
    G::Tangent::from_slice(&v)
}

/// The largest coordinate difference of two points.
fn point_gap<G: Testable>(a: &G::Point, b: &G::Point) -> f64 {
    let (a, b) = (G::point_coordinates(a), G::point_coordinates(b));
    a.iter()
        .zip(&b)
        .map(|(u, v)| (u - v).abs())
        .fold(0.0, f64::max)
}

/// The group axioms at x, y, z, τ and the point p, each to `tolerance` in the geodesic
/// distance: identity, inverse (both sides), associativity, Exp(Log x) = x, Log(Exp τ) = τ,
/// (x ⊕ τ) ⊖ x = τ, x ⊕ (y ⊖ x) = y, x ⊖ x = 0, Exp(Ad(x) τ) = x Exp(τ) x⁻¹ (Solà et al.
/// 2018, eq. 29), vee(hat τ) = τ, the action of a product and of the identity, J_r⁻¹ J_r = I
/// and J_l = Ad(Exp τ) J_r (Solà eq. 75). τ must lie inside the injectivity radius (rotation
/// angle below π).
pub fn check_axioms<G: Testable>(
    x: &G,
    y: &G,
    z: &G,
    tau: &G::Tangent,
    p: &G::Point,
    tolerance: f64,
) -> Result<(), Failure> {
    let e = G::identity();
    let n = x.dim();
    within(
        if G::DIM == Some(n) {
            0.0
        } else {
            f64::INFINITY
        },
        0.0,
        "DIM = dim()",
    )?;
    let t = tolerance;
    within(distance(&x.compose(&e), x), t, "x ∘ e = x")?;
    within(distance(&e.compose(x), x), t, "e ∘ x = x")?;
    within(distance(&x.compose(&x.inverse()), &e), t, "x ∘ x⁻¹ = e")?;
    within(distance(&x.inverse().compose(x), &e), t, "x⁻¹ ∘ x = e")?;
    let assoc = distance(&x.compose(y).compose(z), &x.compose(&y.compose(z)));
    within(assoc, t, "(x ∘ y) ∘ z = x ∘ (y ∘ z)")?;
    within(distance(&G::exp(&x.log()), x), t, "Exp(Log x) = x")?;
    let back = G::exp(tau).log();
    within(norm((back - tau.clone()).as_slice()), t, "Log(Exp τ) = τ")?;
    let moved = x.plus(tau).minus(x);
    within(norm((moved - tau.clone()).as_slice()), t, "(x ⊕ τ) ⊖ x = τ")?;
    within(distance(&x.plus(&y.minus(x)), y), t, "x ⊕ (y ⊖ x) = y")?;
    within(norm(x.minus(x).as_slice()), t, "x ⊖ x = 0")?;
    let ad = jacobian_matrix::<G>(&x.adjoint(), n)
        * nalgebra::DVector::from_column_slice(tau.as_slice());
    let lhs = G::exp(&G::Tangent::from_slice(ad.as_slice()));
    let rhs = x.compose(&G::exp(tau)).compose(&x.inverse());
    within(
        distance(&lhs, &rhs),
        10.0 * t,
        "Exp(Ad(x) τ) = x Exp(τ) x⁻¹",
    )?;
    let hv = G::vee(&G::hat(tau));
    within(norm((hv - tau.clone()).as_slice()), t, "vee(hat τ) = τ")?;
    let product = point_gap::<G>(&x.compose(y).act(p), &x.act(&y.act(p)));
    within(product, 10.0 * t, "(x ∘ y) · p = x · (y · p)")?;
    within(point_gap::<G>(&e.act(p), p), t, "e · p = p")?;
    let jr = jacobian_matrix::<G>(&G::right_jacobian(tau), n);
    let jri = jacobian_matrix::<G>(&G::right_jacobian_inverse(tau), n);
    compare(&(&jri * &jr), &DMatrix::identity(n, n), t, "J_r⁻¹ J_r = I")?;
    let jl = jacobian_matrix::<G>(&G::left_jacobian(tau), n);
    let ad_jr = jacobian_matrix::<G>(&G::exp(tau).adjoint(), n) * jr;
    compare(&jl, &ad_jr, t, "J_l = Ad(Exp τ) J_r")
}

/// The analytic Jacobians against central differences (h = 1e-6), each to `tolerance`
/// ([`relative_error`]): compose (both arguments), inverse, Exp (J_r and J_l, and
/// J_l⁻¹ J_l = I), Log, ⊕ (both), ⊖ (both, and [`Manifold::minus_jacobian`]), and the action
/// (element and point).
pub fn check_numeric_jacobians<G: Testable>(
    x: &G,
    y: &G,
    tau: &G::Tangent,
    p: &G::Point,
    tolerance: f64,
) -> Result<(), Failure> {
    let n = x.dim();
    let t = |d: &[f64]| G::Tangent::from_slice(d);
    let c = |v: G::Tangent| v.as_slice().to_vec();
    let jm = |j: &G::Jacobian| jacobian_matrix::<G>(j, n);
    let tol = tolerance;

    let (xy, ja, jb) = x.compose_with_jacobians(y);
    let na = numeric_jacobian(n, |d| c(x.plus(&t(d)).compose(y).minus(&xy)));
    compare(&jm(&ja), &na, tol, "compose / x (numeric)")?;
    let nb = numeric_jacobian(n, |d| c(x.compose(&y.plus(&t(d))).minus(&xy)));
    compare(&jm(&jb), &nb, tol, "compose / y (numeric)")?;

    let (xi, ji) = x.inverse_with_jacobian();
    let ni = numeric_jacobian(n, |d| c(x.plus(&t(d)).inverse().minus(&xi)));
    compare(&jm(&ji), &ni, tol, "inverse (numeric)")?;

    let (ex, je) = G::exp_with_jacobian(tau);
    let ne = numeric_jacobian(n, |d| c(G::exp(&add::<G>(tau, d)).minus(&ex)));
    compare(&jm(&je), &ne, tol, "Exp / J_r (numeric)")?;
    let nl = numeric_jacobian(n, |d| {
        c(G::exp(&add::<G>(tau, d)).compose(&ex.inverse()).log())
    });
    let jl = jm(&G::left_jacobian(tau));
    compare(&jl, &nl, tol, "J_l (numeric)")?;
    let jli = jm(&G::left_jacobian_inverse(tau)) * &jl;
    compare(&jli, &DMatrix::identity(n, n), tol, "J_l⁻¹ J_l = I")?;

    let (lx, jlog) = x.log_with_jacobian();
    let nlog = numeric_jacobian(n, |d| c(x.plus(&t(d)).log() - lx.clone()));
    compare(&jm(&jlog), &nlog, tol, "Log (numeric)")?;

    let (xp, jpx, jpt) = x.plus_with_jacobians(tau);
    within(
        distance(&xp, &x.plus(tau)),
        tol,
        "plus_with_jacobians = plus",
    )?;
    let npx = numeric_jacobian(n, |d| c(x.plus(&t(d)).plus(tau).minus(&xp)));
    compare(&jm(&jpx), &npx, tol, "plus / x (numeric)")?;
    let npt = numeric_jacobian(n, |d| c(x.plus(&add::<G>(tau, d)).minus(&xp)));
    compare(&jm(&jpt), &npt, tol, "plus / τ (numeric)")?;

    let (m, jmy, jmx) = y.minus_with_jacobians(x);
    let nmy = numeric_jacobian(n, |d| c(y.plus(&t(d)).minus(x) - m.clone()));
    compare(&jm(&jmy), &nmy, tol, "minus / y (numeric)")?;
    let mut mj = vec![0.0; n * n];
    y.minus_jacobian(x, &mut mj);
    let mj = DMatrix::from_column_slice(n, n, &mj);
    compare(&mj, &nmy, tol, "Manifold::minus_jacobian (numeric)")?;
    let nmx = numeric_jacobian(n, |d| c(y.minus(&x.plus(&t(d))) - m.clone()));
    compare(&jm(&jmx), &nmx, tol, "minus / x (numeric)")?;

    let (q, jax, jap) = x.act_with_jacobians(p);
    within(
        point_gap::<G>(&q, &x.act(p)),
        tol,
        "act_with_jacobians = act",
    )?;
    let q0 = G::point_coordinates(&q);
    let diff = |a: Vec<f64>| -> Vec<f64> { a.iter().zip(&q0).map(|(u, v)| u - v).collect() };
    let nax = numeric_jacobian(n, |d| diff(G::point_coordinates(&x.plus(&t(d)).act(p))));
    compare(&G::action_matrix(&jax), &nax, tol, "act / x (numeric)")?;
    let pc = G::point_coordinates(p);
    let nap = numeric_jacobian(pc.len(), |d| {
        let moved: Vec<f64> = pc.iter().zip(d).map(|(u, v)| u + v).collect();
        diff(G::point_coordinates(&x.act(&G::point(&moved))))
    });
    compare(&G::point_matrix(&jap), &nap, tol, "act / p (numeric)")
}

/// ∂f(δ)/∂δ at δ = 0 by dual numbers, one tangent direction at a time: column k is the
/// derivative part of f at δ = ε eₖ.
fn dual_jacobian(n: usize, f: impl Fn(&[Dual64]) -> Vec<Dual64>) -> DMatrix<f64> {
    let cols: Vec<nalgebra::DVector<f64>> = (0..n)
        .map(|k| {
            let d: Vec<Dual64> = (0..n)
                .map(|i| Dual64::new(0.0, if i == k { 1.0 } else { 0.0 }))
                .collect();
            nalgebra::DVector::from_vec(f(&d).iter().map(|v| v.eps).collect())
        })
        .collect();
    DMatrix::from_columns(&cols)
}

/// The analytic Jacobians against forward-mode dual numbers ([`Dual64`]) through the group's
/// generic code, each to `tolerance`: compose (both), inverse, J_r, J_l, Log, ⊕ (both), ⊖
/// (both) and the action (element and point). Dual derivatives are exact to rounding, so
/// `tolerance` can be ~1e-11 where the numeric check needs ~1e-6.
pub fn check_dual_jacobians<G: Testable>(
    x: &G,
    y: &G,
    tau: &G::Tangent,
    p: &G::Point,
    tolerance: f64,
) -> Result<(), Failure> {
    type D<G> = <G as Testable>::Dual;
    type Dt<G> = <<G as Testable>::Dual as Manifold>::Tangent;
    let n = x.dim();
    let tol = tolerance;
    let jm = |j: &G::Jacobian| jacobian_matrix::<G>(j, n);
    let (xd, yd) = (x.to_dual(), y.to_dual());
    let lift =
        |v: &G::Tangent| -> Vec<Dual64> { v.as_slice().iter().map(|a| Dual64::from(*a)).collect() };
    let td = lift(tau);
    let t = |d: &[Dual64]| Dt::<G>::from_slice(d);
    let shifted = |d: &[Dual64]| -> Dt<G> {
        let v: Vec<Dual64> = td.iter().zip(d).map(|(a, b)| *a + *b).collect();
        Dt::<G>::from_slice(&v)
    };
    let c = |v: Dt<G>| v.as_slice().to_vec();

    let (xy, ja, jb) = x.compose_with_jacobians(y);
    let xyd = xy.to_dual();
    let da = dual_jacobian(n, |d| c(xd.plus(&t(d)).compose(&yd).minus(&xyd)));
    compare(&jm(&ja), &da, tol, "compose / x (dual)")?;
    let db = dual_jacobian(n, |d| c(xd.compose(&yd.plus(&t(d))).minus(&xyd)));
    compare(&jm(&jb), &db, tol, "compose / y (dual)")?;

    let (xi, ji) = x.inverse_with_jacobian();
    let xid = xi.to_dual();
    let di = dual_jacobian(n, |d| c(xd.plus(&t(d)).inverse().minus(&xid)));
    compare(&jm(&ji), &di, tol, "inverse (dual)")?;

    let e: D<G> = D::<G>::exp(&t(&td));
    let dr = dual_jacobian(n, |d| c(D::<G>::exp(&shifted(d)).minus(&e)));
    compare(&jm(&G::right_jacobian(tau)), &dr, tol, "J_r (dual)")?;
    let dl = dual_jacobian(n, |d| {
        c(D::<G>::exp(&shifted(d)).compose(&e.inverse()).log())
    });
    compare(&jm(&G::left_jacobian(tau)), &dl, tol, "J_l (dual)")?;

    let lx = xd.log();
    let (_, jlog) = x.log_with_jacobian();
    let dlog = dual_jacobian(n, |d| c(xd.plus(&t(d)).log() - lx.clone()));
    compare(&jm(&jlog), &dlog, tol, "Log (dual)")?;

    let (_, jpx, jpt) = x.plus_with_jacobians(tau);
    let xp = xd.plus(&t(&td));
    let dpx = dual_jacobian(n, |d| c(xd.plus(&t(d)).plus(&t(&td)).minus(&xp)));
    compare(&jm(&jpx), &dpx, tol, "plus / x (dual)")?;
    let dpt = dual_jacobian(n, |d| c(xd.plus(&shifted(d)).minus(&xp)));
    compare(&jm(&jpt), &dpt, tol, "plus / τ (dual)")?;

    let (_, jmy, jmx) = y.minus_with_jacobians(x);
    let m = yd.minus(&xd);
    let dmy = dual_jacobian(n, |d| c(yd.plus(&t(d)).minus(&xd) - m.clone()));
    compare(&jm(&jmy), &dmy, tol, "minus / y (dual)")?;
    let dmx = dual_jacobian(n, |d| c(yd.minus(&xd.plus(&t(d))) - m.clone()));
    compare(&jm(&jmx), &dmx, tol, "minus / x (dual)")?;

    let pd: Vec<Dual64> = G::point_coordinates(p)
        .into_iter()
        .map(Dual64::from)
        .collect();
    let (_, jax, jap) = x.act_with_jacobians(p);
    let point = G::dual_point(&pd);
    let dax = dual_jacobian(n, |d| {
        G::dual_point_coordinates(&xd.plus(&t(d)).act(&point))
    });
    compare(&G::action_matrix(&jax), &dax, tol, "act / x (dual)")?;
    let dap = dual_jacobian(pd.len(), |d| {
        let moved: Vec<Dual64> = pd.iter().zip(d).map(|(a, b)| *a + *b).collect();
        G::dual_point_coordinates(&xd.act(&G::dual_point(&moved)))
    });
    compare(&G::point_matrix(&jap), &dap, tol, "act / p (dual)")
}

/// The tangent vector of dimension `dim` whose rotation coordinates (`rotation`, indices into
/// the tangent) make a rotation of exactly `angle` about a fixed axis, the other coordinates
/// set to `translation`.
pub fn with_rotation_angle(
    dim: usize,
    rotation: &[usize],
    angle: f64,
    translation: f64,
) -> Vec<f64> {
    let mut v = vec![translation; dim];
    // a fixed axis of unit norm in up to 3 dimensions, uniform beyond
    let axis: Vec<f64> = match rotation.len() {
        1 => vec![1.0],
        3 => vec![0.48, -0.6, 0.64],
        k => vec![1.0 / (k as f64).sqrt(); k],
    };
    for (k, &i) in rotation.iter().enumerate() {
        v[i] = angle * axis[k];
    }
    v
}

/// At a rotation of exactly π: Log stays finite, Exp(Log x) = x, the angle of Log x is π
/// (the axis's sign is ambiguous there) and J_r⁻¹ J_r = I at Log x.
pub fn check_at_pi<G: Testable>(rotation: &[usize], tolerance: f64) -> Result<(), Failure> {
    let n = G::identity().dim();
    let pi = std::f64::consts::PI;
    let tau = G::Tangent::from_slice(&with_rotation_angle(n, rotation, pi, 0.7));
    let x = G::exp(&tau);
    let back = x.log();
    let finite = back.as_slice().iter().all(|v| v.is_finite());
    within(
        if finite { 0.0 } else { f64::INFINITY },
        0.0,
        "Log finite at π",
    )?;
    within(
        distance(&G::exp(&back), &x),
        tolerance,
        "Exp(Log x) = x at π",
    )?;
    let angle = norm(
        &rotation
            .iter()
            .map(|&i| back.as_slice()[i])
            .collect::<Vec<_>>(),
    );
    within((angle - pi).abs(), tolerance, "|Log x| = π at π")?;
    let ji = jacobian_matrix::<G>(&G::right_jacobian_inverse(&back), n);
    let jr = jacobian_matrix::<G>(&G::right_jacobian(&back), n);
    compare(
        &(ji * jr),
        &DMatrix::identity(n, n),
        tolerance,
        "J_r⁻¹ J_r = I at π",
    )
}

/// What a [`Suite`] ran.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Report {
    /// How many point sets every check ran on.
    pub checks: usize,
}

/// The whole kit on one group: the axioms and both Jacobian checks at sampled points, at and
/// near the identity, at rotation angles where series switch to closed forms, near π, and the
/// check at π.
#[derive(Clone, Debug, PartialEq)]
pub struct Suite {
    /// Indices of the rotation coordinates in the tangent vector (empty for Rⁿ).
    pub rotation: Vec<usize>,
    /// Half-width of the sampling box of the other tangent coordinates (default 10).
    pub translation_range: f64,
    /// Sampled point sets (default 32).
    pub samples: usize,
    /// Tolerance of the axioms (default 1e-9).
    pub axioms_tolerance: f64,
    /// Tolerance of the numeric comparison (default 1e-6).
    pub numeric_tolerance: f64,
    /// Tolerance of the dual comparison (default 1e-9).
    pub dual_tolerance: f64,
    /// The seed of the samples.
    pub seed: u64,
}

impl Suite {
    /// The suite for a group whose rotation coordinates are `rotation`, with the defaults.
    pub fn new(rotation: &[usize]) -> Self {
        Self {
            rotation: rotation.to_vec(),
            translation_range: 10.0,
            samples: 32,
            axioms_tolerance: 1e-9,
            numeric_tolerance: 1e-6,
            dual_tolerance: 1e-9,
            seed: 1,
        }
    }

    /// A tangent vector sampled in the box: rotation coordinates with a norm below π − 0.05,
    /// the others within ±`translation_range`, from the sample index `k` (a fixed,
    /// irregular sequence, so a failure is reproducible).
    pub fn tangent<G: Testable>(&self, k: u64, scale: f64) -> G::Tangent {
        let n = G::identity().dim();
        let r = (self.rotation.len().max(1) as f64).sqrt();
        let rot = (std::f64::consts::PI - 0.05) / r;
        let v: Vec<f64> = (0..n)
            .map(|i| {
                let u = ((self.seed.wrapping_add(k) as f64 * 12.9898 + i as f64 * 78.233).sin()
                    * 43758.5453)
                    .fract();
                let half = if self.rotation.contains(&i) {
                    rot
                } else {
                    self.translation_range
                };
                u * half * scale
            })
            .collect();
        G::Tangent::from_slice(&v)
    }

    /// Every check, stopping at the first failure.
    pub fn run<G: Testable>(&self) -> Result<Report, Failure> {
        let mut report = Report::default();
        let n = G::identity().dim();
        let base = [0.3, -1.2, 2.0, 0.7, -0.4, 1.1, -2.3, 0.9];
        let p = G::point(&base[..G::point_dim().min(base.len())]);
        let mut one = |x: G, y: G, z: G, tau: G::Tangent| -> Result<(), Failure> {
            check_axioms(&x, &y, &z, &tau, &p, self.axioms_tolerance)?;
            check_numeric_jacobians(&x, &y, &tau, &p, self.numeric_tolerance)?;
            check_dual_jacobians(&x, &y, &tau, &p, self.dual_tolerance)?;
            report.checks += 1;
            Ok(())
        };
        for k in 0..self.samples as u64 {
            let x = G::exp(&self.tangent::<G>(3 * k, 1.0));
            let y = G::exp(&self.tangent::<G>(3 * k + 1, 1.0));
            let z = G::exp(&self.tangent::<G>(3 * k + 2, 1.0));
            one(x, y, z, self.tangent::<G>(3 * k + 7, 0.9))?;
        }
        let e = G::identity();
        one(e, e, e, G::Tangent::zeros(n))?;
        let angles = [
            0.0,
            1e-12,
            1e-8,
            1e-4,
            0.0999,
            0.1,
            0.1001,
            1.0,
            std::f64::consts::PI - 1e-2,
        ];
        for a in angles {
            for trans in [0.0, 1.5] {
                let tau = G::Tangent::from_slice(&with_rotation_angle(n, &self.rotation, a, trans));
                let back = G::Tangent::from_slice(&with_rotation_angle(
                    n,
                    &self.rotation,
                    -0.5 * a,
                    -trans,
                ));
                let (x, y) = (G::exp(&tau), G::exp(&back));
                one(x, y, x, tau)?;
            }
        }
        if !self.rotation.is_empty() {
            check_at_pi::<G>(&self.rotation, self.axioms_tolerance)?;
        }
        Ok(report)
    }
}

/// Runs [`Suite::new(rotation)`](Suite::new) on `G` and panics with the failure, if any.
///
/// # Panics
/// When a check fails: that is its purpose, in a test.
pub fn assert_group<G: Testable>(rotation: &[usize]) {
    if let Err(failure) = Suite::new(rotation).run::<G>() {
        panic!("{}: {failure}", core::any::type_name::<G>());
    }
}
