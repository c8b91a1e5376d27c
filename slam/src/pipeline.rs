//! The pose-graph pipeline: one call from a loaded graph and a [`Job`] (initialisation, error
//! convention, robust method and where it applies, optimiser, linear solver, threads, limits,
//! ground truth) to the solved graph and a serialisable [`Report`], what `sextant optimize
//! --json` prints.
//!
//! ```
//! use sextant_slam::io::{ReadOptions, read_graph};
//! use sextant_slam::pipeline::{Job, run};
//! # let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/manhattan1000.g2o");
//! let loaded = read_graph(&path, &ReadOptions::default())?;
//! let outcome = run(&loaded, "manhattan1000.g2o", &Job::default(), None)?;
//! assert!(outcome.report.final_chi2 < outcome.report.initial_chi2);
//! assert_eq!(outcome.solution.len(), 1000);
//! # Ok::<(), sextant_slam::SlamError>(())
//! ```
//!
//! [`run`] is [`start`] then [`solve`]; a program that reports between the two (the `sextant`
//! program prints the choice of the start before the iterations) calls them in turn.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use sextant_core::{Observer, Optimizer, OptimizerKind, OptimizerSpec, Summary};
use sextant_manifolds::Se3;

use crate::SlamError;
use crate::graph::{PoseGraph, Vertex};
use crate::init::{self, Initialization, initial_values};
use crate::io::{self, Format, Loaded};
use crate::metrics::{Alignment, TrajectoryErrors, evaluate, matched};
use crate::plot::PlotData;
use crate::posegraph::{ErrorConvention, solution};
use crate::robust::{self, RobustMethod, Selection, Strategy};

/// What to do with a graph: everything `sextant optimize` takes but the files.
#[derive(Clone, Debug, Default)]
pub struct Job {
    /// How the start is chosen. [`Initialization::Auto`] takes the file's guess when the
    /// graph has robust edges (see [`start`]).
    pub init: Initialization,
    /// The error convention the information matrices are read in.
    pub convention: ErrorConvention,
    /// The robust method; with [`RobustMethod::None`] edges the file tags robust keep their
    /// tags.
    pub robust: RobustMethod,
    /// Which edges the robust method goes on.
    pub robust_on: Selection,
    /// Return the robust method's own estimate: no least-squares refit of the edges that
    /// switchable constraints or DCS keep ([`robust::Strategy::refit`]). Default false.
    pub no_refit: bool,
    /// The optimiser, its linear solver, threads and limits. Its `kind` is run only when
    /// [`optimizer_named`](Job::optimizer_named) is set; otherwise [`solve`] runs
    /// [`default_optimizer`] for the graph.
    pub optimizer: OptimizerSpec,
    /// Whether `optimizer.kind` was chosen by the user. Default false: the optimiser is
    /// [`default_optimizer`]'s choice for the graph and the robust method.
    pub optimizer_named: bool,
    /// A ground truth (g2o vertices, TUM/KITTI or "x y θ" lines) to compute ATE and RPE.
    pub ground_truth: Option<PathBuf>,
}

/// The start [`start`] chose.
#[derive(Clone, Debug)]
pub struct Start {
    /// The initial values.
    pub values: BTreeMap<u64, Vertex>,
    /// The guess taken: `file`, `odometry` or `chordal`.
    pub init: &'static str,
    /// One line on the choice, for `auto` (empty otherwise).
    pub note: String,
    /// Seconds spent choosing it.
    pub seconds: f64,
}

/// The report of one run, as `sextant optimize --json` prints it (field for field).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Report {
    /// The input's name.
    pub input: String,
    /// Variables of the problem solved.
    pub variables: usize,
    /// Factors of the problem solved.
    pub factors: usize,
    /// χ² at the start.
    pub initial_chi2: f64,
    /// χ² at the solution.
    pub final_chi2: f64,
    /// The error convention's name.
    pub error_convention: &'static str,
    /// The optimiser's name.
    pub optimizer: &'static str,
    /// The linear solver's name.
    pub linear_solver: &'static str,
    /// Iterations over every solve (GNC rounds, staged robust solves).
    pub iterations: usize,
    /// Accepted steps over every solve.
    pub accepted_steps: usize,
    /// The robust method, as `--robust` spells it.
    pub robust: String,
    /// Robust edges.
    pub robust_edges: usize,
    /// Indices of the robust edges rejected (scale below 0.5).
    pub rejected: Vec<usize>,
    /// Why the winning solve stopped.
    pub termination: String,
    /// Seconds from the start to the solution.
    pub solve_seconds: f64,
    /// Seconds of structure building and symbolic analysis of the winning solve.
    pub setup_seconds: f64,
    /// Seconds evaluating and linearising, over every solve.
    pub linearize_seconds: f64,
    /// Seconds in the linear solver, over every solve.
    pub linear_solver_seconds: f64,
    /// Seconds in all (the program adds the time to read the file).
    pub total_seconds: f64,
    /// The guess started from (`file`, `odometry`, `chordal`).
    pub init: &'static str,
    /// Seconds spent choosing it.
    pub init_seconds: f64,
    /// The pose anchored because the file fixes none.
    pub anchored: Option<u64>,
    /// Information matrices repaired while reading.
    pub repaired_information: usize,
    /// ATE RMSE against the ground truth \[m\].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ate_rmse: Option<f64>,
    /// RPE RMSE, translation \[m\].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rpe_rmse: Option<f64>,
    /// RPE RMSE, rotation \[rad\].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rpe_rotation_rmse: Option<f64>,
}

/// A solved graph: the report, the start, the solution and the merged summary.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The report.
    pub report: Report,
    /// The start.
    pub initial: BTreeMap<u64, Vertex>,
    /// The solution, every vertex of the graph (fixed ones at their start).
    pub solution: BTreeMap<u64, Vertex>,
    /// Every solve merged ([`Summary::merge`]): the first start, the winner's end.
    pub summary: Summary,
    /// ATE and RPE, with a ground truth.
    pub errors: Option<TrajectoryErrors>,
}

/// Chooses the start `job.init` asks for. With [`Initialization::Auto`] a graph with robust
/// edges (a robust method, or robust records in the file) starts from the file's guess: the
/// chordal relaxation is least squares over every edge, so outliers bend it (on M3500 with
/// 500 random outliers, SC from the chordal guess ended 31.8 m off, from the file's 0.010 m).
pub fn start(graph: &PoseGraph, job: &Job) -> Result<Start, SlamError> {
    let t = Instant::now();
    let robust_graph = has_robust_edges(graph, job.robust);
    let (values, how, note) = match job.init {
        Initialization::Auto if robust_graph => (
            initial_values(graph, Initialization::File)?,
            Initialization::File,
            "init auto: the file's guess (robust edges: no chordal relaxation)".to_string(),
        ),
        Initialization::Auto => {
            let chosen = init::auto(graph, job.convention)?;
            let note = describe_choice(&chosen);
            (chosen.values, chosen.how, note)
        }
        how => (initial_values(graph, how)?, how, String::new()),
    };
    let init = match how {
        Initialization::Odometry => "odometry",
        Initialization::Chordal => "chordal",
        // `auto` resolves to the file's guess or the chordal relaxation
        Initialization::File | Initialization::Auto => "file",
    };
    Ok(Start {
        values,
        init,
        note,
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// Whether `graph` solved with `robust` has robust edges: a robust method, or robust records
/// in the file (Vertigo's switchable and max-mixture edges).
fn has_robust_edges(graph: &PoseGraph, robust: RobustMethod) -> bool {
    robust != RobustMethod::None || graph.edges.iter().any(|e| e.robust.is_some())
}

/// The optimiser a [`Job`] runs when none is named: Levenberg-Marquardt on a least-squares
/// graph, Dogleg on a graph with robust edges (a robust method, or robust records in the
/// file).
///
/// Robust edges change their weight (DCS, M-estimators, GNC) or bring variables of their own
/// (switches, covariances), and Levenberg-Marquardt then crawls: once a Gauss-Newton step
/// fails, its damped steps must each lower the cost, and the damping hovers between 1e-5 and
/// 1e-3 with every other step rejected. Dogleg keeps the Gauss-Newton step whenever it fits
/// its trust region, accepts it non-monotonically as Levenberg-Marquardt does before its
/// first failure, and a rejected step costs no new solve. Measured on one thread
/// (`cargo bench -p sextant-benches --bench robust`, `sextant optimize --threads 1`,
/// `robust_benchmark --optimizer lm|dogleg`; 2026-12-18 for LM, 2026-12-21 for Dogleg):
/// - City10000 with 1000 random outliers (seed 1), switchable constraints: LM 530
///   iterations and 226.6 s (its first solve stuck with 8210 of 11688 closures switched
///   off, then the graduated fallback), Dogleg 40 iterations and 7.4 s, both 1.6 mm ATE off
///   the clean optimum;
/// - from the files' vertices, SC and DCS on M3500 and City10000 with 100, 500 and 1000
///   random, local, group and local-group outliers, 3 seeds: every run within 0.1 m of the
///   clean optimum, precision 1.000 in every cell (with a monotone Dogleg SC missed one
///   City10000 run with 1000 grouped outliers, 4.2 m off after 100 iterations);
/// - M3500 with 1000 random outliers, LM → Dogleg: SC 35 → 24 iterations, DCS 12 → 9
///   (0.45 → 0.21 s), `auto` 17 → 14 (0.53 → 0.24 s); DCE fails with both (770 and 580
///   iterations, about 30 m off, 41-43 s);
/// - edges-only Intel and M3500, 0, 100 and 500 random and local-group outliers, 3 seeds,
///   `auto`, SC and DCS: the same success and precision/recall in every cell, the same or
///   fewer iterations, the solve time over the clean solve's at most 8.8× (LM: 16×);
/// - Sphere2500, the same cells from the file's guess and from the edges: the same success
///   and precision/recall (within 0.002), the same iterations, and faster in every cell (SC
///   with 500 random outliers: 17.6× the clean solve against 27.8×).
///
/// Least squares keeps Levenberg-Marquardt, which takes Gauss-Newton's iterations on the
/// shared pose graphs (the side-by-side table of the README).
pub fn default_optimizer(graph: &PoseGraph, robust: RobustMethod) -> OptimizerKind {
    if has_robust_edges(graph, robust) {
        OptimizerKind::Dogleg
    } else {
        OptimizerKind::LevenbergMarquardt
    }
}

/// One line on what [`init::auto`] chose.
fn describe_choice(chosen: &init::Chosen) -> String {
    match chosen.chordal_chi2 {
        None => format!(
            "init auto: the file's guess fits the measurements (χ² {:.6e})",
            chosen.file_chi2
        ),
        Some(c) => format!(
            "init auto: {} (χ² {:.6e} chordal, {:.6e} file)",
            if chosen.how == Initialization::Chordal {
                "chordal relaxation"
            } else {
                "the file's guess"
            },
            c,
            chosen.file_chi2
        ),
    }
}

/// Solves `loaded` (named `name` in messages) from `start` as `job` says, calling `observer`
/// after every iteration of every solve, and evaluates the result against the ground truth.
pub fn solve(
    loaded: &Loaded,
    name: &str,
    job: &Job,
    start: &Start,
    observer: Option<Observer>,
) -> Result<Outcome, SlamError> {
    let graph = &loaded.graph;
    let t = Instant::now();
    let mut spec = job.optimizer.clone();
    if !job.optimizer_named {
        spec.kind = default_optimizer(graph, job.robust);
    }
    let mut optimizer = spec.build(observer);
    // A capped first stage runs on its own optimiser, built on first use.
    let mut capped: Option<(usize, Box<dyn Optimizer>)> = None;
    let solved = robust::solve(
        graph,
        &start.values,
        job.convention,
        name,
        job.robust,
        Strategy {
            selection: job.robust_on,
            refit: !job.no_refit,
        },
        |p, cap| match cap {
            None => optimizer.optimize(p),
            Some(n) => {
                if capped.as_ref().is_some_and(|(m, _)| *m != n) {
                    capped = None;
                }
                let (_, o) = capped.get_or_insert_with(|| {
                    let mut s = spec.clone();
                    s.options.max_iterations = s.options.max_iterations.min(n);
                    (n, s.build(None))
                });
                o.optimize(p)
            }
        },
    )?;
    let summaries = &solved.summaries;
    let summary = Summary::merge(summaries, solved.winner).ok_or(SlamError::NotSolved)?;
    let rejected = solved.problem.rejected()?;
    let problem = &solved.problem.built.problem;
    let result = solution(problem, &start.values)?;
    let solve_seconds = t.elapsed().as_secs_f64();
    let errors = match &job.ground_truth {
        Some(path) => Some(errors(graph, &result, path)?),
        None => None,
    };
    let winner = &summaries[solved.winner];
    let records = || summaries.iter().flat_map(|s| &s.iterations);
    let report = Report {
        input: name.to_string(),
        variables: problem.num_variables(),
        factors: problem.num_factors(),
        initial_chi2: summary.initial_chi2,
        final_chi2: summary.final_chi2,
        error_convention: job.convention.name(),
        optimizer: summary.optimizer,
        linear_solver: summary.linear_solver,
        iterations: summary.iterations.len(),
        accepted_steps: summary.accepted_steps(),
        robust: job.robust.to_string(),
        robust_edges: solved.problem.robust.len(),
        rejected,
        termination: format!("{:?}", summary.termination),
        solve_seconds,
        setup_seconds: winner.setup_seconds,
        linearize_seconds: records().map(|r| r.linearize_seconds).sum(),
        linear_solver_seconds: records().map(|r| r.solve_seconds).sum(),
        total_seconds: start.seconds + t.elapsed().as_secs_f64(),
        init: start.init,
        init_seconds: start.seconds,
        anchored: solved.problem.built.anchored,
        repaired_information: loaded.repaired_information,
        ate_rmse: errors.as_ref().map(|e| e.ate.rmse),
        rpe_rmse: errors.as_ref().map(|e| e.rpe_translation.rmse),
        rpe_rotation_rmse: errors.as_ref().map(|e| e.rpe_rotation.rmse),
    };
    Ok(Outcome {
        report,
        initial: start.values.clone(),
        solution: result,
        summary,
        errors,
    })
}

/// [`start`] then [`solve`]: the whole pipeline in one call.
pub fn run(
    loaded: &Loaded,
    name: &str,
    job: &Job,
    observer: Option<Observer>,
) -> Result<Outcome, SlamError> {
    let s = start(&loaded.graph, job)?;
    solve(loaded, name, job, &s, observer)
}

/// ATE (aligned in SE(2) or SE(3) as the graph is) and RPE of `result` against the ground
/// truth in `path`.
fn errors(
    graph: &PoseGraph,
    result: &BTreeMap<u64, Vertex>,
    path: &Path,
) -> Result<TrajectoryErrors, SlamError> {
    let truth = io::read_trajectory(path)?;
    let (est, gt) = matched(&io::trajectory(result), &truth);
    let align = if graph.is_3d() {
        Alignment::Se3
    } else {
        Alignment::Se2
    };
    Ok(evaluate(&est, &gt, align)?)
}

/// The graph format a path's extension asks for: TORO for `.graph`, g2o otherwise.
pub fn graph_format(path: &Path) -> Format {
    let toro = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("graph"));
    if toro { Format::Toro } else { Format::G2o }
}

/// Writes `graph` with its vertices replaced by `vertices`, atomically, in the format the
/// extension of `path` asks for: the trajectory for `.tum` (the vertex id as the timestamp)
/// and `.kitti`, the graph in TORO for `.graph`, in g2o otherwise.
pub fn write(
    graph: &PoseGraph,
    vertices: &BTreeMap<u64, Vertex>,
    path: &Path,
) -> Result<(), SlamError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    match ext.as_str() {
        "tum" => {
            let poses: Vec<(f64, Se3)> = io::trajectory(vertices)
                .into_iter()
                .map(|(id, x)| (id as f64, x))
                .collect();
            io::write_tum(&poses, path)?;
        }
        "kitti" => {
            let poses: Vec<Se3> = io::trajectory(vertices)
                .into_iter()
                .map(|(_, x)| x)
                .collect();
            io::write_kitti(&poses, path)?;
        }
        _ => {
            let mut solved = graph.clone();
            solved.vertices = vertices.clone();
            io::write_graph(&solved, path, graph_format(path))?;
        }
    }
    Ok(())
}

impl Outcome {
    /// The picture of the run: the start and the solution of `graph` (the graph solved), with
    /// its loop closures and a title naming the file `name`.
    pub fn plot_data(&self, graph: &PoseGraph, name: &str) -> PlotData {
        let pos = |v: &BTreeMap<u64, Vertex>| -> Vec<[f64; 3]> {
            io::trajectory(v)
                .iter()
                .map(|(_, x)| {
                    let t = x.translation();
                    [t.x, t.y, t.z]
                })
                .collect()
        };
        let index: BTreeMap<u64, usize> = io::trajectory(&self.solution)
            .iter()
            .enumerate()
            .map(|(i, (id, _))| (*id, i))
            .collect();
        let loops = graph
            .loop_closures()
            .filter_map(|e| Some((*index.get(&e.from)?, *index.get(&e.to)?)))
            .collect();
        let file = Path::new(name)
            .file_name()
            .map(|f| f.to_string_lossy().to_string())
            .unwrap_or_default();
        let r = &self.report;
        PlotData {
            title: format!(
                "{file}: χ² {:.1} → {:.1} ({} convention, {} iterations)",
                r.initial_chi2,
                r.final_chi2,
                r.error_convention,
                self.summary.iterations.len()
            ),
            before: pos(&self.initial),
            after: pos(&self.solution),
            truth: None,
            loops,
            three_d: graph.is_3d(),
        }
    }
}
