//! The `ba` command of the `sextant` program (a module of the binary, not of the library):
//! bundle adjustment of a BAL file.

use std::path::PathBuf;
use std::time::Instant;

use clap::{Args, ValueEnum};
use sextant_slam::SlamError;
use sextant_slam::ba::{BaLinearSolver, BaLoss, BaOptimizer, BaOptions, solve_bal};
use sextant_slam::io::bal::{read_bal, write_bal};

/// `sextant ba`.
#[derive(Args)]
pub struct BaArgs {
    /// The BAL file.
    input: PathBuf,
    /// The linear solver; by default dense-schur up to 200 cameras, sparse-schur beyond
    /// (Ceres' advice).
    #[arg(long, value_enum)]
    linear_solver: Option<BaSolverArg>,
    /// The optimiser.
    #[arg(long, value_enum, default_value = "lm")]
    optimizer: crate::optimize::OptimizerArg,
    /// The loss on each observation: none, huber:K or cauchy:K (K in pixels).
    #[arg(long, default_value = "none", value_parser = BaLoss::parse)]
    robust: BaLoss,
    /// Iterations at most (Ceres' default).
    #[arg(long, default_value_t = 50)]
    max_iterations: usize,
    /// Threads for the linearisation (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Write the solved problem to this BAL file.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Print one JSON object with the results on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum BaSolverArg {
    DenseSchur,
    SparseSchur,
    IterativeSchur,
    Cholesky,
}

/// Runs `sextant ba`.
pub fn ba_command(args: BaArgs) -> Result<(), SlamError> {
    let start = Instant::now();
    let bal = read_bal(&args.input)?;
    let options = BaOptions {
        optimizer: match args.optimizer {
            crate::optimize::OptimizerArg::Lm => BaOptimizer::Lm,
            crate::optimize::OptimizerArg::Gn => BaOptimizer::Gn,
            crate::optimize::OptimizerArg::Dogleg => BaOptimizer::Dogleg,
        },
        linear_solver: args.linear_solver.map(|s| match s {
            BaSolverArg::DenseSchur => BaLinearSolver::DenseSchur,
            BaSolverArg::SparseSchur => BaLinearSolver::SparseSchur,
            BaSolverArg::IterativeSchur => BaLinearSolver::IterativeSchur,
            BaSolverArg::Cholesky => BaLinearSolver::Cholesky,
        }),
        loss: args.robust,
        max_iterations: args.max_iterations,
        threads: args.threads,
    };
    eprintln!(
        "{}: {} cameras, {} points, {} observations",
        args.input.display(),
        bal.cameras.len(),
        bal.points.len(),
        bal.observations.len()
    );
    let (solved, report) = solve_bal(&bal, &options)?;
    eprintln!("{}", report.summary);
    eprintln!(
        "RMS reprojection error {:.4} -> {:.4} px",
        report.initial_rms, report.final_rms
    );
    if let Some(out) = &args.output {
        write_bal(&solved, out)?;
    }
    if args.json {
        super::print_json(&serde_json::json!({
            "cameras": report.cameras,
            "points": report.points,
            "observations": report.observations,
            "initial_cost": report.initial_cost,
            "final_cost": report.final_cost,
            "initial_rms": report.initial_rms,
            "final_rms": report.final_rms,
            "iterations": report.summary.iterations.len(),
            "solve_seconds": report.solve_seconds,
            "total_seconds": start.elapsed().as_secs_f64(),
            "termination": format!("{:?}", report.summary.termination),
            "linear_solver": report.linear_solver.name(),
        }));
    }
    Ok(())
}
