//! `sextant optimize`: the arguments, mapped onto a [`Job`] of the pipeline.

use std::path::PathBuf;
use std::time::Instant;

use clap::ValueEnum;
use sextant_core::linear::LinearSolverKind;
use sextant_core::{IterationRecord, OptimizerKind, OptimizerSpec, Options};
use sextant_slam::SlamError;
use sextant_slam::init::Initialization;
use sextant_slam::io::ReadOptions;
use sextant_slam::pipeline::{self, Job};
use sextant_slam::plot::plot_trajectories;
use sextant_slam::posegraph::ErrorConvention;
use sextant_slam::robust::{RobustMethod, Selection};

use crate::{load, print_json};

#[derive(Clone, Copy, ValueEnum)]
enum RobustOnArg {
    LoopClosures,
    All,
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum OptimizerArg {
    Lm,
    Gn,
    Dogleg,
}

#[derive(Clone, Copy, ValueEnum)]
enum SolverArg {
    Cholesky,
    Ldlt,
    Qr,
    Dense,
    Pcg,
    DenseSchur,
    SparseSchur,
    IterativeSchur,
}

#[derive(Clone, Copy, ValueEnum)]
enum ErrorArg {
    G2o,
    Lie,
}

#[derive(Clone, Copy, ValueEnum)]
enum InitArg {
    Auto,
    File,
    Odometry,
    Chordal,
}

#[derive(clap::Args)]
pub struct OptimizeArgs {
    /// The pose graph (.g2o or .graph; the content decides when the extension does not).
    input: PathBuf,
    /// Where to write the optimised graph (.g2o, .graph), or its trajectory (.tum, .kitti).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// The optimiser; by default lm on a least-squares graph and dogleg on one with robust
    /// edges (a robust method, or robust records in the file).
    #[arg(long, value_enum)]
    optimizer: Option<OptimizerArg>,
    /// The linear solver. The Schur ones eliminate the landmarks first.
    #[arg(long, value_enum, default_value = "cholesky")]
    linear_solver: SolverArg,
    /// The error convention the information matrices are read in: g2o's own errors (what g2o
    /// and Ceres minimise) or Log(z⁻¹ xi⁻¹ xj) (what GTSAM minimises).
    #[arg(long, value_enum, default_value = "g2o")]
    error: ErrorArg,
    /// The initial guess: auto (the file's when it fits the measurements, else the lower-χ²
    /// of it and the chordal relaxation), the file's vertices, a spanning tree of the
    /// measurements, or the chordal relaxation of the rotations.
    #[arg(long, value_enum, default_value = "auto")]
    init: InitArg,
    /// Repair information matrices that are not symmetric positive definite (eigenvalues
    /// floored) instead of rejecting the file.
    #[arg(long)]
    fix_information: bool,
    /// At most this many iterations.
    #[arg(long, default_value_t = 100)]
    max_iterations: usize,
    /// Threads for the linearisation (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Draw the trajectory before and after into this .svg or .png.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// A ground truth (g2o vertices, or one "x y θ" line per pose) to compute ATE and RPE.
    #[arg(long)]
    ground_truth: Option<PathBuf>,
    /// A robust method for the edges --robust-on picks: none, auto, huber:K, cauchy:K, gm:K,
    /// tukey:K, dcs:PHI, sc[:SIGMA], sc-sigmoid, dce, cdce, maxmix:W[:S], gnc-tls, gnc-gm.
    /// With none, edges the file itself makes robust (Vertigo's switchable and max-mixture
    /// records) keep their method.
    #[arg(long, default_value = "none")]
    robust: RobustMethod,
    /// Which edges --robust applies to: loop closures (edges between non-consecutive ids) or
    /// all.
    #[arg(long, value_enum, default_value = "loop-closures")]
    robust_on: RobustOnArg,
    /// Keep the robust method's own estimate: no least-squares refit of the edges that sc,
    /// sc-sigmoid or dcs keep, and no readmission of the compatible ones they reject (auto
    /// always refits).
    #[arg(long)]
    no_refit: bool,
    /// Print one JSON object with the results on stdout.
    #[arg(long)]
    json: bool,
}

impl OptimizeArgs {
    /// The pipeline's job.
    fn job(&self) -> Job {
        Job {
            init: match self.init {
                InitArg::Auto => Initialization::Auto,
                InitArg::File => Initialization::File,
                InitArg::Odometry => Initialization::Odometry,
                InitArg::Chordal => Initialization::Chordal,
            },
            convention: match self.error {
                ErrorArg::G2o => ErrorConvention::G2o,
                ErrorArg::Lie => ErrorConvention::Lie,
            },
            robust: self.robust,
            robust_on: match self.robust_on {
                RobustOnArg::LoopClosures => Selection::LoopClosures,
                RobustOnArg::All => Selection::All,
            },
            no_refit: self.no_refit,
            optimizer: OptimizerSpec {
                kind: match self.optimizer {
                    Some(OptimizerArg::Lm) | None => OptimizerKind::LevenbergMarquardt,
                    Some(OptimizerArg::Gn) => OptimizerKind::GaussNewton,
                    Some(OptimizerArg::Dogleg) => OptimizerKind::Dogleg,
                },
                linear_solver: match self.linear_solver {
                    SolverArg::Cholesky => LinearSolverKind::Cholesky,
                    SolverArg::Ldlt => LinearSolverKind::Ldlt,
                    SolverArg::Qr => LinearSolverKind::Qr,
                    SolverArg::Dense => LinearSolverKind::Dense,
                    SolverArg::Pcg => LinearSolverKind::Pcg,
                    SolverArg::DenseSchur => LinearSolverKind::DenseSchur,
                    SolverArg::SparseSchur => LinearSolverKind::SparseSchur,
                    SolverArg::IterativeSchur => LinearSolverKind::IterativeSchur,
                },
                options: Options {
                    max_iterations: self.max_iterations,
                    num_threads: self.threads,
                    ..Options::default()
                },
            },
            optimizer_named: self.optimizer.is_some(),
            ground_truth: self.ground_truth.clone(),
        }
    }
}

fn iteration_line(r: &IterationRecord, start: Instant) -> String {
    format!(
        "{:>4} {:>15.6e} {:>12.4e} {:>10.3e} {:>10.2e} {:>8.3}{}",
        r.iteration,
        2.0 * r.cost,
        2.0 * r.cost_change,
        r.step_norm,
        r.damping,
        start.elapsed().as_secs_f64(),
        if r.accepted { "" } else { "  (rejected)" }
    )
}

/// Runs `sextant optimize`: the pipeline, with its progress on stderr.
pub fn optimize(args: OptimizeArgs) -> Result<(), SlamError> {
    let t = Instant::now();
    let name = args.input.display().to_string();
    let options = ReadOptions {
        fix_information: args.fix_information,
    };
    let loaded = load(&args.input, &options)?;
    if args.fix_information && loaded.repaired_information > 0 {
        eprintln!(
            "repaired {} information matrices that were not positive definite",
            loaded.repaired_information
        );
    }
    let graph = &loaded.graph;
    let job = args.job();
    let start = pipeline::start(graph, &job)?;
    if !start.note.is_empty() {
        eprintln!("{}", start.note);
    }
    eprintln!(
        "{name}: {} poses, {} edges, {} error convention, robust method {}",
        graph.vertices.len().max(start.values.len()),
        graph.edges.len(),
        job.convention.name(),
        job.robust
    );
    eprintln!("iter              χ²          Δχ²     |step|    damping  time[s]");
    let t0 = Instant::now();
    let observer = Box::new(move |r: &IterationRecord| {
        eprintln!("{}", iteration_line(r, t0));
        true
    });
    let mut outcome = pipeline::solve(&loaded, &name, &job, &start, Some(observer))?;
    report(&outcome.report);
    if let Some(out) = &args.output {
        pipeline::write(graph, &outcome.solution, out)?;
    }
    if let Some(plot) = &args.plot {
        plot_trajectories(&outcome.plot_data(graph, &name), plot)?;
    }
    if args.json {
        outcome.report.total_seconds = t.elapsed().as_secs_f64();
        print_json(&serde_json::to_value(&outcome.report).map_err(SlamError::from)?);
    }
    Ok(())
}

/// The run's summary lines on stderr.
fn report(r: &pipeline::Report) {
    if let Some(id) = r.anchored {
        eprintln!("no vertex is fixed: anchoring the first pose ({id})");
    }
    if r.robust_edges > 0 {
        eprintln!(
            "{} of {} robust edges rejected (scale < 0.5)",
            r.rejected.len(),
            r.robust_edges
        );
    }
    eprintln!(
        "χ² {:.6} -> {:.6} in {} iterations, {:.3} s ({}, {} convention)",
        r.initial_chi2,
        r.final_chi2,
        r.iterations,
        r.solve_seconds,
        r.termination,
        r.error_convention
    );
    if let (Some(ate), Some(rpe), Some(rot)) = (r.ate_rmse, r.rpe_rmse, r.rpe_rotation_rmse) {
        eprintln!("ATE RMSE {ate:.6} m, RPE RMSE {rpe:.6} m / {rot:.6} rad");
    }
}
