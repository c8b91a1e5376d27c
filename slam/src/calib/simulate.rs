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

use nalgebra::{Vector3, Vector6};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use sextant_manifolds::{LieGroup, Se2, Se3};

use super::CalibrationError;
use super::dataset::{Dataset, FORMAT, Header, RandomWalk, Row, SensorKind, SensorSpec, TruthRow};
use super::model::Trajectory;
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

    /// The scenario's sensor kinds (the loop closures are rows of the scan sensor's kind).
    fn kinds(self) -> [SensorKind; 3] {
        match self {
            Self::DiffDrive => [
                SensorKind::WheelEncoders,
                SensorKind::ScanOdometry,
                SensorKind::AbsolutePosition,
            ],
            Self::Imu3d => [
                SensorKind::Gyroscope,
                SensorKind::Accelerometer,
                SensorKind::AbsolutePosition,
            ],
        }
    }

    fn three_d(self) -> bool {
        self == Self::Imu3d
    }

    /// The nominal calibration, the scenario's sensors' [nominal
    /// values](crate::calib::model::SensorModel::nominal): the initial guesses written for the
    /// solver, and the truth unless overridden.
    pub fn nominal(self) -> Vec<(&'static str, f64)> {
        let three_d = self.three_d();
        self.kinds()
            .iter()
            .flat_map(|k| {
                let names = k.parameters(three_d).iter().copied();
                names.zip(k.model().nominal(three_d))
            })
            .collect()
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

fn normal(sigma: f64) -> Result<Normal<f64>, CalibrationError> {
    Normal::new(0.0, sigma.max(0.0)).map_err(|e| CalibrationError::Noise {
        sigma,
        message: e.to_string(),
    })
}

/// The noise distributions of σ `sigma` each, times the noise scale `k`.
fn normals(sigma: &[f64], k: f64) -> Result<Vec<Normal<f64>>, CalibrationError> {
    sigma.iter().map(|s| normal(s * k)).collect()
}

/// The true value of `name` at time `t`.
struct Truth<'a> {
    opts: &'a SimOptions,
    nominal: Vec<(&'static str, f64)>,
}

impl<'a> Truth<'a> {
    fn new(opts: &'a SimOptions) -> Self {
        Self {
            opts,
            nominal: opts.scenario.nominal(),
        }
    }

    fn at(&self, name: &str, t: f64) -> f64 {
        let nominal = self
            .nominal
            .iter()
            .find(|(n, _)| *n == name)
            .map_or(0.0, |(_, v)| *v);
        let base = self.opts.truth.get(name).copied().unwrap_or(nominal);
        base + self.opts.drift.get(name).copied().unwrap_or(0.0) * t
    }
}

fn check(opts: &SimOptions) -> Result<(), CalibrationError> {
    let names: Vec<&'static str> = opts.scenario.nominal().iter().map(|(n, _)| *n).collect();
    for name in opts.truth.keys().chain(opts.drift.keys()) {
        if !names.contains(&name.as_str()) {
            return Err(CalibrationError::UnknownParameter {
                name: name.clone(),
                scenario: opts.scenario.name(),
                names,
            });
        }
    }
    if !(opts.noise_scale.is_finite() && opts.noise_scale >= 0.0) || opts.laps == 0 {
        return Err(CalibrationError::BadSimulation);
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

/// A sensor with the nominal calibration as initial guesses, nominal σ = `sigma` times the
/// noise scale and Σ_min a quarter of it (σ_min = σ/2).
fn sensor(opts: &SimOptions, name: &str, kind: SensorKind, sigma: &[f64]) -> SensorSpec {
    let k = opts.noise_scale.max(1e-3);
    let params = kind.parameters(opts.scenario.three_d());
    SensorSpec {
        name: name.into(),
        kind,
        sigma: sigma.iter().map(|s| s * k).collect(),
        min_sigma: sigma.iter().map(|s| 0.5 * s * k).collect(),
        calibration: opts
            .scenario
            .nominal()
            .iter()
            .filter(|(n, _)| params.contains(n))
            .map(|(n, v)| (n.to_string(), *v))
            .collect(),
        calibration_of: None,
        random_walk: None,
    }
}

fn true_calibration(opts: &SimOptions) -> BTreeMap<String, f64> {
    let t = Truth::new(opts);
    t.nominal
        .iter()
        .map(|(n, _)| (n.to_string(), t.at(n, 0.0)))
        .collect()
}

/// Simulates rows through the sensor models, from one ground truth, one true calibration and
/// one noise stream.
struct Simulator<'a> {
    truth: Truth<'a>,
    trajectory: Trajectory<'a>,
    dt: f64,
    rng: StdRng,
}

impl Simulator<'_> {
    /// The row of `kind` on the pose indices `poses`, with the noise `noise` on its values.
    fn row(
        &mut self,
        kind: SensorKind,
        poses: Vec<usize>,
        noise: &[Normal<f64>],
    ) -> Result<Row, SlamError> {
        let t = poses[0] as f64 * self.dt;
        let three_d = self.truth.opts.scenario.three_d();
        let params: Vec<f64> = kind
            .parameters(three_d)
            .iter()
            .map(|n| self.truth.at(n, t))
            .collect();
        let rng = &mut self.rng;
        let values = kind
            .model()
            .simulate(&self.trajectory, &poses, &params, &mut |i| {
                noise[i].sample(rng)
            })?;
        Ok(Row {
            poses,
            values,
            line: 0,
        })
    }

    /// The rows of `kind` on each pose index set of `at`.
    fn rows(
        &mut self,
        kind: SensorKind,
        at: impl IntoIterator<Item = Vec<usize>>,
        noise: &[Normal<f64>],
    ) -> Result<Vec<Row>, SlamError> {
        at.into_iter().map(|p| self.row(kind, p, noise)).collect()
    }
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

/// The diff-drive robot's time step [s] and lap time [s].
const DIFF_DRIVE_DT: f64 = 0.1;
const LAP_TIME: f64 = 20.0 + 2.0 * PI / 0.5;

/// The diff-drive path: its poses and the twist of each step.
fn planar_path(opts: &SimOptions) -> (Vec<Se2>, Vec<Vector3<f64>>) {
    let dt = DIFF_DRIVE_DT;
    let poses = (opts.laps as f64 * LAP_TIME / dt).round() as usize + 1;
    let mut x = vec![Se2::identity()];
    let mut twists = Vec::with_capacity(poses - 1);
    for step in 0..poses - 1 {
        let (v, w) = command(opts.motion, step as f64 * dt, LAP_TIME);
        let tau = Vector3::new(v * dt, 0.0, w * dt);
        x.push(x[step].compose(&Se2::exp(&tau)));
        twists.push(tau);
    }
    (x, twists)
}

/// The loop closures: `opts.loop_closures` true ones, pose pairs at least one oval apart in
/// time that are within 1 m and 30°, then the false ones, drawn as Vertigo draws outliers;
/// with the indices of the false rows.
fn loop_closures(
    sim: &mut Simulator<'_>,
    x: &[Se2],
    opts: &SimOptions,
) -> Result<(Vec<Row>, Vec<usize>), SlamError> {
    let poses = x.len();
    let mut candidates = Vec::new();
    for i in (0..poses).step_by(7) {
        for j in (i + (LAP_TIME / DIFF_DRIVE_DT) as usize / 2..poses).step_by(7) {
            let d = x[i].inverse().compose(&x[j]);
            if d.translation().norm() < 1.0 && d.angle().abs() < PI / 6.0 {
                candidates.push((i, j));
            }
        }
    }
    let noise = normals(&LOOP_SIGMA, opts.noise_scale)?;
    let mut loops = Vec::new();
    let mut outliers = Vec::new();
    for _ in 0..opts.loop_closures.min(candidates.len()) {
        let (i, j) = candidates.swap_remove(sim.rng.random_range(0..candidates.len()));
        loops.push(sim.row(SensorKind::ScanOdometry, vec![i, j], &noise)?);
    }
    let (m, a) = (normal(0.3)?, normal(10f64.to_radians())?);
    let rng = &mut sim.rng;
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
            values: vec![m.sample(rng), m.sample(rng), a.sample(rng)],
            line: 0,
        });
    }
    Ok((loops, outliers))
}

/// The diff-drive scenario's sensors: wheels (drifting when asked), the scan sensor, the loop
/// closures that borrow its extrinsic, and the antenna when asked.
fn diff_drive_sensors(opts: &SimOptions) -> Vec<SensorSpec> {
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
            ..sensor(opts, "wheels", SensorKind::WheelEncoders, &wheel_sigma)
        },
        sensor(opts, "scan", SensorKind::ScanOdometry, &SCAN_SIGMA),
        SensorSpec {
            calibration: BTreeMap::new(),
            calibration_of: Some("scan".into()),
            ..sensor(opts, "loops", SensorKind::ScanOdometry, &LOOP_SIGMA)
        },
    ];
    if opts.absolute_positions {
        let gnss = sensor(opts, "gnss", SensorKind::AbsolutePosition, &[GNSS_SIGMA; 2]);
        sensors.push(gnss);
    }
    sensors
}

fn diff_drive(opts: &SimOptions) -> Result<Dataset, SlamError> {
    let (dt, k) = (DIFF_DRIVE_DT, opts.noise_scale);
    let (x, twists) = planar_path(opts);
    let poses = x.len();
    let mut sim = Simulator {
        truth: Truth::new(opts),
        trajectory: Trajectory::Planar {
            poses: &x,
            twists: &twists,
            dt,
        },
        dt,
        rng: StdRng::seed_from_u64(opts.seed),
    };
    let encoders = normals(&[ENCODER_SIGMA; 2], k)?;
    let wheels = sim.rows(
        SensorKind::WheelEncoders,
        (0..poses - 1).map(|step| vec![step]),
        &encoders,
    )?;
    let scan = sim.rows(
        SensorKind::ScanOdometry,
        (0..poses - SCAN_EVERY)
            .step_by(SCAN_EVERY)
            .map(|i| vec![i, i + SCAN_EVERY]),
        &normals(&SCAN_SIGMA, k)?,
    )?;
    let (loops, outliers) = loop_closures(&mut sim, &x, opts)?;
    let mut streams = vec![wheels, scan, loops];
    if opts.absolute_positions {
        streams.push(sim.rows(
            SensorKind::AbsolutePosition,
            (0..poses).step_by(GNSS_EVERY).map(|i| vec![i]),
            &normals(&[GNSS_SIGMA; 2], k)?,
        )?);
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
            outliers: outlier_rows,
            ..header(opts, dt, poses, diff_drive_sensors(opts))
        },
        streams,
        ground_truth: Some(ground_truth),
    })
}

/// A header of the scenario `opts` asks for, without outliers.
fn header(opts: &SimOptions, dt: f64, poses: usize, sensors: Vec<SensorSpec>) -> Header {
    Header {
        format: FORMAT.into(),
        scenario: opts.scenario.name().into(),
        three_d: opts.scenario.three_d(),
        dt,
        poses,
        sensors,
        true_calibration: true_calibration(opts),
        true_drift: opts.drift.clone(),
        outliers: BTreeMap::new(),
    }
}

/// The imu-3d path at time `t`: a helix of radius 5 m climbing 0.2 m/s, heading along the
/// path, rolling and pitching by ±0.2 rad: enough excitation for the biases, the scale and the
/// lever arm.
fn helix(t: f64) -> Se3 {
    let w = 2.0 * PI / 30.0;
    let p = Vector3::new(5.0 * (w * t).cos(), 5.0 * (w * t).sin(), 0.2 * t);
    let yaw = w * t + PI / 2.0;
    let turn = |axis: usize, angle: f64| {
        let mut tau = Vector6::zeros();
        tau[axis] = angle;
        Se3::exp(&tau)
    };
    let rot = turn(5, yaw)
        .compose(&turn(4, 0.2 * (0.7 * t).sin()))
        .compose(&turn(3, 0.2 * (0.5 * t).sin()));
    Se3::from_parts(*rot.rotation(), p)
}

fn imu_3d(opts: &SimOptions) -> Result<Dataset, SlamError> {
    let k = opts.noise_scale;
    let dt = 0.05;
    let duration = 30.0 * opts.laps as f64;
    let poses = (duration / dt).round() as usize + 1;
    // The world frame is the first pose's: x₀ is a pure yaw, so gravity stays along −z.
    let origin = helix(0.0).inverse();
    let x: Vec<Se3> = (0..poses)
        .map(|i| origin.compose(&helix(i as f64 * dt)))
        .collect();
    let mut sim = Simulator {
        truth: Truth::new(opts),
        trajectory: Trajectory::Spatial { poses: &x, dt },
        dt,
        rng: StdRng::seed_from_u64(opts.seed),
    };
    let one = |i: usize| vec![i];
    let streams = vec![
        sim.rows(
            SensorKind::Gyroscope,
            (0..poses - 1).map(one),
            &normals(&[0.002; 3], k)?,
        )?,
        sim.rows(
            SensorKind::Accelerometer,
            (1..poses - 1).map(one),
            &normals(&[0.02; 3], k)?,
        )?,
        sim.rows(
            SensorKind::AbsolutePosition,
            (0..poses).step_by(GNSS_EVERY).map(one),
            &normals(&[0.02; 3], k)?,
        )?,
    ];
    let ground_truth = x
        .iter()
        .enumerate()
        .map(|(i, p)| TruthRow {
            pose: i,
            t: i as f64 * dt,
            values: p.to_translation_quaternion().to_vec(),
        })
        .collect();
    let sensors = vec![
        sensor(opts, "gyro", SensorKind::Gyroscope, &[0.002 * dt; 3]),
        sensor(opts, "accel", SensorKind::Accelerometer, &[0.02; 3]),
        sensor(opts, "gnss", SensorKind::AbsolutePosition, &[0.02; 3]),
    ];
    Ok(Dataset {
        header: header(opts, dt, poses, sensors),
        streams,
        ground_truth: Some(ground_truth),
    })
}
