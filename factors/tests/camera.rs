//! The camera factors' Jacobians against central differences and against dual numbers, and
//! their residuals against the projection written out by hand.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use sextant_core::Optimizer as _;
use std::sync::Arc;

use nalgebra::{SVector, Vector2, Vector3, Vector6};
use sextant_core::testing::assert_jacobians;
use sextant_core::{
    AutoDiff, Factor, LevenbergMarquardt, NoiseModel, Problem, RobustKernel, Values,
    symbols::{L, X},
};
use sextant_factors::{Pinhole, Snavely, SnavelyCamera, SnavelyFactor};
use sextant_manifolds::{LieGroup, Se3};

/// Cameras of the size BAL files hold: small rotations and k1, k2, f in the hundreds, and one
/// at exactly zero rotation, where the rotation's derivative takes its series branch.
fn cameras() -> Vec<SnavelyCamera> {
    vec![
        SVector::from([0.01, -0.2, 0.03, 0.7, -0.3, -1.7, 500.0, -0.08, 0.01]),
        SVector::from([0.0, 0.0, 0.0, 0.1, 0.2, -3.0, 800.0, 0.0, 0.0]),
        SVector::from([1.2, 0.4, -2.0, -0.5, 0.1, -2.0, 1400.0, -3e-8, 2e-14]),
    ]
}

fn points() -> Vec<Vector3<f64>> {
    vec![Vector3::new(0.3, -0.2, 0.4), Vector3::new(-1.0, 0.5, -0.8)]
}

fn values(camera: SnavelyCamera, point: Vector3<f64>) -> Values {
    let mut v = Values::new();
    v.insert(X(0), camera);
    v.insert(L(0), point);
    v
}

/// The analytic and the dual-number Jacobians of [`Snavely`] both match central differences,
/// and each other to rounding.
#[test]
fn snavely_jacobians_match_numeric_and_autodiff() {
    let z = Vector2::new(12.0, -40.0);
    for camera in cameras() {
        for point in points() {
            let v = values(camera, point);
            let analytic = SnavelyFactor::new(X(0), L(0), z);
            let dual = AutoDiff::new([X(0), L(0)], Snavely::new(z));
            for f in [&analytic as &dyn Factor, &dual] {
                assert_jacobians(f, &v, 1e-6);
            }
            let (r_dual, j_dual) = dual.dual_jacobian(&(camera, point));
            let mut r = [0.0; 2];
            let mut j = [0.0; 24];
            let vars: Vec<&dyn sextant_core::Variable> =
                vec![v.get_dyn(X(0)).unwrap(), v.get_dyn(L(0)).unwrap()];
            analytic.evaluate(&vars, &mut r, Some(&mut j)).unwrap();
            let scale = j_dual.amax().max(1.0);
            for (a, b) in j.iter().zip(j_dual.as_slice()) {
                assert!((a - b).abs() <= 1e-12 * scale, "{a} vs {b}");
            }
            assert!((Vector2::from(r) - r_dual).amax() < 1e-9);
        }
    }
}

/// The residual is the BAL projection: p = −P/P_z, distortion, minus the observation.
#[test]
fn snavely_residual_is_the_bal_projection() {
    // Identity rotation, so P = X + t = (0.2, -0.1, -2): p = (0.1, -0.05), ‖p‖² = 0.0125.
    let camera = SVector::from([0.0, 0.0, 0.0, 0.0, 0.0, -3.0, 100.0, 0.5, 2.0]);
    let point = Vector3::new(0.2, -0.1, 1.0);
    let d = 1.0 + 0.5 * 0.0125 + 2.0 * 0.0125 * 0.0125;
    let expected = Vector2::new(100.0 * d * 0.1 - 1.0, 100.0 * d * -0.05 - 2.0);
    let f = SnavelyFactor::new(X(0), L(0), Vector2::new(1.0, 2.0));
    let v = values(camera, point);
    let vars = vec![v.get_dyn(X(0)).unwrap(), v.get_dyn(L(0)).unwrap()];
    let mut r = [0.0; 2];
    f.evaluate(&vars, &mut r, None).unwrap();
    assert!((Vector2::from(r) - expected).amax() < 1e-12, "{r:?}");
}

#[test]
fn pinhole_jacobians_match_numeric_and_autodiff() {
    let poses = [
        Se3::identity(),
        Se3::exp(&Vector6::new(0.3, -0.2, -1.0, 0.2, -0.1, 0.4)),
        Se3::exp(&Vector6::new(-0.5, 0.1, -2.0, 3.0, 0.2, -0.3)),
    ];
    for pose in poses {
        // A point in front of the camera: 4 m along its optical axis, off-centre.
        let point = pose.act(&Vector3::new(0.4, -0.3, 4.0));
        let r = Pinhole::new(520.0, 515.0, 320.0, 240.0, Vector2::new(300.0, 200.0));
        let factor = AutoDiff::new([X(0), L(0)], r.clone());
        let mut v = Values::new();
        v.insert(X(0), pose);
        v.insert(L(0), point);
        assert_jacobians(&factor, &v, 1e-6);
        let (ra, ja) = sextant_core::Residual::analytic(&r, &(pose, point)).unwrap();
        let (rd, jd) = factor.dual_jacobian(&(pose, point));
        assert!((ja - jd).amax() < 1e-9 * jd.amax().max(1.0), "{ja}\n{jd}");
        assert!((ra - rd).amax() < 1e-9);
        // 520 · 0.4 / 4 + 320 − 300 = 72; 515 · (−0.3) / 4 + 240 − 200 = 1.375.
        assert!((ra - Vector2::new(72.0, 1.375)).amax() < 1e-9, "{ra}");
    }
}

/// Cauchy's kernel ρ(s) = c² ln(1 + s/c²) with c = 1, to see that a camera factor goes
/// through the robust machinery like any other.
#[derive(Debug)]
struct Cauchy;
impl RobustKernel for Cauchy {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        [
            (1.0 + s).ln(),
            1.0 / (1.0 + s),
            -1.0 / ((1.0 + s) * (1.0 + s)),
        ]
    }
}

/// With a robust kernel the camera factor still solves: a point seen by two fixed cameras is
/// triangulated back to the truth.
#[test]
fn robust_snavely_triangulates() {
    let truth = Vector3::new(0.3, -0.2, 0.4);
    let mut problem = Problem::new();
    for (i, camera) in cameras().into_iter().enumerate() {
        let key = X(i as u64);
        problem.add_variable(key, camera);
        problem.set_constant(key, true).unwrap();
        let vars = (camera, truth);
        let r =
            sextant_core::Residual::<12, 2>::residual::<f64>(&Snavely::new(Vector2::zeros()), vars);
        problem
            .add_robust_factor(
                SnavelyFactor::new(key, L(0), r),
                NoiseModel::unit(2),
                Arc::new(Cauchy),
            )
            .unwrap();
    }
    problem.add_variable(L(0), truth + Vector3::new(0.02, -0.01, 0.03));
    let summary = LevenbergMarquardt::default()
        .optimize(&mut problem)
        .unwrap();
    let found = problem.values().get::<Vector3<f64>>(L(0)).unwrap();
    assert!((found - truth).amax() < 1e-8, "{found} {summary}");
}
