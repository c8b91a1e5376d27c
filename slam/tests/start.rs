//! The defaults from the starts users have: a drifted, edges-only car route under the robust
//! methods, and a Manhattan world whose odometry-chained guess traps a local method.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use sextant_core::Optimizer as _;
use std::collections::BTreeMap;

use nalgebra::DMatrix;
use sextant_core::{LevenbergMarquardt, Options, Problem, Summary};
use sextant_slam::corrupt::{CorruptOptions, OutlierMode, corrupt};
use sextant_slam::graph::{PoseGraph, Vertex};
use sextant_slam::init::{self, Initialization, initial_values};
use sextant_slam::io;
use sextant_slam::metrics::{Alignment, evaluate, matched};
use sextant_slam::posegraph::{ErrorConvention, build_problem, solution};
use sextant_slam::robust::{self, RobustMethod, Selection, Strategy};
use sextant_slam::synthetic::{
    CarOptions, GridOptions, ManhattanOptions, car_route, grid, manhattan,
};

fn lm(problem: &mut Problem, cap: Option<usize>) -> Result<Summary, sextant_core::Error> {
    let defaults = Options::default();
    LevenbergMarquardt::new(Options {
        num_threads: 1,
        max_iterations: cap.unwrap_or(defaults.max_iterations),
        ..defaults
    })
    .optimize(problem)
}

/// The least-squares optimum from `start`, and its χ².
fn least_squares(graph: &PoseGraph, start: &BTreeMap<u64, Vertex>) -> (BTreeMap<u64, Vertex>, f64) {
    let mut built = build_problem(graph, start, ErrorConvention::G2o, "").unwrap();
    let summary = lm(&mut built.problem, None).unwrap();
    (solution(&built.problem, start).unwrap(), summary.final_chi2)
}

fn ate(a: &BTreeMap<u64, Vertex>, b: &BTreeMap<u64, Vertex>) -> f64 {
    let (x, y) = matched(&io::trajectory(a), &io::trajectory(b));
    let three_d = a.values().any(|v| matches!(v, Vertex::Se3(_)));
    let align = if three_d {
        Alignment::Se3
    } else {
        Alignment::Se2
    };
    evaluate(&x, &y, align).unwrap().ate.rmse
}

/// A 1500-pose route on 40 m blocks whose odometry drifts by metres before its loops close,
/// with its information divided by `overstated` (the standard sets carry the square root of
/// their information: Olson's M3500 and City10000).
fn drifting_route(sigma_theta: f64, overstated: f64) -> PoseGraph {
    let (mut graph, _) = car_route(&CarOptions {
        poses: 1500,
        block: 40.0,
        sigmas: [0.05, 0.02, sigma_theta],
        seed: 3,
        ..CarOptions::default()
    });
    for e in &mut graph.edges {
        e.information /= overstated;
    }
    graph
}

/// The robust solution from `start`, and the indices of the edges it rejected.
fn solve_rejecting(
    graph: &PoseGraph,
    start: &BTreeMap<u64, Vertex>,
    method: RobustMethod,
) -> (BTreeMap<u64, Vertex>, Vec<usize>) {
    let solved = robust::solve(
        graph,
        start,
        ErrorConvention::G2o,
        "",
        method,
        Strategy::default(),
        lm,
    )
    .unwrap();
    (
        solution(&solved.problem.built.problem, start).unwrap(),
        solved.problem.rejected().unwrap(),
    )
}

fn solve(
    graph: &PoseGraph,
    start: &BTreeMap<u64, Vertex>,
    method: RobustMethod,
) -> BTreeMap<u64, Vertex> {
    solve_rejecting(graph, start, method).0
}

#[test]
fn auto_closes_the_loops_of_a_drifted_edges_only_route() {
    let graph = drifting_route(0.01, 1.0);
    assert!(graph.vertices.is_empty(), "an edges-only graph");
    let start = initial_values(&graph, Initialization::File).unwrap();
    let (optimum, _) = least_squares(&graph, &start);
    assert!(ate(&start, &optimum) > 2.0, "the start has drifted");
    let loops = graph.loop_closures().count();
    assert!(loops > 20, "{loops} loop closures");
    // One DCS solve from the start stays at the odometry: what `solve` has to undo.
    let mut once = robust::build(
        &graph,
        &start,
        ErrorConvention::G2o,
        "",
        RobustMethod::Dcs(1.0),
        Selection::LoopClosures,
    )
    .unwrap();
    once.optimize(|p| lm(p, None)).unwrap();
    let stuck = solution(&once.built.problem, &start).unwrap();
    assert!(ate(&stuck, &optimum) > 0.5, "a single solve is not stuck");
    let off = ate(&solve(&graph, &start, RobustMethod::Auto), &optimum);
    assert!(off < 0.05, "auto: {off} m off the least-squares optimum");
}

#[test]
fn switchable_constraints_and_dcs_from_a_drifted_edges_only_route() {
    let graph = drifting_route(0.02, 10.0);
    let start = initial_values(&graph, Initialization::File).unwrap();
    let (optimum, _) = least_squares(&graph, &start);
    assert!(ate(&start, &optimum) > 2.0, "the start has drifted");
    for method in [RobustMethod::Dcs(1.0), RobustMethod::Switchable(1.0)] {
        let off = ate(&solve(&graph, &start, method), &optimum);
        assert!(
            off < 0.05,
            "{method}: {off} m off the least-squares optimum"
        );
    }
}

/// A loop closure that alone corrects a long drift: on this simulated car route with 100
/// random outliers, the refit left out the true closures 1101 → 2500 and 1301 → 2899 (χ²
/// about 10⁵ at a solution without them) and ended metres off, until the edges left out
/// were tested for compatibility with the others and put back.
#[test]
fn closures_that_alone_correct_a_long_drift_are_readmitted() {
    let (mut graph, _) = car_route(&CarOptions {
        poses: 4500,
        seed: 2,
        ..CarOptions::default()
    });
    graph.vertices.clear();
    let start = initial_values(&graph, Initialization::File).unwrap();
    let (optimum, _) = least_squares(&graph, &start);
    let spoiled = corrupt(
        &graph,
        &CorruptOptions {
            outliers: 100,
            seed: 2,
            ..CorruptOptions::default()
        },
    )
    .unwrap();
    let truth: Vec<usize> = spoiled.outliers.clone();
    for method in [RobustMethod::Auto, RobustMethod::Switchable(1.0)] {
        let (result, rejected) = solve_rejecting(&spoiled.graph, &start, method);
        let off = ate(&result, &optimum);
        assert!(off < 0.01, "{method}: {off} m off the outlier-free optimum");
        assert_eq!(rejected, truth, "{method}: the edges rejected");
    }
}

#[test]
fn auto_keeps_the_least_squares_optimum_of_a_clean_graph_and_drops_outliers() {
    let (mut graph, _) = manhattan(&ManhattanOptions {
        poses: 600,
        ..ManhattanOptions::default()
    });
    let start = initial_values(&graph, Initialization::File).unwrap();
    let (optimum, _) = least_squares(&graph, &start);
    let solve = |graph: &PoseGraph| {
        robust::solve(
            graph,
            &start,
            ErrorConvention::G2o,
            "",
            RobustMethod::Auto,
            Strategy::default(),
            lm,
        )
        .unwrap()
    };

    // The information is the noise's, so about 1 % of the true loop closures lie beyond the
    // χ² 0.99 quantile; the refit tests each at 0.01/n for n closures, keeps them all, and
    // ends at the least-squares optimum.
    let clean = solve(&graph);
    let result = solution(&clean.problem.built.problem, &start).unwrap();
    let off = ate(&result, &optimum);
    assert!(off < 1e-4, "auto moved a clean graph by {off} m");
    let dropped = clean.problem.rejected().unwrap().len();
    let loops = graph.loop_closures().count();
    assert_eq!(
        dropped, 0,
        "{dropped} of {loops} true loop closures dropped"
    );
    // 30 false loop closures between random poses
    let edges = graph.edges.len();
    let template = graph.edges[graph.loop_closures().count().min(1)].clone();
    for k in 0..30u64 {
        let mut e = template.clone();
        e.from = (k * 37) % 550;
        e.to = e.from + 20 + (k * 13) % 30;
        graph.edges.push(e);
    }
    let spoiled = solve(&graph);
    let result = solution(&spoiled.problem.built.problem, &start).unwrap();
    let off = ate(&result, &optimum);
    assert!(off < 0.05, "{off} m off with 30 outliers");
    let rejected = spoiled.problem.rejected().unwrap();
    let false_negatives = rejected.iter().filter(|&&i| i < edges).count();
    assert!(
        false_negatives * 50 <= loops,
        "{false_negatives} true edges rejected"
    );
    let caught = rejected.iter().filter(|&&i| i >= edges).count();
    assert!(caught >= 28, "{caught} of 30 outliers rejected");
}

#[test]
fn init_auto_escapes_the_minimum_an_odometry_guess_traps_lm_in() {
    // The rotations are 20x noisier than their information says, as in Olson's M3500
    // variants: the chained guess is far off and local methods may stop in a poor minimum.
    // Auto is never worse than the file's guess, and on some seeds far better.
    let info = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
        1.0 / 0.03f64.powi(2),
        1.0 / 0.03f64.powi(2),
        1.0 / 0.01f64.powi(2),
    ]));
    let mut escaped = 0;
    for seed in 1..=4 {
        let (mut graph, truth) = manhattan(&ManhattanOptions {
            poses: 800,
            sigmas: [0.03, 0.03, 0.2],
            seed,
            ..ManhattanOptions::default()
        });
        for e in &mut graph.edges {
            e.information = info.clone();
        }
        let file = initial_values(&graph, Initialization::File).unwrap();
        let chosen = init::auto(&graph, ErrorConvention::G2o).unwrap();
        assert_eq!(chosen.how, Initialization::Chordal, "seed {seed}");
        assert!(chosen.chordal_chi2.unwrap() < chosen.file_chi2);
        let (from_file, chi2_file) = least_squares(&graph, &file);
        let (from_auto, chi2_auto) = least_squares(&graph, &chosen.values);
        assert!(
            chi2_auto <= chi2_file * (1.0 + 1e-6),
            "seed {seed}: auto χ² {chi2_auto} against the file's {chi2_file}"
        );
        if chi2_auto < 0.5 * chi2_file {
            escaped += 1;
            let truth: BTreeMap<u64, Vertex> = truth
                .iter()
                .enumerate()
                .map(|(i, x)| (i as u64, Vertex::Se2(*x)))
                .collect();
            assert!(ate(&from_auto, &truth) < ate(&from_file, &truth));
        }
    }
    assert!(
        escaped > 0,
        "no seed trapped the file's guess: the test shows nothing"
    );
}

#[test]
fn init_auto_keeps_a_guess_that_already_fits() {
    let (graph, _) = manhattan(&ManhattanOptions {
        poses: 300,
        ..ManhattanOptions::default()
    });
    let start = initial_values(&graph, Initialization::File).unwrap();
    let (optimum, _) = least_squares(&graph, &start);
    let mut solved = graph.clone();
    solved.vertices = optimum;
    let chosen = init::auto(&solved, ErrorConvention::G2o).unwrap();
    assert_eq!(chosen.how, Initialization::File);
    assert!(chosen.chordal_chi2.is_none(), "the relaxation was computed");
}

/// The 3D case in miniature: a 5 × 5 × 5 grid of SE(3) poses (300 edges) from its
/// odometry-chained guess, with 150 random outliers (a third of all edges). Over 10 seeds and
/// 100 or 500 outliers, random or in local groups, `auto` and GNC-TLS ended within 0.016 m of
/// the clean optimum every time (`sextant generate grid --three-d --layers 5 --poses 125`).
#[test]
fn auto_and_gnc_on_a_3d_grid_where_a_third_of_the_edges_are_outliers() {
    let (graph, _) = grid(&GridOptions {
        poses: 125,
        three_d: true,
        layers: 5,
        seed: 4,
        ..GridOptions::default()
    });
    let start = initial_values(&graph, Initialization::File).unwrap();
    let (optimum, _) = least_squares(&graph, &start);
    // Clean, `auto` keeps every loop closure: with a fixed 0.99 quantile it left out 2 of
    // 176 on a grid like this one and ended 1 cm off.
    let (result, rejected) = solve_rejecting(&graph, &start, RobustMethod::Auto);
    assert!(rejected.is_empty(), "clean: {} rejected", rejected.len());
    let off = ate(&result, &optimum);
    assert!(off < 1e-4, "clean: {off} m off the least-squares optimum");
    let spoiled = corrupt(
        &graph,
        &CorruptOptions {
            outliers: 150,
            mode: OutlierMode::Random,
            seed: 4,
            ..CorruptOptions::default()
        },
    )
    .unwrap();
    assert_eq!(spoiled.graph.edges.len(), 450);
    for method in [RobustMethod::Auto, RobustMethod::GncTls(None)] {
        let (result, rejected) = solve_rejecting(&spoiled.graph, &start, method);
        let off = ate(&result, &optimum);
        assert!(off < 0.1, "{method}: {off} m off the clean optimum");
        let caught = spoiled
            .outliers
            .iter()
            .filter(|i| rejected.contains(i))
            .count();
        assert!(caught >= 147, "{method}: {caught} of 150 outliers rejected");
    }
}

/// Leaving the rejected edges' couplings out of H (`Options::weak_coupling`) changes the
/// cost of an iteration, not its step: switchable constraints (three variables per edge) and
/// DCS on an 800-pose Manhattan world with 100 random outliers take the same iterations to
/// the same optimum and reject the same edges with and without it, and with it at least the
/// outliers' blocks were left out.
#[test]
fn leaving_rejected_edges_out_of_the_factorisation_keeps_the_steps() {
    let (graph, _) = manhattan(&ManhattanOptions {
        poses: 800,
        seed: 2,
        ..ManhattanOptions::default()
    });
    let start = initial_values(&graph, Initialization::File).unwrap();
    let spoiled = corrupt(
        &graph,
        &CorruptOptions {
            outliers: 100,
            mode: OutlierMode::Random,
            seed: 7,
            ..CorruptOptions::default()
        },
    )
    .unwrap();
    for method in [RobustMethod::Switchable(1.0), RobustMethod::Dcs(1.0)] {
        let mut runs = Vec::new();
        for weak_coupling in [0.0, Options::default().weak_coupling] {
            let mut problem = robust::build(
                &spoiled.graph,
                &start,
                ErrorConvention::G2o,
                "",
                method,
                Selection::LoopClosures,
            )
            .unwrap();
            let summaries = problem
                .optimize(|p| {
                    LevenbergMarquardt::new(Options {
                        num_threads: 1,
                        weak_coupling,
                        ..Options::default()
                    })
                    .optimize(p)
                })
                .unwrap();
            let last = summaries.last().unwrap().clone();
            runs.push((last, problem.rejected().unwrap()));
        }
        let ((full, full_rejected), (pruned, pruned_rejected)) = (&runs[0], &runs[1]);
        assert_eq!(full.weak_blocks, 0);
        assert!(
            pruned.weak_blocks >= 100,
            "{method}: {}",
            pruned.weak_blocks
        );

        assert_eq!(full.iterations.len(), pruned.iterations.len(), "{method}");
        let gap = (full.final_cost - pruned.final_cost).abs() / full.final_cost;
        assert!(
            gap < 1e-9,
            "{method}: {} against {}",
            full.final_cost,
            pruned.final_cost
        );
        assert_eq!(full_rejected, pruned_rejected, "{method}");
        assert!(spoiled.outliers.iter().all(|o| pruned_rejected.contains(o)));
    }
}
