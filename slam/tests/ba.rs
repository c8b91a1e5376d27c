//! Bundle adjustment: BAL files in and out, the `ba` command on the Dubrovnik fixture, and
//! synthetic problems solved to the truth by every Schur solver and optimiser.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod common;
mod program;

use sextant_core::Optimizer as _;
use sextant_core::linear::{DenseSchur, IterativeSchur, LinearSolver, SchurOrdering, SparseSchur};
use sextant_core::{Dogleg, GaussNewton, LevenbergMarquardt, Options};
use sextant_slam::ba::{
    BaLinearSolver, BaLoss, BaOptions, SyntheticBa, build_problem, camera_key, point_key,
    reprojection_error, solution, solve_bal, synthetic_bal,
};
use sextant_slam::io::bal::{BalProblem, parse_bal, read_bal, write_bal};
use sextant_slam::metrics::umeyama;

use program::{sextant, text};

const SOLVERS: [BaLinearSolver; 4] = [
    BaLinearSolver::DenseSchur,
    BaLinearSolver::SparseSchur,
    BaLinearSolver::IterativeSchur,
    BaLinearSolver::Cholesky,
];

fn error_of(text: &str) -> String {
    parse_bal(text.as_bytes(), "t.bal").unwrap_err().to_string()
}

/// A 1-camera, 1-point, 1-observation file with `tail` replacing its last number.
fn tiny(observation: &str, tail: &str) -> String {
    format!("1 1 1\n{observation}\n0\n0\n0\n0\n0\n-3\n500\n0\n0\n0.1\n0.2\n{tail}\n")
}

#[test]
fn bal_errors_name_line_and_field() {
    assert!(parse_bal(tiny("0 0 1.5 -2", "0.3").as_bytes(), "t.bal").is_ok());
    assert_eq!(
        error_of(&tiny("0 0 1.5 x", "0.3")),
        "t.bal:2: field `observation[0].y`: `x` is not a number"
    );
    assert!(
        error_of(&tiny("1 0 1.5 2", "0.3"))
            .starts_with("t.bal:2: field `observation[0].camera`: `1` is out of range")
    );
    assert!(
        error_of(&tiny("0 -1 1.5 2", "0.3")).starts_with("t.bal:2: field `observation[0].point`")
    );
    assert_eq!(
        error_of(&tiny("0 0 1.5 2", "inf")),
        "t.bal:14: field `point[0].z`: `inf` is not a finite number"
    );
    assert!(error_of(&tiny("0 0 1.5 2", "")).contains("field `point[0].z`: the file ends here"));
    assert!(error_of(&tiny("0 0 1.5 2", "0.3 7")).starts_with("t.bal:14: unexpected `7`"));
    assert!(error_of("1 1 1\n0 0 1 2\n0 0 0\n1 2 3 4\n").contains("field `camera[0].k1`"));
    assert!(error_of("\n# nothing\n").contains("empty"));
    assert!(error_of("2 x 1").starts_with("t.bal:1: field `num_points`"));
    // A header that promises more than the file holds is an error, not an allocation.
    assert!(error_of("99999999999 1 1\n").contains("observation[0].camera"));
    assert!(parse_bal(b"1 1 1\n\0", "t.bal").is_err());
}

#[test]
fn bal_round_trip() {
    let (start, _) = synthetic_bal(&SyntheticBa {
        cameras: 3,
        points: 10,
        ..SyntheticBa::default()
    });
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.bal");
    write_bal(&start, &path).unwrap();
    assert_eq!(read_bal(&path).unwrap(), start);
}

/// The gauge-invariant distance of the solved points to the truth: the RMS after the best
/// similarity (BA fixes the scene only up to one).
fn aligned_point_error(solved: &BalProblem, truth: &BalProblem) -> f64 {
    let s = umeyama(&solved.points, &truth.points, true, false);
    let sum: f64 = solved
        .points
        .iter()
        .zip(&truth.points)
        .map(|(p, t)| (s.apply(p) - t).norm_squared())
        .sum();
    (sum / truth.points.len() as f64).sqrt()
}

/// Every linear solver takes LM from the perturbed start to the truth's basin: a cost no
/// higher than the truth's, the pixel noise as the RMS, points aligned to the truth; the Schur
/// solvers and plain Cholesky agree on the final cost.
#[test]
fn synthetic_problem_solved_to_the_truth_by_every_solver() {
    let options = SyntheticBa {
        cameras: 8,
        points: 150,
        ..SyntheticBa::default()
    };
    let (start, truth) = synthetic_bal(&options);
    let (truth_cost, truth_rms) = reprojection_error(&truth);
    let mut costs = Vec::new();
    for solver in SOLVERS {
        let (solved, report) = solve_bal(
            &start,
            &BaOptions {
                linear_solver: Some(solver),
                max_iterations: 100,
                ..BaOptions::default()
            },
        )
        .unwrap();
        assert!(
            report.summary.termination.converged(),
            "{solver:?}: {}",
            report.summary
        );
        assert!(
            report.final_cost <= truth_cost * (1.0 + 1e-6),
            "{solver:?}: {} vs {truth_cost}",
            report.final_cost
        );
        assert!(report.final_rms < truth_rms && report.final_rms > 0.5 * truth_rms);
        let err = aligned_point_error(&solved, &truth);
        assert!(err < 0.01, "{solver:?}: points {err}");
        costs.push(report.final_cost);
    }
    for c in &costs {
        assert!((c - costs[0]).abs() <= 1e-6 * costs[0], "{costs:?}");
    }
}

/// Without pixel noise the solution is the truth up to a similarity.
#[test]
fn noise_free_synthetic_problem_recovers_the_scene() {
    let (start, truth) = synthetic_bal(&SyntheticBa {
        cameras: 6,
        points: 80,
        pixel_sigma: 0.0,
        seed: 4,
        ..SyntheticBa::default()
    });
    let (solved, report) = solve_bal(&start, &BaOptions::default()).unwrap();
    assert_eq!(report.linear_solver, BaLinearSolver::DenseSchur);
    assert!(report.final_rms < 1e-6, "{}", report.summary);
    assert!(aligned_point_error(&solved, &truth) < 1e-6);
}

/// Gauss-Newton, LM and Dogleg run unchanged on each Schur solver and reach the same
/// minimum, with the gauge fixed (camera 0 and one point constant) so Gauss-Newton's
/// undamped system is definite.
#[test]
fn every_optimizer_with_every_schur_solver() {
    let (start, truth) = synthetic_bal(&SyntheticBa {
        cameras: 6,
        points: 60,
        seed: 9,
        ..SyntheticBa::default()
    });
    let mut costs = Vec::new();
    for optimizer in 0..3 {
        for s in 0..3 {
            let mut problem = build_problem(&start, BaLoss::None).unwrap();
            problem.set_constant(camera_key(0), true).unwrap();
            problem.values_mut().insert(point_key(0), truth.points[0]);
            problem.set_constant(point_key(0), true).unwrap();
            let solver: Box<dyn LinearSolver> = match s {
                0 => Box::new(DenseSchur::new(SchurOrdering::Auto)),
                1 => Box::new(SparseSchur::new(SchurOrdering::Auto)),
                _ => Box::new(IterativeSchur::new(SchurOrdering::Auto).with_tolerance(1e-10)),
            };
            let options = Options::default();
            let summary = match optimizer {
                0 => GaussNewton::new(options)
                    .with_linear_solver(solver)
                    .optimize(&mut problem),
                1 => LevenbergMarquardt::new(options)
                    .with_linear_solver(solver)
                    .optimize(&mut problem),
                _ => Dogleg::new(options)
                    .with_linear_solver(solver)
                    .optimize(&mut problem),
            }
            .unwrap();
            assert!(summary.termination.converged(), "{summary}");
            let solved = solution(&problem, &start).unwrap();
            assert!(aligned_point_error(&solved, &truth) < 0.02);
            costs.push(summary.final_cost);
        }
    }
    for c in &costs {
        assert!((c - costs[0]).abs() <= 1e-6 * costs[0], "{costs:?}");
    }
}

/// Naming the points to eliminate by key gives the automatic rule's blocks.
#[test]
fn points_named_by_key() {
    let (start, _) = synthetic_bal(&SyntheticBa {
        cameras: 4,
        points: 30,
        ..SyntheticBa::default()
    });
    let mut problem = build_problem(&start, BaLoss::Huber(1.0)).unwrap();
    let keys: Vec<_> = (0..30).map(point_key).collect();
    let blocks = problem.block_indices(&keys).unwrap();
    // The points come first in the problem (see `build_problem`).
    assert_eq!(blocks, (0..30).collect::<Vec<_>>());
    let summary = LevenbergMarquardt::default()
        .with_linear_solver(Box::new(SparseSchur::new(SchurOrdering::Blocks(blocks))))
        .optimize(&mut problem)
        .unwrap();
    assert!(summary.final_cost < 0.1 * summary.initial_cost, "{summary}");
    problem.set_constant(point_key(3), true).unwrap();
    assert!(problem.block_indices(&[point_key(3)]).is_err());
    assert!(problem.block_indices(&[point_key(99)]).is_err());
}

/// `sextant ba` on the Dubrovnik fixture with each linear solver and a robust loss: the JSON
/// fields, the cost the file starts at, and a solved copy written with `-o`.
#[test]
fn ba_command_on_the_dubrovnik_fixture() {
    let Some(dir) = common::datasets() else {
        return;
    };
    let input = dir.join("bal/dubrovnik-3-7-pre.txt");
    let out_dir = tempfile::tempdir().unwrap();
    let out = out_dir.path().join("solved.txt");
    for solver in SOLVERS {
        let o = sextant(&[
            "ba",
            input.to_str().unwrap(),
            "--linear-solver",
            solver.name(),
            // The fit is exact but the system rank-deficient: LM takes ~75 iterations.
            "--max-iterations",
            "200",
            "-o",
            out.to_str().unwrap(),
            "--json",
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(json["cameras"], 3);
        assert_eq!(json["points"], 7);
        assert_eq!(json["observations"], 19);
        assert_eq!(json["linear_solver"], solver.name());
        for field in [
            "iterations",
            "solve_seconds",
            "total_seconds",
            "termination",
        ] {
            assert!(!json[field].is_null(), "{field}");
        }
        // 38 residuals, 48 unknowns: the fixture can be fitted exactly.
        assert!(json["final_rms"].as_f64().unwrap() < 1e-3, "{json}");
        assert!((json["initial_rms"].as_f64().unwrap() - 17.0579).abs() < 1e-3);
        let solved = read_bal(&out).unwrap();
        assert!(reprojection_error(&solved).1 < 1e-3);
    }
    let o = sextant(&[
        "ba",
        input.to_str().unwrap(),
        "--robust",
        "huber:1",
        "--json",
    ]);
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (initial, last) = (
        json["initial_cost"].as_f64().unwrap(),
        json["final_cost"].as_f64().unwrap(),
    );
    // Huber's cost is below ½Σ‖r‖² at the start (the residuals are beyond k = 1 px).
    assert!(initial < 2764.0 && last < 1e-2 * initial, "{json}");
    let o = sextant(&["ba", input.to_str().unwrap(), "--robust", "tukey:1"]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("huber:K or cauchy:K"));
    // Without a loss the starting cost is ½Σ‖r‖² of the file, as Ceres reports it.
    let o = sextant(&[
        "ba",
        input.to_str().unwrap(),
        "--max-iterations",
        "1",
        "--json",
    ]);
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        (json["initial_cost"].as_f64().unwrap() - 2764.21998).abs() < 1e-4,
        "{json}"
    );
}

/// A synthetic problem through the program: written as a BAL file, solved by `sextant ba`.
#[test]
fn ba_command_on_a_synthetic_problem() {
    let (start, truth) = synthetic_bal(&SyntheticBa::default());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("synthetic.bal");
    write_bal(&start, &path).unwrap();
    let o = sextant(&[
        "ba",
        path.to_str().unwrap(),
        "--optimizer",
        "dogleg",
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (truth_cost, _) = reprojection_error(&truth);
    assert!(
        json["final_cost"].as_f64().unwrap() <= truth_cost * (1.0 + 1e-6),
        "{json}"
    );
    assert_eq!(json["linear_solver"], "dense-schur");
}
