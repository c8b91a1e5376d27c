//! Simulated calibration data sets with ground truth: what `sextant simulate` writes.
//!
//! - `diff-drive`: a 2D differential-drive robot driving ovals alternately left and right (a
//!   figure of eight, so both turn directions excite the baseline) or a straight line; wheel
//!   encoders, a scan-odometry sensor mounted off-centre, loop closures seen by that sensor,
//!   optional false loop closures and optional absolute positions of an antenna.
//! - `imu-3d`: a 3D helix with rolling and pitching; a gyroscope (bias and scale), an
//!   accelerometer (bias) and absolute positions of an antenna at a lever arm.
//!
//! The nominal calibration (`NOMINAL`) is what the header gives the solver as initial
//! guesses; the truth is the nominal unless set (`--true NAME=VALUE`), and a parameter may
//! drift linearly (`--drift NAME=RATE`, per second).

use std::collections::BTreeMap;
use std::f64::consts::PI;

use nalgebra::{Vector2, Vector3, Vector6};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use sextant_manifolds::{LieGroup, Se2, Se3};

use super::dataset::{Dataset, FORMAT, Header, RandomWalk, Row, SensorKind, SensorSpec, TruthRow};
use crate::SlamError;

/// A simulated scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Scenario {
    /// 2D differential drive with wheel encoders and an off-centre scan sensor.
    #[default]
    DiffDrive,
    /// 3D motion with a gyroscope, an accelerometer and an antenna.
    Imu3d,
}

impl Scenario {
    /// The scenario's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::DiffDrive => "diff-drive",
            Self::Imu3d => "imu-3d",
        }
    }

    /// The nominal calibration: the initial guesses written for the solver, and the truth
    /// unless overridden.
    pub fn nominal(self) -> &'static [(&'static str, f64)] {
        match self {
            Self::DiffDrive => &[
                ("r_left", 0.1),
                ("r_right", 0.1),
                ("baseline", 0.5),
                ("extrinsic_x", 0.3),
                ("extrinsic_y", 0.0),
                ("extrinsic_theta", 0.0),
                ("lever_x", 0.0),
                ("lever_y", 0.0),
            ],
            Self::Imu3d => &[
                ("gyro_bias_x", 0.0),
                ("gyro_bias_y", 0.0),
                ("gyro_bias_z", 0.0),
                ("gyro_scale", 0.0),
                ("accel_bias_x", 0.0),
                ("accel_bias_y", 0.0),
                ("accel_bias_z", 0.0),
                ("lever_x", 0.0),
                ("lever_y", 0.0),
                ("lever_z", 0.0),
            ],
        }
    }
}

impl std::str::FromStr for Scenario {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "diff-drive" => Ok(Self::DiffDrive),
            "imu-3d" => Ok(Self::Imu3d),
            _ => Err(format!("unknown scenario `{s}` (diff-drive, imu-3d)")),
        }
    }
}

/// How the diff-drive robot moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Motion {
    /// Ovals alternately left and right.
    #[default]
    FigureEight,
    /// A straight line: the baseline and the extrinsic's y and heading are unobservable.
    Straight,
}

/// What to simulate.
#[derive(Clone, Debug, PartialEq)]
pub struct SimOptions {
    /// The scenario.
    pub scenario: Scenario,
    /// The seed of the noise.
    pub seed: u64,
    /// True values that differ from the nominal, by parameter name.
    pub truth: BTreeMap<String, f64>,
    /// Linear drift of true parameters [unit/s].
    pub drift: BTreeMap<String, f64>,
    /// True loop closures (diff-drive).
    pub loop_closures: usize,
    /// False loop closures (diff-drive), drawn as Vertigo draws outliers.
    pub false_loop_closures: usize,
    /// Absolute positions (always on in imu-3d).
    pub absolute_positions: bool,
    /// The motion (diff-drive).
    pub motion: Motion,
    /// Laps of the figure of eight (each lap one oval).
    pub laps: usize,
    /// Multiplies every noise σ.
    pub noise_scale: f64,
    /// Model the drifting parameters' sensor with a random walk of this σ per √s (0: no).
    pub random_walk_sigma: f64,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            scenario: Scenario::DiffDrive,
            seed: 0,
            truth: BTreeMap::new(),
            drift: BTreeMap::new(),
            loop_closures: 20,
            false_loop_closures: 0,
            absolute_positions: false,
            motion: Motion::FigureEight,
            laps: 4,
            noise_scale: 1.0,
            random_walk_sigma: 0.0,
        }
    }
}

/// Encoder noise σ per step [rad].
const ENCODER_SIGMA: f64 = 0.002;
/// Scan odometry σ (x, y [m], θ [rad]), every [`SCAN_EVERY`] poses.
const SCAN_SIGMA: [f64; 3] = [0.005, 0.005, 0.002];
const SCAN_EVERY: usize = 5;
/// Loop closure σ.
const LOOP_SIGMA: [f64; 3] = [0.02, 0.02, 0.005];
/// Absolute position σ [m], every [`GNSS_EVERY`] poses.
const GNSS_SIGMA: f64 = 0.05;
const GNSS_EVERY: usize = 10;

fn normal(sigma: f64) -> Result<Normal<f64>, SlamError> {
    Normal::new(0.0, sigma.max(0.0)).map_err(|e| SlamError::Graph {
        message: format!("noise σ {sigma}: {e}"),
    })
}

/// The true value of `name` at time `t`.
struct Truth<'a> {
    opts: &'a SimOptions,
}

impl Truth<'_> {
    fn at(&self, name: &str, t: f64) -> f64 {
        let nominal = self
            .opts
            .scenario
            .nominal()
            .iter()
            .find(|(n, _)| *n == name)
            .map_or(0.0, |(_, v)| *v);
        let base = self.opts.truth.get(name).copied().unwrap_or(nominal);
        base + self.opts.drift.get(name).copied().unwrap_or(0.0) * t
    }
}

fn check(opts: &SimOptions) -> Result<(), SlamError> {
    let names: Vec<&str> = opts.scenario.nominal().iter().map(|(n, _)| *n).collect();
    for name in opts.truth.keys().chain(opts.drift.keys()) {
        if !names.contains(&name.as_str()) {
            return Err(SlamError::Graph {
                message: format!(
                    "`{name}` is not a parameter of {} (they are {names:?})",
                    opts.scenario.name()
                ),
            });
        }
    }
    if !(opts.noise_scale.is_finite() && opts.noise_scale >= 0.0) || opts.laps == 0 {
        return Err(SlamError::Graph {
            message: "the noise scale must be ≥ 0 and laps ≥ 1".into(),
        });
    }
    Ok(())
}

/// Simulates the data set `opts` describes.
pub fn simulate(opts: &SimOptions) -> Result<Dataset, SlamError> {
    check(opts)?;
    match opts.scenario {
        Scenario::DiffDrive => diff_drive(opts),
        Scenario::Imu3d => imu_3d(opts),
    }
}

fn calibration(opts: &SimOptions, names: &[&str]) -> BTreeMap<String, f64> {
    opts.scenario
        .nominal()
        .iter()
        .filter(|(n, _)| names.contains(n))
        .map(|(n, v)| (n.to_string(), *v))
        .collect()
}

/// A sensor with the nominal calibration as initial guesses, nominal σ = `sigma` times the
/// noise scale and Σ_min a quarter of it (σ_min = σ/2).
fn sensor(
    opts: &SimOptions,
    name: &str,
    kind: SensorKind,
    sigma: &[f64],
    three_d: bool,
) -> SensorSpec {
    let k = opts.noise_scale.max(1e-3);
    SensorSpec {
        name: name.into(),
        kind,
        sigma: sigma.iter().map(|s| s * k).collect(),
        min_sigma: sigma.iter().map(|s| 0.5 * s * k).collect(),
        calibration: calibration(opts, kind.parameters(three_d)),
        calibration_of: None,
        random_walk: None,
    }
}

fn true_calibration(opts: &SimOptions) -> BTreeMap<String, f64> {
    let t = Truth { opts };
    opts.scenario
        .nominal()
        .iter()
        .map(|(n, _)| (n.to_string(), t.at(n, 0.0)))
        .collect()
}

/// The body twist (v, ω) of the diff-drive path at time `t`.
fn command(motion: Motion, t: f64, lap_time: f64) -> (f64, f64) {
    let v = 0.5;
    match motion {
        Motion::Straight => (v, 0.0),
        Motion::FigureEight => {
            // An oval: 10 s straight, a half turn at 0.5 rad/s, 10 s straight, a half turn;
            // odd laps turn right.
            let turn = PI / 0.5;
            let lap = (t / lap_time).floor() as i64;
            let s = t - lap as f64 * lap_time;
            let omega = if (10.0..10.0 + turn).contains(&s) || s >= 20.0 + turn {
                0.5
            } else {
                0.0
            };
            (v, if lap % 2 == 0 { omega } else { -omega })
        }
    }
}

fn diff_drive(opts: &SimOptions) -> Result<Dataset, SlamError> {
    let mut rng = StdRng::seed_from_u64(opts.seed);
    let truth = Truth { opts };
    let dt = 0.1;
    let lap_time = 20.0 + 2.0 * PI / 0.5;
    let poses = (opts.laps as f64 * lap_time / dt).round() as usize + 1;
    let k = opts.noise_scale;
    let enc = normal(ENCODER_SIGMA * k)?;
    let mut x = vec![Se2::identity()];
    let mut wheels = Vec::with_capacity(poses);
    for step in 0..poses - 1 {
        let t = step as f64 * dt;
        let (v, w) = command(opts.motion, t, lap_time);
        let (rl, rr, b) = (
            truth.at("r_left", t),
            truth.at("r_right", t),
            truth.at("baseline", t),
        );
        // The wheels' true angle increments for this arc, then encoder noise.
        let dl = (v * dt - w * dt * b / 2.0) / rl + enc.sample(&mut rng);
        let dr = (v * dt + w * dt * b / 2.0) / rr + enc.sample(&mut rng);
        let next = x[step].compose(&Se2::exp(&Vector3::new(v * dt, 0.0, w * dt)));
        x.push(next);
        wheels.push(Row {
            poses: vec![step],
            values: vec![dl, dr],
            line: 0,
        });
    }
    let extrinsic = |t: f64| {
        Se2::new(
            truth.at("extrinsic_x", t),
            truth.at("extrinsic_y", t),
            truth.at("extrinsic_theta", t),
        )
    };
    let relative =
        |i: usize, j: usize, rng: &mut StdRng, sigma: [f64; 3]| -> Result<Vec<f64>, SlamError> {
            let l = extrinsic(i as f64 * dt);
            let z = l
                .inverse()
                .compose(&x[i].inverse())
                .compose(&x[j])
                .compose(&l);
            let n = z.compose(&Se2::new(
                normal(sigma[0] * k)?.sample(rng),
                normal(sigma[1] * k)?.sample(rng),
                normal(sigma[2] * k)?.sample(rng),
            ));
            let [a, b, c] = n.to_xyt();
            Ok(vec![a, b, c])
        };
    let mut scan = Vec::new();
    for i in (0..poses - SCAN_EVERY).step_by(SCAN_EVERY) {
        scan.push(Row {
            poses: vec![i, i + SCAN_EVERY],
            values: relative(i, i + SCAN_EVERY, &mut rng, SCAN_SIGMA)?,
            line: 0,
        });
    }
    // Loop closures: pose pairs at least one oval apart in time that are within 1 m and 30°.
    let mut candidates = Vec::new();
    for i in (0..poses).step_by(7) {
        for j in (i + (lap_time / dt) as usize / 2..poses).step_by(7) {
            let d = x[i].inverse().compose(&x[j]);
            if d.translation().norm() < 1.0 && d.angle().abs() < PI / 6.0 {
                candidates.push((i, j));
            }
        }
    }
    let mut loops = Vec::new();
    let mut outliers = Vec::new();
    for _ in 0..opts.loop_closures.min(candidates.len()) {
        let (i, j) = candidates.swap_remove(rng.random_range(0..candidates.len()));
        loops.push(Row {
            poses: vec![i, j],
            values: relative(i, j, &mut rng, LOOP_SIGMA)?,
            line: 0,
        });
    }
    let (m, a) = (normal(0.3)?, normal(10f64.to_radians())?);
    while outliers.len() < opts.false_loop_closures {
        let i = rng.random_range(0..poses);
        let j = rng.random_range(0..poses);
        if i.abs_diff(j) < 2 * SCAN_EVERY || (x[i].translation() - x[j].translation()).norm() < 3.0
        {
            continue;
        }
        outliers.push(loops.len());
        loops.push(Row {
            poses: vec![i.min(j), i.max(j)],
            values: vec![m.sample(&mut rng), m.sample(&mut rng), a.sample(&mut rng)],
            line: 0,
        });
    }
    let wheel_sigma = [
        0.1 * ENCODER_SIGMA / 2f64.sqrt(),
        1e-4,
        0.1 * ENCODER_SIGMA * 2f64.sqrt() / 0.5,
    ];
    let walk = (opts.random_walk_sigma > 0.0).then_some(RandomWalk {
        sigma: opts.random_walk_sigma,
        segment: 10.0,
    });
    let mut sensors = vec![
        SensorSpec {
            random_walk: walk,
            ..sensor(
                opts,
                "wheels",
                SensorKind::WheelEncoders,
                &wheel_sigma,
                false,
            )
        },
        sensor(opts, "scan", SensorKind::ScanOdometry, &SCAN_SIGMA, false),
        SensorSpec {
            calibration: BTreeMap::new(),
            calibration_of: Some("scan".into()),
            ..sensor(opts, "loops", SensorKind::ScanOdometry, &LOOP_SIGMA, false)
        },
    ];
    let mut streams = vec![wheels, scan, loops];
    if opts.absolute_positions {
        let g = normal(GNSS_SIGMA * k)?;
        let rows = (0..poses)
            .step_by(GNSS_EVERY)
            .map(|i| {
                let t = i as f64 * dt;
                let arm = Vector2::new(truth.at("lever_x", t), truth.at("lever_y", t));
                let p = x[i].translation() + x[i].rotation().act(&arm);
                Row {
                    poses: vec![i],
                    values: vec![p.x + g.sample(&mut rng), p.y + g.sample(&mut rng)],
                    line: 0,
                }
            })
            .collect();
        sensors.push(sensor(
            opts,
            "gnss",
            SensorKind::AbsolutePosition,
            &[GNSS_SIGMA; 2],
            false,
        ));
        streams.push(rows);
    }
    let ground_truth = x
        .iter()
        .enumerate()
        .map(|(i, p)| TruthRow {
            pose: i,
            t: i as f64 * dt,
            values: p.to_xyt().to_vec(),
        })
        .collect();
    let mut outlier_rows = BTreeMap::new();
    if !outliers.is_empty() {
        outlier_rows.insert("loops".to_string(), outliers);
    }
    Ok(Dataset {
        header: Header {
            format: FORMAT.into(),
            scenario: Scenario::DiffDrive.name().into(),
            three_d: false,
            dt,
            poses,
            sensors,
            true_calibration: true_calibration(opts),
            true_drift: opts.drift.clone(),
            outliers: outlier_rows,
        },
        streams,
        ground_truth: Some(ground_truth),
    })
}

fn imu_3d(opts: &SimOptions) -> Result<Dataset, SlamError> {
    let mut rng = StdRng::seed_from_u64(opts.seed);
    let truth = Truth { opts };
    let k = opts.noise_scale;
    let dt = 0.05;
    let duration = 30.0 * opts.laps as f64;
    let poses = (duration / dt).round() as usize + 1;
    // A helix of radius 5 m climbing 0.2 m/s, heading along the path, rolling and pitching
    // by ±0.2 rad: enough excitation for the biases, the scale and the lever arm.
    let pose_at = |t: f64| {
        let w = 2.0 * PI / 30.0;
        let p = Vector3::new(5.0 * (w * t).cos(), 5.0 * (w * t).sin(), 0.2 * t);
        let yaw = w * t + PI / 2.0;
        let rot = Se3::exp(&Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, yaw))
            .compose(&Se3::exp(&Vector6::new(
                0.0,
                0.0,
                0.0,
                0.0,
                0.2 * (0.7 * t).sin(),
                0.0,
            )))
            .compose(&Se3::exp(&Vector6::new(
                0.0,
                0.0,
                0.0,
                0.2 * (0.5 * t).sin(),
                0.0,
                0.0,
            )));
        Se3::from_parts(*rot.rotation(), p)
    };
    // The world frame is the first pose's: x₀ is a pure yaw, so gravity stays along −z.
    let origin = pose_at(0.0).inverse();
    let x: Vec<Se3> = (0..poses)
        .map(|i| origin.compose(&pose_at(i as f64 * dt)))
        .collect();
    let (gyro_n, acc_n, gnss_n) = (normal(0.002 * k)?, normal(0.02 * k)?, normal(0.02 * k)?);
    let vec3 = |prefix: &str, t: f64| {
        Vector3::new(
            truth.at(&format!("{prefix}_x"), t),
            truth.at(&format!("{prefix}_y"), t),
            truth.at(&format!("{prefix}_z"), t),
        )
    };
    let mut gyro = Vec::new();
    for i in 0..poses - 1 {
        let t = i as f64 * dt;
        let rel = x[i].rotation().inverse().compose(x[i + 1].rotation());
        let omega = sextant_manifolds::So3::log(&rel) / dt;
        let m = omega / (1.0 + truth.at("gyro_scale", t)) + vec3("gyro_bias", t);
        gyro.push(Row {
            poses: vec![i],
            values: (0..3).map(|c| m[c] + gyro_n.sample(&mut rng)).collect(),
            line: 0,
        });
    }
    let gravity = super::sensors::GRAVITY;
    let mut accel = Vec::new();
    for i in 1..poses - 1 {
        let t = i as f64 * dt;
        let a = (x[i + 1].translation() - 2.0 * x[i].translation() + x[i - 1].translation())
            / (dt * dt);
        let f = x[i].rotation().inverse().act(&(a - gravity)) + vec3("accel_bias", t);
        accel.push(Row {
            poses: vec![i],
            values: (0..3).map(|c| f[c] + acc_n.sample(&mut rng)).collect(),
            line: 0,
        });
    }
    let mut gnss = Vec::new();
    for i in (0..poses).step_by(GNSS_EVERY) {
        let t = i as f64 * dt;
        let p = x[i].translation() + x[i].rotation().act(&vec3("lever", t));
        gnss.push(Row {
            poses: vec![i],
            values: (0..3).map(|c| p[c] + gnss_n.sample(&mut rng)).collect(),
            line: 0,
        });
    }
    let ground_truth = x
        .iter()
        .enumerate()
        .map(|(i, p)| TruthRow {
            pose: i,
            t: i as f64 * dt,
            values: p.to_translation_quaternion().to_vec(),
        })
        .collect();
    Ok(Dataset {
        header: Header {
            format: FORMAT.into(),
            scenario: Scenario::Imu3d.name().into(),
            three_d: true,
            dt,
            poses,
            sensors: vec![
                sensor(opts, "gyro", SensorKind::Gyroscope, &[0.002 * dt; 3], true),
                sensor(opts, "accel", SensorKind::Accelerometer, &[0.02; 3], true),
                sensor(opts, "gnss", SensorKind::AbsolutePosition, &[0.02; 3], true),
            ],
            true_calibration: true_calibration(opts),
            true_drift: opts.drift.clone(),
            outliers: BTreeMap::new(),
        },
        streams: vec![gyro, accel, gnss],
        ground_truth: Some(ground_truth),
    })
}
