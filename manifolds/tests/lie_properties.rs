//! Group axioms and analytic-vs-numeric Jacobians for every Lie group, at random points
//! (proptest), at and near the identity, and near and at a rotation of π.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod common;

use common::*;
use nalgebra::{DMatrix, DVector, Vector3};
use proptest::prelude::*;
use sextant_manifolds::testing::{Suite, check_at_pi, check_axioms, check_numeric_jacobians};
use sextant_manifolds::{LieGroup, Manifold, Se2, Se3, So2, So3};

const TOL: f64 = 1e-9;

/// The axioms and the numeric Jacobian check of the kit, failing the test with its message.
fn axioms<G: Case>(x: G, y: G, z: G, tau: G::Tangent, p: G::Point) {
    if let Err(f) = check_axioms(&x, &y, &z, &tau, &p, TOL) {
        panic!("{f}");
    }
}

fn jacobians<G: Case>(x: G, y: G, tau: G::Tangent, p: G::Point, tol: f64) {
    if let Err(f) = check_numeric_jacobians(&x, &y, &tau, &p, tol) {
        panic!("{f}");
    }
}

/// The whole kit (axioms, numeric and dual Jacobians) at the identity, at the angles where
/// the closed forms switch to series, near π, and at π.
fn special_points<G: Case>() {
    let report = Suite::new(G::ROTATION)
        .run::<G>()
        .unwrap_or_else(|f| panic!("{f}"));
    assert!(report.checks > 18, "{report:?}");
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
                check_at_pi::<$G>(<$G as Case>::ROTATION, 1e-9).unwrap();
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

/// The kit does fail: outside the injectivity radius Log(Exp τ) ≠ τ, and a Jacobian compared
/// with a wrong one is reported with both matrices.
#[test]
fn the_kit_reports_failures() {
    let x = So2::from_angle(0.3);
    let p = nalgebra::Vector2::new(1.0, 2.0);
    let far = nalgebra::Vector1::new(4.0);
    let f = check_axioms(&x, &x, &x, &far, &p, TOL).unwrap_err();
    assert_eq!(f.check, "Log(Exp τ) = τ");
    assert!(f.error > 1.0 && f.to_string().contains("exceeds"));
    let wrong = sextant_manifolds::testing::compare(
        &DMatrix::identity(2, 2),
        &DMatrix::zeros(2, 2),
        1e-9,
        "identity vs zero",
    )
    .unwrap_err();
    assert_eq!(wrong.error, 1.0);
    assert!(wrong.detail.contains('1'));
}
