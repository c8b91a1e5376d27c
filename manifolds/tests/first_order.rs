//! The first-order rules of the group primitives (value in f64, derivative by the chain rule
//! through their Jacobians, taken for first-order dual numbers) against the replay of the
//! scalar code in second-order duals (`HyperDual64`, whose first derivative is the replay's),
//! near θ = 0, at generic angles and near θ = π.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use nalgebra::{Vector3, Vector6};
use num_dual::{Dual64, HyperDual64};
use sextant_manifolds::{LieGroup, Manifold, Real, Se2, Se3, So3, lit};

/// Every primitive with a first-order rule: Log and Exp (with dual inputs), the quaternion
/// product and both rotations (inside the SE(3) products and inverse); the SE(2) product and
/// inverse (dual arithmetic) around them.
fn primitives<T: Real>(a: &Se3<T>, b: &Se3<T>, p: &Se2<T>) -> Vec<T> {
    let mut out: Vec<T> = a.log().iter().copied().collect();
    let phi = a.rotation().log();
    out.extend(phi.iter().copied());
    out.extend(So3::exp(&phi).to_xyzw());
    out.extend(a.compose(b).to_translation_quaternion());
    out.extend(a.inverse().to_translation_quaternion());
    out.extend(a.act(b.translation()).iter().copied());
    let tau = p.log();
    out.extend(tau.iter().copied());
    let q = Se2::exp(&(tau * lit::<T>(1.3)));
    out.extend(q.to_xyt());
    out.extend(p.inverse().compose(&q).matrix().iter().copied());
    out
}

/// The value and the derivative along `dir` (15 numbers: a's, b's, p's tangent) of the
/// primitives, over a scalar built by `make(value, derivative)` and read by `read`.
fn along<T: Real>(
    (a, b, p): (&Se3, &Se3, &Se2),
    dir: &[f64; 15],
    make: impl Fn(f64, f64) -> T,
    read: impl Fn(&T) -> (f64, f64),
) -> Vec<(f64, f64)> {
    let lift = |offset: usize| {
        let make = &make;
        move |re: f64, row: &[f64]| {
            let d = row.iter().zip(&dir[offset..]).map(|(r, d)| r * d).sum();
            make(re, d)
        }
    };
    let a = a.lift_linearised(lift(0));
    let b = b.lift_linearised(lift(6));
    let p = p.lift_linearised(lift(12));
    primitives(&a, &b, &p).iter().map(read).collect()
}

#[test]
fn first_order_rules_match_the_replay() {
    let pi = std::f64::consts::PI;
    let axis = Vector3::new(0.48, -0.6, 0.64); // unit
    let dir = [
        0.3, -0.7, 0.2, 0.5, -0.4, 0.9, -0.2, 0.6, 0.1, -0.8, 0.3, 0.4, 0.7, -0.5, 0.6,
    ];
    for angle in [0.0, 1e-9, 1e-4, 0.3, 2.0, pi - 1e-3, pi - 1e-7] {
        let rot = axis * angle;
        let a = Se3::exp(&Vector6::new(1.0, -2.0, 0.5, rot.x, rot.y, rot.z));
        let b = Se3::exp(&Vector6::new(-0.3, 0.8, 2.0, 0.4, 1.1, -0.2));
        let p = Se2::new(1.5, -0.5, angle);
        let first = along((&a, &b, &p), &dir, Dual64::new, |x| (x.re, x.eps));
        let replay = along(
            (&a, &b, &p),
            &dir,
            |re, d| HyperDual64::new(re, d, 0.0, 0.0),
            |x| (x.re, x.eps1),
        );
        assert_eq!(first.len(), replay.len());
        for (k, ((v1, d1), (v2, d2))) in first.iter().zip(&replay).enumerate() {
            assert!(
                (v1 - v2).abs() < 1e-12,
                "angle {angle}, output {k}: value {v1} vs {v2}"
            );
            let tol = 1e-9 * (1.0 + d2.abs());
            assert!(
                (d1 - d2).abs() < tol,
                "angle {angle}, output {k}: derivative {d1} vs {d2}"
            );
        }
    }
}
