//! Analytic Jacobians against forward-mode dual-number differentiation (num-dual) through the
//! generic implementations (for these first-order duals, with the first-order rules of Exp,
//! Log and the quaternion products, which `first_order.rs` checks against the replay), at
//! random points, at the identity and zero tangent (where the small-angle series are taken),
//! and near a rotation of π.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod common;

use common::{ToD, assert_close};
use nalgebra::{DMatrix, SVector};
use num_dual::DualSVec64;
use sextant_manifolds::{LieGroup, Manifold, Se2, Se3, So2, So3};

macro_rules! dual_suite {
    ($name:ident, $G:ident, $N:literal, $P:literal, $R:literal) => {
        mod $name {
            use super::*;
            type D = DualSVec64<$N>;
            type Dg = $G<D>;
            type V = SVector<f64, $N>;

            /// ∂f/∂δ at δ = 0 by dual numbers.
            fn jac<const M: usize>(
                f: impl FnOnce(SVector<D, $N>) -> SVector<D, M>,
            ) -> DMatrix<f64> {
                num_dual::jacobian(f, &V::zeros()).1.to_d()
            }

            fn lift(v: &V) -> SVector<D, $N> {
                v.map(D::from_re)
            }

            fn check(x: $G, y: $G, tau: V) {
                let tol = 1e-11;
                let (xd, yd): (Dg, Dg) = (x.cast(), y.cast());
                let td = lift(&tau);

                let (xy, ja, jb) = x.compose_with_jacobians(&y);
                let xyd: Dg = xy.cast();
                assert_close(
                    &ja.to_d(),
                    &jac(|d| xd.plus(&d).compose(&yd).minus(&xyd)),
                    tol,
                    "compose / x",
                );
                assert_close(
                    &jb.to_d(),
                    &jac(|d| xd.compose(&yd.plus(&d)).minus(&xyd)),
                    tol,
                    "compose / y",
                );

                let (xi, ji) = x.inverse_with_jacobian();
                let xid: Dg = xi.cast();
                assert_close(
                    &ji.to_d(),
                    &jac(|d| xd.plus(&d).inverse().minus(&xid)),
                    tol,
                    "inverse",
                );

                let e: Dg = Dg::exp(&td);
                assert_close(
                    &$G::right_jacobian(&tau).to_d(),
                    &jac(|d| Dg::exp(&(td + d)).minus(&e)),
                    tol,
                    "J_r",
                );
                assert_close(
                    &$G::left_jacobian(&tau).to_d(),
                    &jac(|d| Dg::exp(&(td + d)).compose(&e.inverse()).log()),
                    tol,
                    "J_l",
                );

                let lx = xd.log();
                let (_, jlog) = x.log_with_jacobian();
                assert_close(&jlog.to_d(), &jac(|d| xd.plus(&d).log() - lx), tol, "Log");

                let (_, jpx, jpt) = x.plus_with_jacobians(&tau);
                let xp = xd.plus(&td);
                assert_close(
                    &jpx.to_d(),
                    &jac(|d| xd.plus(&d).plus(&td).minus(&xp)),
                    tol,
                    "plus / x",
                );
                assert_close(
                    &jpt.to_d(),
                    &jac(|d| xd.plus(&(td + d)).minus(&xp)),
                    tol,
                    "plus / τ",
                );

                let (_, jmy, jmx) = y.minus_with_jacobians(&x);
                let m = yd.minus(&xd);
                assert_close(
                    &jmy.to_d(),
                    &jac(|d| yd.plus(&d).minus(&xd) - m),
                    tol,
                    "minus / y",
                );
                assert_close(
                    &jmx.to_d(),
                    &jac(|d| yd.minus(&xd.plus(&d)) - m),
                    tol,
                    "minus / x",
                );

                let p = SVector::<f64, $P>::from_fn(|i, _| 0.7 - 0.9 * i as f64);
                let pd = p.map(D::from_re);
                let (_, jax, _) = x.act_with_jacobians(&p);
                let q0 = xd.act(&pd);
                assert_close(
                    &jax.to_d(),
                    &jac(|d| xd.plus(&d).act(&pd) - q0),
                    tol,
                    "act / x",
                );
            }

            fn tangent(scale: f64, seed: u64) -> V {
                // a fixed, irregular sequence in [−1, 1]
                V::from_fn(|i, _| {
                    ((seed as f64 * 12.9898 + i as f64 * 78.233).sin() * 43758.5453).fract() * scale
                })
            }

            #[test]
            fn at_identity_and_zero() {
                let e = $G::identity();
                check(e, e, V::zeros());
                check($G::exp(&tangent(1.0, 1)), e, V::zeros());
                check(e, $G::exp(&tangent(1.0, 2)), tangent(1e-9, 3));
            }

            #[test]
            fn at_random_points() {
                for seed in 0..20 {
                    check(
                        $G::exp(&tangent(1.5, seed)),
                        $G::exp(&tangent(1.5, seed + 100)),
                        tangent(1.0, seed + 200),
                    );
                }
            }

            #[test]
            fn near_pi() {
                let mut t = tangent(1.0, 7);
                let rot = $R; // first rotation coordinate
                let n: f64 = (rot..$N).map(|i| t[i] * t[i]).sum::<f64>().sqrt();
                for i in rot..$N {
                    t[i] *= (std::f64::consts::PI - 1e-4) / n;
                }
                check($G::exp(&t), $G::exp(&tangent(0.5, 8)), t);
            }
        }
    };
}

dual_suite!(so2, So2, 1, 2, 0);
dual_suite!(se2, Se2, 3, 2, 2);
dual_suite!(so3, So3, 3, 3, 0);
dual_suite!(se3, Se3, 6, 3, 3);
