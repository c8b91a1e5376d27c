#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The real-robot converters (OptiOdom, MRCLAM) on small files written here, their error
//! messages, the odometer and known-landmark sensors in the solver, and, when the published
//! data sets are there, that the real runs load.

mod common;

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::Path;

use sextant_slam::calib::dataset::{
    Dataset, FORMAT, Header, Row, SensorKind, SensorSpec, TruthRow, read_dataset, write_dataset,
};
use sextant_slam::calib::solve::{CalibrateOptions, Formulation, calibrate};
use sextant_slam::datasets::real::{
    OPTIODOM_MIN_SIGMA, OPTIODOM_SIGMA, mrclam, optiodom, optiodom_metadata, with_truth_positions,
};

const METADATA: &str =
    "type,diff,\nngear,43.7,\nencRes,64,\nLi,0.2,\nDi,0.084,0.086\nN,1,\nL,1.7,\n";

/// Five samples at 20 Hz: the synchronised file (t, x, y, θ, right, left) and the raw ticks
/// (t, left, right) with a byte-order mark, as the real files have.
fn write_optiodom(dir: &Path, sync: &str, odo: &str) {
    std::fs::write(dir.join("42_metadata.csv"), METADATA).unwrap();
    std::fs::write(dir.join("42_run-01.csv"), sync).unwrap();
    std::fs::write(dir.join("42_run-01_odo.csv"), format!("\u{feff}{odo}")).unwrap();
}

const SYNC: &str = "0,0,0,0,0,0\n\
0.05,0.001,0,0.01,20,10\n\
0.1,0.002,0,0.02,21,11\n\
0.15,0.003,0.0001,0.03,-3,5\n\
0.2,0.004,0.0002,0.04,0,0\n";
const ODO: &str = "100.0,0,0\n100.05,10,20\n100.1,11,21\n100.15,5,-3\n100.2,0,0\n";

#[test]
fn optiodom_reads_ticks_as_wheel_angles_with_the_swapped_columns() {
    let dir = tempfile::tempdir().unwrap();
    write_optiodom(dir.path(), SYNC, ODO);
    let meta = optiodom_metadata(dir.path()).unwrap();
    assert_eq!(meta.id, "42");
    assert_eq!(meta.wheel_diameters, [0.084, 0.086]);
    let tick = 2.0 * PI / (64.0 * 43.7);
    assert!((meta.radians_per_tick() - tick).abs() < 1e-15);

    let data = optiodom(dir.path(), 1, 0.05).unwrap();
    assert_eq!(data.header.poses, 5);
    assert_eq!(data.header.sensors.len(), 1);
    let spec = &data.header.sensors[0];
    assert_eq!(spec.kind, SensorKind::WheelEncoders);
    assert_eq!(spec.calibration["r_left"], 0.042);
    assert_eq!(spec.calibration["r_right"], 0.043);
    assert_eq!(spec.calibration["baseline"], 0.2);
    assert_eq!(spec.sigma, OPTIODOM_SIGMA.to_vec());
    assert_eq!(spec.min_sigma, OPTIODOM_MIN_SIGMA.to_vec());
    // Row i's ticks are step i − 1 → i, left from the raw file's second column.
    let rows = &data.streams[0];
    assert_eq!(rows.len(), 4);
    assert_eq!(rows[0].poses, vec![0]);
    assert!((rows[0].values[0] - 10.0 * tick).abs() < 1e-15);
    assert!((rows[0].values[1] - 20.0 * tick).abs() < 1e-15);
    assert!((rows[2].values[0] - 5.0 * tick).abs() < 1e-15);
    assert!((rows[2].values[1] + 3.0 * tick).abs() < 1e-15);
    let truth = data.ground_truth.as_ref().unwrap();
    assert_eq!(truth.len(), 5);
    assert_eq!(truth[3].values, vec![0.003, 0.0001, 0.03]);

    // Two native steps per pose: the ticks add up.
    let coarse = optiodom(dir.path(), 1, 0.1).unwrap();
    assert_eq!(coarse.header.poses, 3);
    assert_eq!(coarse.header.dt, 0.1);
    assert!((coarse.streams[0][0].values[0] - 21.0 * tick).abs() < 1e-15);
    assert!((coarse.streams[0][1].values[1] + 3.0 * tick).abs() < 1e-15);
    assert_eq!(coarse.ground_truth.as_ref().unwrap()[2].values[0], 0.004);
    let s = (2.0f64).sqrt();
    assert!((coarse.header.sensors[0].sigma[2] - OPTIODOM_SIGMA[2] * s).abs() < 1e-15);

    // The converted data set is a valid one: it round-trips through the format.
    let out = tempfile::tempdir().unwrap();
    write_dataset(&data, out.path()).unwrap();
    assert_eq!(read_dataset(out.path()).unwrap(), data);

    // Wheel encoders alone leave their calibration at the guesses.
    let c = calibrate(
        &data,
        &CalibrateOptions {
            formulation: Formulation::Calib,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(
        c.parameters.iter().all(|p| !p.observed),
        "{:?}",
        c.parameters
    );
}

#[test]
fn optiodom_errors_name_the_file_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    // The raw file's left ticks on line 3 disagree with the synchronised file's column 6.
    write_optiodom(dir.path(), SYNC, &ODO.replace("100.1,11,21", "100.1,21,11"));
    let e = optiodom(dir.path(), 1, 0.05).unwrap_err().to_string();
    assert!(
        e.contains("42_run-01_odo.csv:3")
            && e.contains("ticks_left")
            && e.contains("42_run-01.csv:3"),
        "{e}"
    );

    write_optiodom(dir.path(), SYNC, &ODO.replace("100.15,5,-3", "100.15,5,x"));
    let e = optiodom(dir.path(), 1, 0.05).unwrap_err().to_string();
    assert!(
        e.contains("_odo.csv:4") && e.contains("ticks_right") && e.contains("`x`"),
        "{e}"
    );

    write_optiodom(
        dir.path(),
        &SYNC.replace("0.1,0.002,0,0.02,21,11", "0.1,0.002,nan,0.02,21,11"),
        ODO,
    );
    let e = optiodom(dir.path(), 1, 0.05).unwrap_err().to_string();
    assert!(
        e.contains("42_run-01.csv:3") && e.contains("field `y`") && e.contains("finite"),
        "{e}"
    );

    write_optiodom(
        dir.path(),
        &SYNC.replace("0.15,0.003,0.0001,0.03,-3,5\n", "0.15,0.003\n"),
        ODO,
    );
    let e = optiodom(dir.path(), 1, 0.05).unwrap_err().to_string();
    assert!(
        e.contains("42_run-01.csv:4") && e.contains("field `y`") && e.contains("missing"),
        "{e}"
    );

    write_optiodom(dir.path(), &SYNC.replace("0.15,", "0.35,"), ODO);
    let e = optiodom(dir.path(), 1, 0.05).unwrap_err().to_string();
    assert!(
        e.contains("42_run-01.csv:4") && e.contains("field `t`") && e.contains("uniform"),
        "{e}"
    );

    write_optiodom(dir.path(), SYNC, ODO);
    let e = optiodom(dir.path(), 1, 0.07).unwrap_err().to_string();
    assert!(e.contains("multiple"), "{e}");
    let e = optiodom(dir.path(), 2, 0.05).unwrap_err().to_string();
    assert!(e.contains("run 2"), "{e}");

    std::fs::write(
        dir.path().join("42_metadata.csv"),
        METADATA.replace("encRes,64,", "encRes,sixty,"),
    )
    .unwrap();
    let e = optiodom_metadata(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("42_metadata.csv:3") && e.contains("encRes") && e.contains("sixty"),
        "{e}"
    );
    std::fs::write(
        dir.path().join("42_metadata.csv"),
        METADATA.replace("ngear,43.7,\n", ""),
    )
    .unwrap();
    let e = optiodom_metadata(dir.path()).unwrap_err().to_string();
    assert!(e.contains("42_metadata.csv") && e.contains("ngear"), "{e}");
}

#[test]
fn truth_positions_are_added_every_so_often() {
    let dir = tempfile::tempdir().unwrap();
    write_optiodom(dir.path(), SYNC, ODO);
    let data = optiodom(dir.path(), 1, 0.05).unwrap();
    let with = with_truth_positions(&data, "mocap", 0.1, 0.002, 0.0005).unwrap();
    assert_eq!(with.header.sensors[1].kind, SensorKind::AbsolutePosition);
    let poses: Vec<usize> = with.streams[1].iter().map(|r| r.poses[0]).collect();
    assert_eq!(poses, vec![0, 2, 4]);
    assert_eq!(with.streams[1][2].values, vec![0.004, 0.0002]);
    assert!(with_truth_positions(&with, "mocap", 0.1, 0.002, 0.0005).is_err());
    assert!(with_truth_positions(&data, "gps", 0.0, 0.002, 0.0005).is_err());
}

/// A small MRCLAM directory: robot 1 drives at 0.2 m/s along its x axis, passing (1, 2)
/// heading +y (θ = π/2) at t = 1000 s, and sees landmark 6 (barcode 63) and robot 2
/// (barcode 14); barcode 99 is unknown.
fn write_mrclam(dir: &Path, odometry: &str, measurements: &str) {
    let header = "# UTIAS Multi-Robot Cooperative Localization and Mapping Dataset\n# format\n";
    std::fs::write(
        dir.join("Barcodes.dat"),
        format!("{header}  1 \t  5\n  2 \t 14\n  6 \t 63\n"),
    )
    .unwrap();
    std::fs::write(
        dir.join("Landmark_Groundtruth.dat"),
        format!("{header}  6 \t 1.0 \t 5.0 \t 0.0001 \t 0.0002\n"),
    )
    .unwrap();
    std::fs::write(
        dir.join("Robot1_Odometry.dat"),
        format!("{header}{odometry}"),
    )
    .unwrap();
    let truth: String = (0..=11)
        .map(|i| {
            let t = 999.95 + 0.1 * i as f64;
            let y = 2.0 + 0.2 * (t - 1000.0);
            format!("{t:.3} \t 1.0 \t {y:.6} \t 1.5707963\n")
        })
        .collect();
    std::fs::write(
        dir.join("Robot1_Groundtruth.dat"),
        format!("{header}{truth}"),
    )
    .unwrap();
    std::fs::write(
        dir.join("Robot1_Measurement.dat"),
        format!("{header}{measurements}"),
    )
    .unwrap();
}

const ODOMETRY: &str = "1000.000 \t 0.2 \t 0.0\n1000.030 \t 0.2 \t 0.0\n1000.500 \t 0.1 \t 0.1\n1001.000 \t 0.0 \t 0.0\n";
const MEASUREMENTS: &str = "1000.120 \t 63 \t 2.9 \t 0.01\n1000.120 \t 14 \t 1.5 \t 0.2\n1000.500 \t 99 \t 1.0 \t 0.0\n1000.980 \t 63 \t 2.8 \t -0.02\n";

#[test]
fn mrclam_averages_the_held_commands_and_maps_barcodes() {
    let dir = tempfile::tempdir().unwrap();
    write_mrclam(dir.path(), ODOMETRY, MEASUREMENTS);
    let data = mrclam(dir.path(), 1, 0.1, None).unwrap();
    // The window is [1000, 1001]: 10 steps.
    assert_eq!(data.header.poses, 11);
    assert_eq!(data.header.sensors[0].kind, SensorKind::Odometer);
    assert_eq!(data.header.sensors[0].calibration["velocity_scale"], 1.0);
    assert_eq!(data.header.sensors[0].calibration["yaw_rate_bias"], 0.0);
    assert_eq!(
        data.header.sensors[1].kind,
        SensorKind::LandmarkRangeBearing
    );
    assert!(data.header.sensors[1].calibration.is_empty());
    let odo = &data.streams[0];
    assert_eq!(odo.len(), 10);
    assert!((odo[0].values[0] - 0.2).abs() < 1e-9 && odo[0].values[1].abs() < 1e-12);
    // Step 4 covers [1000.4, 1000.5]: all at 0.2; step 5 [1000.5, 1000.6] at 0.1 and ω 0.1.
    assert!((odo[4].values[0] - 0.2).abs() < 1e-9, "{:?}", odo[4]);
    assert!((odo[5].values[0] - 0.1).abs() < 1e-9 && (odo[5].values[1] - 0.1).abs() < 1e-9);

    // The robot and the unknown barcode are skipped; the landmark (1, 5) seen from the first
    // pose (1, 2, π/2) is 3 m straight ahead: (3, 0) in the start frame.
    let seen = &data.streams[1];
    assert_eq!(seen.len(), 2);
    assert_eq!(seen[0].poses, vec![1]);
    assert_eq!(seen[1].poses, vec![10]);
    assert!(
        (seen[0].values[0] - 3.0).abs() < 1e-6 && seen[0].values[1].abs() < 1e-6,
        "{:?}",
        seen[0]
    );
    assert_eq!(&seen[0].values[2..], &[2.9, 0.01]);
    assert!(
        data.header.scenario.contains("1 of robots")
            && data.header.scenario.contains("1 of unknown")
    );

    // The ground truth, interpolated and in the start frame: 0.02 m forward per step.
    let truth = data.ground_truth.as_ref().unwrap();
    assert_eq!(truth.len(), 11);
    assert!(
        truth[0].values.iter().all(|v| v.abs() < 1e-6),
        "{:?}",
        truth[0]
    );
    assert!((truth[5].values[0] - 0.1).abs() < 1e-6 && truth[5].values[1].abs() < 1e-6);

    let cut = mrclam(dir.path(), 1, 0.1, Some(0.5)).unwrap();
    assert_eq!(cut.header.poses, 6);
    assert_eq!(cut.streams[1].len(), 1);

    let out = tempfile::tempdir().unwrap();
    write_dataset(&data, out.path()).unwrap();
    let back = read_dataset(out.path()).unwrap();
    assert_eq!(back.streams, data.streams);
}

/// Writes an MRCLAM robot 1 from `odometry` and `measurements` into `dir` and checks that
/// converting it fails with a message holding each of `needles`.
fn assert_mrclam_error(dir: &Path, odometry: &str, measurements: &str, needles: &[&str]) {
    write_mrclam(dir, odometry, measurements);
    let e = mrclam(dir, 1, 0.1, None).unwrap_err().to_string();
    assert!(needles.iter().all(|n| e.contains(n)), "{e}");
}

#[test]
fn mrclam_errors_name_the_file_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    // Line 4 is the second record after the two comment lines.
    assert_mrclam_error(
        dir.path(),
        ODOMETRY,
        &MEASUREMENTS.replace("1.5 \t 0.2", "1.5 \t abc"),
        &["Robot1_Measurement.dat:4", "bearing", "abc"],
    );

    assert_mrclam_error(
        dir.path(),
        ODOMETRY,
        &MEASUREMENTS.replace("14 \t 1.5 \t 0.2", "14"),
        &["Robot1_Measurement.dat:4", "`range`", "missing"],
    );

    assert_mrclam_error(
        dir.path(),
        &ODOMETRY.replace("1000.500", "999.0"),
        MEASUREMENTS,
        &["Robot1_Odometry.dat:5", "field `t`", "order"],
    );

    assert_mrclam_error(
        dir.path(),
        ODOMETRY,
        &MEASUREMENTS.replace("63 \t 2.9", "6.5 \t 2.9"),
        &["Robot1_Measurement.dat:3", "barcode", "integer"],
    );

    write_mrclam(dir.path(), ODOMETRY, MEASUREMENTS);
    let e = mrclam(dir.path(), 2, 0.1, None).unwrap_err().to_string();
    assert!(e.contains("Robot2_Odometry.dat"), "{e}");
    assert!(mrclam(dir.path(), 1, 0.0, None).is_err());
    assert!(mrclam(dir.path(), 1, 0.1, Some(-1.0)).is_err());
}

/// Odometer and known-landmark rows in the solver: exact measurements from a circle driven
/// with a velocity scale of 0.9 and a turn-rate bias of 0.02 rad/s; `calib` recovers both and
/// beats `plain`.
#[test]
fn the_odometer_calibration_is_observable_with_landmarks() {
    let (dt, steps) = (0.1, 300);
    let (scale, bias) = (0.9, 0.02);
    let (v, w) = (0.5, 0.2);
    let landmarks = [(2.0, 1.0), (-1.0, 3.0), (1.0, 6.0), (4.0, 4.0)];
    let mut pose = (0.0f64, 0.0f64, 0.0f64);
    let (mut odo, mut seen, mut truth) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..=steps {
        truth.push(TruthRow {
            pose: k,
            t: k as f64 * dt,
            values: vec![pose.0, pose.1, pose.2],
        });
        for (lx, ly) in landmarks {
            let (dx, dy) = (lx - pose.0, ly - pose.1);
            let bearing = (dy.atan2(dx) - pose.2 + PI).rem_euclid(2.0 * PI) - PI;
            seen.push(Row {
                poses: vec![k],
                values: vec![lx, ly, dx.hypot(dy), bearing],
                line: 0,
            });
        }
        if k == steps {
            break;
        }
        // The odometer reads v / s and ω + b for the true (v, ω).
        odo.push(Row {
            poses: vec![k],
            values: vec![v / scale, w + bias],
            line: 0,
        });
        // The exact arc of the constant twist.
        let (th, dth) = (pose.2, w * dt);
        pose = (
            pose.0 + v / w * ((th + dth).sin() - th.sin()),
            pose.1 - v / w * ((th + dth).cos() - th.cos()),
            th + dth,
        );
    }
    let spec = |name: &str, kind, sigma: Vec<f64>, calibration: BTreeMap<String, f64>| SensorSpec {
        name: name.into(),
        kind,
        min_sigma: sigma.iter().map(|s| s / 10.0).collect(),
        sigma,
        calibration,
        calibration_of: None,
        random_walk: None,
    };
    let guesses: BTreeMap<String, f64> = [
        ("velocity_scale".to_string(), 1.0),
        ("yaw_rate_bias".to_string(), 0.0),
    ]
    .into();
    let data = Dataset {
        header: Header {
            format: FORMAT.into(),
            scenario: "test circle".into(),
            three_d: false,
            dt,
            poses: steps + 1,
            sensors: vec![
                spec(
                    "odometer",
                    SensorKind::Odometer,
                    vec![0.002, 0.002, 0.005],
                    guesses,
                ),
                spec(
                    "landmarks",
                    SensorKind::LandmarkRangeBearing,
                    vec![0.05, 0.01],
                    BTreeMap::new(),
                ),
            ],
            true_calibration: BTreeMap::new(),
            true_drift: BTreeMap::new(),
            outliers: BTreeMap::new(),
        },
        streams: vec![odo, seen],
        ground_truth: Some(truth),
    };
    let run = |formulation| {
        calibrate(
            &data,
            &CalibrateOptions {
                formulation,
                ..Default::default()
            },
        )
        .unwrap()
    };
    let calib = run(Formulation::Calib);
    // Only the odometer has parameters: no variable for the landmarks.
    assert_eq!(calib.parameters.len(), 2, "{:?}", calib.parameters);
    let get = |name: &str| calib.parameters.iter().find(|p| p.name == name).unwrap();
    assert!(
        (get("velocity_scale").estimate - scale).abs() < 1e-4,
        "{:?}",
        get("velocity_scale")
    );
    assert!(
        (get("yaw_rate_bias").estimate - bias).abs() < 1e-4,
        "{:?}",
        get("yaw_rate_bias")
    );
    assert!(get("velocity_scale").observed && get("yaw_rate_bias").observed);
    let plain = run(Formulation::Plain);
    assert!(calib.ate_rmse.unwrap() < 1e-3, "{:?}", calib.ate_rmse);
    assert!(plain.ate_rmse.unwrap() > 10.0 * calib.ate_rmse.unwrap());
    let full = run(Formulation::Full);
    assert!(
        (full.parameters[0].estimate - scale).abs() < 1e-3,
        "{:?}",
        full.parameters
    );
}

#[test]
fn a_sensor_without_parameters_cannot_drift_or_borrow() {
    let dir = tempfile::tempdir().unwrap();
    write_mrclam(dir.path(), ODOMETRY, MEASUREMENTS);
    let mut data = mrclam(dir.path(), 1, 0.1, None).unwrap();
    data.header.sensors[1].random_walk = Some(sextant_slam::calib::dataset::RandomWalk {
        sigma: 0.1,
        segment: 1.0,
    });
    let out = tempfile::tempdir().unwrap();
    let e = write_dataset(&data, out.path()).unwrap_err().to_string();
    assert!(
        e.contains("sensors[1].random_walk") && e.contains("no calibration"),
        "{e}"
    );
    data.header.sensors[1].random_walk = None;
    data.header.sensors[1].calibration_of = Some("odometer".into());
    let e = write_dataset(&data, out.path()).unwrap_err().to_string();
    assert!(
        e.contains("sensors[1].calibration_of") && e.contains("no calibration"),
        "{e}"
    );
}

#[test]
fn the_real_runs_load() {
    let Some(root) = common::datasets() else {
        return;
    };
    let dir = root.join("calibration/optiodom/diff_square_231220200045");
    if !dir.is_dir() {
        eprintln!("skipped: no {}", dir.display());
        return;
    }
    // The README's sample counts: 1394 and 1389 at 20 Hz.
    for (run, samples) in [(1, 1394), (2, 1389)] {
        let data = optiodom(&dir, run, 0.05).unwrap();
        assert_eq!(data.header.poses, samples);
        assert_eq!(data.streams[0].len(), samples - 1);
        assert_eq!(data.ground_truth.as_ref().unwrap().len(), samples);
        // A lap of the square: the wheels roll about 6.1 and 7.3 m with the nominal radius.
        let (l, r) = data.streams[0].iter().fold((0.0, 0.0), |(a, b), row| {
            (a + row.values[0], b + row.values[1])
        });
        let (l, r) = (l * 0.042, r * 0.042);
        let (short, long) = if run == 1 { (r, l) } else { (l, r) };
        assert!(
            (short - 6.09).abs() < 0.02 && (long - 7.34).abs() < 0.02,
            "{l} {r}"
        );
    }
    let dir = root.join("calibration/mrclam/MRCLAM_Dataset6");
    let data = mrclam(&dir, 1, 0.1, None).unwrap();
    // Odometry from 1248444187.156 s, ground truth to 1248444946.976 s.
    assert_eq!(data.header.poses, 7599);
    assert_eq!(data.streams[0].len(), 7598);
    // 1942 measurements: 1534 of landmarks, 407 of robots, 1 of barcode 43 (no subject).
    assert_eq!(data.streams[1].len(), 1534, "{}", data.header.scenario);
    assert!(
        data.header.scenario.contains("407 of robots"),
        "{}",
        data.header.scenario
    );
}
