#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The self-calibration sensor models (`sextant_slam::calib::sensors`): every Jacobian against
//! central differences, every residual zero at a noise-free measurement of the truth and not
//! with a wrong calibration, and a differential-drive run whose wheel radii and baseline are
//! recovered by least squares.

use nalgebra::{SVector, Vector1, Vector2, Vector3, Vector6};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use sextant_core::Optimizer as _;
use sextant_core::testing::assert_jacobians;
use sextant_core::{
    AutoDiff, Error, Factor, LevenbergMarquardt, NoiseModel, Options, Problem, Residual, Values,
    symbols::{C, L, X},
};
use sextant_factors::{Between, Range};
use sextant_manifolds::{LieGroup, Se2, Se3, So3};
use sextant_slam::calib::sensors::{
    AbsolutePosition, Accelerometer, GRAVITY, Gyroscope, Odometer, ScaleBias, ScanOdometry,
    WheelOdometry, random_walk, wheel_twist,
};

/// Random points per model.
const POINTS: usize = 6;

/// The factor's Jacobian against central differences, with the tolerance of
/// `factors/tests/jacobians.rs`.
fn check(factor: &dyn Factor, values: &Values) {
    assert_jacobians(factor, values, 1e-7);
}

/// The factor's residual at `values`.
fn residual(factor: &dyn Factor, values: &Values) -> Vec<f64> {
    let vars: Vec<_> = factor
        .keys()
        .iter()
        .map(|&k| values.get_dyn(k).unwrap())
        .collect();
    let mut r = vec![0.0; factor.residual_dim()];
    factor.evaluate(&vars, &mut r, None).unwrap();
    r
}

fn norm(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Asserts the residual is ~0 at `truth` and clearly not at `wrong`.
fn consistent(factor: &dyn Factor, truth: &Values, wrong: &Values) {
    let at_truth = norm(&residual(factor, truth));
    let at_wrong = norm(&residual(factor, wrong));
    assert!(
        at_truth < 1e-10,
        "{}: {at_truth:e} at the truth",
        factor.name()
    );
    assert!(
        at_wrong > 1e-3,
        "{}: {at_wrong:e} with a wrong calibration",
        factor.name()
    );
}

fn uniform(rng: &mut StdRng, lo: f64, hi: f64) -> f64 {
    rng.random_range(lo..hi)
}

fn vec3(rng: &mut StdRng, lo: f64, hi: f64) -> Vector3<f64> {
    Vector3::new(
        uniform(rng, lo, hi),
        uniform(rng, lo, hi),
        uniform(rng, lo, hi),
    )
}

fn se2(rng: &mut StdRng) -> Se2 {
    Se2::new(
        uniform(rng, -3.0, 3.0),
        uniform(rng, -3.0, 3.0),
        uniform(rng, -3.0, 3.0),
    )
}

/// A pose whose rotation angle stays below √3 rad, inside Log's injectivity domain.
fn se3(rng: &mut StdRng) -> Se3 {
    let t = vec3(rng, -3.0, 3.0);
    let r = vec3(rng, -1.0, 1.0);
    Se3::exp(&Vector6::new(t.x, t.y, t.z, r.x, r.y, r.z))
}

fn values2<A, B>(a: A, b: B) -> Values
where
    A: sextant_manifolds::Manifold<Scalar = f64>,
    B: sextant_manifolds::Manifold<Scalar = f64>,
{
    let mut v = Values::new();
    v.insert(X(0), a);
    v.insert(C(0), b);
    v
}

fn values3<A, B>(a: A, b: A, c: B) -> Values
where
    A: sextant_manifolds::Manifold<Scalar = f64>,
    B: sextant_manifolds::Manifold<Scalar = f64>,
{
    let mut v = Values::new();
    v.insert(X(0), a);
    v.insert(X(1), b);
    v.insert(C(0), c);
    v
}

fn autodiff<R: Residual<IN, OUT>, const IN: usize, const OUT: usize>(
    keys: &[sextant_core::Key],
    r: R,
) -> AutoDiff<R, IN, OUT> {
    AutoDiff::new(keys.to_vec(), r)
}

const K3: [sextant_core::Key; 3] = [X(0), X(1), C(0)];

// ---------------------------------------------------------------------------------------------
// Jacobians

#[test]
fn scan_odometry_jacobians() {
    let mut rng = StdRng::seed_from_u64(1);
    for _ in 0..POINTS {
        let f = autodiff(&K3, ScanOdometry::<Se2>::new(se2(&mut rng)));
        check(&f, &values3(se2(&mut rng), se2(&mut rng), se2(&mut rng)));
        let f = autodiff(&K3, ScanOdometry::<Se3>::new(se3(&mut rng)));
        check(&f, &values3(se3(&mut rng), se3(&mut rng), se3(&mut rng)));
    }
    // at the identity, where Exp and Log take their series branches
    let f = autodiff(&K3, ScanOdometry::<Se3>::new(Se3::identity()));
    check(
        &f,
        &values3(Se3::identity(), Se3::identity(), Se3::identity()),
    );
    let f = autodiff(&K3, ScanOdometry::<Se2>::new(Se2::identity()));
    check(
        &f,
        &values3(Se2::identity(), Se2::identity(), Se2::identity()),
    );
}

#[test]
fn odometer_jacobians() {
    let mut rng = StdRng::seed_from_u64(2);
    for _ in 0..POINTS {
        let v = vec3(&mut rng, -2.0, 2.0);
        let f = autodiff(
            &K3,
            Odometer::<Se2>::new(v.xy(), uniform(&mut rng, -1.0, 1.0), 0.3),
        );
        let c = Vector2::new(uniform(&mut rng, 0.8, 1.2), uniform(&mut rng, -0.2, 0.2));
        check(&f, &values3(se2(&mut rng), se2(&mut rng), c));
        let f = autodiff(&K3, Odometer::<Se3>::new(v, vec3(&mut rng, -1.0, 1.0), 0.3));
        let c = SVector::<f64, 4>::new(
            uniform(&mut rng, 0.8, 1.2),
            uniform(&mut rng, -0.2, 0.2),
            uniform(&mut rng, -0.2, 0.2),
            uniform(&mut rng, -0.2, 0.2),
        );
        check(&f, &values3(se3(&mut rng), se3(&mut rng), c));
    }
}

#[test]
fn wheel_odometry_jacobians() {
    let mut rng = StdRng::seed_from_u64(3);
    for _ in 0..POINTS {
        let f = autodiff(
            &K3,
            WheelOdometry::new(uniform(&mut rng, -2.0, 3.0), uniform(&mut rng, -2.0, 3.0)),
        );
        let k = Vector3::new(
            uniform(&mut rng, 0.08, 0.12),
            uniform(&mut rng, 0.08, 0.12),
            uniform(&mut rng, 0.4, 0.6),
        );
        check(&f, &values3(se2(&mut rng), se2(&mut rng), k));
    }
    // straight ahead (zero turn: the arc's series branch)
    let f = autodiff(&K3, WheelOdometry::new(1.0, 1.0));
    let k = Vector3::new(0.1, 0.1, 0.5);
    check(&f, &values3(Se2::identity(), Se2::new(0.1, 0.0, 0.0), k));
}

#[test]
fn gyroscope_jacobians() {
    let mut rng = StdRng::seed_from_u64(4);
    let keys = [X(0), X(1), C(0), C(1)];
    for _ in 0..POINTS {
        let f = autodiff(&keys, Gyroscope::new(vec3(&mut rng, -2.0, 2.0), 0.2));
        let mut v = values3(se3(&mut rng), se3(&mut rng), vec3(&mut rng, -0.1, 0.1));
        v.insert(C(1), Vector1::new(uniform(&mut rng, -0.05, 0.05)));
        check(&f, &v);
    }
}

#[test]
fn accelerometer_jacobians() {
    let mut rng = StdRng::seed_from_u64(5);
    let keys = [X(0), X(1), X(2), C(0)];
    for _ in 0..POINTS {
        let f = autodiff(&keys, Accelerometer::new(vec3(&mut rng, -12.0, 12.0), 0.5));
        let mut v = Values::new();
        for i in 0..3 {
            v.insert(X(i), se3(&mut rng));
        }
        v.insert(C(0), vec3(&mut rng, -0.3, 0.3));
        check(&f, &v);
    }
}

#[test]
fn absolute_position_jacobians() {
    let mut rng = StdRng::seed_from_u64(6);
    let keys = [X(0), C(0)];
    for _ in 0..POINTS {
        let z = vec3(&mut rng, -5.0, 5.0);
        let lever = vec3(&mut rng, -0.5, 0.5);
        let f = autodiff(&keys, AbsolutePosition::<Se2>::new(z.xy()));
        check(&f, &values2(se2(&mut rng), lever.xy()));
        let f = autodiff(&keys, AbsolutePosition::<Se3>::new(z));
        check(&f, &values2(se3(&mut rng), lever));
    }
}

/// `ScaleBias`'s hand-written Jacobian, around a dual-number factor and an analytic one.
#[test]
fn scale_bias_jacobians() {
    let mut rng = StdRng::seed_from_u64(7);
    for _ in 0..POINTS {
        let c = Vector2::new(uniform(&mut rng, 0.8, 1.2), uniform(&mut rng, -0.3, 0.3));
        let z = uniform(&mut rng, 1.0, 4.0);
        let range = AutoDiff::new([X(0), L(0)], Range::<Se2>::new(z));
        let f = ScaleBias::new(range, vec![z], C(0)).unwrap();
        let mut v = Values::new();
        v.insert(X(0), se2(&mut rng));
        v.insert(L(0), vec3(&mut rng, -4.0, 4.0).xy());
        v.insert(C(0), c);
        check(&f, &v);

        let m = se2(&mut rng);
        let between = Between::<Se2>::new(X(0), X(1), m);
        let f = ScaleBias::new(between, vec![0.3, -0.2, 0.1], C(0)).unwrap();
        check(&f, &values3(se2(&mut rng), se2(&mut rng), c));
    }
}

#[test]
fn random_walk_factor() {
    let (f, noise) = random_walk::<3>(C(0), C(1), 0.01).unwrap();
    assert_eq!(noise.dim(), 3);
    assert!((noise.information()[(0, 0)] - 1e4).abs() < 1e-6);
    let mut v = Values::new();
    v.insert(C(0), Vector3::new(1.0, 2.0, 3.0));
    v.insert(C(1), Vector3::new(1.5, 1.0, 3.25));
    check(&f, &v);
    let r = residual(&f, &v);
    assert!((Vector3::from_column_slice(&r) - Vector3::new(0.5, -1.0, 0.25)).norm() < 1e-15);
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(
            matches!(random_walk::<2>(C(0), C(1), bad), Err(Error::Noise(_))),
            "σ = {bad}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Consistency with noise-free measurements

#[test]
fn scan_odometry_consistency() {
    let mut rng = StdRng::seed_from_u64(11);
    for _ in 0..POINTS {
        let (a, b, l) = (se2(&mut rng), se2(&mut rng), se2(&mut rng));
        let z = l.inverse().compose(&a.inverse()).compose(&b).compose(&l);
        let f = autodiff(&K3, ScanOdometry::<Se2>::new(z));
        let wrong = l.compose(&Se2::new(0.05, -0.02, 0.03));
        consistent(&f, &values3(a, b, l), &values3(a, b, wrong));

        let (a, b, l) = (se3(&mut rng), se3(&mut rng), se3(&mut rng));
        let z = l.inverse().compose(&a.inverse()).compose(&b).compose(&l);
        let f = autodiff(&K3, ScanOdometry::<Se3>::new(z));
        let wrong = l.compose(&Se3::exp(&Vector6::new(0.05, 0.0, -0.02, 0.0, 0.03, 0.01)));
        consistent(&f, &values3(a, b, l), &values3(a, b, wrong));
    }
    // an identity extrinsic is the plain relative-pose measurement
    let (a, b) = (Se2::new(1.0, 2.0, 0.3), Se2::new(-1.0, 0.5, 2.0));
    let f = autodiff(&K3, ScanOdometry::<Se2>::new(a.inverse().compose(&b)));
    assert!(norm(&residual(&f, &values3(a, b, Se2::identity()))) < 1e-12);
}

#[test]
fn odometer_consistency() {
    let mut rng = StdRng::seed_from_u64(12);
    let dt = 0.25;
    for _ in 0..POINTS {
        // SE(2): the true twist (s v, ω − b), measured as v and ω
        let (s, bias) = (uniform(&mut rng, 0.8, 1.2), uniform(&mut rng, -0.2, 0.2));
        let v_true = vec3(&mut rng, -2.0, 2.0).xy();
        let w_true = uniform(&mut rng, -1.5, 1.5);
        let a = se2(&mut rng);
        let b = a.compose(&Se2::exp(&(Vector3::new(v_true.x, v_true.y, w_true) * dt)));
        let f = autodiff(&K3, Odometer::<Se2>::new(v_true / s, w_true + bias, dt));
        let truth = values3(a, b, Vector2::new(s, bias));
        let wrong = values3(a, b, Vector2::new(1.0, 0.0));
        consistent(&f, &truth, &wrong);

        // SE(3)
        let s = uniform(&mut rng, 0.8, 1.2);
        let bias = vec3(&mut rng, -0.2, 0.2);
        let v_true = vec3(&mut rng, -2.0, 2.0);
        let w_true = vec3(&mut rng, -1.5, 1.5);
        let a = se3(&mut rng);
        let tau = Vector6::new(v_true.x, v_true.y, v_true.z, w_true.x, w_true.y, w_true.z);
        let b = a.compose(&Se3::exp(&(tau * dt)));
        let f = autodiff(&K3, Odometer::<Se3>::new(v_true / s, w_true + bias, dt));
        let c = SVector::<f64, 4>::new(s, bias.x, bias.y, bias.z);
        let plain = SVector::<f64, 4>::new(1.0, 0.0, 0.0, 0.0);
        consistent(&f, &values3(a, b, c), &values3(a, b, plain));
    }
}

#[test]
fn wheel_odometry_consistency() {
    let mut rng = StdRng::seed_from_u64(13);
    let k_true = Vector3::new(0.102, 0.098, 0.52);
    for _ in 0..POINTS {
        let (dl, dr) = (uniform(&mut rng, -1.0, 3.0), uniform(&mut rng, -1.0, 3.0));
        let a = se2(&mut rng);
        let b = a.compose(&Se2::exp(&wheel_twist(&k_true, dl, dr)));
        let f = autodiff(&K3, WheelOdometry::new(dl, dr));
        let wrong = Vector3::new(0.1, 0.1, 0.5);
        consistent(&f, &values3(a, b, k_true), &values3(a, b, wrong));
    }
    // the formula itself: equal increments go straight, opposite ones turn on the spot
    let k = Vector3::new(0.1, 0.1, 0.5);
    let straight = wheel_twist(&k, 2.0, 2.0);
    assert!((straight - Vector3::new(0.2, 0.0, 0.0)).norm() < 1e-15);
    let spin = wheel_twist(&k, -1.0, 1.0);
    assert!((spin - Vector3::new(0.0, 0.0, 0.4)).norm() < 1e-15);
    // a quarter circle of radius 1 m ends at (1, 1) facing +y
    let k = Vector3::new(1.0, 1.0, 1.0);
    let (inner, outer) = (
        0.5 * std::f64::consts::FRAC_PI_2,
        1.5 * std::f64::consts::FRAC_PI_2,
    );
    let end = Se2::exp(&wheel_twist(&k, inner, outer));
    let [x, y, th] = end.to_xyt();
    assert!(
        (x - 1.0).abs() < 1e-12 && (y - 1.0).abs() < 1e-12,
        "{x} {y}"
    );
    assert!((th - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
}

#[test]
fn gyroscope_consistency() {
    let mut rng = StdRng::seed_from_u64(14);
    let dt = 0.1;
    let keys = [X(0), X(1), C(0), C(1)];
    for _ in 0..POINTS {
        let a = se3(&mut rng);
        let b = a.compose(&Se3::exp(&Vector6::new(
            1.0,
            0.0,
            0.0,
            uniform(&mut rng, -0.3, 0.3),
            uniform(&mut rng, -0.3, 0.3),
            uniform(&mut rng, -0.3, 0.3),
        )));
        let bias = vec3(&mut rng, -0.05, 0.05);
        let s = uniform(&mut rng, -0.05, 0.05);
        // ω_true from the true relative rotation, inverted through ω_true = (1 + s)(ω_m − b)
        let w_true = a.rotation().inverse().compose(b.rotation()).log() / dt;
        let w_m = w_true / (1.0 + s) + bias;
        let f = autodiff(&keys, Gyroscope::new(w_m, dt));
        let with = |bias: Vector3<f64>, s: f64| {
            let mut v = values3(a, b, bias);
            v.insert(C(1), Vector1::new(s));
            v
        };
        consistent(&f, &with(bias, s), &with(Vector3::zeros(), s));
        consistent(&f, &with(bias, s), &with(bias, s + 0.05));
    }
}

#[test]
fn accelerometer_consistency() {
    let mut rng = StdRng::seed_from_u64(15);
    let keys = [X(0), X(1), X(2), C(0)];
    let dt = 0.2;
    for _ in 0..POINTS {
        // p(t) = p₀ + v₀ t + ½ a t², whose central second difference is exactly a
        let (p0, v0, acc) = (
            vec3(&mut rng, -5.0, 5.0),
            vec3(&mut rng, -2.0, 2.0),
            vec3(&mut rng, -3.0, 3.0),
        );
        let p = |t: f64| p0 + v0 * t + acc * (0.5 * t * t);
        let rot = |rng: &mut StdRng| So3::exp(&vec3(rng, -1.0, 1.0));
        let poses = [
            Se3::from_parts(rot(&mut rng), p(-dt)),
            Se3::from_parts(rot(&mut rng), p(0.0)),
            Se3::from_parts(rot(&mut rng), p(dt)),
        ];
        let bias = vec3(&mut rng, -0.2, 0.2);
        let r_t = poses[1].rotation().matrix();
        let f_m = r_t.transpose() * (acc - GRAVITY) + bias;
        let f = autodiff(&keys, Accelerometer::new(f_m, dt));
        let with = |bias: Vector3<f64>| {
            let mut v = Values::new();
            for (i, x) in poses.iter().enumerate() {
                v.insert(X(i as u64), *x);
            }
            v.insert(C(0), bias);
            v
        };
        consistent(&f, &with(bias), &with(Vector3::zeros()));
    }
    // at rest and level the accelerometer reads +g₀ up
    let f = autodiff(
        &keys,
        Accelerometer::new(Vector3::new(0.0, 0.0, 9.80665), 0.1),
    );
    let mut v = Values::new();
    for i in 0..3 {
        v.insert(X(i), Se3::identity());
    }
    v.insert(C(0), Vector3::zeros());
    assert!(norm(&residual(&f, &v)) < 1e-12);
}

#[test]
fn absolute_position_consistency() {
    let mut rng = StdRng::seed_from_u64(16);
    let keys = [X(0), C(0)];
    for _ in 0..POINTS {
        let x = se2(&mut rng);
        let lever = vec3(&mut rng, -0.5, 0.5).xy();
        let z = x.translation() + x.rotation().matrix() * lever;
        let f = autodiff(&keys, AbsolutePosition::<Se2>::new(z));
        consistent(&f, &values2(x, lever), &values2(x, Vector2::zeros()));

        let x = se3(&mut rng);
        let lever = vec3(&mut rng, -0.5, 0.5);
        let z = x.translation() + x.rotation().matrix() * lever;
        let f = autodiff(&keys, AbsolutePosition::<Se3>::new(z));
        consistent(&f, &values2(x, lever), &values2(x, Vector3::zeros()));
    }
}

#[test]
fn scale_bias_consistency_and_errors() {
    let x = Se2::new(0.5, -1.0, 0.3);
    let l = Vector2::new(3.0, 2.0);
    let h = (l - x.translation()).norm();
    let c = Vector2::new(1.03, -0.2);
    let z = c[0] * h + c[1];
    let range = || AutoDiff::new([X(0), L(0)], Range::<Se2>::new(z));
    let f = ScaleBias::new(range(), vec![z], C(0)).unwrap();
    assert_eq!(f.keys(), &[X(0), L(0), C(0)]);
    assert_eq!(f.calibration(), C(0));
    let with = |c: Vector2<f64>| {
        let mut v = Values::new();
        v.insert(X(0), x);
        v.insert(L(0), l);
        v.insert(C(0), c);
        v
    };
    consistent(&f, &with(c), &with(Vector2::new(1.0, 0.0)));
    // the identity calibration leaves the inner residual as it is
    let plain = residual(&range(), &with(c));
    let wrapped = residual(&f, &with(Vector2::new(1.0, 0.0)));
    assert!((plain[0] - wrapped[0]).abs() < 1e-15);

    // a measurement of the wrong length, a non-finite one, a repeated key: errors
    assert!(matches!(
        ScaleBias::new(range(), vec![z, z], C(0)),
        Err(Error::InvalidOption(_))
    ));
    assert!(matches!(
        ScaleBias::new(range(), vec![f64::NAN], C(0)),
        Err(Error::InvalidOption(_))
    ));
    assert!(matches!(
        ScaleBias::new(range(), vec![z], L(0)),
        Err(Error::InvalidKeys { .. })
    ));
    // a calibration of the wrong type is an error at evaluation
    let mut v = with(c);
    v.insert(C(0), Vector3::new(1.0, 0.0, 0.0));
    let vars: Vec<_> = f.keys().iter().map(|&k| v.get_dyn(k).unwrap()).collect();
    let mut r = [0.0];
    assert!(matches!(
        f.evaluate(&vars, &mut r, None),
        Err(Error::WrongType { .. })
    ));
    assert!(matches!(
        f.evaluate(&vars[..2], &mut r, None),
        Err(Error::InvalidKeys { .. })
    ));
}

// ---------------------------------------------------------------------------------------------
// End to end

/// A differential-drive run of 200 steps that turns both ways, with noisy wheel increments and
/// a position fix (at a known lever arm) every 10 steps: starting from k = (0.1, 0.1, 0.5) and
/// the dead-reckoned path it gives, Levenberg-Marquardt recovers k = (0.102, 0.098, 0.52).
#[test]
fn wheel_calibration_end_to_end() {
    const STEPS: u64 = 200;
    const FIX_EVERY: u64 = 10;
    let k_true = Vector3::new(0.102, 0.098, 0.52);
    let k_init = Vector3::new(0.1, 0.1, 0.5);
    let lever = Vector2::new(0.2, 0.05);
    let (sigma_phi, sigma_fix) = (1e-3, 0.01);
    let mut rng = StdRng::seed_from_u64(2021);
    let phi_noise = Normal::new(0.0, sigma_phi).unwrap();
    let fix_noise = Normal::new(0.0, sigma_fix).unwrap();

    // the true path: the wheels' difference swings both ways, so the robot weaves
    let mut truth = vec![Se2::new(1.0, -2.0, 0.4)];
    let mut wheels = Vec::new();
    for t in 0..STEPS {
        let swing = 0.3 * (2.0 * std::f64::consts::PI * t as f64 / 70.0).sin();
        let (dl, dr) = (1.0 - swing, 1.0 + swing);
        let last = truth[truth.len() - 1];
        truth.push(last.compose(&Se2::exp(&wheel_twist(&k_true, dl, dr))));
        wheels.push((
            dl + phi_noise.sample(&mut rng),
            dr + phi_noise.sample(&mut rng),
        ));
    }

    let mut problem = Problem::new();
    // dead reckoning with the initial calibration from the true start
    let mut pose = truth[0];
    problem.add_variable(X(0), pose);
    for (t, &(dl, dr)) in wheels.iter().enumerate() {
        pose = pose.compose(&Se2::exp(&wheel_twist(&k_init, dl, dr)));
        problem.add_variable(X(t as u64 + 1), pose);
    }
    problem.add_variable(C(0), k_init);
    problem.add_variable(L(0), lever);
    problem.set_constant(L(0), true).unwrap();

    // the residual's noise: the increments' σ through the twist, which is ≈ (7e-5 m, ·,
    // 3e-4 rad) at these radii; the lateral row (zero by the model) gets the forward one's
    let wheel_noise = NoiseModel::from_sigmas(&[1e-4, 1e-4, 3e-4]).unwrap();
    for (t, &(dl, dr)) in wheels.iter().enumerate() {
        let t = t as u64;
        let f = AutoDiff::new([X(t), X(t + 1), C(0)], WheelOdometry::new(dl, dr));
        problem.add_factor(f, wheel_noise.clone()).unwrap();
    }
    let fix_model = NoiseModel::isotropic(2, sigma_fix).unwrap();
    for t in (0..=STEPS).step_by(FIX_EVERY as usize) {
        let x = truth[t as usize];
        let antenna = x.translation() + x.rotation().matrix() * lever;
        let z = antenna + Vector2::new(fix_noise.sample(&mut rng), fix_noise.sample(&mut rng));
        let f = AutoDiff::new([X(t), L(0)], AbsolutePosition::<Se2>::new(z));
        problem.add_factor(f, fix_model.clone()).unwrap();
    }

    let worst_error = |problem: &Problem| {
        (0..=STEPS)
            .map(|t| {
                let x: &Se2 = problem.values().get(X(t)).unwrap();
                (x.translation() - truth[t as usize].translation()).norm()
            })
            .fold(0.0, f64::max)
    };
    // the start is far off: dead reckoning with the wrong radii drifts by metres
    let initial = worst_error(&problem);
    assert!(
        initial > 1.0,
        "dead reckoning is already {initial} m from the truth"
    );

    let options = Options {
        num_threads: 1,
        ..Options::default()
    };
    let summary = LevenbergMarquardt::new(options)
        .optimize(&mut problem)
        .unwrap();
    assert!(summary.termination.converged(), "{:?}", summary.termination);
    let k: &Vector3<f64> = problem.values().get(C(0)).unwrap();
    for i in 0..3 {
        let rel = (k[i] - k_true[i]).abs() / k_true[i];
        assert!(
            rel < 5e-3,
            "k = {k:?}, truth {k_true:?}: entry {i} off by {rel:e}"
        );
    }
    // and the path with it
    let worst = worst_error(&problem);
    assert!(worst < 0.05, "worst position error {worst} m");
}

// ---------------------------------------------------------------------------------------------
// Sensor models: the registry, and a sensor added from outside the crate.

mod custom_sensor {
    use nalgebra::SVector;
    use sextant_core::{AutoDiff, Factor, Residual};
    use sextant_manifolds::{Real, Se2, lit};
    use sextant_slam::calib::CalibrationError;
    use sextant_slam::calib::dataset::Row;
    use sextant_slam::calib::model::{RowContext, SensorModel, Trajectory};

    /// A compass reading the heading θ plus a bias b: e = wrap(θ + b − z) [rad].
    pub struct Heading {
        z: f64,
    }

    impl Residual<4, 1> for Heading {
        type Vars = (Se2, SVector<f64, 1>);
        fn residual<T: Real>(&self, (x, b): (Se2<T>, SVector<T, 1>)) -> SVector<T, 1> {
            let d = x.angle() + b[0] - lit::<T>(self.z);
            SVector::from([d.sin().atan2(d.cos())])
        }
    }

    /// The whole sensor: one type, one impl.
    pub struct Compass;

    impl SensorModel for Compass {
        fn name(&self) -> &'static str {
            "compass"
        }
        fn parameters(&self, _: bool) -> &'static [&'static str] {
            &["compass_bias"]
        }
        fn prior_sigma(&self, _: &str, _: f64) -> f64 {
            0.5
        }
        fn columns(&self, _: bool) -> &'static [&'static str] {
            &["pose", "heading"]
        }
        fn residual_dim(&self, _: bool) -> usize {
            1
        }
        fn accepts(&self, _: &[usize], _: usize) -> bool {
            true
        }
        fn factor(&self, row: &Row, ctx: &RowContext<'_>) -> Box<dyn Factor> {
            Box::new(AutoDiff::new(
                [ctx.pose(row.poses[0]), ctx.calibration[0]],
                Heading { z: row.values[0] },
            ))
        }
        fn simulate(
            &self,
            truth: &Trajectory<'_>,
            poses: &[usize],
            bias: &[f64],
            noise: &mut dyn FnMut(usize) -> f64,
        ) -> Result<Vec<f64>, CalibrationError> {
            let Trajectory::Planar { poses: x, .. } = truth else {
                return Err(CalibrationError::NotSimulated { kind: self.label() });
            };
            Ok(vec![x[poses[0]].angle() + bias[0] + noise(0)])
        }
    }
}

#[test]
fn the_registry_names_every_built_in_sensor() {
    use sextant_slam::calib::dataset::SensorKind;
    use sextant_slam::calib::models::{BUILT_IN, find};
    assert_eq!(BUILT_IN.len(), 7);
    for kind in BUILT_IN {
        assert_eq!(find(kind.name()), Some(*kind));
        let json = serde_json::to_string(kind).unwrap();
        assert_eq!(json, format!("\"{}\"", kind.name()));
        assert_eq!(serde_json::from_str::<SensorKind>(&json).unwrap(), *kind);
    }
    // The messages keep the names the closed enum printed.
    assert_eq!(format!("{:?}", SensorKind::WheelEncoders), "WheelEncoders");
    assert_eq!(
        format!("{:?}", SensorKind::LandmarkRangeBearing),
        "LandmarkRangeBearing"
    );
    let e = serde_json::from_str::<SensorKind>("\"sonar\"").unwrap_err();
    assert!(e.to_string().contains("unknown variant `sonar`"), "{e}");
    assert_eq!(
        sextant_slam::calib::solve::prior_sigma("baseline", 0.5),
        0.25
    );
    assert_eq!(
        sextant_slam::calib::solve::prior_sigma("gyro_bias_y", 0.0),
        0.1
    );
}

#[test]
fn a_sensor_defined_outside_the_crate_is_calibrated() {
    use sextant_slam::calib::dataset::{Row, SensorKind, SensorSpec};
    use sextant_slam::calib::model::{SensorModel, Trajectory};
    use sextant_slam::calib::simulate::{SimOptions, simulate};
    use sextant_slam::calib::solve::{CalibrateOptions, Formulation, calibrate};

    let mut data = simulate(&SimOptions {
        laps: 1,
        loop_closures: 0,
        ..Default::default()
    })
    .unwrap();
    let truth: Vec<Se2> = data
        .ground_truth
        .as_ref()
        .unwrap()
        .iter()
        .map(|t| Se2::new(t.values[0], t.values[1], t.values[2]))
        .collect();
    let trajectory = Trajectory::Planar {
        poses: &truth,
        twists: &[],
        dt: data.header.dt,
    };
    let compass = custom_sensor::Compass;
    let bias = 0.05;
    let rows: Vec<Row> = (0..truth.len())
        .step_by(10)
        .map(|i| Row {
            poses: vec![i],
            values: compass
                .simulate(&trajectory, &[i], &[bias], &mut |_| 0.0)
                .unwrap(),
            line: 0,
        })
        .collect();
    data.header.sensors.push(SensorSpec {
        name: "compass".into(),
        kind: SensorKind::new(&custom_sensor::Compass),
        sigma: vec![0.01],
        min_sigma: vec![0.005],
        calibration: [("compass_bias".to_string(), 0.0)].into(),
        calibration_of: None,
        random_walk: None,
    });
    data.streams.push(rows);
    let c = calibrate(
        &data,
        &CalibrateOptions {
            formulation: Formulation::Calib,
            ..Default::default()
        },
    )
    .unwrap();
    let b = c
        .parameters
        .iter()
        .find(|p| p.name == "compass_bias")
        .unwrap();
    assert_eq!(b.sensor, "compass");
    assert_eq!(b.prior_std, 0.5);
    // The first pose is held at the origin, where the truth starts, so the heading readings
    // observe the bias directly.
    assert!((b.estimate - bias).abs() < 5e-3, "{}", b.estimate);
    assert!(b.observed);
}
