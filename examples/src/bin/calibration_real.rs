//! Self-calibration on real robots: the differential-drive runs of OptiOdom (raw wheel-encoder
//! ticks, motion-capture ground truth) and robots 1 and 2 of UTIAS MRCLAM data set 6
//! (commanded velocity odometry, range-bearing to landmarks with known positions, Vicon ground
//! truth), each solved with the calibration held at its nominal guesses (`plain`), estimated
//! (`calib`), and estimated together with the sensors' covariances (`full`).
//!
//! ```text
//! cargo run --release -p sextant-examples --bin calibration_real -- --out examples/results/calibration-real
//! ```
//!
//! Prints one markdown table on stdout (a progress line per solve on stderr) and writes it,
//! with the notes below and the converters' summaries of the data, to `--out`/`results.md`.
//! No data is written: the data sets are only read from `--data-dir`.
//!
//! # What is solved
//!
//! The data sets are converted by `sextant_slam::datasets::real` (see its docs for the formats,
//! the tick conversion, the time association, the frames and the noise models).
//!
//! **OptiOdom** (`calibration/optiodom/diff_square_231220200045`, both runs), poses every
//! `--optiodom-dt` (the native 0.05 s):
//! - `wheels`: the wheel encoders alone. They do not observe their calibration: for any
//!   (r_l, r_r, b) the dead reckoning meets every wheel residual exactly, so `calib` returns
//!   the guesses with the prior's standard deviation and the same ATE. Reported to show it.
//! - `wheels + mocap every N s`: the mocap's positions every `--mocap-every` seconds added as
//!   an absolute-position sensor (σ `--mocap-sigma`, its lever arm estimated too). This uses
//!   ground truth as a sensor; its ATE is against the same ground truth, at all poses, most of
//!   which have no position.
//! - `reference: wheels + mocap every M s`: the same with positions every `--reference-every`
//!   seconds (`calib` only), the calibration a dense ground truth gives.
//! - `wheels, calibration of run-0X + mocap every …`: dead reckoning (`plain`) with the
//!   calibration that the two previous variants estimated on run X: on the same run
//!   (in-sample), and on the other run (held out; the other run turns the other way round the
//!   square).
//!
//! **MRCLAM** (`calibration/mrclam/MRCLAM_Dataset6`, robots `--robots`), poses every
//! `--mrclam-dt`, over the whole run unless `--mrclam-seconds` cuts it:
//! - `odometer`: the commanded velocities alone, unobservable in the same way.
//! - `odometer + landmarks`: with the range-bearing measurements to the 15 landmarks.
//! - `reference: odometer + Vicon every M s`: the odometer with the Vicon positions every
//!   `--reference-every` seconds (`calib`), the calibration a dense ground truth gives.
//! - `odometer, calibration from …`: dead reckoning with the `calib` estimate of the landmark
//!   or the reference variant (in-sample: the same run, but neither the landmarks nor the
//!   positions enter the dead reckoning).
//!
//! The ATE is the translational RMSE after an SE(2) alignment, over every pose with a ground
//! truth. Estimates are ± their marginal standard deviation (the Laplace approximation at the
//! optimum, with the weak priors of `calib::solve`); "(prior)" marks a parameter the data did
//! not narrow to less than half its prior's σ. "estimated σ" are the covariances `full`
//! estimates (per residual component). Iterations are Levenberg-Marquardt's, of all the stages
//! `calibrate` runs, with the reason the last stopped. Seconds are the wall time of one
//! `calibrate` call (conversion excluded). With `CALIBRATION_REAL_TRACE` set, every tenth
//! iteration of each solve is printed on stderr.

#![allow(clippy::print_stdout)]

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Parser;
use sextant_slam::SlamError;
use sextant_slam::calib::dataset::Dataset;
use sextant_slam::calib::solve::{CalibrateOptions, Calibrated, Formulation, calibrate};
use sextant_slam::datasets::real::{mrclam, optiodom, optiodom_metadata, with_truth_positions};
use sextant_slam::io::write_atomically;

/// Self-calibration on the OptiOdom and MRCLAM robots.
#[derive(Parser)]
struct Args {
    /// The data sets' root (holding `calibration/optiodom` and `calibration/mrclam`).
    #[arg(long, default_value = "../shared/datasets")]
    data_dir: PathBuf,
    /// Where `results.md` goes.
    #[arg(long, default_value = "examples/results/calibration-real")]
    out: PathBuf,
    /// The OptiOdom pose spacing [s], a multiple of the native 0.05 s.
    #[arg(long, default_value_t = 0.05)]
    optiodom_dt: f64,
    /// The interval between the mocap positions of the "+ mocap" variant [s].
    #[arg(long, default_value_t = 5.0)]
    mocap_every: f64,
    /// The σ of those positions [m] (Σ_min is a quarter of it).
    #[arg(long, default_value_t = 0.002)]
    mocap_sigma: f64,
    /// The MRCLAM pose spacing [s].
    #[arg(long, default_value_t = 0.1)]
    mrclam_dt: f64,
    /// Use only the first this many seconds of each MRCLAM run (default: all of it).
    #[arg(long)]
    mrclam_seconds: Option<f64>,
    /// The MRCLAM robots.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    robots: Vec<usize>,
    /// The interval of the ground-truth positions of the reference variants [s].
    #[arg(long, default_value_t = 1.0)]
    reference_every: f64,
    /// Iteration limit of Levenberg-Marquardt (MRCLAM robot 2 from dead reckoning needs about
    /// 205).
    #[arg(long, default_value_t = 500)]
    max_iterations: usize,
}

/// One line of the table.
struct Line {
    data: String,
    sensors: String,
    formulation: &'static str,
    ate: Option<f64>,
    estimates: String,
    sigmas: String,
    iterations: usize,
    termination: String,
    seconds: f64,
}

/// How many decimals a parameter's value and σ get.
fn decimals(name: &str) -> usize {
    match name {
        "r_left" | "r_right" | "baseline" => 5,
        n if n.starts_with("lever") => 4,
        "yaw_rate_bias" => 5,
        _ => 4,
    }
}

fn estimates(c: &Calibrated) -> String {
    let held = !matches!(c.formulation, Formulation::Calib | Formulation::Full);
    c.parameters
        .iter()
        .map(|p| {
            let d = decimals(&p.name);
            match (held, p.std) {
                (true, _) => format!("{} {:.d$} (held)", p.name, p.estimate),
                (false, Some(s)) => format!(
                    "{} {:.d$} ± {:.d$}{}",
                    p.name,
                    p.estimate,
                    s,
                    if p.observed { "" } else { " (prior)" }
                ),
                (false, None) => format!("{} {:.d$} ± ?", p.name, p.estimate),
            }
        })
        .collect::<Vec<_>>()
        .join("; ")
}

fn sigmas(c: &Calibrated) -> String {
    c.covariances
        .iter()
        .map(|cov| {
            let s: Vec<String> = cov.sigma.iter().map(|v| format!("{v:.2e}")).collect();
            format!("{} ({})", cov.sensor, s.join(", "))
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// Solves `data` and makes its line.
/// The reference calibration: `data` (whose sensors are `sensors.0`) plus ground-truth
/// positions every `args.reference_every` s as a sensor named after `sensors.1`, solved in the
/// calib formulation.
fn solve_reference(
    args: &Args,
    data: &Dataset,
    name: &str,
    sensors: (&str, &str),
) -> Result<(Line, Calibrated), SlamError> {
    let reference = with_truth_positions(
        data,
        &sensors.1.to_lowercase(),
        args.reference_every,
        args.mocap_sigma,
        args.mocap_sigma / 4.0,
    )?;
    let label = format!(
        "reference: {} + {} every {} s ({} positions)",
        sensors.0,
        sensors.1,
        args.reference_every,
        reference.streams[1].len()
    );
    solve(
        &reference,
        (name, &label),
        Formulation::Calib,
        &BTreeMap::new(),
        args.max_iterations,
    )
}

fn solve(
    data: &Dataset,
    label: (&str, &str),
    formulation: Formulation,
    overrides: &BTreeMap<String, f64>,
    max_iterations: usize,
) -> Result<(Line, Calibrated), SlamError> {
    let start = Instant::now();
    let c = calibrate(
        data,
        &CalibrateOptions {
            formulation,
            max_iterations,
            override_calibration: overrides.clone(),
            ..Default::default()
        },
    )?;
    let seconds = start.elapsed().as_secs_f64();
    if let Some(e) = &c.marginals_error {
        eprintln!("  marginals failed: {e}");
    }
    let line = Line {
        data: label.0.to_owned(),
        sensors: label.1.to_owned(),
        formulation: formulation.name(),
        ate: c.ate_rmse,
        estimates: estimates(&c),
        sigmas: sigmas(&c),
        iterations: c.summary.iterations.len(),
        termination: format!("{:?}", c.summary.termination),
        seconds,
    };
    if std::env::var_os("CALIBRATION_REAL_TRACE").is_some() {
        for it in c.summary.iterations.iter().step_by(10) {
            eprintln!(
                "    it {} cost {:.6e} step {:.3e} grad {:.3e} damping {:.1e} {}",
                it.iteration, it.cost, it.step_norm, it.gradient_norm, it.damping, it.accepted
            );
        }
    }
    eprintln!(
        "{} | {} | {} | ATE {} | {} it ({}) | {:.2} s",
        line.data,
        line.sensors,
        line.formulation,
        line.ate.map_or("-".into(), |a| format!("{a:.4}")),
        line.iterations,
        line.termination,
        seconds
    );
    Ok((line, c))
}

/// The calibration estimates of `c`, by parameter name, for use as overrides.
fn calibration_of(c: &Calibrated) -> BTreeMap<String, f64> {
    c.parameters
        .iter()
        .map(|p| (p.name.clone(), p.estimate))
        .collect()
}

/// `data` with only the sensors named in `keep`.
fn only(data: &Dataset, keep: &[&str]) -> Dataset {
    let mut out = data.clone();
    let (sensors, streams): (Vec<_>, Vec<_>) = data
        .header
        .sensors
        .iter()
        .cloned()
        .zip(data.streams.iter().cloned())
        .filter(|(s, _)| keep.contains(&s.name.as_str()))
        .unzip();
    out.header.sensors = sensors;
    out.streams = streams;
    out
}

const FORMULATIONS: [Formulation; 3] = [Formulation::Plain, Formulation::Calib, Formulation::Full];

fn run_optiodom(
    args: &Args,
    lines: &mut Vec<Line>,
    notes: &mut Vec<String>,
) -> Result<(), SlamError> {
    let dir = args
        .data_dir
        .join("calibration/optiodom/diff_square_231220200045");
    let meta = optiodom_metadata(&dir)?;
    notes.push(format!(
        "OptiOdom {}: {} runs; one tick = 2π/({}·{}) = {:.4e} rad of wheel; nominal r = {} / {} m, b = {} m",
        meta.id,
        meta.runs,
        meta.ticks_per_revolution,
        meta.gear_ratio,
        meta.radians_per_tick(),
        meta.wheel_diameters[0] / 2.0,
        meta.wheel_diameters[1] / 2.0,
        meta.wheelbase
    ));
    let none = BTreeMap::new();
    let mut wheels_only = Vec::new();
    let mut learned = Vec::new();
    for run in 1..=meta.runs {
        let data = optiodom(&dir, run, args.optiodom_dt)?;
        let name = format!("optiodom run-{run:02}");
        notes.push(format!(
            "{}: {} poses every {} s, {} wheel rows",
            data.header.scenario,
            data.header.poses,
            data.header.dt,
            data.streams[0].len()
        ));
        for f in FORMULATIONS {
            lines.push(solve(&data, (&name, "wheels"), f, &none, args.max_iterations)?.0);
        }
        let mocap = with_truth_positions(
            &data,
            "mocap",
            args.mocap_every,
            args.mocap_sigma,
            args.mocap_sigma / 4.0,
        )?;
        let sensors = format!(
            "wheels + mocap every {} s ({} positions)",
            args.mocap_every,
            mocap.streams[1].len()
        );
        let mut estimate = None;
        for f in FORMULATIONS {
            let (line, c) = solve(&mocap, (&name, &sensors), f, &none, args.max_iterations)?;
            lines.push(line);
            if f == Formulation::Calib {
                estimate = Some(calibration_of(&c));
            }
        }
        let (line, c) = solve_reference(args, &data, &name, ("wheels", "mocap"))?;
        lines.push(line);
        wheels_only.push((run, data));
        learned.push((
            run,
            format!("{} s", args.mocap_every),
            estimate.unwrap_or_default(),
        ));
        learned.push((
            run,
            format!("{} s, reference", args.reference_every),
            calibration_of(&c),
        ));
    }
    for (run, data) in &wheels_only {
        for (from, every, cal) in &learned {
            let sensors = format!(
                "wheels, calibration of run-{from:02} + mocap every {every} ({})",
                if from == run { "in-sample" } else { "held out" }
            );
            let name = format!("optiodom run-{run:02}");
            lines.push(
                solve(
                    data,
                    (&name, &sensors),
                    Formulation::Plain,
                    cal,
                    args.max_iterations,
                )?
                .0,
            );
        }
    }
    Ok(())
}

fn run_mrclam(
    args: &Args,
    lines: &mut Vec<Line>,
    notes: &mut Vec<String>,
) -> Result<(), SlamError> {
    let dir = args.data_dir.join("calibration/mrclam/MRCLAM_Dataset6");
    let none = BTreeMap::new();
    for &robot in &args.robots {
        let data = mrclam(&dir, robot, args.mrclam_dt, args.mrclam_seconds)?;
        notes.push(format!(
            "{}: {} poses every {} s, {} with ground truth",
            data.header.scenario,
            data.header.poses,
            data.header.dt,
            data.ground_truth.as_ref().map_or(0, Vec::len)
        ));
        let name = format!("MRCLAM6 robot {robot}");
        let odometer = only(&data, &["odometer"]);
        for f in [Formulation::Plain, Formulation::Calib] {
            lines.push(
                solve(
                    &odometer,
                    (&name, "odometer"),
                    f,
                    &none,
                    args.max_iterations,
                )?
                .0,
            );
        }
        let mut estimate = BTreeMap::new();
        for f in FORMULATIONS {
            let (line, c) = solve(
                &data,
                (&name, "odometer + landmarks"),
                f,
                &none,
                args.max_iterations,
            )?;
            lines.push(line);
            if f == Formulation::Calib {
                estimate = calibration_of(&c);
            }
        }
        let (line, c) = solve_reference(args, &odometer, &name, ("odometer", "Vicon"))?;
        lines.push(line);
        let from_truth = calibration_of(&c);
        for (what, cal) in [("landmarks", &estimate), ("the reference", &from_truth)] {
            let sensors = format!("odometer, calibration from {what} (in-sample)");
            lines.push(
                solve(
                    &odometer,
                    (&name, &sensors),
                    Formulation::Plain,
                    cal,
                    args.max_iterations,
                )?
                .0,
            );
        }
    }
    Ok(())
}

fn table(lines: &[Line]) -> String {
    let mut t = String::from(
        "| data | sensors | formulation | ATE RMSE [m] | calibration (± marginal σ) | estimated σ (full) | iterations (stop) | seconds |\n\
         | --- | --- | --- | ---: | --- | --- | ---: | ---: |\n",
    );
    for l in lines {
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} | {} | {} ({}) | {:.2} |",
            l.data,
            l.sensors,
            l.formulation,
            l.ate.map_or("-".into(), |a| format!("{a:.4}")),
            l.estimates,
            if l.sigmas.is_empty() { "-" } else { &l.sigmas },
            l.iterations,
            l.termination,
            l.seconds
        );
    }
    t
}

fn write(path: &Path, text: &str) -> Result<(), SlamError> {
    write_atomically(path, |w| w.write_all(text.as_bytes()))?;
    Ok(())
}

fn run(args: &Args) -> Result<(), SlamError> {
    let mut lines = Vec::new();
    let mut notes = Vec::new();
    run_optiodom(args, &mut lines, &mut notes)?;
    run_mrclam(args, &mut lines, &mut notes)?;
    let table = table(&lines);
    println!("{table}");
    let mut md = String::from("# Self-calibration on real robots\n\n");
    let _ = writeln!(
        md,
        "Made by `cargo run --release -p sextant-examples --bin calibration_real -- --optiodom-dt {} \
         --mocap-every {} --mocap-sigma {} --mrclam-dt {}{} --robots {} --max-iterations {}` \
         (the variants are described in the program's docs, `examples/src/bin/calibration_real.rs`).\n",
        args.optiodom_dt,
        args.mocap_every,
        args.mocap_sigma,
        args.mrclam_dt,
        args.mrclam_seconds
            .map_or(String::new(), |s| format!(" --mrclam-seconds {s}")),
        args.robots
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join(","),
        args.max_iterations
    );
    md.push_str(&table);
    md.push_str("\nData:\n\n");
    for n in &notes {
        let _ = writeln!(md, "- {n}");
    }
    std::fs::create_dir_all(&args.out)
        .map_err(|e| sextant_slam::io::FileError::io(&args.out, "cannot create", e))?;
    write(&args.out.join("results.md"), &md)?;
    eprintln!("wrote {}", args.out.join("results.md").display());
    Ok(())
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
