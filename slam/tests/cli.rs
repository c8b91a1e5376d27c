//! The `sextant` program end to end on the demo graph shipped in `data/`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod program;

use std::path::Path;
use std::process::Output;

use sextant_manifolds::Manifold;
use sextant_slam::graph::Vertex;
use sextant_slam::io::{ReadOptions, read_graph};
use sextant_slam::posegraph::{ErrorConvention, chi2};
use sextant_slam::synthetic::{ManhattanOptions, manhattan};

use program::{data, sextant, text};

#[test]
fn the_demo_data_is_what_the_generator_makes() {
    let (graph, truth) = manhattan(&ManhattanOptions::default());
    let loaded = read_graph(&data("manhattan1000.g2o"), &ReadOptions::default())
        .unwrap()
        .graph;
    assert_eq!(loaded.edges.len(), graph.edges.len());
    // the file holds (x, y, θ), so cos θ and sin θ come back to rounding
    for (id, v) in &graph.vertices {
        let (Vertex::Se2(a), Some(Vertex::Se2(b))) = (v, loaded.vertices.get(id)) else {
            panic!("vertex {id} differs in kind");
        };
        assert!(a.minus(b).norm() < 1e-12, "vertex {id}");
    }
    let gt = read_graph(
        &data("manhattan1000_groundtruth.g2o"),
        &ReadOptions::default(),
    )
    .unwrap()
    .graph;
    assert_eq!(gt.vertices.len(), truth.len());
}

#[test]
fn optimize_writes_json_a_solution_and_a_plot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("solved.g2o");
    let svg = dir.path().join("plot.svg");
    let input = data("manhattan1000.g2o");
    let gt = data("manhattan1000_groundtruth.g2o");
    let o = sextant(&[
        "optimize",
        input.to_str().unwrap(),
        "--json",
        "-o",
        out.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
        "--ground-truth",
        gt.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for field in [
        "variables",
        "factors",
        "initial_chi2",
        "final_chi2",
        "error_convention",
        "iterations",
        "solve_seconds",
        "total_seconds",
        "termination",
        "ate_rmse",
        "rpe_rmse",
    ] {
        assert!(json.get(field).is_some(), "missing {field} in {json}");
    }
    assert_eq!(json["variables"], 1000);
    assert_eq!(json["error_convention"], "g2o");
    let final_chi2 = json["final_chi2"].as_f64().unwrap();
    assert!(final_chi2 < json["initial_chi2"].as_f64().unwrap());
    // the demo's odometry-chained guess is far off, so --init auto took the relaxation
    assert_eq!(json["init"], "chordal", "{json}");
    assert!(json["ate_rmse"].as_f64().unwrap() < 0.1, "{json}");
    // the iteration table goes to stderr, with the anchoring note
    let err = text(&o.stderr);
    assert!(
        err.contains("anchoring the first pose") && err.contains("χ²"),
        "{err}"
    );
    // the solution has every pose and its χ² is the reported one
    let solved = read_graph(&out, &ReadOptions::default()).unwrap().graph;
    assert_eq!(
        solved
            .vertices
            .values()
            .filter(|v| matches!(v, Vertex::Se2(_)))
            .count(),
        1000
    );
    let again = chi2(&solved, &solved.vertices, ErrorConvention::G2o).unwrap();
    assert!(
        (again - final_chi2).abs() < 1e-6 * final_chi2,
        "{again} vs {final_chi2}"
    );
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
    // evaluate agrees with optimize's ATE
    let e = sextant(&[
        "evaluate",
        out.to_str().unwrap(),
        "--ground-truth",
        gt.to_str().unwrap(),
        "--align",
        "se2",
        "--json",
    ]);
    assert!(e.status.success(), "{}", text(&e.stderr));
    let ev: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    let ate = ev["ate"]["rmse"].as_f64().unwrap();
    assert!(
        (ate - json["ate_rmse"].as_f64().unwrap()).abs() < 1e-9,
        "{ev}"
    );
    let table = sextant(&[
        "evaluate",
        out.to_str().unwrap(),
        "--ground-truth",
        gt.to_str().unwrap(),
    ]);
    assert!(text(&table.stdout).contains("RPE rotation"));
}

#[test]
fn trajectories_export_to_tum_and_kitti() {
    let dir = tempfile::tempdir().unwrap();
    let input = data("manhattan1000.g2o");
    for (ext, fields) in [("tum", 8), ("kitti", 12)] {
        let out = dir.path().join(format!("traj.{ext}"));
        let o = sextant(&[
            "optimize",
            input.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--optimizer",
            "gn",
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let body = std::fs::read_to_string(&out).unwrap();
        let lines: Vec<&str> = body.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(lines.len(), 1000);
        assert_eq!(lines[5].split_whitespace().count(), fields);
    }
}

#[test]
fn bad_input_is_a_clear_error_and_leaves_the_old_output() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.g2o");
    std::fs::write(
        &bad,
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0\n",
    )
    .unwrap();
    let out = dir.path().join("out.g2o");
    std::fs::write(&out, "previous result\n").unwrap();
    let o = sextant(&[
        "optimize",
        bad.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(err.contains("bad.g2o:3"), "{err}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "previous result\n");
    let missing = sextant(&["optimize", "/nonexistent/graph.g2o"]);
    assert!(!missing.status.success());
    assert!(text(&missing.stderr).contains("/nonexistent/graph.g2o"));
}

#[test]
fn every_optimizer_and_solver_reaches_the_optimum() {
    let input = data("manhattan1000.g2o");
    let mut best = f64::INFINITY;
    let mut results = Vec::new();
    for args in [
        ["--optimizer", "lm", "--linear-solver", "cholesky"],
        ["--optimizer", "gn", "--linear-solver", "ldlt"],
        ["--optimizer", "dogleg", "--linear-solver", "qr"],
        ["--optimizer", "lm", "--linear-solver", "pcg"],
        ["--optimizer", "lm", "--init", "chordal"],
    ] {
        let mut all = vec!["optimize", input.to_str().unwrap(), "--json"];
        all.extend(args);
        let o = sextant(&all);
        assert!(o.status.success(), "{args:?}: {}", text(&o.stderr));
        let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let c = json["final_chi2"].as_f64().unwrap();
        best = best.min(c);
        results.push((args, c));
    }
    for (args, c) in results {
        assert!(c <= best * 1.001, "{args:?}: χ² {c} vs {best}");
    }
}

fn json_of(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The demo graph with 50 random false loop closures: least squares is bent by metres,
/// GNC-TLS and DCS are not, GNC rejects exactly the outliers, and a switchable file written by
/// `corrupt --switchable` solves with its own switches and no `--robust`.
#[test]
fn robust_methods_survive_a_corrupted_graph() {
    let dir = tempfile::tempdir().unwrap();
    let corrupted = dir.path().join("corrupted.g2o");
    let gt = data("manhattan1000_groundtruth.g2o");
    let out = sextant(&[
        "corrupt",
        data("manhattan1000.g2o").to_str().unwrap(),
        "--outliers",
        "50",
        "--mode",
        "random",
        "--seed",
        "1",
        "-o",
        corrupted.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let outliers: Vec<u64> = std::fs::read_to_string(dir.path().join("corrupted.g2o.outliers"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.trim().parse().unwrap())
        .collect();
    assert_eq!(outliers.len(), 50);
    let run = |robust: &str, file: &Path| {
        json_of(&sextant(&[
            "optimize",
            file.to_str().unwrap(),
            "--robust",
            robust,
            "--ground-truth",
            gt.to_str().unwrap(),
            "--json",
        ]))
    };
    let l2 = run("none", &corrupted);
    let l2_ate = l2["ate_rmse"].as_f64().unwrap();
    assert!(l2_ate > 2.0, "L2 ATE {l2_ate}");
    assert_eq!(l2["rejected"].as_array().unwrap().len(), 0);

    let gnc = run("gnc-tls", &corrupted);
    assert!(gnc["ate_rmse"].as_f64().unwrap() < 0.15, "{gnc}");
    let rejected: Vec<u64> = gnc["rejected"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let hits = rejected.iter().filter(|r| outliers.contains(r)).count();
    assert_eq!(hits, 50, "recall: {rejected:?}");
    assert!(
        rejected.len() <= 55,
        "precision: {} rejected",
        rejected.len()
    );

    let dcs = run("dcs:1", &corrupted);
    assert!(dcs["ate_rmse"].as_f64().unwrap() < 0.3, "{dcs}");

    let switchable = dir.path().join("switchable.g2o");
    let out = sextant(&[
        "corrupt",
        data("manhattan1000.g2o").to_str().unwrap(),
        "--outliers",
        "50",
        "--mode",
        "group",
        "--seed",
        "2",
        "--switchable",
        "-o",
        switchable.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let sc = run("none", &switchable);
    assert!(sc["robust_edges"].as_u64().unwrap() > 50, "{sc}");
    assert!(sc["ate_rmse"].as_f64().unwrap() < 1.0, "{sc}");

    let bad = sextant(&["optimize", corrupted.to_str().unwrap(), "--robust", "huber"]);
    assert!(!bad.status.success());
    assert!(
        text(&bad.stderr).contains("needs a parameter"),
        "{}",
        text(&bad.stderr)
    );
}
