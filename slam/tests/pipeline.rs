//! The pose-graph pipeline in-process, on the demo graph shipped in `data/`: every optimiser
//! and solver, the robust methods on a corrupted graph, and the program's JSON being the
//! pipeline's report.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod program;

use sextant_core::linear::LinearSolverKind;
use sextant_core::{OptimizerKind, OptimizerSpec};
use sextant_slam::corrupt::{CorruptOptions, OutlierInformation, OutlierMode, corrupt};
use sextant_slam::init::Initialization;
use sextant_slam::io::{Format, Loaded, ReadOptions, parse_graph, read_graph};
use sextant_slam::pipeline::{Job, Report, run};
use sextant_slam::robust::RobustMethod;

use program::{data, same, sextant, text};

fn demo() -> Loaded {
    read_graph(&data("manhattan1000.g2o"), &ReadOptions::default()).unwrap()
}

fn with_truth(robust: RobustMethod) -> Job {
    Job {
        robust,
        ground_truth: Some(data("manhattan1000_groundtruth.g2o")),
        ..Job::default()
    }
}

#[test]
fn every_optimizer_and_solver_reaches_the_optimum() {
    let loaded = demo();
    let mut results = Vec::new();
    for (kind, linear_solver, init) in [
        (
            OptimizerKind::LevenbergMarquardt,
            LinearSolverKind::Cholesky,
            Initialization::Auto,
        ),
        (
            OptimizerKind::GaussNewton,
            LinearSolverKind::Ldlt,
            Initialization::Auto,
        ),
        (
            OptimizerKind::Dogleg,
            LinearSolverKind::Qr,
            Initialization::Auto,
        ),
        (
            OptimizerKind::LevenbergMarquardt,
            LinearSolverKind::Pcg,
            Initialization::Auto,
        ),
        (
            OptimizerKind::LevenbergMarquardt,
            LinearSolverKind::Cholesky,
            Initialization::Chordal,
        ),
    ] {
        let job = Job {
            init,
            optimizer: OptimizerSpec {
                kind,
                linear_solver,
                ..OptimizerSpec::default()
            },
            optimizer_named: true,
            ..Job::default()
        };
        let out = run(&loaded, "demo", &job, None).unwrap();
        assert_eq!(out.solution.len(), 1000);
        results.push(((kind, linear_solver, init), out.report.final_chi2));
    }
    let best = results.iter().map(|r| r.1).fold(f64::INFINITY, f64::min);
    for (what, c) in results {
        assert!(c <= best * 1.001, "{what:?}: χ² {c} vs {best}");
    }
}

/// A planar landmark graph in g2o text: 40 poses on a gentle curve with odometry, 60
/// landmarks on both sides, each seen from the poses within 4 m, measurements off the truth
/// by a deterministic few centimetres, and a start drifted from the truth.
fn landmark_graph() -> String {
    let pose = |i: usize| {
        let t = i as f64;
        (t, 0.2 * (0.1 * t).sin(), 0.02 * (0.1 * t).cos())
    };
    let landmark = |j: usize| {
        let side = if j.is_multiple_of(2) { 2.0 } else { -2.5 };
        (0.65 * j as f64, side + 0.3 * (j as f64).sin())
    };
    let wiggle = |k: usize| 0.03 * ((k * 7919 % 1000) as f64 / 500.0 - 1.0);
    let mut text = String::new();
    for i in 0..40 {
        let (x, y, th) = pose(i);
        let drift = 0.01 * i as f64;
        text += &format!(
            "VERTEX_SE2 {i} {} {} {}\n",
            x + drift,
            y - drift,
            th + 0.1 * drift
        );
    }
    for j in 0..60 {
        let (x, y) = landmark(j);
        text += &format!("VERTEX_XY {} {} {}\n", 100 + j, x + 0.3, y - 0.2);
    }
    text += "FIX 0\n";
    let relative = |from: (f64, f64, f64), x: f64, y: f64| {
        let (dx, dy) = (x - from.0, y - from.1);
        let (c, s) = (from.2.cos(), from.2.sin());
        (c * dx + s * dy, -s * dx + c * dy)
    };
    for i in 0..39 {
        let (a, b) = (pose(i), pose(i + 1));
        let (dx, dy) = relative(a, b.0, b.1);
        let dth = b.2 - a.2;
        text += &format!(
            "EDGE_SE2 {i} {} {} {} {} 100 0 0 100 0 400\n",
            i + 1,
            dx + wiggle(i),
            dy - wiggle(i + 1),
            dth + 0.1 * wiggle(i + 2)
        );
    }
    let mut k = 0;
    for i in 0..40 {
        for j in 0..60 {
            let (lx, ly) = landmark(j);
            if (lx - pose(i).0).abs() > 4.0 {
                continue;
            }
            let (mx, my) = relative(pose(i), lx, ly);
            k += 1;
            text += &format!(
                "EDGE_SE2_XY {i} {} {} {} 25 0 25\n",
                100 + j,
                mx + wiggle(k),
                my + wiggle(k + 1)
            );
        }
    }
    text
}

/// Landmark SLAM through the Schur solvers: with the landmarks eliminated, every Schur solver
/// reaches the χ² of plain sparse Cholesky on the whole system.
#[test]
fn schur_solvers_eliminate_the_landmarks_of_a_planar_graph() {
    let loaded = parse_graph(
        &landmark_graph(),
        "landmarks.g2o",
        Format::G2o,
        &ReadOptions::default(),
    )
    .unwrap();
    let solve = |linear_solver| {
        let job = Job {
            optimizer: OptimizerSpec {
                linear_solver,
                ..OptimizerSpec::default()
            },
            ..Job::default()
        };
        run(&loaded, "landmarks", &job, None).unwrap().report
    };
    let reference = solve(LinearSolverKind::Cholesky);
    assert_eq!(reference.variables, 100);
    assert!(
        reference.final_chi2 < 0.05 * reference.initial_chi2,
        "{reference:?}"
    );
    for (kind, name) in [
        (LinearSolverKind::DenseSchur, "dense-schur"),
        (LinearSolverKind::SparseSchur, "sparse-schur"),
        (LinearSolverKind::IterativeSchur, "iterative-schur"),
    ] {
        let report = solve(kind);
        assert_eq!(report.linear_solver, name);
        let rel = (report.final_chi2 - reference.final_chi2).abs() / reference.final_chi2;
        assert!(
            rel < 1e-6,
            "{name}: χ² {} against {}",
            report.final_chi2,
            reference.final_chi2
        );
    }
}

/// The demo graph with 50 random false loop closures: least squares is bent by metres,
/// GNC-TLS and DCS are not, GNC rejects exactly the outliers, and a graph made switchable by
/// `corrupt` solves with its own switches and no robust method.
#[test]
fn robust_methods_survive_a_corrupted_graph() {
    let clean = demo().graph;
    let spoil = |mode, seed, switchable| {
        corrupt(
            &clean,
            &CorruptOptions {
                outliers: 50,
                mode,
                group_size: 10,
                information: OutlierInformation::Copy,
                seed,
                switchable,
            },
        )
        .unwrap()
    };
    let corrupted = spoil(OutlierMode::Random, 1, false);
    assert_eq!(corrupted.outliers.len(), 50);
    let loaded = Loaded {
        graph: corrupted.graph,
        warnings: Vec::new(),
        repaired_information: 0,
    };
    let report = |robust| {
        run(&loaded, "corrupted", &with_truth(robust), None)
            .unwrap()
            .report
    };

    let l2 = report(RobustMethod::None);
    assert!(l2.ate_rmse.unwrap() > 2.0, "L2 ATE {:?}", l2.ate_rmse);
    assert!(l2.rejected.is_empty());
    // With no optimiser named, least squares runs Levenberg-Marquardt and every robust
    // method (the file's own robust records too, below) Dogleg (`default_optimizer`).
    assert_eq!(l2.optimizer, "Levenberg-Marquardt");

    let gnc = report(RobustMethod::GncTls(None));
    assert!(gnc.ate_rmse.unwrap() < 0.15, "{gnc:?}");
    let hits = gnc
        .rejected
        .iter()
        .filter(|r| corrupted.outliers.contains(r))
        .count();
    assert_eq!(hits, 50, "recall: {:?}", gnc.rejected);
    assert!(gnc.rejected.len() <= 55, "precision: {:?}", gnc.rejected);

    let dcs = report(RobustMethod::Dcs(1.0));
    assert!(dcs.ate_rmse.unwrap() < 0.3, "{dcs:?}");
    assert_eq!((gnc.optimizer, dcs.optimizer), ("Dogleg", "Dogleg"));

    let switchable = Loaded {
        graph: spoil(OutlierMode::Group, 2, true).graph,
        warnings: Vec::new(),
        repaired_information: 0,
    };
    let sc = run(
        &switchable,
        "switchable",
        &with_truth(RobustMethod::None),
        None,
    )
    .unwrap()
    .report;
    assert!(sc.robust_edges > 50, "{sc:?}");
    assert!(sc.ate_rmse.unwrap() < 1.0, "{sc:?}");
    assert_eq!(sc.optimizer, "Dogleg");
}

/// `sextant optimize --json` prints the pipeline's report, field for field: the program is a
/// shell over the library call.
#[test]
fn the_program_prints_the_pipelines_report() {
    let input = data("manhattan1000.g2o");
    let gt = data("manhattan1000_groundtruth.g2o");
    for (flags, robust) in [
        (vec![], RobustMethod::None),
        (vec!["--robust", "cauchy:1"], RobustMethod::Cauchy(1.0)),
    ] {
        let name = input.to_str().unwrap();
        let mut args = vec!["optimize", name, "--json", "--ground-truth"];
        args.push(gt.to_str().unwrap());
        args.extend(flags);
        let o = sextant(&args);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let printed: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let report: Report = run(&demo(), name, &with_truth(robust), None)
            .unwrap()
            .report;
        let ours = serde_json::to_value(&report).unwrap();
        if let Err(e) = same(&printed, &ours, "report") {
            panic!("{e}");
        }
    }
}
