//! The optimisers against known optima, every linear solver, marginals against the dense
//! inverse, autodiff against analytic Jacobians, determinism across thread counts, and the
//! errors a user must get.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod common;

use sextant_core::Optimizer as _;
use std::sync::Arc;

use common::*;
use nalgebra::{DMatrix, DVector, SVector, Vector1, Vector2, Vector3, Vector4};
use sextant_core::linear::{
    ConjugateGradient, DenseCholesky, LinearSolver, SparseCholesky, SparseLdlt, SparseQr,
};
use sextant_core::symbols::{C, X};
use sextant_core::testing::{FactorCheckError, assert_jacobians, check_analytic, check_factor};
use sextant_core::{
    AutoDiff, Dogleg, Error, GaussNewton, Key, LevenbergMarquardt, Marginals, NoiseModel, Options,
    Problem, Residual, RobustKernel, RobustMode, Termination, check_jacobians,
};
use sextant_manifolds::{LieGroup, Manifold, Real, Se2, So3, lit};

fn solvers() -> Vec<(&'static str, Box<dyn LinearSolver>)> {
    vec![
        ("cholesky", Box::new(SparseCholesky::default())),
        ("ldlt", Box::new(SparseLdlt::default())),
        ("qr", Box::new(SparseQr::default())),
        ("dense", Box::new(DenseCholesky::default())),
        ("pcg", Box::new(ConjugateGradient::default())),
    ]
}

/// Runs `problem` (rebuilt by `make`) through the three optimisers and every solver.
fn all_optimizers(make: impl Fn() -> Problem, check: impl Fn(&str, &Problem)) {
    for (name, solver) in solvers() {
        let mut p = make();
        let s = LevenbergMarquardt::default()
            .with_linear_solver(solver)
            .optimize(&mut p)
            .unwrap();
        assert!(s.termination.converged(), "LM/{name}: {s}");
        check(&format!("LM/{name}"), &p);
    }
    let mut p = make();
    let s = Dogleg::default().optimize(&mut p).unwrap();
    assert!(s.termination.converged(), "dogleg: {s}");
    check("dogleg", &p);
    let mut p = make();
    let s = GaussNewton::default().optimize(&mut p).unwrap();
    assert!(s.termination.converged(), "GN: {s}");
    check("GN", &p);
}

/// One row of A x = b.
struct Row {
    a: Vector3<f64>,
    b: f64,
}

impl Residual<3, 1> for Row {
    type Vars = (Vector3<f64>,);
    fn residual<T: Real>(&self, (x,): (Vector3<T>,)) -> SVector<T, 1> {
        SVector::from([x.dot(&self.a.map(lit)) - lit(self.b)])
    }
}

fn linear_problem() -> (Problem, DMatrix<f64>, DVector<f64>, Vec<f64>) {
    let m = 12;
    let a = DMatrix::from_fn(m, 3, |i, j| {
        ((i * 7 + j * 3) as f64 * 0.37).sin() + if i % 3 == j { 2.0 } else { 0.0 }
    });
    let b = DVector::from_fn(m, |i, _| (i as f64 * 0.9).cos() * 3.0);
    let sigmas: Vec<f64> = (0..m).map(|i| 0.5 + 0.1 * i as f64).collect();
    let mut p = Problem::new();
    p.add_variable(X(0), Vector3::new(10.0, -10.0, 5.0));
    for i in 0..m {
        let row = Row {
            a: Vector3::new(a[(i, 0)], a[(i, 1)], a[(i, 2)]),
            b: b[i],
        };
        p.add_factor(
            AutoDiff::new([X(0)], row),
            NoiseModel::isotropic(1, sigmas[i]).unwrap(),
        )
        .unwrap();
    }
    (p, a, b, sigmas)
}

#[test]
fn linear_least_squares_matches_the_closed_form() {
    let (_, a, b, sigmas) = linear_problem();
    let w = DMatrix::from_diagonal(&DVector::from_iterator(
        sigmas.len(),
        sigmas.iter().map(|s| 1.0 / (s * s)),
    ));
    let normal = a.transpose() * &w * &a;
    let x_star = normal
        .clone()
        .cholesky()
        .unwrap()
        .solve(&(a.transpose() * &w * &b));
    all_optimizers(
        || linear_problem().0,
        |name, p| {
            let x = p.values().get::<Vector3<f64>>(X(0)).unwrap();
            assert!((x - &x_star).norm() < 1e-8, "{name}: {x} vs {x_star}");
        },
    );
    // the marginal covariance of a linear problem is (AᵀWA)⁻¹ exactly
    let (mut p, ..) = linear_problem();
    LevenbergMarquardt::default().optimize(&mut p).unwrap();
    let cov = Marginals::new(&p).unwrap().covariance(X(0)).unwrap();
    let expected = normal.try_inverse().unwrap();
    assert!((cov - &expected).amax() < 1e-12 * expected.amax());
}

/// Rosenbrock's function as least squares: r = (10(y − x²), 1 − x), minimum (1, 1).
struct Rosenbrock;
impl Residual<2, 2> for Rosenbrock {
    type Vars = (Vector2<f64>,);
    fn residual<T: Real>(&self, (v,): (Vector2<T>,)) -> SVector<T, 2> {
        SVector::from([lit::<T>(10.0) * (v.y - v.x * v.x), T::one() - v.x])
    }
}

#[test]
fn rosenbrock() {
    all_optimizers(
        || {
            let mut p = Problem::new();
            p.add_variable(X(0), Vector2::new(-1.2, 1.0));
            p.add_factor(AutoDiff::new([X(0)], Rosenbrock), NoiseModel::unit(2))
                .unwrap();
            p
        },
        |name, p| {
            let v = p.values().get::<Vector2<f64>>(X(0)).unwrap();
            assert!((v - Vector2::new(1.0, 1.0)).norm() < 1e-6, "{name}: {v}");
        },
    );
}

/// Powell's singular function (Moré, Garbow & Hillstrom 1981, problem 13): the minimum 0 at the
/// origin, where the Jacobian is singular.
struct Powell;
impl Residual<4, 4> for Powell {
    type Vars = (Vector4<f64>,);
    fn residual<T: Real>(&self, (x,): (Vector4<T>,)) -> SVector<T, 4> {
        let (a, b, c, d) = (x[0], x[1], x[2], x[3]);
        SVector::from([
            a + b * lit::<T>(10.0),
            (c - d) * lit::<T>(5f64.sqrt()),
            (b - c * lit::<T>(2.0)) * (b - c * lit::<T>(2.0)),
            (a - d) * (a - d) * lit::<T>(10f64.sqrt()),
        ])
    }
}

fn powell_problem() -> Problem {
    let mut p = Problem::new();
    p.add_variable(X(0), Vector4::new(3.0, -1.0, 0.0, 1.0));
    p.add_factor(AutoDiff::new([X(0)], Powell), NoiseModel::unit(4))
        .unwrap();
    p
}

#[test]
fn powell_singular_function() {
    let options = Options {
        function_tolerance: 1e-14,
        max_iterations: 500,
        ..Options::default()
    };
    let mut lm = powell_problem();
    LevenbergMarquardt::new(options.clone())
        .optimize(&mut lm)
        .unwrap();
    let mut dl = powell_problem();
    Dogleg::new(options).optimize(&mut dl).unwrap();
    for (name, p) in [("LM", lm), ("dogleg", dl)] {
        let x = *p.values().get::<Vector4<f64>>(X(0)).unwrap();
        assert!(x.norm() < 1e-2, "{name}: {x}");
        let mut r = [0.0; 4];
        let f = AutoDiff::new([X(0)], Powell);
        sextant_core::Factor::evaluate(&f, &[&x], &mut r, None).unwrap();
        assert!(r.iter().map(|v| v * v).sum::<f64>() < 1e-10, "{name}: cost");
    }
}

/// y = exp(m x + c), the curve-fitting example of Ceres, with exact data: two scalar variables
/// on every factor.
struct ExpPoint {
    x: f64,
    y: f64,
}
impl Residual<2, 1> for ExpPoint {
    type Vars = (Vector1<f64>, Vector1<f64>);
    fn residual<T: Real>(&self, (m, c): (Vector1<T>, Vector1<T>)) -> SVector<T, 1> {
        SVector::from([lit::<T>(self.y) - (m.x * lit::<T>(self.x) + c.x).exp()])
    }
}

#[test]
fn curve_fitting_recovers_the_curve() {
    let make = || {
        let mut p = Problem::new();
        p.add_variable(C(0), Vector1::new(0.0));
        p.add_variable(C(1), Vector1::new(0.0));
        for i in 0..50 {
            let x = i as f64 * 0.1;
            let f = ExpPoint {
                x,
                y: (0.3 * x + 0.1).exp(),
            };
            p.add_factor(AutoDiff::new([C(0), C(1)], f), NoiseModel::unit(1))
                .unwrap();
        }
        p
    };
    all_optimizers(make, |name, p| {
        let m = p.values().get::<Vector1<f64>>(C(0)).unwrap().x;
        let c = p.values().get::<Vector1<f64>>(C(1)).unwrap().x;
        assert!(
            (m - 0.3).abs() < 1e-8 && (c - 0.1).abs() < 1e-8,
            "{name}: {m} {c}"
        );
    });
}

#[test]
fn se2_pose_graph_recovers_the_truth() {
    for analytic in [false, true] {
        all_optimizers(
            || pose_graph(16, analytic).0,
            |name, p| {
                let (_, truth) = pose_graph(16, analytic);
                for (i, t) in truth.iter().enumerate() {
                    let x = p.values().get::<Se2>(Key::new('x', i as u64)).unwrap();
                    assert!(x.minus(t).norm() < 1e-7, "{name}: pose {i}");
                }
            },
        );
    }
}

#[test]
fn so3_rotation_averaging_recovers_the_truth() {
    let n = 12;
    let truth: Vec<So3> = (0..n)
        .map(|i| {
            let t = i as f64;
            So3::exp(&Vector3::new(
                (t * 0.7).sin() * 2.0,
                (t * 1.3).cos(),
                t * 0.4 - 2.0,
            ))
        })
        .collect();
    let mut p = Problem::new();
    for (i, r) in truth.iter().enumerate() {
        let d = i as f64;
        let guess = if i == 0 {
            *r
        } else {
            r.plus(&Vector3::new(0.2 * d.sin(), -0.25, 0.1 * d.cos()))
        };
        p.add_variable(X(i as u64), guess);
    }
    for i in 0..n {
        for j in [(i + 1) % n, (i + 3) % n] {
            let z = truth[i].inverse().compose(&truth[j]);
            p.add_factor(
                AutoDiff::new([X(i as u64), X(j as u64)], BetweenSo3 { z }),
                NoiseModel::isotropic(3, 0.01).unwrap(),
            )
            .unwrap();
        }
    }
    p.set_constant(X(0), true).unwrap();
    let s = LevenbergMarquardt::default().optimize(&mut p).unwrap();
    assert!(s.final_cost < 1e-12, "{s}");
    for (i, r) in truth.iter().enumerate() {
        let x = p.values().get::<So3>(X(i as u64)).unwrap();
        assert!(x.minus(r).norm() < 1e-8, "rotation {i}");
    }
}

/// The dense information matrix JᵀJ assembled from every factor's whitened Jacobian.
fn dense_information(p: &Problem, keys: &[Key]) -> DMatrix<f64> {
    let dims: Vec<usize> = keys
        .iter()
        .map(|&k| p.values().get_dyn(k).unwrap().tangent_dim())
        .collect();
    let offsets: Vec<usize> = dims
        .iter()
        .scan(0, |acc, d| {
            let o = *acc;
            *acc += d;
            Some(o)
        })
        .collect();
    let n: usize = dims.iter().sum();
    let mut h = DMatrix::zeros(n, n);
    for id in p.factor_ids() {
        let f = p.factor(id).unwrap();
        let check = check_jacobians(f, p.values()).unwrap();
        let r = p.noise(id).unwrap().sqrt_information();
        let j = &r * &check.analytic;
        let mut cols = Vec::new();
        for k in f.keys() {
            let pos = keys.iter().position(|x| x == k);
            let d = p.values().get_dyn(*k).unwrap().tangent_dim();
            for c in 0..d {
                cols.push(pos.map(|b| offsets[b] + c));
            }
        }
        for (a, ca) in cols.iter().enumerate() {
            for (b, cb) in cols.iter().enumerate() {
                if let (Some(ca), Some(cb)) = (ca, cb) {
                    h[(*ca, *cb)] += j.column(a).dot(&j.column(b));
                }
            }
        }
    }
    h
}

#[test]
fn marginals_match_the_dense_inverse() {
    let (mut p, _) = pose_graph(10, true);
    LevenbergMarquardt::default().optimize(&mut p).unwrap();
    let free: Vec<Key> = (1..10).map(|i| Key::new('x', i)).collect();
    let cov = dense_information(&p, &free).try_inverse().unwrap();
    let mut m = Marginals::new(&p).unwrap();
    let c3 = m.covariance(free[2]).unwrap();
    assert!((&c3 - cov.view((6, 6), (3, 3))).amax() < 1e-10 * cov.amax());
    let joint = m.joint_covariance(&[free[7], free[1]]).unwrap();
    let idx: Vec<usize> = (21..24).chain(3..6).collect();
    let expected = DMatrix::from_fn(6, 6, |i, j| cov[(idx[i], idx[j])]);
    assert!((joint - expected).amax() < 1e-10 * cov.amax());
    assert!(matches!(
        m.covariance(Key::new('x', 0)),
        Err(Error::NotOptimised(_))
    ));
}

/// b − a − z over two points of the plane: a linear factor.
struct Offset {
    z: Vector2<f64>,
}

impl Residual<4, 2> for Offset {
    type Vars = (Vector2<f64>, Vector2<f64>);
    fn residual<T: Real>(&self, (a, b): (Vector2<T>, Vector2<T>)) -> SVector<T, 2> {
        b - a - self.z.map(lit::<T>)
    }
}

#[test]
fn compatibility_is_the_rise_of_the_optimum_a_factor_would_cause() {
    // A chain x0 (constant) → x1 → x2 → x3 of offsets, and a closure x3 − x0 that disagrees
    // with it. The problem is linear, so D² is the exact rise of the optimum's χ².
    let chain = || {
        let mut p = Problem::new();
        for i in 0..4 {
            p.add_variable(X(i), Vector2::new(0.3 * i as f64, -0.1));
        }
        p.set_constant(X(0), true).unwrap();
        for (i, (x, y, s)) in (0u64..).zip([(1.0, 0.2, 0.5), (0.9, -0.1, 0.3), (1.2, 0.4, 0.7)]) {
            let noise = NoiseModel::from_sigmas(&[s, 2.0 * s]).unwrap();
            let f = AutoDiff::new(
                [X(i), X(i + 1)],
                Offset {
                    z: Vector2::new(x, y),
                },
            );
            p.add_factor(f, noise).unwrap();
        }
        p
    };
    let closure = || {
        AutoDiff::new(
            [X(0), X(3)],
            Offset {
                z: Vector2::new(4.1, -0.9),
            },
        )
    };
    let noise = NoiseModel::from_sigmas(&[0.2, 0.4]).unwrap();
    let (mut without, mut with) = (chain(), chain());
    GaussNewton::default().optimize(&mut without).unwrap();
    let before = without.evaluate(RobustMode::Triggs).unwrap().chi2;
    let mut marginals = Marginals::new(&without).unwrap();
    let id = without.add_factor(closure(), noise.clone()).unwrap();
    let d2 = marginals.compatibility(&without, id).unwrap();
    with.add_factor(closure(), noise).unwrap();
    GaussNewton::default().optimize(&mut with).unwrap();
    let after = with.evaluate(RobustMode::Triggs).unwrap().chi2;
    assert!(d2 > 1.0, "the closure disagrees: D² {d2}");
    assert!(
        (d2 - (after - before)).abs() < 1e-9 * after,
        "D² {d2} against the rise {}",
        after - before
    );
    assert!(matches!(
        marginals.compatibility(&without, sextant_core::FactorId(99)),
        Err(Error::MissingFactor(99))
    ));
}

#[test]
fn autodiff_matches_the_analytic_jacobian() {
    let (p, _) = pose_graph(8, false);
    for id in p.factor_ids() {
        assert_jacobians(p.factor(id).unwrap(), p.values(), 1e-8);
    }
    let a = Se2::new(1.0, 2.0, 0.4);
    let b = Se2::new(-0.5, 1.0, 2.9);
    let f = AutoDiff::new(
        [X(0), X(1)],
        BetweenSe2 {
            z: Se2::new(0.3, 0.1, -0.2),
            analytic: true,
        },
    );
    let (r_dual, _) = f.dual_jacobian(&(a, b));
    let (r_an, _) = f.inner().analytic(&(a, b)).unwrap();
    assert!((r_dual - r_an).norm() < 1e-14);
    check_analytic(&f, &(a, b), 1e-12).unwrap();
    // a wrong analytic Jacobian is caught, by both checks
    let wrong = AutoDiff::new([X(0), X(1)], WrongJacobian);
    let err = check_analytic(&wrong, &(a, b), 1e-6).unwrap_err();
    let FactorCheckError::Mismatch(m) = &err else {
        panic!("{err}")
    };
    assert_eq!(m.reference, "dual");
    let mut v = sextant_core::Values::new();
    v.insert(X(0), a);
    v.insert(X(1), b);
    let err = check_factor(&wrong, &v, 1e-6).unwrap_err();
    let FactorCheckError::Mismatch(m) = &err else {
        panic!("{err}")
    };
    assert_eq!((m.reference, m.row, m.column), ("numeric", 0, 3), "{err}");
}

/// b − a on the translations, with ∂/∂b's first column doubled.
struct WrongJacobian;
impl Residual<6, 2> for WrongJacobian {
    type Vars = (Se2, Se2);
    fn residual<T: Real>(&self, (a, b): (Se2<T>, Se2<T>)) -> SVector<T, 2> {
        b.translation() - a.translation()
    }
    fn analytic(
        &self,
        vars: &(Se2, Se2),
    ) -> Option<(SVector<f64, 2>, nalgebra::SMatrix<f64, 2, 6>)> {
        let (r, mut j) = AutoDiff::new([X(0), X(1)], WrongJacobian).dual_jacobian(vars);
        j[(0, 3)] *= 2.0;
        Some((r, j))
    }
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let run = |threads| {
        let (mut p, _) = pose_graph(400, false);
        let options = Options {
            num_threads: threads,
            ..Options::default()
        };
        let s = LevenbergMarquardt::new(options).optimize(&mut p).unwrap();
        let poses: Vec<[f64; 3]> = (0..400)
            .map(|i| p.values().get::<Se2>(Key::new('x', i)).unwrap().to_xyt())
            .collect();
        (
            s.iterations.iter().map(|r| r.cost).collect::<Vec<_>>(),
            poses,
        )
    };
    assert_eq!(run(1), run(2));
}

/// A residual that is NaN for negative x.
struct Sqrt;
impl Residual<1, 1> for Sqrt {
    type Vars = (Vector1<f64>,);
    fn residual<T: Real>(&self, (x,): (Vector1<T>,)) -> SVector<T, 1> {
        SVector::from([x.x.sqrt()])
    }
}

#[test]
fn non_finite_residuals_name_the_factor() {
    let mut p = Problem::new();
    p.add_variable(X(4), Vector1::new(-1.0));
    p.add_factor(AutoDiff::new([X(4)], Sqrt), NoiseModel::unit(1))
        .unwrap();
    let err = LevenbergMarquardt::default().optimize(&mut p).unwrap_err();
    assert!(
        matches!(&err, Error::NonFinite { keys, what: "residual", .. } if keys == &vec![X(4)]),
        "{err}"
    );
    assert!(err.to_string().contains("Sqrt"), "{err}");
}

#[test]
fn gauge_freedom_is_reported_and_damped() {
    let (mut p, truth) = pose_graph(8, true);
    p.set_constant(Key::new('x', 0), false).unwrap();
    assert_eq!(p.gauge_warnings().len(), 1);
    let err = GaussNewton::default().optimize(&mut p).unwrap_err();
    assert!(matches!(err, Error::Indefinite { .. }), "{err}");
    assert!(err.to_string().contains("gauge"), "{err}");
    assert!(matches!(Marginals::new(&p), Err(Error::Indefinite { .. })));
    // LM damps the singular direction and still closes the loop: relative poses are right
    let s = LevenbergMarquardt::default().optimize(&mut p).unwrap();
    assert!(s.final_cost < 1e-12, "{s}");
    let x0 = *p.values().get::<Se2>(Key::new('x', 0)).unwrap();
    let x5 = *p.values().get::<Se2>(Key::new('x', 5)).unwrap();
    let rel = x0
        .inverse()
        .compose(&x5)
        .minus(&truth[0].inverse().compose(&truth[5]));
    assert!(rel.norm() < 1e-7);
    p.add_factor(
        AutoDiff::new([Key::new('x', 0)], PriorSe2 { z: truth[0] }),
        NoiseModel::unit(3),
    )
    .unwrap();
    assert!(p.gauge_warnings().is_empty());
}

#[test]
fn problem_bookkeeping() {
    let (mut p, truth) = pose_graph(8, true);
    assert_eq!(p.components().len(), 1);
    p.add_variable(Key::new('y', 0), Vector2::new(1.0, 1.0));
    assert_eq!(p.components().len(), 2);
    // a constant variable stays put; an unobserved one too
    let s = LevenbergMarquardt::default().optimize(&mut p).unwrap();
    assert_eq!(*p.values().get::<Se2>(Key::new('x', 0)).unwrap(), truth[0]);
    assert_eq!(
        p.values().get::<Vector2<f64>>(Key::new('y', 0)).unwrap().x,
        1.0
    );
    assert_eq!(s.variables.0, 7);
    let removed = p.remove_variable(Key::new('x', 3)).unwrap();
    assert_eq!(removed, 2);
    assert_eq!(p.num_factors(), 10 - 2); // the two on x3 went with it
    let bad = AutoDiff::new(
        [X(9), X(9)],
        BetweenSe2 {
            z: truth[0],
            analytic: true,
        },
    );
    assert!(matches!(
        p.add_factor(bad, NoiseModel::unit(3)),
        Err(Error::InvalidKeys { .. })
    ));
    let f = AutoDiff::new([Key::new('x', 1)], PriorSe2 { z: truth[1] });
    assert!(matches!(
        p.add_factor(f, NoiseModel::unit(2)),
        Err(Error::NoiseDimension {
            noise: 2,
            residual: 3,
            ..
        })
    ));
    let missing = AutoDiff::new(
        [Key::new('x', 1), Key::new('x', 3)],
        BetweenSe2 {
            z: truth[0],
            analytic: true,
        },
    );
    p.add_factor(missing, NoiseModel::unit(3)).unwrap();
    assert!(matches!(
        LevenbergMarquardt::default().optimize(&mut p),
        Err(Error::MissingKey(_))
    ));
}

#[test]
fn observer_sees_every_iteration_and_can_stop() {
    let (mut p, _) = pose_graph(16, true);
    let seen = Arc::new(std::sync::Mutex::new(Vec::new()));
    let log = seen.clone();
    let s = LevenbergMarquardt::default()
        .with_observer(move |r| {
            log.lock().unwrap().push(r.cost);
            r.iteration < 2
        })
        .optimize(&mut p)
        .unwrap();
    assert_eq!(s.termination, Termination::UserRequested);
    assert_eq!(seen.lock().unwrap().len(), 2);
    assert_eq!(s.iterations.len(), 2);
    assert!(s.iterations[0].cost < s.initial_cost);
}

/// Cauchy's loss ρ(s) = log(1 + s).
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

#[test]
fn a_robust_kernel_rejects_an_outlier() {
    let (mut p, truth) = pose_graph(16, true);
    // a false loop closure 3 m and 90° off
    let z = truth[2]
        .inverse()
        .compose(&truth[11])
        .compose(&Se2::new(3.0, 0.0, 1.57));
    let f = AutoDiff::new(
        [Key::new('x', 2), Key::new('x', 11)],
        BetweenSe2 { z, analytic: true },
    );
    let noise = NoiseModel::from_sigmas(&[0.1, 0.1, 0.05]).unwrap();
    let id = p.add_robust_factor(f, noise, Arc::new(Cauchy)).unwrap();
    let s = LevenbergMarquardt::default().optimize(&mut p).unwrap();
    let err = |p: &Problem| {
        (0..16)
            .map(|i| {
                p.values()
                    .get::<Se2>(Key::new('x', i))
                    .unwrap()
                    .minus(&truth[i as usize])
                    .norm()
            })
            .fold(0.0, f64::max)
    };
    let robust_err = err(&p);
    // the outlier is the one factor the kernel down-weights
    let weights = p.kernel_weights().unwrap();
    assert_eq!(weights.len(), p.num_factors());
    for (f, w) in &weights {
        if *f == id {
            assert!(*w < 1e-3, "outlier weight {w}");
        } else {
            assert_eq!(*w, 1.0);
        }
    }
    assert!(p.kernel(id).is_some());
    // with its weight the outlier barely informs the marginals; counted in full, it does
    let trace = |mode| {
        let mut m = Marginals::with_robust_mode(&p, mode).unwrap();
        m.covariance(Key::new('x', 11)).unwrap().trace()
    };
    let (triggs, ignored) = (trace(RobustMode::Triggs), trace(RobustMode::Ignore));
    assert_eq!(
        triggs,
        Marginals::new(&p)
            .unwrap()
            .covariance(Key::new('x', 11))
            .unwrap()
            .trace()
    );
    assert!(ignored < 0.9 * triggs, "{ignored} vs {triggs}");
    p.set_kernel(id, None).unwrap();
    assert!(p.kernel(id).is_none());
    LevenbergMarquardt::default().optimize(&mut p).unwrap();
    assert!(robust_err < 0.05, "robust error {robust_err}: {s}");
    assert!(
        err(&p) > 5.0 * robust_err,
        "L2 error {} vs {robust_err}",
        err(&p)
    );
}
