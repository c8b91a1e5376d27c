//! `sextant`: optimise, evaluate and draw pose graphs.

mod ba_command;
mod calibrate_command;

use sextant_core::Optimizer as _;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand, ValueEnum};
use sextant_core::linear::{
    ConjugateGradient, DenseCholesky, LinearSolver, SparseCholesky, SparseLdlt, SparseQr,
};
use sextant_core::{
    Dogleg, GaussNewton, IterationRecord, LevenbergMarquardt, Options, Problem, Summary,
};
use sextant_manifolds::Se3;
use sextant_slam::SlamError;
use sextant_slam::corrupt::{
    CorruptOptions, DEFAULT_GROUP_SIZE, OutlierInformation, OutlierMode, corrupt, outliers_path,
    write_outliers,
};
use sextant_slam::graph::{PoseGraph, Vertex};
use sextant_slam::init::{self, Initialization, initial_values};
use sextant_slam::io::{self, Format, ReadOptions};
use sextant_slam::metrics::{Alignment, TrajectoryErrors, evaluate, matched};
use sextant_slam::plot::{PlotData, plot_trajectories};
use sextant_slam::posegraph::{ErrorConvention, solution};
use sextant_slam::robust::{self, RobustMethod, Selection};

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
    /// Add outlier loop closures as Vertigo's generateDataset.py does, and list them in
    /// OUTPUT.outliers.
    Corrupt(CorruptArgs),
    /// Simulate a calibration data set (raw sensor streams and ground truth).
    Simulate(calibrate_command::SimulateArgs),
    /// Estimate poses, calibration parameters and covariances from a calibration data set.
    Calibrate(calibrate_command::CalibrateArgs),
    /// Bundle adjustment of a BAL file, with the points eliminated by a Schur complement.
    Ba(ba_command::BaArgs),
}

#[derive(Clone, Copy, ValueEnum)]
enum RobustOnArg {
    LoopClosures,
    All,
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
    Auto,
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
    /// A robust method for the edges --robust-on picks: none, huber:K, cauchy:K, gm:K,
    /// tukey:K, dcs:PHI, sc[:SIGMA], sc-sigmoid, dce, cdce, maxmix:W[:S], gnc-tls, gnc-gm.
    /// With none, edges the file itself makes robust (Vertigo's switchable and max-mixture
    /// records) keep their method.
    #[arg(long, default_value = "none")]
    robust: RobustMethod,
    /// Which edges --robust applies to: loop closures (edges between non-consecutive ids) or
    /// all.
    #[arg(long, value_enum, default_value = "loop-closures")]
    robust_on: RobustOnArg,
    /// Print one JSON object with the results on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    Random,
    Local,
    Group,
    LocalGroup,
}

#[derive(clap::Args)]
struct CorruptArgs {
    /// The pose graph (.g2o or .graph; the content decides when the extension does not).
    input: PathBuf,
    /// How many outlier edges to add (a group of G counts G; the last group is cut to fit).
    #[arg(long)]
    outliers: usize,
    /// Where they go: both ends uniform (random), at most 20 poses apart (local), or groups of
    /// consecutive edges placed either way (group, local-group).
    #[arg(long, value_enum)]
    mode: ModeArg,
    /// The number of edges in a group (group and local-group modes).
    #[arg(long, default_value_t = DEFAULT_GROUP_SIZE)]
    group_size: usize,
    /// The outliers' information: `diag:V` for V·I, or `copy` for the first loop closure's.
    #[arg(long, default_value = "copy")]
    information: OutlierInformation,
    /// The seed of the random numbers (the same seed gives the same file).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Make every loop closure switchable (Vertigo's VERTEX_SWITCH, EDGE_SWITCH_PRIOR and
    /// EDGE_SE2_SWITCHABLE / EDGE_SE3_SWITCHABLE records).
    #[arg(long)]
    switchable: bool,
    /// Where to write the graph with the outliers (g2o; TORO for .graph); the outliers' edge
    /// indices go to OUTPUT.outliers.
    #[arg(short, long)]
    output: PathBuf,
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
        Command::Corrupt(args) => corrupt_command(args),
        Command::Simulate(args) => calibrate_command::simulate_command(args),
        Command::Calibrate(args) => calibrate_command::calibrate_command(args),
        Command::Ba(args) => ba_command::ba_command(args),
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
    let convention = match args.error {
        ErrorArg::G2o => ErrorConvention::G2o,
        ErrorArg::Lie => ErrorConvention::Lie,
    };
    let init_start = Instant::now();
    // The chordal relaxation is least squares over every edge: outliers bend it, so a robust
    // solve starts from the file's guess (on M3500 with 500 random outliers, SC from the
    // chordal guess ended 31.8 m off, from the file's 0.010 m).
    let robust_graph =
        args.robust != RobustMethod::None || graph.edges.iter().any(|e| e.robust.is_some());
    let (initial, init_name) = match args.init {
        InitArg::Auto if robust_graph => {
            eprintln!("init auto: the file's guess (robust edges: no chordal relaxation)");
            (initial_values(&graph, Initialization::File)?, "file")
        }
        InitArg::Auto => {
            let chosen = init::auto(&graph, convention)?;
            eprintln!("{}", describe_choice(&chosen));
            let name = match chosen.how {
                Initialization::Chordal => "chordal",
                _ => "file",
            };
            (chosen.values, name)
        }
        InitArg::File => (initial_values(&graph, Initialization::File)?, "file"),
        InitArg::Odometry => (
            initial_values(&graph, Initialization::Odometry)?,
            "odometry",
        ),
        InitArg::Chordal => (initial_values(&graph, Initialization::Chordal)?, "chordal"),
    };
    let init_seconds = init_start.elapsed().as_secs_f64();
    let selection = match args.robust_on {
        RobustOnArg::LoopClosures => Selection::LoopClosures,
        RobustOnArg::All => Selection::All,
    };
    let opts = Options {
        max_iterations: args.max_iterations,
        num_threads: args.threads,
        ..Options::default()
    };
    let solver = linear_solver(args.linear_solver, args.threads);
    eprintln!(
        "{name}: {} poses, {} edges, {} error convention, robust method {}",
        graph.vertices.len().max(initial.len()),
        graph.edges.len(),
        convention.name(),
        args.robust
    );
    eprintln!("iter              χ²          Δχ²     |step|    damping  time[s]");
    let t0 = Instant::now();
    let observer = move |r: &IterationRecord| {
        eprintln!("{}", iteration_line(r, t0));
        true
    };
    let solve_start = Instant::now();
    type Solve = Box<dyn FnMut(&mut Problem) -> Result<Summary, sextant_core::Error>>;
    let mut run: Solve = match args.optimizer {
        OptimizerArg::Lm => {
            let mut o = LevenbergMarquardt::new(opts)
                .with_linear_solver(solver)
                .with_observer(observer);
            Box::new(move |p| o.optimize(p))
        }
        OptimizerArg::Gn => {
            let mut o = GaussNewton::new(opts)
                .with_linear_solver(solver)
                .with_observer(observer);
            Box::new(move |p| o.optimize(p))
        }
        OptimizerArg::Dogleg => {
            let mut o = Dogleg::new(opts)
                .with_linear_solver(solver)
                .with_observer(observer);
            Box::new(move |p| o.optimize(p))
        }
    };
    let solved = robust::solve(
        &graph,
        &initial,
        convention,
        &name,
        args.robust,
        selection,
        &mut run,
    )?;
    let (rp, summaries) = (solved.problem, solved.summaries);
    if let Some(id) = rp.built.anchored {
        eprintln!("no vertex is fixed: anchoring the first pose ({id})");
    }
    let iterations: usize = summaries.iter().map(|s| s.iterations.len()).sum();
    let mut summary: Summary =
        summaries
            .get(solved.winner)
            .cloned()
            .ok_or_else(|| SlamError::Graph {
                message: "the optimiser did not run".into(),
            })?;
    if let Some(first) = summaries.first() {
        summary.initial_chi2 = first.initial_chi2;
        summary.initial_cost = first.initial_cost;
    }
    let rejected = rp.rejected(&graph)?;
    if !rp.robust.is_empty() {
        eprintln!(
            "{} of {} robust edges rejected (scale < 0.5)",
            rejected.len(),
            rp.robust.len()
        );
    }
    let built = &rp.built;
    let solve_seconds = solve_start.elapsed().as_secs_f64();
    let result = solution(&built.problem, &initial)?;
    eprintln!(
        "χ² {:.6} -> {:.6} in {} iterations, {:.3} s ({:?}, {} convention)",
        summary.initial_chi2,
        summary.final_chi2,
        iterations,
        solve_seconds,
        summary.termination,
        convention.name()
    );
    if let Some(out) = &args.output {
        write_output(&graph, &result, out)?;
    }
    let errors = match &args.ground_truth {
        Some(gt) => {
            let truth = io::read_trajectory(gt)?;
            let (est, gt) = matched(&io::trajectory(&result), &truth);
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
            "iterations": iterations,
            "accepted_steps": summaries.iter().map(Summary::accepted_steps).sum::<usize>(),
            "robust": args.robust.to_string(),
            "robust_edges": rp.robust.len(),
            "rejected": rejected,
            "termination": format!("{:?}", summary.termination),
            "solve_seconds": solve_seconds,
            "setup_seconds": summary.setup_seconds,
            "linearize_seconds": summaries.iter().flat_map(|s| &s.iterations).map(|r| r.linearize_seconds).sum::<f64>(),
            "linear_solver_seconds": summaries.iter().flat_map(|s| &s.iterations).map(|r| r.solve_seconds).sum::<f64>(),
            "total_seconds": start.elapsed().as_secs_f64(),
            "init": init_name,
            "init_seconds": init_seconds,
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

/// One line on what `--init auto` chose.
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

#[allow(clippy::print_stdout)]
pub(crate) fn print_json(value: &serde_json::Value) {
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
            let poses: Vec<(f64, Se3)> = io::trajectory(result)
                .into_iter()
                .map(|(id, x)| (id as f64, x))
                .collect();
            io::write_tum(&poses, out)?;
        }
        "kitti" => {
            let poses: Vec<Se3> = io::trajectory(result).into_iter().map(|(_, x)| x).collect();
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
        io::trajectory(v)
            .iter()
            .map(|(_, x)| {
                let t = x.translation();
                [t.x, t.y, t.z]
            })
            .collect()
    };
    let index: BTreeMap<u64, usize> = io::trajectory(result)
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
    let est = io::read_trajectory(&args.estimate)?;
    let truth = io::read_trajectory(&args.ground_truth)?;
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

fn corrupt_command(args: CorruptArgs) -> Result<(), SlamError> {
    let name = args.input.display().to_string();
    let loaded = load(&args.input, &ReadOptions::default())?;
    for w in &loaded.warnings {
        log::warn!("{w}");
    }
    let mode = match args.mode {
        ModeArg::Random => OutlierMode::Random,
        ModeArg::Local => OutlierMode::Local,
        ModeArg::Group => OutlierMode::Group,
        ModeArg::LocalGroup => OutlierMode::LocalGroup,
    };
    let opts = CorruptOptions {
        outliers: args.outliers,
        mode,
        group_size: args.group_size,
        information: args.information,
        seed: args.seed,
        switchable: args.switchable,
    };
    let spoiled = corrupt(&loaded.graph, &opts)?;
    let is_toro = args
        .output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("graph"));
    let format = if is_toro { Format::Toro } else { Format::G2o };
    io::write_graph(&spoiled.graph, &args.output, format)?;
    let sidecar = outliers_path(&args.output);
    write_outliers(&sidecar, &spoiled.outliers)?;
    let groups = if mode.is_grouped() {
        format!(", groups of {}", opts.group_size)
    } else {
        String::new()
    };
    eprintln!(
        "{name}: added {} outlier edges ({mode}{groups}, information {}, seed {}) to its {} \
         edges",
        spoiled.outliers.len(),
        opts.information,
        opts.seed,
        loaded.graph.edges.len(),
    );
    let switches = if opts.switchable {
        format!(", {} switches", spoiled.graph.switches.len())
    } else {
        String::new()
    };
    eprintln!(
        "wrote {} ({} edges{switches}); the outliers' edge indices are in {}",
        args.output.display(),
        spoiled.graph.edges.len(),
        sidecar.display()
    );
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
