//! `sextant`: optimise, evaluate and draw pose graphs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand, ValueEnum};
use sextant_core::linear::{
    ConjugateGradient, DenseCholesky, LinearSolver, SparseCholesky, SparseLdlt, SparseQr,
};
use sextant_core::{Dogleg, GaussNewton, IterationRecord, LevenbergMarquardt, Options, Summary};
use sextant_manifolds::Se3;
use sextant_slam::SlamError;
use sextant_slam::graph::{PoseGraph, Vertex};
use sextant_slam::init::{Initialization, initial_values};
use sextant_slam::io::{self, Format, ReadOptions};
use sextant_slam::metrics::{Alignment, TrajectoryErrors, evaluate};
use sextant_slam::plot::{PlotData, plot_trajectories};
use sextant_slam::posegraph::{ErrorConvention, build_problem, solution};

#[derive(Parser)]
#[command(
    name = "sextant",
    version,
    about = "Pose-graph optimisation on manifolds"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Optimise a pose graph (g2o or TORO) and write, plot and evaluate the result.
    Optimize(OptimizeArgs),
    /// Compare an estimated trajectory with a ground truth: ATE and RPE.
    Evaluate(EvaluateArgs),
}

#[derive(Clone, Copy, ValueEnum)]
enum OptimizerArg {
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
}

#[derive(Clone, Copy, ValueEnum)]
enum ErrorArg {
    G2o,
    Lie,
}

#[derive(Clone, Copy, ValueEnum)]
enum InitArg {
    File,
    Odometry,
    Chordal,
}

#[derive(Clone, Copy, ValueEnum)]
enum AlignArg {
    None,
    Se2,
    Se3,
    Sim3,
}

#[derive(clap::Args)]
struct OptimizeArgs {
    /// The pose graph (.g2o or .graph; the content decides when the extension does not).
    input: PathBuf,
    /// Where to write the optimised graph (.g2o, .graph), or its trajectory (.tum, .kitti).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// The optimiser.
    #[arg(long, value_enum, default_value = "lm")]
    optimizer: OptimizerArg,
    /// The linear solver.
    #[arg(long, value_enum, default_value = "cholesky")]
    linear_solver: SolverArg,
    /// The error convention the information matrices are read in: g2o's own errors (what g2o
    /// and Ceres minimise) or Log(z⁻¹ xi⁻¹ xj) (what GTSAM minimises).
    #[arg(long, value_enum, default_value = "g2o")]
    error: ErrorArg,
    /// The initial guess: the file's vertices, a spanning tree of the measurements, or the
    /// chordal relaxation of the rotations.
    #[arg(long, value_enum, default_value = "file")]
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
    /// Print one JSON object with the results on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct EvaluateArgs {
    /// The estimate (g2o, TORO, or "x y θ" lines).
    estimate: PathBuf,
    /// The ground truth, in the same forms.
    #[arg(long)]
    ground_truth: PathBuf,
    /// How to align the estimate before the absolute error.
    #[arg(long, value_enum, default_value = "se3")]
    align: AlignArg,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn"))
        .format_timestamp(None)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Optimize(args) => optimize(args),
        Command::Evaluate(args) => evaluate_command(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn linear_solver(arg: SolverArg, threads: usize) -> Box<dyn LinearSolver> {
    let par = match threads {
        1 => faer::Par::Seq,
        n => faer::Par::rayon(n),
    };
    match arg {
        SolverArg::Cholesky => Box::new(SparseCholesky::default().with_parallelism(par)),
        SolverArg::Ldlt => Box::new(SparseLdlt::default()),
        SolverArg::Qr => Box::new(SparseQr::default()),
        SolverArg::Dense => Box::new(DenseCholesky::default()),
        SolverArg::Pcg => Box::new(ConjugateGradient::default()),
    }
}

/// Positions of the poses of `vertices` in id order, lifted to 3D.
fn trajectory(vertices: &BTreeMap<u64, Vertex>) -> Vec<(u64, Se3)> {
    vertices
        .iter()
        .filter_map(|(&id, v)| match v {
            Vertex::Se2(x) => Some((id, io::se2_to_se3(x))),
            Vertex::Se3(x) => Some((id, *x)),
            _ => None,
        })
        .collect()
}

/// Reads a graph, with a progress bar on stderr for files over 4 MB.
fn load(path: &Path, options: &ReadOptions) -> Result<io::Loaded, SlamError> {
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    if size < 4 << 20 {
        return Ok(io::read_graph(path, options)?);
    }
    let bar = indicatif::ProgressBar::new(size).with_style(
        indicatif::ProgressStyle::with_template("loading {bar:40} {bytes}/{total_bytes} {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let loaded = io::read_graph_with_progress(path, options, &mut |done, _| bar.set_position(done));
    bar.finish_and_clear();
    Ok(loaded?)
}

/// Reads a trajectory from a g2o/TORO graph's vertices or from "x y θ" lines.
fn read_trajectory(path: &Path) -> Result<Vec<(u64, Se3)>, SlamError> {
    let head = std::fs::read(path).map_err(|e| SlamError::Graph {
        message: format!("{}: {e}", path.display()),
    })?;
    let first = String::from_utf8_lossy(&head[..head.len().min(4096)])
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .unwrap_or_default()
        .to_string();
    if first.starts_with(|c: char| c.is_ascii_alphabetic()) {
        let loaded = io::read_graph(path, &ReadOptions::default())?;
        Ok(trajectory(&loaded.graph.vertices))
    } else {
        let poses = io::read_poses_xyt(path)?;
        Ok(poses
            .iter()
            .enumerate()
            .map(|(i, x)| (i as u64, io::se2_to_se3(x)))
            .collect())
    }
}

/// Pairs the poses of `estimate` with those of `truth` by id.
fn matched(estimate: &[(u64, Se3)], truth: &[(u64, Se3)]) -> (Vec<Se3>, Vec<Se3>) {
    let by_id: BTreeMap<u64, Se3> = truth.iter().copied().collect();
    estimate
        .iter()
        .filter_map(|(id, x)| by_id.get(id).map(|t| (*x, *t)))
        .unzip()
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

fn optimize(args: OptimizeArgs) -> Result<(), SlamError> {
    let start = Instant::now();
    let name = args.input.display().to_string();
    let options = ReadOptions {
        fix_information: args.fix_information,
    };
    let loaded = load(&args.input, &options)?;
    for w in &loaded.warnings {
        log::warn!("{w}");
    }
    if args.fix_information && loaded.repaired_information > 0 {
        eprintln!(
            "repaired {} information matrices that were not positive definite",
            loaded.repaired_information
        );
    }
    let graph = loaded.graph;
    let how = match args.init {
        InitArg::File => Initialization::File,
        InitArg::Odometry => Initialization::Odometry,
        InitArg::Chordal => Initialization::Chordal,
    };
    let initial = initial_values(&graph, how)?;
    let convention = match args.error {
        ErrorArg::G2o => ErrorConvention::G2o,
        ErrorArg::Lie => ErrorConvention::Lie,
    };
    let mut built = build_problem(&graph, &initial, convention, &name)?;
    if let Some(id) = built.anchored {
        eprintln!("no vertex is fixed: anchoring the first pose ({id})");
    }
    let opts = Options {
        max_iterations: args.max_iterations,
        num_threads: args.threads,
        ..Options::default()
    };
    let solver = linear_solver(args.linear_solver, args.threads);
    eprintln!(
        "{name}: {} variables, {} factors, {} error convention",
        built.problem.num_variables(),
        built.problem.num_factors(),
        convention.name()
    );
    eprintln!("iter              χ²          Δχ²     |step|    damping  time[s]");
    let t0 = Instant::now();
    let observer = move |r: &IterationRecord| {
        eprintln!("{}", iteration_line(r, t0));
        true
    };
    let solve_start = Instant::now();
    let summary: Summary = match args.optimizer {
        OptimizerArg::Lm => LevenbergMarquardt::new(opts)
            .with_linear_solver(solver)
            .with_observer(observer)
            .optimize(&mut built.problem)?,
        OptimizerArg::Gn => GaussNewton::new(opts)
            .with_linear_solver(solver)
            .with_observer(observer)
            .optimize(&mut built.problem)?,
        OptimizerArg::Dogleg => Dogleg::new(opts)
            .with_linear_solver(solver)
            .with_observer(observer)
            .optimize(&mut built.problem)?,
    };
    let solve_seconds = solve_start.elapsed().as_secs_f64();
    let result = solution(&built.problem, &initial)?;
    eprintln!(
        "χ² {:.6} -> {:.6} in {} iterations, {:.3} s ({:?}, {} convention)",
        summary.initial_chi2,
        summary.final_chi2,
        summary.iterations.len(),
        solve_seconds,
        summary.termination,
        convention.name()
    );
    if let Some(out) = &args.output {
        write_output(&graph, &result, out)?;
    }
    let errors = match &args.ground_truth {
        Some(gt) => {
            let truth = read_trajectory(gt)?;
            let (est, gt) = matched(&trajectory(&result), &truth);
            let align = if graph.is_3d() {
                Alignment::Se3
            } else {
                Alignment::Se2
            };
            Some(evaluate(&est, &gt, align)?)
        }
        None => None,
    };
    if let Some(e) = &errors {
        eprintln!(
            "ATE RMSE {:.6} m, RPE RMSE {:.6} m / {:.6} rad",
            e.ate.rmse, e.rpe_translation.rmse, e.rpe_rotation.rmse
        );
    }
    if let Some(plot) = &args.plot {
        let data = plot_data(&graph, &initial, &result, &name, &summary, convention);
        plot_trajectories(&data, plot)?;
    }
    if args.json {
        let mut json = serde_json::json!({
            "input": name,
            "variables": built.problem.num_variables(),
            "factors": built.problem.num_factors(),
            "initial_chi2": summary.initial_chi2,
            "final_chi2": summary.final_chi2,
            "error_convention": convention.name(),
            "optimizer": summary.optimizer,
            "linear_solver": summary.linear_solver,
            "iterations": summary.iterations.len(),
            "accepted_steps": summary.accepted_steps(),
            "termination": format!("{:?}", summary.termination),
            "solve_seconds": solve_seconds,
            "setup_seconds": summary.setup_seconds,
            "linearize_seconds": summary.iterations.iter().map(|r| r.linearize_seconds).sum::<f64>(),
            "linear_solver_seconds": summary.iterations.iter().map(|r| r.solve_seconds).sum::<f64>(),
            "total_seconds": start.elapsed().as_secs_f64(),
            "anchored": built.anchored,
            "repaired_information": loaded.repaired_information,
        });
        if let Some(e) = &errors {
            json["ate_rmse"] = e.ate.rmse.into();
            json["rpe_rmse"] = e.rpe_translation.rmse.into();
            json["rpe_rotation_rmse"] = e.rpe_rotation.rmse.into();
        }
        print_json(&json);
    }
    Ok(())
}

#[allow(clippy::print_stdout)]
fn print_json(value: &serde_json::Value) {
    println!("{value}");
}

fn write_output(
    graph: &PoseGraph,
    result: &BTreeMap<u64, Vertex>,
    out: &Path,
) -> Result<(), SlamError> {
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    match ext.as_str() {
        "tum" => {
            let poses: Vec<(f64, Se3)> = trajectory(result)
                .into_iter()
                .map(|(id, x)| (id as f64, x))
                .collect();
            io::write_tum(&poses, out)?;
        }
        "kitti" => {
            let poses: Vec<Se3> = trajectory(result).into_iter().map(|(_, x)| x).collect();
            io::write_kitti(&poses, out)?;
        }
        _ => {
            let mut solved = graph.clone();
            solved.vertices = result.clone();
            let format = if ext == "graph" {
                Format::Toro
            } else {
                Format::G2o
            };
            io::write_graph(&solved, out, format)?;
        }
    }
    Ok(())
}

fn plot_data(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    result: &BTreeMap<u64, Vertex>,
    name: &str,
    summary: &Summary,
    convention: ErrorConvention,
) -> PlotData {
    let pos = |v: &BTreeMap<u64, Vertex>| -> Vec<[f64; 3]> {
        trajectory(v)
            .iter()
            .map(|(_, x)| {
                let t = x.translation();
                [t.x, t.y, t.z]
            })
            .collect()
    };
    let index: BTreeMap<u64, usize> = trajectory(result)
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
    PlotData {
        title: format!(
            "{file}: χ² {:.1} → {:.1} ({} convention, {} iterations)",
            summary.initial_chi2,
            summary.final_chi2,
            convention.name(),
            summary.iterations.len()
        ),
        before: pos(initial),
        after: pos(result),
        truth: None,
        loops,
        three_d: graph.is_3d(),
    }
}

fn evaluate_command(args: EvaluateArgs) -> Result<(), SlamError> {
    let est = read_trajectory(&args.estimate)?;
    let truth = read_trajectory(&args.ground_truth)?;
    let (e, t) = matched(&est, &truth);
    let align = match args.align {
        AlignArg::None => Alignment::None,
        AlignArg::Se2 => Alignment::Se2,
        AlignArg::Se3 => Alignment::Se3,
        AlignArg::Sim3 => Alignment::Sim3,
    };
    let errors: TrajectoryErrors = evaluate(&e, &t, align)?;
    let row = |s: &sextant_slam::metrics::Stats| serde_json::json!({"rmse": s.rmse, "mean": s.mean, "median": s.median, "max": s.max});
    if args.json {
        print_json(&serde_json::json!({
            "poses": errors.ate.count,
            "ate": row(&errors.ate),
            "rpe_translation": row(&errors.rpe_translation),
            "rpe_rotation": row(&errors.rpe_rotation),
            "alignment_scale": errors.alignment.scale,
        }));
    } else {
        let table = format!(
            "{} poses matched\n{:<22} {:>12} {:>12} {:>12} {:>12}\n{}\n{}\n{}",
            errors.ate.count,
            "",
            "rmse",
            "mean",
            "median",
            "max",
            stats_line("ATE [m]", &errors.ate),
            stats_line("RPE translation [m]", &errors.rpe_translation),
            stats_line("RPE rotation [rad]", &errors.rpe_rotation)
        );
        print_text(&table);
    }
    Ok(())
}

fn stats_line(name: &str, s: &sextant_slam::metrics::Stats) -> String {
    format!(
        "{name:<22} {:>12.6} {:>12.6} {:>12.6} {:>12.6}",
        s.rmse, s.mean, s.median, s.max
    )
}

#[allow(clippy::print_stdout)]
fn print_text(text: &str) {
    println!("{text}");
}
