//! Regression tests on the published pose graphs: sextant's final χ² must be within 0.1 % of the
//! best of GTSAM 4.3.0 and Ceres 2.1.0 in the same error convention, or lower.
//!
//! The reference values were measured with `benches/peers/compare.py` (Ceres minimises g2o's
//! own errors, GTSAM the Log errors). The datasets are found through `SEXTANT_DATASETS` or
//! `../shared/datasets`; without them the tests say so and pass.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

mod common;

use common::datasets;
use sextant_core::Optimizer as _;
use std::path::Path;

use sextant_core::LevenbergMarquardt;
use sextant_slam::init::{Initialization, initial_values};
use sextant_slam::io::{ReadOptions, read_graph};
use sextant_slam::posegraph::{ErrorConvention, build_problem};

/// (file, best peer χ² in the g2o convention (Ceres), in the Lie convention (GTSAM)).
const REFERENCE: [(&str, f64, f64); 6] = [
    ("M3500.g2o", 137.91296, 137.91488),
    ("intel.g2o", 45.004727, 45.004233),
    ("city10000.g2o", 511.98546, 511.98745),
    ("sphere2500.g2o", 727.14976, 1351.4019),
    ("parking-garage.g2o", 1.2389665, 1.2683848),
    ("tinyGrid3D.g2o", 6.7278828, 18.627819),
];

fn solve(path: &Path, convention: ErrorConvention, init: Initialization) -> f64 {
    let graph = read_graph(path, &ReadOptions::default()).unwrap().graph;
    let initial = initial_values(&graph, init).unwrap();
    let mut built = build_problem(&graph, &initial, convention, "test").unwrap();
    let summary = LevenbergMarquardt::default()
        .optimize(&mut built.problem)
        .unwrap();
    assert!(
        summary.termination.converged(),
        "{}: {summary}",
        path.display()
    );
    summary.final_chi2
}

#[test]
fn final_chi2_matches_the_best_peer() {
    let Some(dir) = datasets() else { return };
    for (file, g2o, lie) in REFERENCE {
        let path = dir.join(file);
        for (convention, reference) in [(ErrorConvention::G2o, g2o), (ErrorConvention::Lie, lie)] {
            let chi2 = solve(&path, convention, Initialization::File);
            assert!(
                chi2 <= reference * 1.001,
                "{file} ({}): χ² {chi2} vs best peer {reference}",
                convention.name()
            );
        }
    }
}

/// M3500 with its vertices removed: the spanning-tree initial guess reaches the same optimum.
#[test]
fn edges_only_files_reach_the_same_optimum() {
    let Some(dir) = datasets() else { return };
    let text = std::fs::read_to_string(dir.join("M3500.g2o")).unwrap();
    let edges: String = text
        .lines()
        .filter(|l| l.starts_with("EDGE"))
        .map(|l| format!("{l}\n"))
        .collect();
    let tmp = tempfile::Builder::new().suffix(".g2o").tempfile().unwrap();
    std::fs::write(tmp.path(), edges).unwrap();
    let chi2 = solve(tmp.path(), ErrorConvention::G2o, Initialization::File);
    assert!(chi2 <= 137.91296 * 1.001, "edges-only M3500: χ² {chi2}");
}

/// The chordal initialisation reaches the optimum too, on a 2D and a 3D graph.
#[test]
fn chordal_initialisation_reaches_the_optimum() {
    let Some(dir) = datasets() else { return };
    for (file, reference) in [("M3500.g2o", 137.91296), ("sphere2500.g2o", 727.14976)] {
        let chi2 = solve(
            &dir.join(file),
            ErrorConvention::G2o,
            Initialization::Chordal,
        );
        assert!(chi2 <= reference * 1.001, "{file} from chordal: χ² {chi2}");
    }
}
