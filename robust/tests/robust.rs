#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Every wrapper's Jacobian against central differences, and every method on a small SE(2)
//! graph with false loop closures, against the outlier-free optimum.

use sextant_core::Optimizer as _;
use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use sextant_core::testing::{assert_jacobians, check_factor};
use sextant_core::{
    Dogleg, FactorId, GaussNewton, Key, LevenbergMarquardt, NoiseModel, Problem, Values,
};
use sextant_factors::{Between, G2oChart};
use sextant_manifolds::{LieGroup, Se2, Se3};
use sextant_robust::{
    Attached, Cauchy, ClosedFormDce, Dce, FullDce, Gnc, GncLoss, GncOptions, Huber, MaxMixture,
    Robustify, SwitchFunction, Switchable, attach, covariance_variable, full_covariance_variable,
};

fn x(i: u64) -> Key {
    Key::new('x', i)
}

fn full_noise3() -> NoiseModel {
    let info = DMatrix::from_row_slice(3, 3, &[40.0, 3.0, 1.0, 3.0, 30.0, -2.0, 1.0, -2.0, 90.0]);
    NoiseModel::from_information(info).unwrap()
}

fn full_noise6() -> NoiseModel {
    let mut info = DMatrix::<f64>::identity(6, 6) * 20.0;
    for i in 0..5 {
        info[(i, i + 1)] = 1.5;
        info[(i + 1, i)] = 1.5;
    }
    NoiseModel::from_information(info).unwrap()
}

fn se2_values() -> (Values, Se2) {
    let mut v = Values::new();
    v.insert(x(0), Se2::new(0.3, -1.2, 0.4));
    v.insert(x(1), Se2::new(1.9, 0.7, 2.1));
    (v, Se2::new(1.0, 2.0, 1.0))
}

fn se3_values() -> (Values, Se3) {
    let mut v = Values::new();
    v.insert(
        x(0),
        Se3::identity().plus(&nalgebra::SVector::<f64, 6>::from([
            0.3, -0.2, 0.5, 0.2, -0.4, 0.1,
        ])),
    );
    v.insert(
        x(1),
        Se3::identity().plus(&nalgebra::SVector::<f64, 6>::from([
            1.3, 0.8, -0.5, 0.9, 0.3, -1.1,
        ])),
    );
    (
        v,
        Se3::identity().plus(&nalgebra::SVector::<f64, 6>::from([
            0.1, 0.2, 0.3, 0.1, 0.2, 0.3,
        ])),
    )
}

use sextant_manifolds::Manifold;

#[test]
fn switchable_jacobians() {
    let (mut v, z) = se2_values();
    for (function, s) in [
        (SwitchFunction::Linear, 0.6),
        (SwitchFunction::Sigmoid, 1.3),
    ] {
        v.insert(Key::new('s', 0), function.variable(s));
        let f = Switchable::new(
            Between::with_chart(x(0), x(1), z, G2oChart),
            Key::new('s', 0),
            function,
        );
        let c = check_factor(&f, &v, 1e-6).unwrap();
        assert_ne!(c.analytic.column(6).amax(), 0.0);
    }
    let (mut v, z) = se3_values();
    v.insert(Key::new('s', 0), SwitchFunction::Linear.variable(0.3));
    let f = Switchable::new(
        Between::with_chart(x(0), x(1), z, G2oChart),
        Key::new('s', 0),
        SwitchFunction::Linear,
    );
    assert_jacobians(&f, &v, 1e-6);
}

#[test]
fn dce_jacobians() {
    let c = Key::new('c', 0);
    let (mut v, z) = se2_values();
    let mut w = covariance_variable(3);
    w = w.plus(&DVector::from_vec(vec![0.4, 1.1, 0.05]));
    v.insert(c, w);
    let f = Dce::new(
        Between::with_chart(x(0), x(1), z, G2oChart),
        full_noise3(),
        c,
    )
    .unwrap();
    assert_jacobians(&f, &v, 1e-6);
    let g =
        ClosedFormDce::new(Between::with_chart(x(0), x(1), z, G2oChart), full_noise3()).unwrap();
    assert_jacobians(&g, &v, 1e-6);

    let full = Key::new('c', 1);
    let mut p = full_covariance_variable(3);
    p.copy_from_slice(&[0.4, -0.7, 0.2, 0.3, -0.5, 0.25]);
    v.insert(full, p);
    let f = FullDce::new(
        Between::with_chart(x(0), x(1), z, G2oChart),
        full_noise3(),
        full,
    )
    .unwrap();
    assert_jacobians(&f, &v, 1e-6);
    let cov = sextant_robust::covariance::full_covariance(
        v.get::<DVector<f64>>(full).unwrap().as_slice(),
        &full_noise3(),
    );
    assert!(
        cov.clone().cholesky().is_some()
            && cov.determinant()
                >= full_noise3()
                    .information()
                    .try_inverse()
                    .unwrap()
                    .determinant()
    );

    let (mut v, z) = se3_values();
    v.insert(
        c,
        covariance_variable(6).plus(&DVector::from_element(6, 0.3)),
    );
    let f = Dce::new(
        Between::with_chart(x(0), x(1), z, G2oChart),
        full_noise6(),
        c,
    )
    .unwrap();
    assert_jacobians(&f, &v, 1e-6);
}

/// Both branches of the max-mixture: the measurement's own Gaussian near the truth, the null
/// hypothesis far from it.
#[test]
fn max_mixture_jacobians_on_both_components() {
    let (v, _) = se2_values();
    let truth = v
        .get::<Se2>(x(0))
        .unwrap()
        .inverse()
        .compose(v.get::<Se2>(x(1)).unwrap());
    let near = truth.compose(&Se2::new(0.05, -0.02, 0.01));
    let far = truth.compose(&Se2::new(3.0, 2.0, 1.0));
    for (z, want) in [(near, 0), (far, 1)] {
        let f = MaxMixture::with_null_hypothesis(
            Between::with_chart(x(0), x(1), z, G2oChart),
            full_noise3(),
            0.01,
            1e-3,
        )
        .unwrap();
        let vars: Vec<_> = [x(0), x(1)]
            .iter()
            .map(|k| v.get_dyn(*k).unwrap())
            .collect();
        assert_eq!(f.active(&vars).unwrap(), want);
        assert_jacobians(&f, &v, 1e-6);
    }
}

/// A circle driven three times (20 poses a lap), loop closures between laps, and `outliers`
/// false loop closures between poses far apart claiming to be close.
/// Measurement noise (x, y, θ) of odometry and of loop closures.
const SIGMA: [f64; 3] = [0.01, 0.01, 0.001];
const SIGMA_LOOP: [f64; 3] = [0.3, 0.3, 0.05];

struct Graph {
    truth: Vec<Se2>,
    odometry: Vec<(u64, u64, Se2)>,
    loops: Vec<(u64, u64, Se2, bool)>,
}

fn graph(outliers: usize, seed: u64) -> Graph {
    let n = 60;
    let truth: Vec<Se2> = (0..n)
        .map(|k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / 20.0;
            Se2::new(
                5.0 * a.cos(),
                5.0 * a.sin(),
                a + std::f64::consts::FRAC_PI_2,
            )
        })
        .collect();
    let mut rng = StdRng::seed_from_u64(seed);
    let (sx, st) = (
        Normal::new(0.0, SIGMA[0]).unwrap(),
        Normal::new(0.0, SIGMA[2]).unwrap(),
    );
    let noisy = |z: Se2, rng: &mut StdRng| {
        z.compose(&Se2::new(sx.sample(rng), sx.sample(rng), st.sample(rng)))
    };
    let rel = |i: usize, j: usize| truth[i].inverse().compose(&truth[j]);
    let odometry = (0..n - 1)
        .map(|i| (i as u64, i as u64 + 1, noisy(rel(i, i + 1), &mut rng)))
        .collect();
    // Loop closures are drawn with a third of their stated σ: front-ends overstate their
    // covariance, as in the standard datasets (M3500's loop closures end at χ² ≪ 1).
    let (lx, lt) = (
        Normal::new(0.0, SIGMA_LOOP[0] / 3.0).unwrap(),
        Normal::new(0.0, SIGMA_LOOP[2] / 3.0).unwrap(),
    );
    let mut loops: Vec<_> = (0..n - 20)
        .step_by(2)
        .map(|i| {
            let z = rel(i, i + 20).compose(&Se2::new(
                lx.sample(&mut rng),
                lx.sample(&mut rng),
                lt.sample(&mut rng),
            ));
            (i as u64, i as u64 + 20, z, false)
        })
        .collect();
    let (m, a) = (
        Normal::new(0.0, 0.3).unwrap(),
        Normal::new(0.0, 10f64.to_radians()).unwrap(),
    );
    let mut added = 0;
    while added < outliers {
        let i = rand::RngExt::random_range(&mut rng, 0..n);
        let j = rand::RngExt::random_range(&mut rng, 0..n);
        // Far apart on the circle, so the claim "0.3 m apart" is false.
        let lap = (i as i64 - j as i64).rem_euclid(20);
        if (4..=16).contains(&lap) {
            loops.push((
                i as u64,
                j as u64,
                Se2::new(m.sample(&mut rng), m.sample(&mut rng), a.sample(&mut rng)),
                true,
            ));
            added += 1;
        }
    }
    Graph {
        truth,
        odometry,
        loops,
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Method {
    L2,
    Huber,
    Dcs,
    Sc,
    ScSigmoid,
    Dce,
    ClosedFormDce,
    MaxMixture,
    GncTls,
    GncGm,
}

struct Built {
    problem: Problem,
    /// The loop closures' ids.
    loops: Vec<FactorId>,
    /// Their handles (none for least squares).
    attached: Vec<Attached>,
}

fn info() -> NoiseModel {
    NoiseModel::from_sigmas(&SIGMA).unwrap()
}

fn loop_info() -> NoiseModel {
    NoiseModel::from_sigmas(&SIGMA_LOOP).unwrap()
}

impl Method {
    /// What the method attaches to a loop closure; `None` for least squares.
    fn robustify(self) -> Option<Robustify> {
        Some(match self {
            Method::L2 => return None,
            Method::GncTls | Method::GncGm => Robustify::Gnc,
            Method::Huber => Robustify::kernel(Huber { k: 1.0 }),
            Method::Dcs => Robustify::dcs(1.0),
            Method::Sc => Robustify::switchable(SwitchFunction::Linear),
            Method::ScSigmoid => Robustify::switchable(SwitchFunction::Sigmoid),
            Method::Dce => Robustify::dce(),
            Method::ClosedFormDce => Robustify::ClosedFormDce,
            Method::MaxMixture => Robustify::null_hypothesis(0.01, 1e-4),
        })
    }
}

fn build(g: &Graph, method: Method) -> Built {
    let mut p = Problem::new();
    let mut pose = g.truth[0];
    p.add_variable(x(0), pose);
    for &(i, j, z) in &g.odometry {
        pose = pose.compose(&z);
        p.add_variable(x(j), pose);
        p.add_factor(Between::with_chart(x(i), x(j), z, G2oChart), info())
            .unwrap();
    }
    p.set_constant(x(0), true).unwrap();
    let (mut loops, mut attached) = (Vec::new(), Vec::new());
    for &(i, j, z, _) in &g.loops {
        let f = Box::new(Between::with_chart(x(i), x(j), z, G2oChart));
        match method.robustify() {
            None => loops.push(p.add_entry(f, loop_info(), None).unwrap()),
            Some(r) => {
                let a = attach(&mut p, &r, f, loop_info()).unwrap();
                loops.push(a.id());
                attached.push(a);
            }
        }
    }
    Built {
        problem: p,
        loops,
        attached,
    }
}

/// Largest position difference between the solution and `reference`.
fn max_error(p: &Problem, reference: &[Se2]) -> f64 {
    reference
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let e = p.values().get::<Se2>(x(i as u64)).unwrap();
            (e.translation() - r.translation()).norm()
        })
        .fold(0.0, f64::max)
}

fn solve(b: &mut Built, method: Method) {
    match method {
        Method::GncTls | Method::GncGm => {
            let loss = if method == Method::GncTls {
                GncLoss::TruncatedLeastSquares
            } else {
                GncLoss::GemanMcClure
            };
            let options = GncOptions {
                loss,
                ..Default::default()
            };
            let mut gnc =
                Gnc::attached(LevenbergMarquardt::default(), &b.attached, options).unwrap();
            let merged = gnc.optimize(&mut b.problem).unwrap();
            let report = gnc.report().unwrap();
            assert!(report.converged, "{method:?} did not converge");
            let iterations: usize = gnc.rounds().iter().map(|s| s.iterations.len()).sum();
            assert_eq!(merged.iterations.len(), iterations);
        }
        _ => {
            let mut lm = LevenbergMarquardt::default();
            if method == Method::Dce {
                // The covariance variables enter through exp(v²), flat at their start: the
                // undamped first steps of the default overshoot there (1.34 m off), so DCE
                // is solved with the damping on from the start.
                lm.initial_lambda = 1e-6;
                lm.collapse_lambda = 0.0;
            }
            let s = lm.optimize(&mut b.problem).unwrap();
            assert!(s.termination.converged(), "{method:?}: {s}");
        }
    }
}

fn clean_optimum(g: &Graph) -> Vec<Se2> {
    let clean = Graph {
        truth: g.truth.clone(),
        odometry: g.odometry.clone(),
        loops: g.loops.iter().filter(|l| !l.3).copied().collect(),
    };
    let mut b = build(&clean, Method::L2);
    solve(&mut b, Method::L2);
    (0..g.truth.len())
        .map(|i| *b.problem.values().get::<Se2>(x(i as u64)).unwrap())
        .collect()
}

/// L2 is bent by 12 false loop closures; every robust method lands within 5 cm of the
/// outlier-free optimum, and with no outliers stays within 5 cm of it (σ of a loop closure:
/// 0.3 m).
#[test]
fn robust_methods_reject_false_loop_closures() {
    let g = graph(12, 7);
    let reference = clean_optimum(&g);
    let mut l2 = build(&g, Method::L2);
    solve(&mut l2, Method::L2);
    let bent = max_error(&l2.problem, &reference);
    assert!(bent > 0.5, "the outliers should bend L2 ({bent} m)");
    for method in [
        Method::Dcs,
        Method::Sc,
        Method::ScSigmoid,
        Method::Dce,
        Method::ClosedFormDce,
        Method::MaxMixture,
        Method::GncTls,
        Method::GncGm,
    ] {
        let mut b = build(&g, method);
        solve(&mut b, method);
        let e = max_error(&b.problem, &reference);
        assert!(
            e < 0.05,
            "{method:?}: {e} m from the outlier-free optimum (L2: {bent} m)"
        );
    }
    // Huber is convex: it limits the damage (here by an order of magnitude).
    let mut h = build(&g, Method::Huber);
    solve(&mut h, Method::Huber);
    let e = max_error(&h.problem, &reference);
    assert!(e < 0.1 * bent, "Huber {e} vs L2 {bent}");

    let clean = graph(0, 7);
    let reference = clean_optimum(&clean);
    for method in [
        Method::Dcs,
        Method::Sc,
        Method::Dce,
        Method::MaxMixture,
        Method::GncTls,
    ] {
        let mut b = build(&clean, method);
        solve(&mut b, method);
        let e = max_error(&b.problem, &reference);
        assert!(e < 0.05, "{method:?} on clean data: {e} m");
    }
}

/// Switches of outliers end below 0.5 and those of inliers above.
#[test]
fn switches_identify_the_outliers() {
    let g = graph(12, 3);
    let mut b = build(&g, Method::Sc);
    solve(&mut b, Method::Sc);
    for (k, (l, a)) in g.loops.iter().zip(&b.attached).enumerate() {
        let key = a.switch().unwrap();
        let s = b
            .problem
            .values()
            .get::<nalgebra::Vector1<f64>>(key)
            .unwrap()
            .x;
        assert_eq!(a.scale(&b.problem).unwrap(), s);
        assert_eq!(s < 0.5, l.3, "loop {k} ({}, {}) switch {s}", l.0, l.1);
        assert_eq!(a.rejected(&b.problem).unwrap(), l.3);
    }
}

/// DCS in the paper's form converges under Gauss-Newton, Levenberg-Marquardt and Dogleg,
/// with and without outliers, to the same solution.
#[test]
fn dcs_converges_under_every_optimiser() {
    for outliers in [0, 12] {
        let g = graph(outliers, 11);
        let reference = clean_optimum(&g);
        let mut gn = build(&g, Method::Dcs);
        let s = GaussNewton::default().optimize(&mut gn.problem).unwrap();
        assert!(s.termination.converged(), "GN: {s}");
        let mut dl = build(&g, Method::Dcs);
        let s = Dogleg::default().optimize(&mut dl.problem).unwrap();
        assert!(s.termination.converged(), "Dogleg: {s}");
        let mut lm = build(&g, Method::Dcs);
        let s = LevenbergMarquardt::default()
            .optimize(&mut lm.problem)
            .unwrap();
        assert!(s.termination.converged(), "LM: {s}");
        assert!(s.iterations.len() > 1, "LM must move off the initial guess");
        for (name, b) in [("GN", &gn), ("Dogleg", &dl), ("LM", &lm)] {
            let e = max_error(&b.problem, &reference);
            assert!(e < 0.05, "{name} with {outliers} outliers: {e} m");
        }
    }
}

/// A Cauchy kernel is an M-estimator like the others: a quick check that kernels plug in.
#[test]
fn kernels_plug_into_the_problem() {
    let g = graph(0, 5);
    let mut b = build(&g, Method::L2);
    for &id in &b.loops {
        b.problem
            .set_kernel(id, Some(Arc::new(Cauchy { k: 2.0 })))
            .unwrap();
    }
    solve(&mut b, Method::L2);
    assert!(max_error(&b.problem, &clean_optimum(&g)) < 0.05);
}
