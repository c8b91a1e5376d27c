//! Bundle adjustment of a BAL problem with the defaults of `sextant_slam::ba::solve_bal`
//! (Levenberg-Marquardt, the Schur solver picked by the number of cameras, no loss), and a
//! picture of the point cloud and the cameras before and after.
//!
//! ```text
//! cargo run --release -p sextant-examples --bin bundle_adjustment
//! cargo run --release -p sextant-examples --bin bundle_adjustment -- \
//!     ../shared/datasets/bal/problem-49-7776-pre.txt -o examples/results/ba/ladybug
//! ```
//!
//! Without a file it solves a synthetic problem (`sextant_slam::ba::synthetic_bal`: cameras
//! on a ring around points in a cube, perturbed more than the generator's defaults so that
//! the start is visibly off). Prints the report and writes `before_after.svg` and
//! `before_after.png` to `--out` (default `examples/results/ba`).

#![allow(clippy::print_stdout)]

use std::path::PathBuf;

use clap::Parser;
use sextant_slam::SlamError;
use sextant_slam::ba::{BaOptions, SyntheticBa, solve_bal, synthetic_bal};
use sextant_slam::io::FileError;
use sextant_slam::io::bal::{BalProblem, read_bal};
use sextant_slam::plot::{BalPlot, plot_bal};

#[derive(Parser, Debug)]
struct Args {
    /// A BAL file; without it a synthetic problem is solved.
    file: Option<PathBuf>,
    /// Output directory.
    #[arg(short, long, default_value = "examples/results/ba")]
    out: PathBuf,
    /// Synthetic problem: cameras on the ring.
    #[arg(long, default_value_t = 20)]
    cameras: usize,
    /// Synthetic problem: points in the cube.
    #[arg(long, default_value_t = 2000)]
    points: usize,
    /// Synthetic problem: the seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// The problem to solve and its name in the title.
fn problem(args: &Args) -> Result<(BalProblem, String), SlamError> {
    if let Some(file) = &args.file {
        let name = file.file_name().map_or_else(
            || file.display().to_string(),
            |n| n.to_string_lossy().into(),
        );
        return Ok((read_bal(file)?, name));
    }
    let options = SyntheticBa {
        cameras: args.cameras,
        points: args.points,
        rotation_sigma: 0.02,
        translation_sigma: 0.2,
        point_sigma: 0.15,
        seed: args.seed,
        ..SyntheticBa::default()
    };
    let (start, _truth) = synthetic_bal(&options);
    let name = format!(
        "synthetic (σ: {} px, start {} rad, {} and {} units)",
        options.pixel_sigma, options.rotation_sigma, options.translation_sigma, options.point_sigma
    );
    Ok((start, name))
}

fn run(args: &Args) -> Result<(), SlamError> {
    let (bal, name) = problem(args)?;
    let (solved, report) = solve_bal(&bal, &BaOptions::default())?;
    println!(
        "{name}: {} cameras, {} points, {} observations",
        report.cameras, report.points, report.observations
    );
    println!(
        "{} with {}: {} iterations ({} accepted), {:.3} s, {:?}",
        report.summary.optimizer,
        report.linear_solver.name(),
        report.summary.iterations.len(),
        report.summary.accepted_steps(),
        report.solve_seconds,
        report.summary.termination
    );
    println!(
        "cost {:.6e} -> {:.6e}, RMS reprojection error {:.4} px -> {:.4} px",
        report.initial_cost, report.final_cost, report.initial_rms, report.final_rms
    );
    std::fs::create_dir_all(&args.out).map_err(|e| FileError::io(&args.out, "cannot create", e))?;
    let title = format!(
        "Bundle adjustment of {name}: {} cameras, {} points, {} iterations",
        report.cameras,
        report.points,
        report.summary.iterations.len()
    );
    let plot = BalPlot::new(title, &bal, &solved);
    for ext in ["svg", "png"] {
        let path = args.out.join(format!("before_after.{ext}"));
        plot_bal(&plot, &path)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
