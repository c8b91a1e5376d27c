//! Every factor's Jacobian against central differences, at generic points, at the identity and
//! near a half turn; and the charts' coordinates against their definitions.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use nalgebra::{DVector, Vector2, Vector3, Vector6};
use sextant_core::testing::{assert_jacobians, check_analytic};
use sextant_core::{
    AutoDiff, Factor, Key, Values,
    symbols::{L, X},
};
use sextant_factors::{
    Bearing, Between, Chart, G2oChart, KnownBearing, KnownRange, LogChart, Prior, Range,
    RelativePosition,
};
use sextant_manifolds::{LieGroup, Manifold, Se2, Se3, So2, So3};

fn check(factor: &dyn Factor, values: &Values) {
    assert_jacobians(factor, values, 1e-7);
}

fn pair<G: Manifold<Scalar = f64>>(a: G, b: G) -> Values {
    let mut v = Values::new();
    v.insert(X(0), a);
    v.insert(X(1), b);
    v
}

fn between_cases<G: LieGroup<Scalar = f64> + Copy, C: Chart<G>>(samples: &[G]) {
    for a in samples {
        for b in samples {
            for z in samples {
                let f = Between::<G, C>::with_chart(X(0), X(1), *z, C::default());
                check(&f, &pair(*a, *b));
            }
        }
    }
}

#[test]
fn between_jacobians() {
    let pi = std::f64::consts::PI;
    let se2 = [
        Se2::identity(),
        Se2::new(1.0, -2.0, 0.7),
        Se2::new(-0.3, 0.5, pi - 1e-3),
        Se2::new(0.0, 0.0, 1e-9),
    ];
    between_cases::<Se2, LogChart>(&se2);
    between_cases::<Se2, G2oChart>(&se2);
    let se3 = [
        Se3::identity(),
        Se3::exp(&Vector6::new(1.0, 2.0, -0.5, 0.3, -0.2, 1.1)),
        Se3::exp(&Vector6::new(-0.4, 0.1, 0.9, 0.0, 2.0, -1.0)),
        Se3::exp(&Vector6::new(0.5, 0.0, 0.0, pi - 1e-3, 0.0, 0.0)),
    ];
    between_cases::<Se3, LogChart>(&se3);
    between_cases::<Se3, G2oChart>(&se3);
    between_cases::<So2, LogChart>(&[So2::identity(), So2::from_angle(2.0), So2::from_angle(-3.1)]);
    between_cases::<So3, LogChart>(&[So3::identity(), So3::exp(&Vector3::new(0.3, 1.0, -2.0))]);
    between_cases::<Vector3<f64>, LogChart>(&[Vector3::new(1.0, 2.0, 3.0), Vector3::zeros()]);
}

#[test]
fn g2o_chart_is_g2os_error() {
    // SE(2): (x, y, wrapped θ) of Δ
    let d = Se2::new(1.0, 2.0, 3.0).compose(&Se2::new(0.0, 0.0, 0.5));
    let c = <G2oChart as Chart<Se2>>::coordinates(&d);
    assert!((c.z - (3.5 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
    // SE(3): the quaternion's vector part with qw ≥ 0, whatever sign is stored
    let q = Se3::try_from_translation_quaternion([1.0, 2.0, 3.0], [-0.1, 0.2, -0.3, -0.9]).unwrap();
    let c = <G2oChart as Chart<Se3>>::coordinates(&q);
    let n = (0.01f64 + 0.04 + 0.09 + 0.81).sqrt();
    let expect = Vector6::new(1.0, 2.0, 3.0, 0.1 / n, -0.2 / n, 0.3 / n);
    assert!((c - expect).norm() < 1e-15);
    // near the identity the g2o coordinates are (t, φ/2) and the Lie ones (≈t, φ)
    let small = Se3::exp(&Vector6::new(0.0, 0.0, 0.0, 1e-4, 0.0, 0.0));
    let g = <G2oChart as Chart<Se3>>::coordinates(&small);
    let l = <LogChart as Chart<Se3>>::coordinates(&small);
    assert!((g[3] - 0.5 * l[3]).abs() < 1e-12);
}

#[test]
fn prior_jacobians() {
    let mut v = Values::new();
    v.insert(
        X(0),
        Se3::exp(&Vector6::new(1.0, 2.0, -0.5, 0.3, -0.2, 1.1)),
    );
    v.insert(X(1), Se2::new(1.0, 2.0, -2.5));
    v.insert(X(2), DVector::from_vec(vec![1.0, 2.0, 3.0, 4.0]));
    v.insert(X(3), So3::exp(&Vector3::new(2.9, 0.4, 0.1)));
    check(
        &Prior::new(X(0), Se3::exp(&Vector6::new(0.0, 1.0, 0.0, 0.0, 0.4, 1.0))),
        &v,
    );
    check(&Prior::new(X(1), Se2::new(0.0, 0.0, 2.9)), &v);
    check(
        &Prior::new(X(2), DVector::from_vec(vec![0.0, 1.0, 0.0, 2.0])),
        &v,
    );
    check(&Prior::new(X(3), So3::identity()), &v);
    // a prior of the wrong dimension is an error, not a panic
    let wrong = Prior::new(X(2), DVector::from_vec(vec![0.0; 3]));
    let mut r = [0.0; 3];
    assert!(
        wrong
            .evaluate(&[v.get_dyn(X(2)).unwrap()], &mut r, None)
            .is_err()
    );
}

#[test]
fn landmark_jacobians() {
    let mut v = Values::new();
    v.insert(X(0), Se2::new(1.0, -2.0, 0.7));
    v.insert(L(0), Vector2::new(4.0, 1.0));
    v.insert(
        X(1),
        Se3::exp(&Vector6::new(1.0, 2.0, -0.5, 0.3, -0.2, 1.1)),
    );
    v.insert(L(1), Vector3::new(-3.0, 2.0, 5.0));
    let k2 = [X(0), L(0)];
    let k3 = [X(1), L(1)];
    check(
        &AutoDiff::new(k2, RelativePosition::<Se2>::new(Vector2::new(2.0, 1.0))),
        &v,
    );
    check(
        &AutoDiff::new(
            k3,
            RelativePosition::<Se3>::new(Vector3::new(2.0, 1.0, 0.0)),
        ),
        &v,
    );
    check(&AutoDiff::new(k2, Range::<Se2>::new(3.0)), &v);
    check(&AutoDiff::new(k3, Range::<Se3>::new(3.0)), &v);
    check(&AutoDiff::new(k2, Bearing::<Se2>::new(3.0)), &v);
    check(
        &AutoDiff::new(
            k3,
            Bearing::<Se3>::new(Vector3::new(1.0, 1.0, 0.0)).unwrap(),
        ),
        &v,
    );
    assert!(Bearing::<Se3>::new(Vector3::zeros()).is_none());
    // the 2D bearing wraps: measured 3.1 rad, predicted −3.1 rad is an error of 0.083
    let mut w = Values::new();
    w.insert(X(0), Se2::identity());
    w.insert(L(0), Vector2::new((-3.1f64).cos(), (-3.1f64).sin()));
    let f = AutoDiff::new(k2, Bearing::<Se2>::new(3.1));
    let mut r = [0.0];
    f.evaluate(
        &[w.get_dyn(X(0)).unwrap(), w.get_dyn(L(0)).unwrap()],
        &mut r,
        None,
    )
    .unwrap();
    assert!(
        (r[0] - (2.0 * std::f64::consts::PI - 6.2)).abs() < 1e-12,
        "{}",
        r[0]
    );
    let _ = Key::new('x', 0);
}

/// The known-point factors' analytic Jacobians against central differences and against dual
/// numbers, at generic poses, at the identity and near a half turn; their residuals against
/// the landmark factors with the point held at the known position.
#[test]
fn known_point_jacobians() {
    let pi = std::f64::consts::PI;
    let beacon = Vector2::new(4.0, 1.0);
    let beacon3 = Vector3::new(-3.0, 2.0, 5.0);
    let poses = [
        Se2::identity(),
        Se2::new(1.0, -2.0, 0.7),
        Se2::new(-0.3, 0.5, pi - 1e-3),
    ];
    for x in poses {
        let mut v = Values::new();
        v.insert(X(0), x);
        v.insert(L(0), beacon);
        let range = KnownRange::new(beacon, 3.0).factor(X(0));
        let bearing = KnownBearing::new(beacon, 2.5).factor(X(0));
        check(&range, &v);
        check(&bearing, &v);
        check_analytic(&range, &(x,), 1e-12).unwrap();
        check_analytic(&bearing, &(x,), 1e-12).unwrap();
        // the same residual as the landmark factors with the point a variable
        let r = |f: &dyn Factor, keys: &[Key]| {
            let vars: Vec<_> = keys.iter().map(|k| v.get_dyn(*k).unwrap()).collect();
            let mut out = [0.0];
            f.evaluate(&vars, &mut out, None).unwrap();
            out[0]
        };
        let k2 = [X(0), L(0)];
        let landmark = AutoDiff::new(k2, Range::<Se2>::new(3.0));
        assert!((r(&range, &[X(0)]) - r(&landmark, &k2)).abs() < 1e-12);
        let landmark = AutoDiff::new(k2, Bearing::<Se2>::new(2.5));
        assert!((r(&bearing, &[X(0)]) - r(&landmark, &k2)).abs() < 1e-12);
    }
    for x in [
        Se3::identity(),
        Se3::exp(&Vector6::new(1.0, 2.0, -0.5, 0.3, -0.2, 1.1)),
        Se3::exp(&Vector6::new(0.5, 0.0, 0.0, pi - 1e-3, 0.0, 0.0)),
    ] {
        let mut v = Values::new();
        v.insert(X(1), x);
        let range = KnownRange::new(beacon3, 4.0).factor(X(1));
        check(&range, &v);
        check_analytic(&range, &(x,), 1e-12).unwrap();
    }
    assert_eq!(KnownRange::new(beacon, 3.0).measured(), 3.0);
    assert_eq!(KnownBearing::new(beacon, 0.0).point(), &beacon);
}
