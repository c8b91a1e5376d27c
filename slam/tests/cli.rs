//! The `sextant` program end to end on the demo graph shipped in `data/`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod program;

use std::path::Path;
use std::process::Output;

use sextant_manifolds::Manifold;
use sextant_slam::ba::{SyntheticBa, reprojection_error, synthetic_bal};
use sextant_slam::graph::Vertex;
use sextant_slam::io::bal::read_bal;
use sextant_slam::io::{ReadOptions, read_graph};
use sextant_slam::posegraph::{ErrorConvention, chi2};
use sextant_slam::synthetic::{GridOptions, ManhattanOptions, grid, manhattan};

use program::{data, same, sextant, text};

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
fn a_robust_method_without_its_parameter_is_a_clear_error() {
    let input = data("manhattan1000.g2o");
    let bad = sextant(&["optimize", input.to_str().unwrap(), "--robust", "huber"]);
    assert!(!bad.status.success());
    assert!(
        text(&bad.stderr).contains("needs a parameter"),
        "{}",
        text(&bad.stderr)
    );
}

/// Runs `sextant` with `args`, in `dir`, and parses its JSON.
fn json_in(dir: &Path, args: &[&str]) -> serde_json::Value {
    let o: Output = std::process::Command::new(env!("CARGO_BIN_EXE_sextant"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "{args:?}: {}", text(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The program's JSON on the demo graph, a robust run and a calibration run is what it was
/// before the library-first refactor (issue 10): `tests/golden/*.json` were printed by the
/// program at commit 9ec3dad with the same arguments. `robust.json` changed once since, on
/// purpose: with `auto`'s refit at the tail 0.01/n instead of the 0.99 quantile, the 4 true
/// loop closures it used to reject (355, 721, 849, 1435) are kept, and the final χ² (the
/// outliers' included) rose by 1098; and again when robust graphs got Dogleg as their
/// default optimiser (`pipeline::default_optimizer`): the optimiser's name, and 215
/// iterations instead of 214 to the same χ².
#[test]
fn output_is_what_it_was_before_the_refactor() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let demo = data("manhattan1000.g2o");
    let demo = demo.to_str().unwrap();
    std::fs::copy(demo, d.join("demo.g2o")).unwrap();
    let ok = |o: Output| assert!(o.status.success(), "{}", text(&o.stderr));
    let runs: [(&str, Vec<&str>); 3] = [
        ("optimize", vec!["optimize", "demo.g2o", "--json"]),
        (
            "robust",
            vec!["optimize", "corrupted.g2o", "--robust", "auto", "--json"],
        ),
        ("calibrate", vec!["calibrate", "run", "--json"]),
    ];
    ok(std::process::Command::new(env!("CARGO_BIN_EXE_sextant"))
        .current_dir(d)
        .args([
            "corrupt",
            "demo.g2o",
            "--outliers",
            "50",
            "--mode",
            "random",
            "--seed",
            "1",
            "-o",
            "corrupted.g2o",
        ])
        .output()
        .unwrap());
    ok(std::process::Command::new(env!("CARGO_BIN_EXE_sextant"))
        .current_dir(d)
        .args(["simulate", "--seed", "3", "-o", "run"])
        .output()
        .unwrap());
    for (name, args) in runs {
        let now = json_in(d, &args);
        let golden = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/golden")
            .join(format!("{name}.json"));
        let before: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&golden).unwrap()).unwrap();
        if let Err(e) = same(&now, &before, name) {
            panic!("{e}\nnow: {now}");
        }
    }
}

#[test]
fn generate_writes_the_library_grid_and_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    let (out, gt) = (dir.path().join("grid.g2o"), dir.path().join("truth.g2o"));
    let o = sextant(&[
        "generate",
        "grid",
        "--poses",
        "200",
        "--three-d",
        "--seed",
        "2",
        "-o",
        out.to_str().unwrap(),
        "--ground-truth",
        gt.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let (expected, truth) = grid(&GridOptions {
        poses: 200,
        three_d: true,
        seed: 2,
        ..GridOptions::default()
    });
    let read = |p: &Path| read_graph(p, &ReadOptions::default()).unwrap().graph;
    let (written, written_truth) = (read(&out), read(&gt));
    assert_eq!(written.edges.len(), expected.edges.len());
    assert_eq!(written.vertices.len(), 200);
    assert_eq!(written_truth.vertices.len(), truth.len());
    assert!(written.is_3d() && written_truth.is_3d());
    // A graph that needs at least one pose says so, and writes nothing.
    let none = dir.path().join("none.g2o");
    let o = sextant(&[
        "generate",
        "grid",
        "--poses",
        "0",
        "-o",
        none.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("--poses"), "{}", text(&o.stderr));
    assert!(!none.exists());
}

#[test]
fn generate_bal_writes_the_library_problem_and_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    let (out, gt) = (dir.path().join("ba.bal"), dir.path().join("truth.bal"));
    let (o, g) = (out.to_str().unwrap(), gt.to_str().unwrap());
    let o = sextant(&[
        "generate",
        "bal",
        "--cameras",
        "7",
        "--points",
        "40",
        "--views-per-point",
        "3",
        "--view-arc",
        "200",
        "--seed",
        "5",
        "-o",
        o,
        "--ground-truth",
        g,
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let (start, truth) = synthetic_bal(&SyntheticBa {
        cameras: 7,
        points: 40,
        views_per_point: 3,
        view_arc: 200f64.to_radians(),
        seed: 5,
        ..SyntheticBa::default()
    });
    let (written, written_truth) = (read_bal(&out).unwrap(), read_bal(&gt).unwrap());
    assert_eq!(written.cameras.len(), 7);
    assert_eq!(written.points.len(), 40);
    assert_eq!(written.observations.len(), 120);
    // 17 significant digits: the files hold the library's problem exactly
    assert_eq!(written, start);
    assert_eq!(written_truth, truth);
    // the start is perturbed, the truth is not: its error is the pixel noise alone
    let (_, start_rms) = reprojection_error(&written);
    let (_, truth_rms) = reprojection_error(&written_truth);
    assert!(
        truth_rms < 1.0 && start_rms > 2.0 * truth_rms,
        "{start_rms} {truth_rms}"
    );
    // Bad sizes are refused by name, and nothing is written.
    let none = dir.path().join("none.bal");
    let n = none.to_str().unwrap();
    for (bad, option) in [
        (&["--cameras", "0", "--points", "10"][..], "--cameras"),
        (&["--cameras", "3", "--points", "0"], "--points"),
        (
            &["--cameras", "5", "--points", "3", "--view-arc", "400"],
            "--view-arc",
        ),
    ] {
        let o = sextant(&[&["generate", "bal"][..], bad, &["-o", n]].concat());
        assert!(!o.status.success());
        assert!(text(&o.stderr).contains(option), "{}", text(&o.stderr));
        assert!(!none.exists());
    }
    for views in ["1", "4"] {
        let o = sextant(&[
            "generate",
            "bal",
            "--cameras",
            "3",
            "--points",
            "10",
            "--views-per-point",
            views,
            "-o",
            n,
        ]);
        assert!(!o.status.success());
        assert!(
            text(&o.stderr).contains("--views-per-point"),
            "{}",
            text(&o.stderr)
        );
        assert!(!none.exists());
    }
    let o = sextant(&["generate", "bal", "--points", "10", "-o", n]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("--cameras") && !none.exists());
}
