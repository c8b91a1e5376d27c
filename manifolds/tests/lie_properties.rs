//! Group axioms and analytic-vs-numeric Jacobians for every Lie group, at random points
//! (proptest), at and near the identity, and near and at a rotation of π.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod common;

use common::*;
use nalgebra::{DMatrix, DVector, Vector3};
use proptest::prelude::*;
use sextant_manifolds::{LieGroup, Manifold, Se2, Se3, So2, So3, TangentVector};

const TOL: f64 = 1e-9;

fn coords<G: Case>(v: &G::Tangent) -> Vec<f64> {
    v.as_slice().to_vec()
}

fn add<G: Case>(a: &G::Tangent, d: &[f64]) -> G::Tangent {
    let v: Vec<f64> = a.as_slice().iter().zip(d).map(|(x, y)| x + y).collect();
    G::Tangent::from_slice(&v)
}

fn tnorm<G: Case>(v: &G::Tangent) -> f64 {
    v.as_slice().iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn mat_vec<G: Case>(m: &G::Jacobian, v: &G::Tangent) -> G::Tangent
where
    G::Jacobian: ToD,
{
    let r = m.to_d() * DVector::from_column_slice(v.as_slice());
    G::Tangent::from_slice(r.as_slice())
}

fn axioms<G: Case>(x: G, y: G, z: G, tau: G::Tangent, p: G::Point)
where
    G::Jacobian: ToD,
{
    let e = G::identity();
    let n = x.dim();
    assert_eq!(G::DIM, Some(n));
    assert!(dist(&x.compose(&e), &x) < TOL, "right identity");
    assert!(dist(&e.compose(&x), &x) < TOL, "left identity");
    assert!(dist(&x.compose(&x.inverse()), &e) < TOL, "inverse");
    assert!(dist(&x.inverse().compose(&x), &e) < TOL, "inverse (left)");
    assert!(
        dist(&x.compose(&y).compose(&z), &x.compose(&y.compose(&z))) < TOL,
        "associativity"
    );
    assert!(dist(&G::exp(&x.log()), &x) < TOL, "Exp(Log x) = x");
    let back = G::exp(&tau).log();
    assert!(tnorm::<G>(&(back - tau.clone())) < TOL, "Log(Exp τ) = τ");
    let moved = x.plus(&tau).minus(&x);
    assert!(tnorm::<G>(&(moved - tau.clone())) < TOL, "(x ⊕ τ) ⊖ x = τ");
    assert!(dist(&x.plus(&y.minus(&x)), &y) < TOL, "x ⊕ (y ⊖ x) = y");
    assert!(tnorm::<G>(&x.minus(&x)) < TOL, "x ⊖ x = 0");
    // Exp(Ad_x τ) = x Exp(τ) x⁻¹
    let lhs = G::exp(&mat_vec::<G>(&x.adjoint(), &tau));
    let rhs = x.compose(&G::exp(&tau)).compose(&x.inverse());
    assert!(dist(&lhs, &rhs) < 1e-8, "adjoint");
    let hv = G::vee(&G::hat(&tau));
    assert!(tnorm::<G>(&(hv - tau.clone())) < TOL, "vee(hat τ) = τ");
    // the action is a group action
    let a = G::point_coords(&x.compose(&y).act(&p));
    let b = G::point_coords(&x.act(&y.act(&p)));
    let err: f64 = a
        .iter()
        .zip(&b)
        .map(|(u, v)| (u - v).abs())
        .fold(0.0, f64::max);
    assert!(err < 1e-8, "action of a product");
    let fixed = G::point_coords(&e.act(&p));
    assert!(
        fixed
            .iter()
            .zip(G::point_coords(&p))
            .all(|(u, v)| (u - v).abs() < TOL),
        "identity acts trivially"
    );
    // J_r⁻¹ J_r = I and J_l(τ) = Ad(Exp τ) J_r(τ) (Solà eq. 75)
    let prod = G::right_jacobian_inverse(&tau).to_d() * G::right_jacobian(&tau).to_d();
    assert_close(&prod, &DMatrix::identity(n, n), 1e-9, "J_r⁻¹ J_r");
    let jl = G::left_jacobian(&tau).to_d();
    let ad_jr = G::exp(&tau).adjoint().to_d() * G::right_jacobian(&tau).to_d();
    assert_close(&jl, &ad_jr, 1e-9, "J_l = Ad J_r");
}

fn jacobians<G: Case>(x: G, y: G, tau: G::Tangent, p: G::Point, tol: f64)
where
    G::Jacobian: ToD,
    G::ActionJacobian: ToD,
    G::PointJacobian: ToD,
{
    let n = x.dim();
    let t = |d: &[f64]| G::Tangent::from_slice(d);

    let (xy, ja, jb) = x.compose_with_jacobians(&y);
    let na = numeric_jacobian(n, |d| coords::<G>(&x.plus(&t(d)).compose(&y).minus(&xy)));
    let nb = numeric_jacobian(n, |d| coords::<G>(&x.compose(&y.plus(&t(d))).minus(&xy)));
    assert_close(&ja.to_d(), &na, tol, "compose / x");
    assert_close(&jb.to_d(), &nb, tol, "compose / y");

    let (xi, ji) = x.inverse_with_jacobian();
    let ni = numeric_jacobian(n, |d| coords::<G>(&x.plus(&t(d)).inverse().minus(&xi)));
    assert_close(&ji.to_d(), &ni, tol, "inverse");

    let (ex, je) = G::exp_with_jacobian(&tau);
    let ne = numeric_jacobian(n, |d| coords::<G>(&G::exp(&add::<G>(&tau, d)).minus(&ex)));
    assert_close(&je.to_d(), &ne, tol, "Exp / J_r");
    let nl = numeric_jacobian(n, |d| {
        coords::<G>(&G::exp(&add::<G>(&tau, d)).compose(&ex.inverse()).log())
    });
    assert_close(&G::left_jacobian(&tau).to_d(), &nl, tol, "J_l");
    let jli = G::left_jacobian_inverse(&tau).to_d() * G::left_jacobian(&tau).to_d();
    assert_close(&jli, &DMatrix::identity(n, n), 1e-9, "J_l⁻¹ J_l");

    let (lx, jlog) = x.log_with_jacobian();
    let nlog = numeric_jacobian(n, |d| {
        let v = x.plus(&t(d)).log();
        coords::<G>(&(v - lx.clone()))
    });
    assert_close(&jlog.to_d(), &nlog, tol, "Log");

    let (xp, jpx, jpt) = x.plus_with_jacobians(&tau);
    assert!(dist(&xp, &x.plus(&tau)) < TOL);
    let npx = numeric_jacobian(n, |d| coords::<G>(&x.plus(&t(d)).plus(&tau).minus(&xp)));
    let npt = numeric_jacobian(n, |d| coords::<G>(&x.plus(&add::<G>(&tau, d)).minus(&xp)));
    assert_close(&jpx.to_d(), &npx, tol, "plus / x");
    assert_close(&jpt.to_d(), &npt, tol, "plus / τ");

    let (m, jmy, jmx) = y.minus_with_jacobians(&x);
    let nmy = numeric_jacobian(n, |d| coords::<G>(&(y.plus(&t(d)).minus(&x) - m.clone())));
    let nmx = numeric_jacobian(n, |d| coords::<G>(&(y.minus(&x.plus(&t(d))) - m.clone())));
    assert_close(&jmy.to_d(), &nmy, tol, "minus / y");
    let mut mj = vec![0.0; n * n];
    y.minus_jacobian(&x, &mut mj);
    assert_close(
        &DMatrix::from_column_slice(n, n, &mj),
        &nmy,
        tol,
        "Manifold::minus_jacobian",
    );
    assert_close(&jmx.to_d(), &nmx, tol, "minus / x");

    let (q, jax, jap) = x.act_with_jacobians(&p);
    let q0 = G::point_coords(&q);
    let diff = |a: Vec<f64>| -> Vec<f64> { a.iter().zip(&q0).map(|(u, v)| u - v).collect() };
    let nax = numeric_jacobian(n, |d| diff(G::point_coords(&x.plus(&t(d)).act(&p))));
    let pc = G::point_coords(&p);
    let nap = numeric_jacobian(G::POINT_DIM, |d| {
        let moved: Vec<f64> = pc.iter().zip(d).map(|(u, v)| u + v).collect();
        diff(G::point_coords(&x.act(&G::point(&moved))))
    });
    assert_close(&jax.to_d(), &nax, tol, "act / x");
    assert_close(&jap.to_d(), &nap, tol, "act / p");
    let plain = G::point_coords(&x.act(&p));
    assert!(
        plain.iter().zip(&q0).all(|(u, v)| (u - v).abs() < 1e-12),
        "act agrees"
    );
}

/// The same checks at points where the closed forms switch to series or become singular.
fn special_points<G: Case>()
where
    G::Jacobian: ToD,
    G::ActionJacobian: ToD,
    G::PointJacobian: ToD,
{
    let p = G::point(&[0.3, -1.2, 2.0]);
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
    for &a in &angles {
        for trans in [0.0, 1.5] {
            let tau = with_rotation_angle::<G>(a, trans);
            let x = G::exp(&tau);
            let y = G::exp(&with_rotation_angle::<G>(-0.5 * a, -trans));
            jacobians(x, y, tau.clone(), p, 1e-6);
            axioms(x, y, x, tau, p);
        }
    }
}

/// At exactly π: Exp and Log stay finite and invert each other (up to the sign of the axis,
/// which is ambiguous there), and J_r⁻¹ is finite.
fn at_pi<G: Case>()
where
    G::Jacobian: ToD,
{
    let tau = with_rotation_angle::<G>(std::f64::consts::PI, 0.7);
    let x = G::exp(&tau);
    let back = x.log();
    assert!(back.as_slice().iter().all(|v| v.is_finite()));
    assert!(dist(&G::exp(&back), &x) < 1e-9);
    let rot: f64 = G::ROTATION
        .iter()
        .map(|&i| back.as_slice()[i].powi(2))
        .sum::<f64>()
        .sqrt();
    assert!((rot - std::f64::consts::PI).abs() < 1e-9, "angle {rot}");
    let ji = G::right_jacobian_inverse(&back).to_d();
    assert!(ji.iter().all(|v| v.is_finite()));
    let prod = ji * G::right_jacobian(&back).to_d();
    assert_close(
        &prod,
        &DMatrix::identity(x.dim(), x.dim()),
        1e-9,
        "J_r⁻¹ J_r at π",
    );
}

macro_rules! suite {
    ($name:ident, $G:ty) => {
        mod $name {
            use super::*;
            proptest! {
                #![proptest_config(ProptestConfig { cases: 128, failure_persistence: None, ..ProptestConfig::default() })]
                #[test]
                fn axioms_hold(x in element::<$G>(), y in element::<$G>(), z in element::<$G>(),
                               tau in tangent::<$G>(1.0), p in point::<$G>()) {
                    axioms(x, y, z, tau, p);
                }
                #[test]
                fn jacobians_match_numeric(x in element::<$G>(), y in element::<$G>(),
                                           tau in tangent::<$G>(0.9), p in point::<$G>()) {
                    jacobians(x, y, tau, p, 1e-6);
                }
            }
            #[test]
            fn special_angles() {
                special_points::<$G>();
            }
            #[test]
            fn exactly_pi() {
                at_pi::<$G>();
            }
        }
    };
}

suite!(so2, So2);
suite!(se2, Se2);
suite!(so3, So3);
suite!(se3, Se3);

mod r3 {
    use super::*;
    proptest! {
        #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::default() })]
        #[test]
        fn axioms_and_jacobians(x in element::<Vector3<f64>>(), y in element::<Vector3<f64>>(),
                                tau in tangent::<Vector3<f64>>(1.0), p in point::<Vector3<f64>>()) {
            axioms(x, y, x, tau, p);
            jacobians(x, y, tau, p, 1e-6);
        }
    }
}

#[test]
fn dynamic_vectors_are_a_manifold() {
    let x = DVector::from_vec(vec![1.0, 2.0, 3.0, 4.0]);
    let d = DVector::from_vec(vec![0.5, -1.0, 0.0, 2.0]);
    assert_eq!(<DVector<f64> as Manifold>::DIM, None);
    assert_eq!(x.dim(), 4);
    assert_eq!(x.plus(&d).minus(&x), d);
    let mut j = vec![0.0; 16];
    x.minus_jacobian(&d, &mut j);
    assert_eq!(
        DMatrix::from_column_slice(4, 4, &j),
        DMatrix::identity(4, 4)
    );
    let c: DVector<f32> = Manifold::cast(&x);
    assert_eq!(c[3], 4.0_f32);
}

#[test]
fn quaternion_double_cover_gives_the_shortest_rotation() {
    let q = So3::try_from_xyzw(0.1, -0.2, 0.3, 0.9).unwrap();
    let minus_q = So3::try_from_xyzw(-0.1, 0.2, -0.3, -0.9).unwrap();
    let (a, b) = (q.log(), minus_q.log());
    assert!((a - b).norm() < 1e-15);
    assert!(a.norm() < std::f64::consts::PI);
    // a rotation of 350° about z comes back as −10°
    let r = So3::try_from_xyzw(
        0.0,
        0.0,
        (175f64).to_radians().sin(),
        (175f64).to_radians().cos(),
    )
    .unwrap();
    assert!((r.log().z + 10f64.to_radians()).abs() < 1e-12);
    // w = 0 exactly: a half turn
    let half = So3::try_from_xyzw(1.0, 0.0, 0.0, 0.0).unwrap();
    assert!((half.log() - Vector3::new(std::f64::consts::PI, 0.0, 0.0)).norm() < 1e-15);
}

#[test]
fn renormalisation_removes_the_drift_of_plus() {
    let mut x = Se3::<f64>::identity();
    let step = nalgebra::Vector6::new(0.1, 0.2, -0.3, 0.31, -0.7, 0.9);
    for _ in 0..10_000 {
        x = x.plus(&step);
    }
    let drift = (x.rotation().quaternion().as_ref().norm() - 1.0).abs();
    assert!(drift < 1e-11, "{drift}");
    let fixed = x.renormalised();
    assert!((fixed.rotation().quaternion().as_ref().norm() - 1.0).abs() < 1e-15);
    assert!(fixed.minus(&x).norm() < 1e-11);
    let r = So2::from_angle(0.3_f64)
        .compose(&So2::from_angle(1e-3))
        .renormalised();
    assert!((r.cos().hypot(r.sin()) - 1.0).abs() < 1e-15);
}

#[test]
fn invalid_inputs_are_rejected() {
    assert!(So3::<f64>::try_from_xyzw(0.0, 0.0, 0.0, 0.0).is_none());
    assert!(So3::try_from_xyzw(f64::NAN, 0.0, 0.0, 1.0).is_none());
    assert!(So2::try_from_cos_sin(0.0, 0.0).is_none());
    assert!(
        Se3::try_from_translation_quaternion([f64::INFINITY, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
            .is_none()
    );
    let unnormalised = So3::try_from_xyzw(0.0, 0.0, 0.0, 2.0).unwrap();
    assert_eq!(unnormalised, So3::identity());
}
