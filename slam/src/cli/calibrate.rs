//! The `simulate` and `calibrate` commands of the `sextant` program (a module of the binary,
//! not of the library).

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use sextant_slam::SlamError;
use sextant_slam::calib::dataset::{read_dataset, write_dataset};
use sextant_slam::calib::report;
use sextant_slam::calib::simulate::{Motion, Scenario, SimOptions, simulate};
use sextant_slam::calib::solve::{CalibrateOptions, Formulation, LoopTreatment, calibrate};

/// `sextant simulate`.
#[derive(Args)]
pub struct SimulateArgs {
    /// The scenario: diff-drive (wheel encoders, an off-centre scan sensor, loop closures) or
    /// imu-3d (gyroscope, accelerometer, antenna).
    #[arg(long, default_value = "diff-drive")]
    scenario: Scenario,
    /// The seed of the noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A true calibration value, NAME=VALUE (repeatable; e.g. r_left=0.105).
    #[arg(long = "true", value_parser = name_value)]
    truth: Vec<(String, f64)>,
    /// A linear drift of a true value, NAME=RATE per second (repeatable).
    #[arg(long, value_parser = name_value)]
    drift: Vec<(String, f64)>,
    /// True loop closures (diff-drive).
    #[arg(long, default_value_t = 20)]
    loop_closures: usize,
    /// False loop closures (diff-drive).
    #[arg(long, default_value_t = 0)]
    false_loop_closures: usize,
    /// Add absolute positions of an antenna (diff-drive; always on in imu-3d).
    #[arg(long)]
    absolute_positions: bool,
    /// The motion (diff-drive).
    #[arg(long, value_enum, default_value = "figure-eight")]
    motion: MotionArg,
    /// Laps (ovals in diff-drive, 30 s helix turns in imu-3d).
    #[arg(long, default_value_t = 4)]
    laps: usize,
    /// Multiplies every noise σ.
    #[arg(long, default_value_t = 1.0)]
    noise_scale: f64,
    /// Model the wheels' calibration as a random walk of this σ per √s (0: constant).
    #[arg(long, default_value_t = 0.0)]
    random_walk: f64,
    /// The output directory.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Clone, Copy, ValueEnum)]
enum MotionArg {
    FigureEight,
    Straight,
}

#[derive(Clone, Copy, ValueEnum)]
enum CovarianceArg {
    Diagonal,
    Full,
}

#[derive(Clone, Copy, ValueEnum)]
enum LoopArg {
    AsFormulation,
    Dce,
    Sc,
    Dcs,
}

/// `sextant calibrate`.
#[derive(Args)]
pub struct CalibrateArgs {
    /// The data set directory (dataset.json and the streams).
    dir: PathBuf,
    /// What is estimated besides the poses: nothing (plain), the calibration (calib), the
    /// covariances (cov) or both (full).
    #[arg(long, default_value = "full")]
    formulation: Formulation,
    /// How loop closures are treated: as the formulation says, or with a covariance per
    /// loop closure (dce), switchable constraints (sc) or DCS.
    #[arg(long, value_enum, default_value = "as-formulation")]
    loops: LoopArg,
    /// At most this many iterations.
    #[arg(long, default_value_t = 200)]
    max_iterations: usize,
    /// With cov and full: diagonal covariances, or full ones through their Cholesky factors.
    #[arg(long, value_enum, default_value = "diagonal")]
    covariance: CovarianceArg,
    /// Print one JSON object with the results on stdout.
    #[arg(long)]
    json: bool,
    /// Write PREFIX_<parameter>.svg histories (±3σ), PREFIX_map_<parameter>.svg and
    /// PREFIX_history.csv.
    #[arg(long)]
    plot: Option<PathBuf>,
}

fn name_value(s: &str) -> Result<(String, f64), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}` is not NAME=VALUE"))?;
    let v: f64 = value
        .parse()
        .map_err(|_| format!("`{value}` in `{s}` is not a number"))?;
    if !v.is_finite() {
        return Err(format!("`{value}` in `{s}` is not finite"));
    }
    Ok((name.to_string(), v))
}

/// Runs `sextant simulate`.
pub fn simulate_command(args: SimulateArgs) -> Result<(), SlamError> {
    let opts = SimOptions {
        scenario: args.scenario,
        seed: args.seed,
        truth: args.truth.into_iter().collect(),
        drift: args.drift.into_iter().collect(),
        loop_closures: args.loop_closures,
        false_loop_closures: args.false_loop_closures,
        absolute_positions: args.absolute_positions,
        motion: match args.motion {
            MotionArg::FigureEight => Motion::FigureEight,
            MotionArg::Straight => Motion::Straight,
        },
        laps: args.laps,
        noise_scale: args.noise_scale,
        random_walk_sigma: args.random_walk,
    };
    let data = simulate(&opts)?;
    write_dataset(&data, &args.output)?;
    let rows: usize = data.streams.iter().map(Vec::len).sum();
    eprintln!(
        "{}: {} poses over {:.1} s, {} sensor rows; wrote {}",
        args.scenario.name(),
        data.header.poses,
        data.header.dt * (data.header.poses - 1) as f64,
        rows,
        args.output.display()
    );
    Ok(())
}

/// Runs `sextant calibrate`.
pub fn calibrate_command(args: CalibrateArgs) -> Result<(), SlamError> {
    let data = read_dataset(&args.dir)?;
    let opts = CalibrateOptions {
        formulation: args.formulation,
        loops: match args.loops {
            LoopArg::AsFormulation => LoopTreatment::AsFormulation,
            LoopArg::Dce => LoopTreatment::CovariancePerLoop,
            LoopArg::Sc => LoopTreatment::Switchable,
            LoopArg::Dcs => LoopTreatment::Dcs,
        },
        max_iterations: args.max_iterations,
        full_covariance: matches!(args.covariance, CovarianceArg::Full),
        ..Default::default()
    };
    let out = calibrate(&data, &opts)?;
    for line in report::table(&out, &data.header.true_calibration) {
        eprintln!("{line}");
    }
    if let Some(prefix) = &args.plot {
        report::plots(&out, &data, prefix)?;
    }
    if args.json {
        crate::print_json(&report::json(&out));
    }
    Ok(())
}
