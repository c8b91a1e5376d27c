//! Analytic Jacobians against forward-mode dual-number differentiation (num-dual) through the
//! generic implementations (for these first-order duals, with the first-order rules of Exp,
//! Log and the quaternion products, which `first_order.rs` checks against the replay), at
//! random points, at the identity and zero tangent (where the small-angle series are taken),
//! and near a rotation of π: the kit's `check_dual_jacobians`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use sextant_manifolds::testing::{Testable, check_dual_jacobians, with_rotation_angle};
use sextant_manifolds::{Se2, Se3, So2, So3, TangentVector};

const TOL: f64 = 1e-11;

fn check<G: Testable>(x: G, y: G, tau: &G::Tangent) {
    let p = G::point(&[0.7, -0.2, -1.1][..G::point_dim()]);
    if let Err(f) = check_dual_jacobians(&x, &y, tau, &p, TOL) {
        panic!("{}: {f}", core::any::type_name::<G>());
    }
}

/// A fixed, irregular sequence in [−scale, scale].
fn tangent<G: Testable>(scale: f64, seed: u64) -> G::Tangent {
    let n = G::identity().dim();
    let v: Vec<f64> = (0..n)
        .map(|i| ((seed as f64 * 12.9898 + i as f64 * 78.233).sin() * 43758.5453).fract() * scale)
        .collect();
    G::Tangent::from_slice(&v)
}

fn suite<G: Testable>(rotation: &[usize]) {
    let e = G::identity();
    let zero = G::Tangent::zeros(e.dim());
    check(e, e, &zero);
    check(G::exp(&tangent::<G>(1.0, 1)), e, &zero);
    check(e, G::exp(&tangent::<G>(1.0, 2)), &tangent::<G>(1e-9, 3));
    for seed in 0..20 {
        let x = G::exp(&tangent::<G>(1.5, seed));
        let y = G::exp(&tangent::<G>(1.5, seed + 100));
        check(x, y, &tangent::<G>(1.0, seed + 200));
    }
    let near = std::f64::consts::PI - 1e-4;
    let t = G::Tangent::from_slice(&with_rotation_angle(e.dim(), rotation, near, 0.4));
    check(G::exp(&t), G::exp(&tangent::<G>(0.5, 8)), &t);
}

#[test]
fn so2() {
    suite::<So2>(&[0]);
}

#[test]
fn se2() {
    suite::<Se2>(&[2]);
}

#[test]
fn so3() {
    suite::<So3>(&[0, 1, 2]);
}

#[test]
fn se3() {
    suite::<Se3>(&[3, 4, 5]);
}
