//! The `simulate` and `calibrate` commands of the `sextant` program (a module of the binary,
//! not of the library).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use sextant_slam::SlamError;
use sextant_slam::calib::dataset::{read_dataset, write_dataset};
use sextant_slam::calib::simulate::{Motion, Scenario, SimOptions, simulate};
use sextant_slam::calib::solve::{
    CalibrateOptions, Calibrated, Formulation, LoopTreatment, ParameterEstimate, calibrate,
};
use sextant_slam::io::write_atomically;
use sextant_slam::plot::{ColouredPath, LineChart, Series, plot_coloured_path, plot_lines};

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
    print_report(&out, &data.header.true_calibration);
    if let Some(prefix) = &args.plot {
        plots(&out, &data, prefix)?;
    }
    if args.json {
        crate::print_json(&json(&out));
    }
    Ok(())
}

/// Each parameter's segments, in time order, by name.
fn by_name(out: &Calibrated) -> BTreeMap<&str, Vec<&ParameterEstimate>> {
    let mut map: BTreeMap<&str, Vec<&ParameterEstimate>> = BTreeMap::new();
    for p in &out.parameters {
        map.entry(p.name.as_str()).or_default().push(p);
    }
    map
}

fn print_report(out: &Calibrated, truth: &BTreeMap<String, f64>) {
    eprintln!(
        "{}: {} iterations, final cost {:.6e} ({:?})",
        out.formulation.name(),
        out.summary.iterations.len(),
        out.summary.final_cost,
        out.summary.termination
    );
    eprintln!(
        "{:<16} {:>12} {:>11} {:>12}  note",
        "parameter", "estimate", "std", "truth"
    );
    for (name, segs) in by_name(out) {
        let last = segs[segs.len() - 1];
        let std = last.std.map_or("-".to_string(), |s| format!("{s:.3e}"));
        let t = truth
            .get(name)
            .map_or("-".to_string(), |v| format!("{v:.6}"));
        let note = match (last.std, last.observed, segs.len()) {
            (None, _, _) => "held at the initial guess".to_string(),
            (Some(_), false, _) => {
                "NOT OBSERVABLE from this run: the data barely narrow the prior".to_string()
            }
            (_, _, n) if n > 1 => format!("{n} segments; last shown"),
            _ => String::new(),
        };
        eprintln!(
            "{name:<16} {:>12.6} {std:>11} {t:>12}  {note}",
            last.estimate
        );
    }
    if let Some(e) = &out.marginals_error {
        eprintln!("marginal covariances unavailable: {e}");
    }
    for c in &out.covariances {
        eprintln!(
            "covariance of {}: σ {:?} (minimum {:?})",
            c.sensor,
            c.sigma
                .iter()
                .map(|s| format!("{s:.3e}"))
                .collect::<Vec<_>>(),
            c.min_sigma
        );
    }
    if let (Some(a), Some(r)) = (out.ate_rmse, out.rpe_rmse) {
        eprintln!("ATE RMSE {a:.6} m, RPE RMSE {r:.6} m");
    }
    if !out.rejected_loops.is_empty() {
        eprintln!("rejected loop closures (rows): {:?}", out.rejected_loops);
    }
}

fn json(out: &Calibrated) -> serde_json::Value {
    let mut calibration = serde_json::Map::new();
    for (name, segs) in by_name(out) {
        let last = segs[segs.len() - 1];
        let mut entry = serde_json::json!({
            "estimate": last.estimate,
            "std": last.std,
            "observed": last.observed,
            "sensor": last.sensor,
        });
        if segs.len() > 1 {
            entry["history"] = segs
                .iter()
                .map(|p| serde_json::json!({"t": p.t, "estimate": p.estimate, "std": p.std}))
                .collect();
        }
        calibration.insert(name.to_string(), entry);
    }
    let covariances: serde_json::Map<String, serde_json::Value> = out
        .covariances
        .iter()
        .map(|c| {
            (
                c.sensor.clone(),
                serde_json::json!({"sigma": c.sigma, "min_sigma": c.min_sigma}),
            )
        })
        .collect();
    serde_json::json!({
        "formulation": out.formulation.name(),
        "calibration": calibration,
        "covariances": covariances,
        "ate_rmse": out.ate_rmse,
        "rpe_rmse": out.rpe_rmse,
        "iterations": out.summary.iterations.len(),
        "final_cost": out.summary.final_cost,
        "termination": format!("{:?}", out.summary.termination),
        "rejected_loops": out.rejected_loops,
        "marginals_error": out.marginals_error,
    })
}

fn with_suffix(prefix: &Path, suffix: &str) -> PathBuf {
    let mut s = prefix.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

fn plots(
    out: &Calibrated,
    data: &sextant_slam::calib::dataset::Dataset,
    prefix: &Path,
) -> Result<(), SlamError> {
    let duration = data.header.dt * (data.header.poses - 1) as f64;
    let mut csv = String::from("parameter,sensor,t,estimate,std\n");
    for (name, segs) in by_name(out) {
        // A segment holds from its start to the next one's (the last to the end).
        let mut points = Vec::new();
        let mut band = Vec::new();
        for (k, p) in segs.iter().enumerate() {
            let end = segs.get(k + 1).map_or(duration, |n| n.t);
            let s = 3.0 * p.std.unwrap_or(0.0);
            for t in [p.t, end] {
                points.push((t, p.estimate));
                band.push((t, p.estimate - s, p.estimate + s));
            }
            csv.push_str(&format!(
                "{name},{},{},{},{}\n",
                p.sensor,
                p.t,
                p.estimate,
                p.std.map_or(String::new(), |s| s.to_string())
            ));
        }
        let mut series = vec![Series {
            name: format!("{name} estimate ±3σ"),
            points,
            band: Some(band),
        }];
        if let Some(v) = data.header.true_calibration.get(name) {
            let rate = data.header.true_drift.get(name).copied().unwrap_or(0.0);
            series.push(Series {
                name: "truth".into(),
                points: vec![(0.0, *v), (duration, v + rate * duration)],
                band: None,
            });
        }
        let chart = LineChart {
            title: format!("{name} ({})", out.formulation.name()),
            x_label: "time [s]".into(),
            y_label: name.to_string(),
            series,
            log_x: false,
        };
        plot_lines(&chart, &with_suffix(prefix, &format!("_{name}.svg")))?;
        // The map coloured by the parameter's value along the trajectory.
        let value_at = |t: f64| {
            segs.iter()
                .rev()
                .find(|p| p.t <= t)
                .map_or(segs[0].estimate, |p| p.estimate)
        };
        let path = ColouredPath {
            title: format!("map coloured by {name}"),
            label: name.to_string(),
            points: out
                .poses
                .iter()
                .map(|(i, p)| {
                    let t = *i as f64 * data.header.dt;
                    (p.translation().x, p.translation().y, value_at(t))
                })
                .collect(),
        };
        plot_coloured_path(&path, &with_suffix(prefix, &format!("_map_{name}.svg")))?;
    }
    for c in &out.covariances {
        let series = c
            .sigma
            .iter()
            .enumerate()
            .map(|(i, s)| Series {
                name: format!("σ{i} (minimum {:.2e})", c.min_sigma[i]),
                points: vec![(0.0, *s), (duration, *s)],
                band: None,
            })
            .collect();
        let chart = LineChart {
            title: format!("estimated σ of {}", c.sensor),
            x_label: "time [s]".into(),
            y_label: "σ".into(),
            series,
            log_x: false,
        };
        plot_lines(
            &chart,
            &with_suffix(prefix, &format!("_covariance_{}.svg", c.sensor)),
        )?;
    }
    write_atomically(&with_suffix(prefix, "_history.csv"), |w: &mut dyn Write| {
        w.write_all(csv.as_bytes())
    })?;
    Ok(())
}
