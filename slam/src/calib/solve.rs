//! The four formulations of van Liere (2021), eqs. 8-1 to 8-4, built from a calibration data
//! set, solved, and reported with marginal uncertainties.
//!
//! | formulation | poses | calibration | covariances |
//! | --- | --- | --- | --- |
//! | `plain` (8-1) | estimated | held at the initial guesses | fixed at the nominal σ |
//! | `calib` (8-2) | estimated | estimated | fixed at the nominal σ |
//! | `cov` (8-3) | estimated | held at the initial guesses | estimated, one per sensor, ⪰ Σ_min |
//! | `full` (8-4) | estimated | estimated | estimated |
//!
//! Calibration parameters that are estimated get a weak prior at their initial guess (σ
//! [`prior_sigma`]), so a parameter the data do not observe (the baseline on a straight line,
//! say) stays at its guess with a standard deviation near the prior's instead of making the
//! system singular; [`ParameterEstimate::observed`] flags how much the data narrowed it.
//! Covariances are estimated with `sextant-robust`'s [`Dce`], a diagonal covariance in
//! whitened coordinates shared by all the rows of a sensor.

use sextant_core::Optimizer as _;
use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::{DVector, SVector, Vector2, Vector3};
use sextant_core::{
    AutoDiff, Factor, FactorId, Key, LevenbergMarquardt, Marginals, NoiseModel, Options, Problem,
    Summary,
};
use sextant_factors::Prior;
use sextant_manifolds::{LieGroup, Se2, Se3, So3};
use sextant_robust::{Dce, Dcs, SwitchFunction, Switchable, covariance, covariance_variable};

use super::dataset::{Dataset, Row, SensorKind, SensorSpec};
use super::sensors::{
    AbsolutePosition, Accelerometer, Gyroscope, LandmarkRangeBearing, Odometer, ScanOdometry,
    WheelOdometry, random_walk, wheel_twist,
};
use crate::SlamError;
use crate::io::se2_to_se3;
use crate::metrics::{Alignment, evaluate};

/// Which quantities are estimated (see the [module docs](self)).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Formulation {
    /// Poses only.
    Plain,
    /// Poses and calibration.
    Calib,
    /// Poses and covariances.
    Cov,
    /// Poses, calibration and covariances.
    #[default]
    Full,
}

impl Formulation {
    /// Its name: plain, calib, cov, full.
    pub fn name(self) -> &'static str {
        match self {
            Self::Plain => "plain",
            Self::Calib => "calib",
            Self::Cov => "cov",
            Self::Full => "full",
        }
    }
    fn calibrates(self) -> bool {
        matches!(self, Self::Calib | Self::Full)
    }
    fn estimates_covariances(self) -> bool {
        matches!(self, Self::Cov | Self::Full)
    }
}

impl std::str::FromStr for Formulation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "plain" => Ok(Self::Plain),
            "calib" => Ok(Self::Calib),
            "cov" => Ok(Self::Cov),
            "full" => Ok(Self::Full),
            _ => Err(format!(
                "unknown formulation `{s}` (plain, calib, cov, full)"
            )),
        }
    }
}

/// A robust treatment of the loop closures (rows of a scan sensor that borrows another's
/// extrinsic), for comparing covariance estimation with the robust back-ends.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum LoopTreatment {
    /// As the formulation says.
    #[default]
    AsFormulation,
    /// A covariance variable per loop closure (DCE proper).
    CovariancePerLoop,
    /// Switchable constraints (linear, prior σ 1).
    Switchable,
    /// Dynamic covariance scaling, Φ = 1.
    Dcs,
}

/// Options of [`calibrate`].
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrateOptions {
    /// The formulation.
    pub formulation: Formulation,
    /// How loop closures are treated.
    pub loops: LoopTreatment,
    /// Iteration limit of Levenberg-Marquardt.
    pub max_iterations: usize,
    /// Estimate full covariances (through their Cholesky factors) instead of diagonal ones.
    pub full_covariance: bool,
    /// Calibration values to use instead of the header's initial guesses (the oracle).
    pub override_calibration: BTreeMap<String, f64>,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        Self {
            formulation: Formulation::Full,
            loops: LoopTreatment::AsFormulation,
            max_iterations: 200,
            full_covariance: false,
            override_calibration: BTreeMap::new(),
        }
    }
}

/// One calibration parameter's estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct ParameterEstimate {
    /// Its name (`r_left`, …).
    pub name: String,
    /// The sensor it belongs to.
    pub sensor: String,
    /// The start time of its segment [s] (0 for a constant parameter).
    pub t: f64,
    /// The estimate (the initial guess when not estimated).
    pub estimate: f64,
    /// The marginal standard deviation, when estimated and computable.
    pub std: Option<f64>,
    /// The prior's standard deviation.
    pub prior_std: f64,
    /// Whether the data narrowed the prior to less than half (`false`: unobservable from this
    /// run, the estimate is essentially the initial guess).
    pub observed: bool,
}

/// An estimated sensor covariance.
#[derive(Clone, Debug, PartialEq)]
pub struct CovarianceEstimate {
    /// The sensor.
    pub sensor: String,
    /// The estimated σ of each residual component (diagonal of C, square-rooted).
    pub sigma: Vec<f64>,
    /// Σ_min's σ.
    pub min_sigma: Vec<f64>,
}

/// What [`calibrate`] found.
#[derive(Clone, Debug)]
pub struct Calibrated {
    /// The formulation solved.
    pub formulation: Formulation,
    /// Every calibration parameter (and every segment of a drifting one).
    pub parameters: Vec<ParameterEstimate>,
    /// The estimated covariances (empty for `plain` and `calib`).
    pub covariances: Vec<CovarianceEstimate>,
    /// The poses, by index, in space.
    pub poses: Vec<(u64, Se3)>,
    /// The solver's summary.
    pub summary: Summary,
    /// Translational ATE RMSE [m] against the ground truth, when there is one.
    pub ate_rmse: Option<f64>,
    /// Translational RPE RMSE [m] between consecutive poses, when there is a ground truth.
    pub rpe_rmse: Option<f64>,
    /// Why marginals could not be computed, if they could not.
    pub marginals_error: Option<String>,
    /// Loop-closure rows judged false (scale < 0.5) under a robust loop treatment.
    pub rejected_loops: Vec<usize>,
}

/// The weak prior's σ of parameter `name` at initial value `initial`.
pub fn prior_sigma(name: &str, initial: f64) -> f64 {
    match name {
        "r_left" | "r_right" | "baseline" => 0.5 * initial.abs().max(0.01),
        "extrinsic_x" | "extrinsic_y" | "extrinsic_theta" => 0.5,
        n if n.starts_with("lever") => 1.0,
        n if n.starts_with("gyro_bias") => 0.1,
        "gyro_scale" => 0.1,
        n if n.starts_with("accel_bias") => 1.0,
        // The scale like the wheel radii (half its guess), the bias like a gyroscope's.
        "velocity_scale" => 0.5 * initial.abs().max(0.01),
        "yaw_rate_bias" => 0.1,
        _ => 1.0,
    }
}

fn pose_key(i: usize) -> Key {
    Key::new('x', i as u64)
}

/// One calibration variable: a key and the parameters it holds, in order.
#[derive(Clone, Debug)]
struct Block {
    key: Key,
    sensor: usize,
    names: Vec<String>,
    t: f64,
}

/// Where each sensor's calibration lives: blocks per segment.
struct Layout {
    /// blocks[sensor][segment] (a sensor may have two blocks per segment: gyro bias and scale).
    blocks: Vec<Vec<Vec<Block>>>,
    segment: Vec<Option<f64>>,
}

impl Layout {
    fn segment_of(&self, sensor: usize, t: f64) -> usize {
        match self.segment[sensor] {
            Some(len) => ((t / len).floor().max(0.0) as usize).min(self.blocks[sensor].len() - 1),
            None => 0,
        }
    }
    /// The calibration keys of `sensor` at time `t`; none for a sensor without parameters.
    fn keys(&self, sensor: usize, t: f64) -> Vec<Key> {
        if self.blocks[sensor].is_empty() {
            return Vec::new();
        }
        self.blocks[sensor][self.segment_of(sensor, t)]
            .iter()
            .map(|b| b.key)
            .collect()
    }
}

fn owner(data: &Dataset, sensor: usize) -> usize {
    let spec = &data.header.sensors[sensor];
    spec.calibration_of
        .as_ref()
        .and_then(|o| data.header.sensors.iter().position(|s| &s.name == o))
        .unwrap_or(sensor)
}

fn value(spec: &SensorSpec, name: &str, overrides: &BTreeMap<String, f64>) -> f64 {
    overrides
        .get(name)
        .copied()
        .unwrap_or_else(|| spec.initial(name))
}

fn vector<const N: usize>(
    spec: &SensorSpec,
    names: &[&str],
    o: &BTreeMap<String, f64>,
) -> SVector<f64, N> {
    SVector::from_iterator(names.iter().map(|n| value(spec, n, o)))
}

/// Adds the calibration variables (with weak priors and random walks when estimated).
fn add_calibration(
    data: &Dataset,
    problem: &mut Problem,
    opts: &CalibrateOptions,
) -> Result<Layout, SlamError> {
    let h = &data.header;
    let duration = h.dt * (h.poses - 1) as f64;
    let mut blocks = Vec::new();
    let mut segment = Vec::new();
    let o = &opts.override_calibration;
    for (si, spec) in h.sensors.iter().enumerate() {
        let params = spec.kind.parameters(h.three_d);
        // A borrowed calibration lives in its owner's blocks; a sensor without parameters
        // (known landmarks) has no variable and so no prior either.
        if spec.calibration_of.is_some() || params.is_empty() {
            blocks.push(Vec::new());
            segment.push(None);
            continue;
        }
        let len = spec.random_walk.map(|w| w.segment);
        let segments = len.map_or(1, |l| ((duration / l).ceil() as usize).max(1));
        let mut per_segment = Vec::new();
        for seg in 0..segments {
            let t = len.map_or(0.0, |l| seg as f64 * l);
            let id = (si * 10_000 + seg) as u64;
            let mut b = Vec::new();
            let key = Key::new('k', id);
            match spec.kind {
                SensorKind::WheelEncoders | SensorKind::Accelerometer => {
                    problem.add_variable(key, vector::<3>(spec, params, o));
                    b.push(Block {
                        key,
                        sensor: si,
                        names: own(params),
                        t,
                    });
                }
                SensorKind::ScanOdometry => {
                    let v = vector::<3>(spec, params, o);
                    problem.add_variable(key, Se2::new(v[0], v[1], v[2]));
                    b.push(Block {
                        key,
                        sensor: si,
                        names: own(params),
                        t,
                    });
                }
                SensorKind::AbsolutePosition if h.three_d => {
                    problem.add_variable(key, vector::<3>(spec, params, o));
                    b.push(Block {
                        key,
                        sensor: si,
                        names: own(params),
                        t,
                    });
                }
                SensorKind::AbsolutePosition | SensorKind::Odometer => {
                    problem.add_variable(key, vector::<2>(spec, params, o));
                    b.push(Block {
                        key,
                        sensor: si,
                        names: own(params),
                        t,
                    });
                }
                // No parameters: skipped above.
                SensorKind::LandmarkRangeBearing => {}
                SensorKind::Gyroscope => {
                    problem.add_variable(key, vector::<3>(spec, &params[..3], o));
                    b.push(Block {
                        key,
                        sensor: si,
                        names: own(&params[..3]),
                        t,
                    });
                    let scale = Key::new('q', id);
                    problem.add_variable(scale, vector::<1>(spec, &params[3..], o));
                    b.push(Block {
                        key: scale,
                        sensor: si,
                        names: own(&params[3..]),
                        t,
                    });
                }
            }
            per_segment.push(b);
        }
        blocks.push(per_segment);
        segment.push(len);
    }
    let layout = Layout { blocks, segment };
    for (si, segs) in layout.blocks.iter().enumerate() {
        let spec = &h.sensors[si];
        for (seg, bs) in segs.iter().enumerate() {
            for b in bs {
                if !opts.formulation.calibrates() {
                    problem.set_constant(b.key, true)?;
                    continue;
                }
                if seg == 0 {
                    add_prior(problem, spec, b, o)?;
                } else if let Some(w) = spec.random_walk {
                    let prev = segs[seg - 1]
                        .iter()
                        .find(|p| p.names == b.names)
                        .map(|p| p.key)
                        .ok_or_else(|| SlamError::Graph {
                            message: "calibration segments differ".into(),
                        })?;
                    add_walk(
                        problem,
                        prev,
                        b.key,
                        b.names.len(),
                        spec.kind,
                        w.sigma * w.segment.sqrt(),
                    )?;
                }
            }
        }
    }
    Ok(layout)
}

fn own(names: &[&str]) -> Vec<String> {
    names.iter().map(|s| s.to_string()).collect()
}

fn add_prior(
    problem: &mut Problem,
    spec: &SensorSpec,
    b: &Block,
    o: &BTreeMap<String, f64>,
) -> Result<(), SlamError> {
    let sigmas: Vec<f64> = b
        .names
        .iter()
        .map(|n| prior_sigma(n, value(spec, n, o)))
        .collect();
    let noise = NoiseModel::from_sigmas(&sigmas)?;
    match (spec.kind, b.names.len()) {
        (SensorKind::ScanOdometry, _) => prior_at_current::<Se2>(problem, b.key, noise),
        (_, 1) => prior_at_current::<SVector<f64, 1>>(problem, b.key, noise),
        (_, 2) => prior_at_current::<SVector<f64, 2>>(problem, b.key, noise),
        _ => prior_at_current::<SVector<f64, 3>>(problem, b.key, noise),
    }
}

/// A prior on `key` at its current value.
fn prior_at_current<M: sextant_manifolds::Manifold<Scalar = f64>>(
    problem: &mut Problem,
    key: Key,
    noise: NoiseModel,
) -> Result<(), SlamError> {
    let at = problem.values().get::<M>(key)?.clone();
    problem.add_factor(Prior::new(key, at), noise)?;
    Ok(())
}

fn add_walk(
    problem: &mut Problem,
    from: Key,
    to: Key,
    dim: usize,
    kind: SensorKind,
    sigma: f64,
) -> Result<(), SlamError> {
    match (kind, dim) {
        (SensorKind::ScanOdometry, _) => {
            let between = sextant_factors::Between::<Se2, sextant_factors::LogChart>::new(
                from,
                to,
                Se2::identity(),
            );
            problem.add_factor(between, NoiseModel::isotropic(3, sigma)?)?;
        }
        (_, 1) => {
            let (f, n) = random_walk::<1>(from, to, sigma)?;
            problem.add_factor(f, n)?;
        }
        (_, 2) => {
            let (f, n) = random_walk::<2>(from, to, sigma)?;
            problem.add_factor(f, n)?;
        }
        _ => {
            let (f, n) = random_walk::<3>(from, to, sigma)?;
            problem.add_factor(f, n)?;
        }
    }
    Ok(())
}

/// The factor of row `row` of sensor `si`.
fn row_factor(
    data: &Dataset,
    si: usize,
    row: &Row,
    layout: &Layout,
) -> Result<Box<dyn Factor>, SlamError> {
    let h = &data.header;
    let spec = &h.sensors[si];
    let t = row.poses[0] as f64 * h.dt;
    let calib = layout.keys(owner(data, si), t);
    let v = &row.values;
    let x = |i: usize| pose_key(row.poses[i]);
    Ok(match spec.kind {
        SensorKind::WheelEncoders => {
            let next = pose_key(row.poses[0] + 1);
            Box::new(AutoDiff::new(
                [x(0), next, calib[0]],
                WheelOdometry::new(v[0], v[1]),
            ))
        }
        SensorKind::ScanOdometry => Box::new(AutoDiff::new(
            [x(0), x(1), calib[0]],
            ScanOdometry::<Se2>::new(Se2::new(v[0], v[1], v[2])),
        )),
        SensorKind::AbsolutePosition if h.three_d => Box::new(AutoDiff::new(
            [x(0), calib[0]],
            AbsolutePosition::<Se3>::new(Vector3::new(v[0], v[1], v[2])),
        )),
        SensorKind::AbsolutePosition => Box::new(AutoDiff::new(
            [x(0), calib[0]],
            AbsolutePosition::<Se2>::new(Vector2::new(v[0], v[1])),
        )),
        SensorKind::Gyroscope => {
            let next = pose_key(row.poses[0] + 1);
            Box::new(AutoDiff::new(
                [x(0), next, calib[0], calib[1]],
                Gyroscope::new(Vector3::new(v[0], v[1], v[2]), h.dt),
            ))
        }
        SensorKind::Accelerometer => {
            let i = row.poses[0];
            Box::new(AutoDiff::new(
                [pose_key(i - 1), pose_key(i), pose_key(i + 1), calib[0]],
                Accelerometer::new(Vector3::new(v[0], v[1], v[2]), h.dt),
            ))
        }
        SensorKind::Odometer => {
            let next = pose_key(row.poses[0] + 1);
            Box::new(AutoDiff::new(
                [x(0), next, calib[0]],
                Odometer::<Se2>::new(Vector2::new(v[0], 0.0), v[1], h.dt),
            ))
        }
        SensorKind::LandmarkRangeBearing => Box::new(AutoDiff::new(
            [x(0)],
            LandmarkRangeBearing::new(Vector2::new(v[0], v[1]), v[2], v[3]),
        )),
    })
}

/// Checks that rows reference poses their models can use.
fn check_rows(data: &Dataset) -> Result<(), SlamError> {
    let h = &data.header;
    for (spec, rows) in h.sensors.iter().zip(&data.streams) {
        if spec.kind == SensorKind::ScanOdometry && h.three_d {
            return Err(SlamError::Graph {
                message: format!(
                    "sensor {}: scan odometry is 2D only in this format",
                    spec.name
                ),
            });
        }
        if matches!(spec.kind, SensorKind::Gyroscope | SensorKind::Accelerometer) && !h.three_d {
            return Err(SlamError::Graph {
                message: format!("sensor {}: {:?} needs a 3D data set", spec.name, spec.kind),
            });
        }
        if matches!(
            spec.kind,
            SensorKind::Odometer | SensorKind::LandmarkRangeBearing
        ) && h.three_d
        {
            return Err(SlamError::Graph {
                message: format!(
                    "sensor {}: {:?} is 2D only in this format",
                    spec.name, spec.kind
                ),
            });
        }
        for r in rows {
            let bad = match spec.kind {
                SensorKind::WheelEncoders | SensorKind::Gyroscope | SensorKind::Odometer => {
                    r.poses[0] + 1 >= h.poses
                }
                SensorKind::Accelerometer => r.poses[0] == 0 || r.poses[0] + 1 >= h.poses,
                SensorKind::ScanOdometry => r.poses[0] == r.poses[1],
                SensorKind::AbsolutePosition | SensorKind::LandmarkRangeBearing => false,
            };
            if bad {
                return Err(SlamError::Graph {
                    message: format!(
                        "{}.csv:{}: pose index {:?} cannot be used by a {:?} row",
                        spec.name, r.line, r.poses, spec.kind
                    ),
                });
            }
        }
    }
    Ok(())
}

/// Dead reckoning with the initial calibration: the wheels in 2D (the first pose at the
/// origin), or the odometer when there are no wheel encoders; the gyroscope for rotations and
/// the absolute positions, interpolated, for positions in 3D.
fn initial_poses(data: &Dataset, opts: &CalibrateOptions) -> Result<Vec<Se3>, SlamError> {
    let h = &data.header;
    let o = &opts.override_calibration;
    let find = |kind: SensorKind| {
        h.sensors
            .iter()
            .position(|s| s.kind == kind && s.calibration_of.is_none())
    };
    if !h.three_d {
        let steps = planar_steps(
            data,
            o,
            find(SensorKind::WheelEncoders),
            find(SensorKind::Odometer),
        )?;
        let mut x = vec![Se2::identity()];
        for s in steps {
            let last = x[x.len() - 1];
            x.push(last.compose(&Se2::exp(&s.unwrap_or_else(Vector3::zeros))));
        }
        return Ok(x.iter().map(se2_to_se3).collect());
    }
    let g = find(SensorKind::Gyroscope).ok_or_else(|| SlamError::Graph {
        message: "a 3D data set needs a gyroscope for the initial guess".into(),
    })?;
    let spec = &h.sensors[g];
    let params = spec.kind.parameters(true);
    let bias = vector::<3>(spec, &params[..3], o);
    let scale = 1.0 + value(spec, params[3], o);
    let mut rot = vec![So3::identity(); h.poses];
    let mut rates = vec![Vector3::zeros(); h.poses - 1];
    for r in &data.streams[g] {
        rates[r.poses[0]] = (Vector3::new(r.values[0], r.values[1], r.values[2]) - bias) * scale;
    }
    for i in 1..h.poses {
        rot[i] = rot[i - 1].compose(&So3::exp(&(rates[i - 1] * h.dt)));
    }
    let mut fixes: Vec<(usize, Vector3<f64>)> = Vec::new();
    if let Some(a) = find(SensorKind::AbsolutePosition) {
        fixes = data.streams[a]
            .iter()
            .map(|r| {
                (
                    r.poses[0],
                    Vector3::new(r.values[0], r.values[1], r.values[2]),
                )
            })
            .collect();
        fixes.sort_by_key(|f| f.0);
    }
    let position = |i: usize| -> Vector3<f64> {
        match fixes.iter().position(|f| f.0 >= i) {
            None => fixes.last().map_or(Vector3::zeros(), |f| f.1),
            Some(0) => fixes[0].1,
            Some(k) => {
                let (a, b) = (fixes[k - 1], fixes[k]);
                let s = (i - a.0) as f64 / (b.0 - a.0).max(1) as f64;
                a.1 + (b.1 - a.1) * s
            }
        }
    };
    Ok((0..h.poses)
        .map(|i| Se3::from_parts(rot[i], position(i)))
        .collect())
}

/// The twist of each step from pose i to i + 1 under the initial calibration, from the wheel
/// encoders `wheels` or else the odometer `odometer` (sensor indices); `None` for a step
/// neither covers.
fn planar_steps(
    data: &Dataset,
    o: &BTreeMap<String, f64>,
    wheels: Option<usize>,
    odometer: Option<usize>,
) -> Result<Vec<Option<Vector3<f64>>>, SlamError> {
    let h = &data.header;
    let mut steps = vec![None; h.poses - 1];
    if let Some(w) = wheels {
        let spec = &h.sensors[w];
        let k = vector::<3>(spec, spec.kind.parameters(false), o);
        for r in &data.streams[w] {
            steps[r.poses[0]] = Some(wheel_twist(&k, r.values[0], r.values[1]));
        }
    } else if let Some(m) = odometer {
        let spec = &h.sensors[m];
        // The twist Odometer<Se2> integrates: (s v Δτ, 0, (ω − b) Δτ).
        let c = vector::<2>(spec, spec.kind.parameters(false), o);
        for r in &data.streams[m] {
            steps[r.poses[0]] = Some(Vector3::new(
                c[0] * r.values[0] * h.dt,
                0.0,
                (r.values[1] - c[1]) * h.dt,
            ));
        }
    } else {
        return Err(SlamError::Graph {
            message: "a 2D data set needs wheel encoders or an odometer for the initial guess"
                .into(),
        });
    }
    Ok(steps)
}

/// A built problem and what is needed to report on it.
struct Built {
    problem: Problem,
    layout: Layout,
    covs: Vec<(usize, Key, NoiseModel)>,
    loop_ids: Vec<(usize, FactorId, Option<Key>)>,
}

/// Builds and solves `data` in the formulation `opts` asks for.
///
/// When the data set has loop closures or covariances are estimated, the odometry-like
/// sensors are solved first, without loop closures and with the nominal σ, and their
/// solution starts the problem asked for: from dead reckoning with a wrong calibration, loop
/// closures alone are best met by shrinking the whole map (wheel radii towards zero), and
/// covariance variables by declaring the miscalibrated sensor noisy, two local minima the
/// first stage does not have.
pub fn calibrate(data: &Dataset, opts: &CalibrateOptions) -> Result<Calibrated, SlamError> {
    check_rows(data)?;
    let mut lm = LevenbergMarquardt::new(Options {
        max_iterations: opts.max_iterations,
        ..Default::default()
    });
    // Damped from the start and for good, unlike the pose-graph default: calibration and
    // covariance variables are weakly observed at first (covariances enter through exp(v²),
    // flat at their start), and undamped steps there left the wheel radius 2.4 % off on the
    // simulated diff-drive robot.
    lm.initial_lambda = 1e-6;
    lm.collapse_lambda = 0.0;
    let has_loops = data
        .header
        .sensors
        .iter()
        .zip(&data.streams)
        .any(|(s, rows)| s.calibration_of.is_some() && !rows.is_empty());
    let mut built = build(data, opts, true)?;
    let mut iterations = Vec::new();
    if has_loops || opts.formulation.estimates_covariances() {
        // Covariance variables would absorb a wrong calibration as noise before the
        // calibration moves: the first stage keeps the nominal σ.
        let first_opts = CalibrateOptions {
            formulation: if opts.formulation.calibrates() {
                Formulation::Calib
            } else {
                Formulation::Plain
            },
            ..opts.clone()
        };
        let mut first = build(data, &first_opts, false)?;
        let summary = lm.optimize(&mut first.problem)?;
        iterations = summary.iterations;
        for (key, var) in first.problem.values().iter() {
            built
                .problem
                .values_mut()
                .insert_boxed(key, var.clone_box());
        }
    }
    let mut summary = lm.optimize(&mut built.problem)?;
    iterations.append(&mut summary.iterations);
    summary.iterations = iterations;
    report(data, opts, &built, summary)
}

fn build(data: &Dataset, opts: &CalibrateOptions, with_loops: bool) -> Result<Built, SlamError> {
    let h = &data.header;
    let mut problem = Problem::new();
    let initial = initial_poses(data, opts)?;
    for (i, p) in initial.iter().enumerate() {
        if h.three_d {
            problem.add_variable(pose_key(i), *p);
        } else {
            let t = p.translation();
            let yaw = So3::log(p.rotation())[2];
            problem.add_variable(pose_key(i), Se2::new(t.x, t.y, yaw));
        }
    }
    let anchored = h
        .sensors
        .iter()
        .any(|s| s.kind == SensorKind::AbsolutePosition);
    if !anchored {
        problem.set_constant(pose_key(0), true)?;
    }
    let layout = add_calibration(data, &mut problem, opts)?;
    let mut covs = Vec::new();
    let mut loop_ids: Vec<(usize, FactorId, Option<Key>)> = Vec::new();
    for (si, (spec, rows)) in h.sensors.iter().zip(&data.streams).enumerate() {
        let nominal = NoiseModel::from_sigmas(&spec.sigma)?;
        let minimum = NoiseModel::from_sigmas(&spec.min_sigma)?;
        let is_loop = spec.calibration_of.is_some();
        if is_loop && !with_loops {
            continue;
        }
        let treatment = if is_loop {
            opts.loops
        } else {
            LoopTreatment::AsFormulation
        };
        let shared = Key::new('c', si as u64);
        let per_sensor =
            opts.formulation.estimates_covariances() && treatment == LoopTreatment::AsFormulation;
        if per_sensor && !rows.is_empty() {
            // Start at the nominal covariance, c = (σ/σ_min)² = exp(v²), which the first
            // stage's solution was weighted with, rather than at Σ_min.
            let start = DVector::from_iterator(
                spec.sigma.len(),
                spec.sigma.iter().zip(&spec.min_sigma).map(|(s, m)| {
                    (2.0 * (s / m).ln())
                        .max(0.0)
                        .sqrt()
                        .max(sextant_robust::covariance::INITIAL_V)
                }),
            );
            if opts.full_covariance {
                let mut full = sextant_robust::full_covariance_variable(start.len());
                full.rows_mut(0, start.len()).copy_from(&start);
                problem.add_variable(shared, full);
            } else {
                problem.add_variable(shared, start);
            }
            covs.push((si, shared, minimum.clone()));
        }
        for (ri, row) in rows.iter().enumerate() {
            let f = row_factor(data, si, row, &layout)?;
            match treatment {
                LoopTreatment::AsFormulation if per_sensor && opts.full_covariance => {
                    let d = sextant_robust::FullDce::new(f, minimum.clone(), shared)?;
                    let unit = d.unit_noise();
                    problem.add_entry(Box::new(d), unit, None)?
                }
                LoopTreatment::AsFormulation if per_sensor => {
                    let d = Dce::new(f, minimum.clone(), shared)?;
                    let unit = d.unit_noise();
                    problem.add_entry(Box::new(d), unit, None)?
                }
                LoopTreatment::AsFormulation => problem.add_entry(f, nominal.clone(), None)?,
                LoopTreatment::CovariancePerLoop => {
                    let key = Key::new('d', ri as u64);
                    problem.add_variable(key, covariance_variable(spec.sigma.len()));
                    let d = Dce::new(f, minimum.clone(), key)?;
                    let unit = d.unit_noise();
                    let id = problem.add_entry(Box::new(d), unit, None)?;
                    loop_ids.push((ri, id, Some(key)));
                    id
                }
                LoopTreatment::Switchable => {
                    let key = Key::new('s', ri as u64);
                    let function = SwitchFunction::Linear;
                    problem.add_variable(key, function.variable(1.0));
                    let (prior, n) = function.prior(key, 1.0, 1.0)?;
                    problem.add_factor(prior, n)?;
                    let id = problem.add_entry(
                        Box::new(Switchable::new(f, key, function)),
                        nominal.clone(),
                        None,
                    )?;
                    loop_ids.push((ri, id, Some(key)));
                    id
                }
                LoopTreatment::Dcs => {
                    let id =
                        problem.add_entry(f, nominal.clone(), Some(Arc::new(Dcs { phi: 1.0 })))?;
                    loop_ids.push((ri, id, None));
                    id
                }
            };
        }
    }
    Ok(Built {
        problem,
        layout,
        covs,
        loop_ids,
    })
}
fn report(
    data: &Dataset,
    opts: &CalibrateOptions,
    built: &Built,
    summary: Summary,
) -> Result<Calibrated, SlamError> {
    let (problem, layout, covs, loop_ids) =
        (&built.problem, &built.layout, &built.covs, &built.loop_ids);
    let h = &data.header;
    let values = problem.values();
    let (mut marginals, marginals_error) = if opts.formulation.calibrates() {
        match Marginals::new(problem) {
            Ok(m) => (Some(m), None),
            Err(e) => (None, Some(e.to_string())),
        }
    } else {
        (None, None)
    };
    let mut parameters = Vec::new();
    for segs in &layout.blocks {
        for bs in segs {
            for b in bs {
                let spec = &h.sensors[b.sensor];
                let var = values.get_dyn(b.key)?;
                let est = coordinates(b.key, var)?;
                let cov = marginals.as_mut().and_then(|m| m.covariance(b.key).ok());
                for (i, name) in b.names.iter().enumerate() {
                    let std = cov.as_ref().map(|c| c[(i, i)].max(0.0).sqrt());
                    // The extrinsic's tangent is in its own frame, close enough to (x, y, θ)
                    // for a standard deviation.
                    let prior_std =
                        prior_sigma(name, value(spec, name, &opts.override_calibration));
                    parameters.push(ParameterEstimate {
                        name: name.clone(),
                        sensor: spec.name.clone(),
                        t: b.t,
                        estimate: est[i],
                        std,
                        prior_std,
                        observed: std.is_some_and(|s| s < 0.5 * prior_std),
                    });
                }
            }
        }
    }
    let covariances = covs
        .iter()
        .map(|(si, key, minimum)| {
            let v = values.get::<DVector<f64>>(*key)?;
            let c = if opts.full_covariance {
                covariance::full_covariance(v.as_slice(), minimum)
            } else {
                covariance::covariance(v.as_slice(), minimum)
            };
            Ok(CovarianceEstimate {
                sensor: h.sensors[*si].name.clone(),
                sigma: (0..c.nrows()).map(|i| c[(i, i)].sqrt()).collect(),
                min_sigma: h.sensors[*si].min_sigma.clone(),
            })
        })
        .collect::<Result<Vec<_>, SlamError>>()?;
    let poses: Vec<(u64, Se3)> = (0..h.poses)
        .map(|i| {
            let v = values.get_dyn(pose_key(i))?;
            Ok((
                i as u64,
                match sextant_core::downcast::<Se2>(pose_key(i), v) {
                    Ok(p) => se2_to_se3(p),
                    Err(_) => *sextant_core::downcast::<Se3>(pose_key(i), v)?,
                },
            ))
        })
        .collect::<Result<_, SlamError>>()?;
    let (ate_rmse, rpe_rmse) = match &data.ground_truth {
        Some(gt) => {
            let truth: Vec<Se3> = gt
                .iter()
                .map(|t| truth_pose(&t.values))
                .collect::<Result<_, _>>()?;
            let est: Vec<Se3> = gt.iter().map(|t| poses[t.pose].1).collect();
            let align = if h.three_d {
                Alignment::Se3
            } else {
                Alignment::Se2
            };
            let e = evaluate(&est, &truth, align)?;
            (Some(e.ate.rmse), Some(e.rpe_translation.rmse))
        }
        None => (None, None),
    };
    let norms: BTreeMap<FactorId, f64> = problem.squared_norms()?.into_iter().collect();
    let mut rejected_loops = Vec::new();
    for &(ri, id, key) in loop_ids {
        let scale = match (opts.loops, key) {
            (LoopTreatment::Switchable, Some(k)) => values.get::<nalgebra::Vector1<f64>>(k)?.x,
            (LoopTreatment::CovariancePerLoop, Some(k)) => {
                covariance::scale(values.get::<DVector<f64>>(k)?.as_slice())
            }
            _ => Dcs { phi: 1.0 }.scale(norms.get(&id).copied().unwrap_or(0.0)),
        };
        if scale < 0.5 {
            rejected_loops.push(ri);
        }
    }
    Ok(Calibrated {
        formulation: opts.formulation,
        parameters,
        covariances,
        poses,
        summary,
        ate_rmse,
        rpe_rmse,
        marginals_error,
        rejected_loops,
    })
}

/// A ground-truth row's pose: (x, y, θ) or (x, y, z, qx, qy, qz, qw).
pub fn truth_pose(v: &[f64]) -> Result<Se3, SlamError> {
    match v {
        [x, y, t] => Ok(se2_to_se3(&Se2::new(*x, *y, *t))),
        [x, y, z, qx, qy, qz, qw] => {
            Se3::try_from_translation_quaternion([*x, *y, *z], [*qx, *qy, *qz, *qw]).ok_or_else(
                || SlamError::Graph {
                    message: format!("ground truth: {v:?} is not a pose (zero quaternion)"),
                },
            )
        }
        _ => Err(SlamError::Graph {
            message: format!("ground truth: {} values are no pose", v.len()),
        }),
    }
}

/// The coordinates of a calibration variable: (x, y, θ) of an extrinsic, the vector itself
/// otherwise.
fn coordinates(key: Key, var: &dyn sextant_core::Variable) -> Result<Vec<f64>, SlamError> {
    use sextant_core::downcast;
    if let Ok(e) = downcast::<Se2>(key, var) {
        return Ok(e.to_xyt().to_vec());
    }
    if let Ok(v) = downcast::<SVector<f64, 1>>(key, var) {
        return Ok(v.as_slice().to_vec());
    }
    if let Ok(v) = downcast::<SVector<f64, 2>>(key, var) {
        return Ok(v.as_slice().to_vec());
    }
    Ok(downcast::<SVector<f64, 3>>(key, var)?.as_slice().to_vec())
}
