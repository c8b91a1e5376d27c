#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The attach API on every method: an inlier and an outlier measurement of a point held at
//! the origin, and what each handle reports about them.

use nalgebra::{DVector, Vector1, Vector2};
use sextant_core::{LevenbergMarquardt, NoiseModel, Optimizer, Problem, symbols::X};
use sextant_factors::Prior;
use sextant_robust::{
    Attached, CovarianceForm, GemanMcClure, Gnc, GncOptions, RobustError, RobustMethod, Robustify,
    SwitchFunction, add_switch, attach,
};

/// σ of both measurements: the inlier is 0.5 σ off (χ² 0.25), the outlier 50 σ (χ² 2500).
const SIGMA: f64 = 0.1;
const INLIER: [f64; 2] = [0.05, 0.0];
const OUTLIER: [f64; 2] = [5.0, 0.0];

fn noise() -> NoiseModel {
    NoiseModel::isotropic(2, SIGMA).unwrap()
}

fn measurement(at: [f64; 2]) -> Box<Prior<Vector2<f64>>> {
    Box::new(Prior::new(X(0), Vector2::from(at)))
}

/// A point held at the origin and its two measurements under `method`.
fn problem(method: &Robustify) -> (Problem, Attached, Attached) {
    let mut p = Problem::new();
    p.add_variable(X(0), Vector2::new(0.0, 0.0));
    p.set_constant(X(0), true).unwrap();
    let inlier = attach(&mut p, method, measurement(INLIER), noise()).unwrap();
    let outlier = attach(&mut p, method, measurement(OUTLIER), noise()).unwrap();
    (p, inlier, outlier)
}

/// Solves the auxiliary variables (switches, covariances) with damping on from the start
/// (they enter through exp(v²) or ψ, flat at their start).
fn solve(p: &mut Problem) {
    let mut lm = LevenbergMarquardt::default();
    lm.initial_lambda = 1e-6;
    lm.collapse_lambda = 0.0;
    let s = lm.optimize(p).unwrap();
    assert!(s.termination.converged(), "{s}");
}

fn verdicts(p: &Problem, inlier: &Attached, outlier: &Attached) -> (f64, f64) {
    assert!(!inlier.rejected(p).unwrap());
    assert!(outlier.rejected(p).unwrap());
    (inlier.scale(p).unwrap(), outlier.scale(p).unwrap())
}

#[test]
fn kernel_scale_is_the_root_of_the_weight() {
    let (p, inlier, outlier) = problem(&Robustify::dcs(1.0));
    let (i, o) = verdicts(&p, &inlier, &outlier);
    assert_eq!(i, 1.0);
    // DCS: s = 2Φ/(Φ + χ²).
    assert!((o - 2.0 / 2501.0).abs() < 1e-12, "{o}");
    let (p, inlier, outlier) = problem(&Robustify::kernel(GemanMcClure { k: 1.0 }));
    let (i, o) = verdicts(&p, &inlier, &outlier);
    // Geman-McClure: √ρ′ = k²/(k² + χ²).
    assert!((i - 1.0 / 1.25).abs() < 1e-12, "{i}");
    assert!((o - 1.0 / 2501.0).abs() < 1e-12, "{o}");
    assert!(inlier.switch().is_none() && inlier.covariance().is_none());
}

#[test]
fn switchable_constraints_on_new_switches() {
    let (mut p, inlier, outlier) = problem(&Robustify::switchable(SwitchFunction::Linear));
    let (si, so) = (inlier.switch().unwrap(), outlier.switch().unwrap());
    assert_ne!(si, so);
    assert!(inlier.prior().is_some() && outlier.prior().is_some());
    assert_eq!(p.num_factors(), 4, "two measurements and two switch priors");
    assert_eq!(inlier.scale(&p).unwrap(), 1.0, "switches start on");
    solve(&mut p);
    let (i, o) = verdicts(&p, &inlier, &outlier);
    // The optimum of ψ²χ² + (1 − s)²/σ² with ψ(s) = s and σ = 1 is 1/(1 + χ²).
    assert!((i - 1.0 / 1.25).abs() < 1e-6, "{i}");
    assert!((o - 1.0 / 2501.0).abs() < 1e-6, "{o}");
    assert_eq!(p.values().get::<Vector1<f64>>(so).unwrap().x, o);
}

/// A switch given by a file, with its own value and prior, shared by two measurements: added
/// once, and both handles read it.
#[test]
fn switchable_constraints_on_a_file_switch() {
    let mut p = Problem::new();
    p.add_variable(X(0), Vector2::new(0.0, 0.0));
    p.set_constant(X(0), true).unwrap();
    let file = add_switch(&mut p, SwitchFunction::Linear, 0.9, Some((1.0, 1.0))).unwrap();
    let shared = Robustify::on_switch(file.key, SwitchFunction::Linear);
    let a = attach(&mut p, &shared, measurement(OUTLIER), noise()).unwrap();
    let b = attach(&mut p, &shared, measurement([5.0, 0.1]), noise()).unwrap();
    assert_eq!(a.switch(), Some(file.key));
    assert_eq!(b.switch(), Some(file.key));
    assert!(a.prior().is_none(), "the file's prior is the caller's");
    assert_eq!(p.num_factors(), 3);
    assert!(
        (a.scale(&p).unwrap() - 0.9).abs() < 1e-15,
        "the file's value"
    );
    solve(&mut p);
    assert!(a.rejected(&p).unwrap() && b.rejected(&p).unwrap());
    assert_eq!(a.scale(&p).unwrap(), b.scale(&p).unwrap());

    // A separate problem whose switch this key is not.
    let mut other = Problem::new();
    other.add_variable(X(0), Vector2::new(0.0, 0.0));
    let missing = attach(&mut other, &shared, measurement(INLIER), noise());
    assert!(matches!(missing, Err(RobustError::MissingVariable(k)) if k == file.key));
}

#[test]
fn dynamic_covariance_estimation() {
    let (mut p, inlier, outlier) = problem(&Robustify::dce());
    let c = outlier.covariance().unwrap();
    assert_ne!(inlier.covariance(), Some(c));
    assert_eq!(p.factor(outlier.id()).unwrap().residual_dim(), 4);
    solve(&mut p);
    let (i, o) = verdicts(&p, &inlier, &outlier);
    assert!(i > 0.99, "{i}");
    // c₁ = u² = 2500, c₂ = 1: the mean log-covariance is ln 2500 / 2.
    let expected = (-0.25 * 2500f64.ln()).exp();
    assert!((o - expected).abs() < 1e-3, "{o} vs {expected}");
}

/// Two factors sharing one full covariance variable the caller started (a per-sensor
/// covariance); a variable of the wrong length is refused.
#[test]
fn a_shared_full_covariance() {
    let mut p = Problem::new();
    p.add_variable(X(0), Vector2::new(0.0, 0.0));
    p.set_constant(X(0), true).unwrap();
    let key = p.allocate_keys(1).key(0);
    p.add_variable(key, CovarianceForm::Full.variable(2));
    let shared = Robustify::Dce {
        form: CovarianceForm::Full,
        covariance: Some(key),
    };
    let a = attach(&mut p, &shared, measurement(INLIER), noise()).unwrap();
    let b = attach(&mut p, &shared, measurement([-0.05, 0.02]), noise()).unwrap();
    assert_eq!((a.covariance(), b.covariance()), (Some(key), Some(key)));
    solve(&mut p);
    assert!(!a.rejected(&p).unwrap());
    assert_eq!(a.scale(&p).unwrap(), b.scale(&p).unwrap());
    let wrong = Robustify::Dce {
        form: CovarianceForm::Diagonal,
        covariance: Some(key),
    };
    let refused = attach(&mut p, &wrong, measurement(INLIER), noise());
    assert!(matches!(
        refused,
        Err(RobustError::CovarianceLength {
            expected: 2,
            found: 3,
            ..
        })
    ));
    assert!(p.values().get::<DVector<f64>>(key).unwrap().len() == 3);
}

#[test]
fn closed_form_dce_needs_no_solve() {
    let (p, inlier, outlier) = problem(&Robustify::ClosedFormDce);
    let (i, o) = verdicts(&p, &inlier, &outlier);
    assert_eq!(i, 1.0);
    let expected = (-0.25 * 2500f64.ln()).exp();
    assert!((o - expected).abs() < 1e-12, "{o} vs {expected}");
    assert_eq!(p.num_variables(), 1, "no auxiliary variable");
}

#[test]
fn max_mixture_reports_the_winning_component() {
    let (p, inlier, outlier) = problem(&Robustify::null_hypothesis(0.01, 1e-4));
    assert_eq!(verdicts(&p, &inlier, &outlier), (1.0, 0.0));
    let (p, inlier, outlier) = problem(
        &RobustMethod::MaxMixture {
            weight: 0.01,
            scale: 1e-8,
        }
        .robustify()
        .unwrap(),
    );
    assert_eq!(verdicts(&p, &inlier, &outlier), (1.0, 0.0));
}

/// GNC factors are plain until a `Gnc` built from their handles reweights them; the merged
/// summary holds every round's iterations.
#[test]
fn gnc_weights_reach_the_handles() {
    let method = RobustMethod::GncTls(None);
    let (mut p, inlier, outlier) = problem(&method.robustify().unwrap());
    assert_eq!(outlier.scale(&p).unwrap(), 1.0, "plain before GNC runs");
    let mut gnc = Gnc::attached(
        LevenbergMarquardt::default(),
        [&inlier, &outlier],
        method.gnc_options().unwrap(),
    )
    .unwrap();
    let merged = gnc.optimize(&mut p).unwrap();
    let report = gnc.report().unwrap();
    assert!(report.converged);
    assert!(gnc.rounds().len() > 1);
    assert_eq!(gnc.weights(), report.weights);
    assert_eq!(verdicts(&p, &inlier, &outlier), (1.0, 0.0));
    let iterations: usize = gnc.rounds().iter().map(|s| s.iterations.len()).sum();
    assert_eq!(merged.iterations.len(), iterations);

    // Only GNC handles can be reweighted.
    let (_, kernel, _) = problem(&Robustify::dcs(1.0));
    let refused = Gnc::attached((), [&kernel], GncOptions::default());
    assert!(matches!(refused, Err(RobustError::NotGnc(id)) if id == kernel.id()));
}

/// A handle whose factor was removed says so.
#[test]
fn a_removed_factor_has_no_verdict() {
    let (mut p, inlier, _) = problem(&Robustify::ClosedFormDce);
    p.remove_factor(inlier.id()).unwrap();
    assert!(matches!(
        inlier.scale(&p),
        Err(RobustError::MissingFactor(id)) if id == inlier.id()
    ));
}
