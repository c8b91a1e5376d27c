//! What a calibration run reports: the table of estimates, the JSON `sextant calibrate
//! --json` prints, and the plots and history CSV of `--plot`.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::SlamError;
use crate::calib::dataset::Dataset;
use crate::calib::solve::{Calibrated, ParameterEstimate};
use crate::io::write_atomically;
use crate::plot::{ColouredPath, LineChart, Series, plot_coloured_path, plot_lines};

/// Each parameter's segments, in time order, by name.
pub fn by_name(out: &Calibrated) -> BTreeMap<&str, Vec<&ParameterEstimate>> {
    let mut map: BTreeMap<&str, Vec<&ParameterEstimate>> = BTreeMap::new();
    for p in &out.parameters {
        map.entry(p.name.as_str()).or_default().push(p);
    }
    map
}

/// The table of estimates, covariances and accuracy against `truth` (the data set's true
/// calibration), a line per row, as `sextant calibrate` prints it.
pub fn table(out: &Calibrated, truth: &BTreeMap<String, f64>) -> Vec<String> {
    let mut lines = Vec::new();
    lines.push(format!(
        "{}: {} iterations, final cost {:.6e} ({:?})",
        out.formulation.name(),
        out.summary.iterations.len(),
        out.summary.final_cost,
        out.summary.termination
    ));
    lines.push(format!(
        "{:<16} {:>12} {:>11} {:>12}  note",
        "parameter", "estimate", "std", "truth"
    ));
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
        lines.push(format!(
            "{name:<16} {:>12.6} {std:>11} {t:>12}  {note}",
            last.estimate
        ));
    }
    if let Some(e) = &out.marginals_error {
        lines.push(format!("marginal covariances unavailable: {e}"));
    }
    for c in &out.covariances {
        lines.push(format!(
            "covariance of {}: σ {:?} (minimum {:?})",
            c.sensor,
            c.sigma
                .iter()
                .map(|s| format!("{s:.3e}"))
                .collect::<Vec<_>>(),
            c.min_sigma
        ));
    }
    if let (Some(a), Some(r)) = (out.ate_rmse, out.rpe_rmse) {
        lines.push(format!("ATE RMSE {a:.6} m, RPE RMSE {r:.6} m"));
    }
    if !out.rejected_loops.is_empty() {
        lines.push(format!(
            "rejected loop closures (rows): {:?}",
            out.rejected_loops
        ));
    }
    lines
}

/// The JSON object `sextant calibrate --json` prints.
pub fn json(out: &Calibrated) -> serde_json::Value {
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

/// Writes the plots of `--plot PREFIX`: each parameter's estimate ±3σ over time with its
/// truth, the map coloured by it, each estimated covariance, and PREFIX_history.csv.
pub fn plots(out: &Calibrated, data: &Dataset, prefix: &Path) -> Result<(), SlamError> {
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
