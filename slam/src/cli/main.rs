//! `sextant`: optimise, evaluate and draw pose graphs. A thin shell over
//! [`sextant_slam::pipeline`] and the library's other modules: argument parsing, progress on
//! stderr, results on stdout.

mod ba;
mod calibrate;
mod optimize;
mod tools;

use std::path::Path;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use sextant_slam::SlamError;
use sextant_slam::io::{self, ReadOptions};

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
    Optimize(optimize::OptimizeArgs),
    /// Compare an estimated trajectory with a ground truth: ATE and RPE.
    Evaluate(tools::EvaluateArgs),
    /// Add outlier loop closures as Vertigo's generateDataset.py does, and list them in
    /// OUTPUT.outliers.
    Corrupt(tools::CorruptArgs),
    /// Write a simulated pose graph (a grid, a Manhattan world or a car route) or bundle
    /// adjustment problem (BAL), and its truth.
    Generate(tools::GenerateArgs),
    /// Simulate a calibration data set (raw sensor streams and ground truth).
    Simulate(calibrate::SimulateArgs),
    /// Estimate poses, calibration parameters and covariances from a calibration data set.
    Calibrate(calibrate::CalibrateArgs),
    /// Bundle adjustment of a BAL file, with the points eliminated by a Schur complement.
    Ba(ba::BaArgs),
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn"))
        .format_timestamp(None)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Optimize(args) => optimize::optimize(args),
        Command::Evaluate(args) => tools::evaluate_command(args),
        Command::Corrupt(args) => tools::corrupt_command(args),
        Command::Generate(args) => tools::generate_command(args),
        Command::Simulate(args) => calibrate::simulate_command(args),
        Command::Calibrate(args) => calibrate::calibrate_command(args),
        Command::Ba(args) => ba::ba_command(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Reads a graph, with a progress bar on stderr for files over 4 MB, and logs what the reader
/// noticed.
pub(crate) fn load(path: &Path, options: &ReadOptions) -> Result<io::Loaded, SlamError> {
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let loaded = if size < 4 << 20 {
        io::read_graph(path, options)?
    } else {
        read_with_bar(path, options, size)?
    };
    for w in &loaded.warnings {
        log::warn!("{w}");
    }
    Ok(loaded)
}

/// [`io::read_graph`] with a progress bar of the file's `size` bytes.
fn read_with_bar(path: &Path, options: &ReadOptions, size: u64) -> Result<io::Loaded, SlamError> {
    let bar = indicatif::ProgressBar::new(size).with_style(
        indicatif::ProgressStyle::with_template("loading {bar:40} {bytes}/{total_bytes} {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let loaded = io::read_graph_with_progress(path, options, &mut |done, _| bar.set_position(done));
    bar.finish_and_clear();
    Ok(loaded?)
}

/// Prints one JSON object on stdout.
#[allow(clippy::print_stdout)]
pub(crate) fn print_json(value: &serde_json::Value) {
    println!("{value}");
}

#[allow(clippy::print_stdout)]
pub(crate) fn print_text(text: &str) {
    println!("{text}");
}
