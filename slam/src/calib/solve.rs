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
//! Covariances are estimated with [`sextant_robust::Dce`], a diagonal covariance in
//! whitened coordinates shared by all the rows of a sensor.

use sextant_core::Optimizer as _;
use std::collections::BTreeMap;

use nalgebra::{DVector, Vector3};
use sextant_core::{
    Factor, Key, LevenbergMarquardt, Marginals, NoiseModel, Options, Problem, Summary,
};
use sextant_manifolds::{LieGroup, Se2, Se3, So3};
use sextant_robust::{
    Attached, CovarianceForm, Robustify, SwitchFunction, attach as robust_attach, covariance,
};

use super::CalibrationError;
use super::dataset::{Dataset, Row, SensorSpec};
use super::model::{Role, RowContext, Space, pose_key};
use super::models;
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
    /// The start time of its segment \[s\] (0 for a constant parameter).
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
    /// Translational ATE RMSE \[m\] against the ground truth, when there is one.
    pub ate_rmse: Option<f64>,
    /// Translational RPE RMSE \[m\] between consecutive poses, when there is a ground truth.
    pub rpe_rmse: Option<f64>,
    /// Why marginals could not be computed, if they could not.
    pub marginals_error: Option<String>,
    /// Loop-closure rows judged false (scale < 0.5) under a robust loop treatment.
    pub rejected_loops: Vec<usize>,
}

/// The weak prior's σ of parameter `name` at initial value `initial`, as the registered
/// sensor model that has the parameter says (1 for a name no model has).
pub fn prior_sigma(name: &str, initial: f64) -> f64 {
    models::owner_of(name).map_or(1.0, |m| m.prior_sigma(name, initial))
}

/// One calibration variable: a key and the parameters it holds, in order.
#[derive(Clone, Debug)]
struct Block {
    key: Key,
    sensor: usize,
    names: Vec<String>,
    t: f64,
    space: Space,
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

/// The values of the parameters `names` of `spec`, overrides first.
fn values(spec: &SensorSpec, names: &[&str], o: &BTreeMap<String, f64>) -> Vec<f64> {
    names.iter().map(|n| value(spec, n, o)).collect()
}

/// Adds the calibration variables (with weak priors and random walks when estimated).
fn add_calibration(
    data: &Dataset,
    problem: &mut Problem,
    opts: &CalibrateOptions,
) -> Result<Layout, SlamError> {
    let h = &data.header;
    let duration = h.dt * (h.poses - 1) as f64;
    let mut layout = Layout {
        blocks: Vec::new(),
        segment: Vec::new(),
    };
    for (si, spec) in h.sensors.iter().enumerate() {
        let (blocks, len) = sensor_blocks(problem, spec, si, duration, h.three_d, opts)?;
        layout.blocks.push(blocks);
        layout.segment.push(len);
    }
    for (spec, segs) in h.sensors.iter().zip(&layout.blocks) {
        constrain_blocks(problem, spec, segs, opts)?;
    }
    Ok(layout)
}

/// Adds the calibration variables of sensor `si`: its blocks per segment of a random walk
/// (one segment when it does not drift), and the segment length.
fn sensor_blocks(
    problem: &mut Problem,
    spec: &SensorSpec,
    si: usize,
    duration: f64,
    three_d: bool,
    opts: &CalibrateOptions,
) -> Result<(Vec<Vec<Block>>, Option<f64>), SlamError> {
    let model = spec.kind.model();
    let params = model.parameters(three_d);
    // A borrowed calibration lives in its owner's blocks; a sensor without parameters
    // (known landmarks) has no variable and so no prior either.
    if spec.calibration_of.is_some() || params.is_empty() {
        return Ok((Vec::new(), None));
    }
    let len = spec.random_walk.map(|w| w.segment);
    let segments = len.map_or(1, |l| ((duration / l).ceil() as usize).max(1));
    let shapes = model.blocks(three_d);
    let keys = problem.allocate_keys((segments * shapes.len()) as u64);
    let mut per_segment = Vec::with_capacity(segments);
    for seg in 0..segments {
        let t = len.map_or(0.0, |l| seg as f64 * l);
        let mut start = 0;
        let mut blocks = Vec::with_capacity(shapes.len());
        for (bi, shape) in shapes.iter().enumerate() {
            let names = &params[start..start + shape.len];
            start += shape.len;
            let key = keys.key((seg * shapes.len() + bi) as u64);
            let initial = values(spec, names, &opts.override_calibration);
            problem.add_variable_boxed(key, shape.space.variable(&initial)?);
            blocks.push(Block {
                key,
                sensor: si,
                names: names.iter().map(|s| s.to_string()).collect(),
                t,
                space: shape.space,
            });
        }
        per_segment.push(blocks);
    }
    Ok((per_segment, len))
}

/// Holds a sensor's blocks constant, or gives the first segment a weak prior and ties each
/// later segment to the one before by the random walk.
fn constrain_blocks(
    problem: &mut Problem,
    spec: &SensorSpec,
    segs: &[Vec<Block>],
    opts: &CalibrateOptions,
) -> Result<(), SlamError> {
    for (seg, bs) in segs.iter().enumerate() {
        for b in bs {
            if !opts.formulation.calibrates() {
                problem.set_constant(b.key, true)?;
                continue;
            }
            if seg == 0 {
                add_prior(problem, spec, b, &opts.override_calibration)?;
            } else if let Some(w) = spec.random_walk {
                let prev = segs[seg - 1]
                    .iter()
                    .find(|p| p.names == b.names)
                    .map(|p| p.key)
                    .ok_or(CalibrationError::SegmentsDiffer)?;
                let sigma = w.sigma * w.segment.sqrt();
                b.space
                    .add_walk(problem, (prev, b.key), b.names.len(), sigma)?;
            }
        }
    }
    Ok(())
}

fn add_prior(
    problem: &mut Problem,
    spec: &SensorSpec,
    b: &Block,
    o: &BTreeMap<String, f64>,
) -> Result<(), SlamError> {
    let model = spec.kind.model();
    let sigmas: Vec<f64> = b
        .names
        .iter()
        .map(|n| model.prior_sigma(n, value(spec, n, o)))
        .collect();
    let noise = NoiseModel::from_sigmas(&sigmas)?;
    b.space.add_prior(problem, b.key, b.names.len(), noise)
}

/// The factor of row `row` of sensor `si`.
fn row_factor(data: &Dataset, si: usize, row: &Row, layout: &Layout) -> Box<dyn Factor> {
    let h = &data.header;
    let t = row.poses[0] as f64 * h.dt;
    let calibration = layout.keys(owner(data, si), t);
    let ctx = RowContext {
        three_d: h.three_d,
        dt: h.dt,
        calibration: &calibration,
    };
    h.sensors[si].kind.model().factor(row, &ctx)
}

/// Checks that every sensor suits the data set's dimension and that rows reference poses
/// their models can use.
fn check_rows(data: &Dataset) -> Result<(), CalibrationError> {
    let h = &data.header;
    for (spec, rows) in h.sensors.iter().zip(&data.streams) {
        let model = spec.kind.model();
        if let Some(reason) = model.unsupported(h.three_d) {
            return Err(CalibrationError::Unsupported {
                sensor: spec.name.clone(),
                reason,
            });
        }
        if let Some(r) = rows.iter().find(|r| !model.accepts(&r.poses, h.poses)) {
            return Err(CalibrationError::BadRow {
                sensor: spec.name.clone(),
                line: r.line,
                poses: r.poses.clone(),
                kind: model.label(),
            });
        }
    }
    Ok(())
}

/// The first sensor with its own calibration whose model plays `role`, trying the registry's
/// kinds in order (then any unregistered kind, in the header's order).
fn find_role(data: &Dataset, role: Role) -> Option<usize> {
    let sensors = &data.header.sensors;
    let own = |s: &SensorSpec| s.calibration_of.is_none();
    models::BUILT_IN
        .iter()
        .filter(|k| k.model().role() == Some(role))
        .find_map(|k| sensors.iter().position(|s| s.kind == *k && own(s)))
        .or_else(|| {
            sensors
                .iter()
                .position(|s| s.kind.model().role() == Some(role) && own(s))
        })
}

/// Each row's dead-reckoning contribution from sensor `si` under the initial calibration,
/// by the row's first pose index.
fn reckon(
    data: &Dataset,
    si: usize,
    o: &BTreeMap<String, f64>,
) -> impl Iterator<Item = (usize, Option<Vector3<f64>>)> {
    let h = &data.header;
    let spec = &h.sensors[si];
    let model = spec.kind.model();
    let calibration = values(spec, model.parameters(h.three_d), o);
    data.streams[si].iter().map(move |r| {
        (
            r.poses[0],
            model.dead_reckoning(&r.values, &calibration, h.dt),
        )
    })
}

/// Dead reckoning with the initial calibration: the planar motion sensor in 2D (the first
/// pose at the origin; wheel encoders before an odometer), the turn-rate sensor for
/// rotations and the position fixes, interpolated, for positions in 3D.
fn initial_poses(data: &Dataset, opts: &CalibrateOptions) -> Result<Vec<Se3>, SlamError> {
    let h = &data.header;
    let o = &opts.override_calibration;
    if !h.three_d {
        let m = find_role(data, Role::PlanarMotion).ok_or(CalibrationError::NoPlanarMotion)?;
        let mut steps = vec![None; h.poses - 1];
        for (i, step) in reckon(data, m, o) {
            steps[i] = step;
        }
        let mut x = vec![Se2::identity()];
        for s in steps {
            let last = x[x.len() - 1];
            x.push(last.compose(&Se2::exp(&s.unwrap_or_else(Vector3::zeros))));
        }
        return Ok(x.iter().map(se2_to_se3).collect());
    }
    let g = find_role(data, Role::TurnRate).ok_or(CalibrationError::NoTurnRate)?;
    let mut rot = vec![So3::identity(); h.poses];
    let mut rates = vec![Vector3::zeros(); h.poses - 1];
    for (i, rate) in reckon(data, g, o) {
        rates[i] = rate.unwrap_or_else(Vector3::zeros);
    }
    for i in 1..h.poses {
        rot[i] = rot[i - 1].compose(&So3::exp(&(rates[i - 1] * h.dt)));
    }
    let mut fixes: Vec<(usize, Vector3<f64>)> = Vec::new();
    if let Some(a) = find_role(data, Role::Position) {
        fixes = reckon(data, a, o)
            .filter_map(|(i, p)| Some((i, p?)))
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

/// A built problem and what is needed to report on it.
struct Built {
    problem: Problem,
    layout: Layout,
    covs: Vec<(usize, Key, NoiseModel)>,
    /// The robust loop closures: row index and handle.
    loop_ids: Vec<(usize, Attached)>,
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
        // Both builds allocate the calibration keys first and in the same order, so the
        // first stage's keys name the same variables in the second.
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

/// Adds the poses at their dead-reckoned initial values, holding the first one unless a
/// sensor fixes the world frame.
fn add_poses(
    problem: &mut Problem,
    data: &Dataset,
    opts: &CalibrateOptions,
) -> Result<(), SlamError> {
    let h = &data.header;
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
    if !h.sensors.iter().any(|s| s.kind.model().anchors()) {
        problem.set_constant(pose_key(0), true)?;
    }
    Ok(())
}

fn build(data: &Dataset, opts: &CalibrateOptions, with_loops: bool) -> Result<Built, SlamError> {
    let mut problem = Problem::new();
    add_poses(&mut problem, data, opts)?;
    let layout = add_calibration(data, &mut problem, opts)?;
    let mut built = Built {
        problem,
        layout,
        covs: Vec::new(),
        loop_ids: Vec::new(),
    };
    for si in 0..data.header.sensors.len() {
        if data.header.sensors[si].calibration_of.is_none() || with_loops {
            add_sensor(data, opts, si, &mut built)?;
        }
    }
    Ok(built)
}

/// Adds the rows of sensor `si`, with its covariance variable when the formulation estimates
/// one per sensor.
fn add_sensor(
    data: &Dataset,
    opts: &CalibrateOptions,
    si: usize,
    built: &mut Built,
) -> Result<(), SlamError> {
    let (spec, rows) = (&data.header.sensors[si], &data.streams[si]);
    let nominal = NoiseModel::from_sigmas(&spec.sigma)?;
    let minimum = NoiseModel::from_sigmas(&spec.min_sigma)?;
    let treatment = if spec.calibration_of.is_some() {
        opts.loops
    } else {
        LoopTreatment::AsFormulation
    };
    let per_sensor =
        opts.formulation.estimates_covariances() && treatment == LoopTreatment::AsFormulation;
    let shared = if per_sensor && !rows.is_empty() {
        let key = add_covariance(&mut built.problem, spec, opts.full_covariance);
        built.covs.push((si, key, minimum.clone()));
        Some(key)
    } else {
        None
    };
    let attachment = Attachment {
        treatment,
        shared,
        full_covariance: opts.full_covariance,
        nominal: &nominal,
        minimum: &minimum,
    };
    for (ri, row) in rows.iter().enumerate() {
        let f = row_factor(data, si, row, &built.layout);
        if let Some(handle) = attach(&mut built.problem, f, &attachment)? {
            built.loop_ids.push((ri, handle));
        }
    }
    Ok(())
}

/// Adds a sensor's covariance variable, started at the nominal covariance,
/// c = (σ/σ_min)² = exp(v²), which the first stage's solution was weighted with, rather than
/// at Σ_min.
fn add_covariance(problem: &mut Problem, spec: &SensorSpec, full: bool) -> Key {
    let key = problem.allocate_keys(1).key(0);
    let start = DVector::from_iterator(
        spec.sigma.len(),
        spec.sigma.iter().zip(&spec.min_sigma).map(|(s, m)| {
            (2.0 * (s / m).ln())
                .max(0.0)
                .sqrt()
                .max(sextant_robust::covariance::INITIAL_V)
        }),
    );
    if full {
        let mut variable = sextant_robust::full_covariance_variable(start.len());
        variable.rows_mut(0, start.len()).copy_from(&start);
        problem.add_variable(key, variable);
    } else {
        problem.add_variable(key, start);
    }
    key
}

/// How the rows of one sensor enter the problem.
struct Attachment<'a> {
    treatment: LoopTreatment,
    /// The sensor's covariance variable, when it has one.
    shared: Option<Key>,
    full_covariance: bool,
    nominal: &'a NoiseModel,
    minimum: &'a NoiseModel,
}

/// Adds the factor `f` as `how` says: weighted by the nominal σ, under the sensor's
/// covariance variable, or under a robust loop treatment; for the latter, its handle to read
/// the verdict back.
fn attach(
    problem: &mut Problem,
    f: Box<dyn Factor>,
    how: &Attachment<'_>,
) -> Result<Option<Attached>, SlamError> {
    let (method, noise) = match (how.treatment, how.shared) {
        (LoopTreatment::AsFormulation, Some(shared)) => {
            let form = if how.full_covariance {
                CovarianceForm::Full
            } else {
                CovarianceForm::Diagonal
            };
            let dce = Robustify::Dce {
                form,
                covariance: Some(shared),
            };
            robust_attach(problem, &dce, f, how.minimum.clone())?;
            return Ok(None);
        }
        (LoopTreatment::AsFormulation, None) => {
            problem.add_entry(f, how.nominal.clone(), None)?;
            return Ok(None);
        }
        (LoopTreatment::CovariancePerLoop, _) => (Robustify::dce(), how.minimum),
        // the linear switch, initial value 1 and prior σ 1 (Sünderhauf & Protzel 2012)
        (LoopTreatment::Switchable, _) => {
            (Robustify::switchable(SwitchFunction::Linear), how.nominal)
        }
        (LoopTreatment::Dcs, _) => (Robustify::dcs(1.0), how.nominal),
    };
    Ok(Some(robust_attach(problem, &method, f, noise.clone())?))
}

fn report(
    data: &Dataset,
    opts: &CalibrateOptions,
    built: &Built,
    summary: Summary,
) -> Result<Calibrated, SlamError> {
    let problem = &built.problem;
    let (mut marginals, marginals_error) = if opts.formulation.calibrates() {
        match Marginals::new(problem) {
            Ok(m) => (Some(m), None),
            Err(e) => (None, Some(e.to_string())),
        }
    } else {
        (None, None)
    };
    let parameters = parameter_estimates(data, opts, built, marginals.as_mut())?;
    let covariances = covariance_estimates(data, opts, built)?;
    let poses = solved_poses(data, problem)?;
    let (ate_rmse, rpe_rmse) = accuracy(data, &poses)?;
    let rejected_loops = rejected_loops(built)?;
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

/// Every calibration parameter's estimate, with its marginal σ when there are marginals.
fn parameter_estimates(
    data: &Dataset,
    opts: &CalibrateOptions,
    built: &Built,
    mut marginals: Option<&mut Marginals>,
) -> Result<Vec<ParameterEstimate>, SlamError> {
    let values = built.problem.values();
    let mut parameters = Vec::new();
    for b in built.layout.blocks.iter().flatten().flatten() {
        let spec = &data.header.sensors[b.sensor];
        let model = spec.kind.model();
        let est = b.space.coordinates(b.key, values.get_dyn(b.key)?)?;
        let cov = marginals.as_mut().and_then(|m| m.covariance(b.key).ok());
        for (i, name) in b.names.iter().enumerate() {
            let std = cov.as_ref().map(|c| c[(i, i)].max(0.0).sqrt());
            // The extrinsic's tangent is in its own frame, close enough to (x, y, θ) for a
            // standard deviation.
            let prior_std = model.prior_sigma(name, value(spec, name, &opts.override_calibration));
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
    Ok(parameters)
}

/// The estimated covariance of every sensor that has a covariance variable.
fn covariance_estimates(
    data: &Dataset,
    opts: &CalibrateOptions,
    built: &Built,
) -> Result<Vec<CovarianceEstimate>, SlamError> {
    let values = built.problem.values();
    built
        .covs
        .iter()
        .map(|(si, key, minimum)| {
            let v = values.get::<DVector<f64>>(*key)?;
            let c = if opts.full_covariance {
                covariance::full_covariance(v.as_slice(), minimum)
            } else {
                covariance::covariance(v.as_slice(), minimum)
            };
            Ok(CovarianceEstimate {
                sensor: data.header.sensors[*si].name.clone(),
                sigma: (0..c.nrows()).map(|i| c[(i, i)].sqrt()).collect(),
                min_sigma: data.header.sensors[*si].min_sigma.clone(),
            })
        })
        .collect()
}

/// The solved poses, by index, in space.
fn solved_poses(data: &Dataset, problem: &Problem) -> Result<Vec<(u64, Se3)>, SlamError> {
    let values = problem.values();
    (0..data.header.poses)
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
        .collect()
}

/// The translational ATE and RPE RMSE [m] against the ground truth, when there is one.
fn accuracy(data: &Dataset, poses: &[(u64, Se3)]) -> Result<(Option<f64>, Option<f64>), SlamError> {
    let Some(gt) = &data.ground_truth else {
        return Ok((None, None));
    };
    let truth: Vec<Se3> = gt
        .iter()
        .map(|t| truth_pose(&t.values))
        .collect::<Result<_, _>>()?;
    let est: Vec<Se3> = gt.iter().map(|t| poses[t.pose].1).collect();
    let align = if data.header.three_d {
        Alignment::Se3
    } else {
        Alignment::Se2
    };
    let e = evaluate(&est, &truth, align)?;
    Ok((Some(e.ate.rmse), Some(e.rpe_translation.rmse)))
}

/// The loop-closure rows judged false (scale < 0.5) under a robust loop treatment.
fn rejected_loops(built: &Built) -> Result<Vec<usize>, SlamError> {
    let mut rejected = Vec::new();
    for (ri, loop_closure) in &built.loop_ids {
        if loop_closure.rejected(&built.problem)? {
            rejected.push(*ri);
        }
    }
    Ok(rejected)
}

/// A ground-truth row's pose: (x, y, θ) or (x, y, z, qx, qy, qz, qw).
pub fn truth_pose(v: &[f64]) -> Result<Se3, SlamError> {
    match v {
        [x, y, t] => Ok(se2_to_se3(&Se2::new(*x, *y, *t))),
        [x, y, z, qx, qy, qz, qw] => {
            Se3::try_from_translation_quaternion([*x, *y, *z], [*qx, *qy, *qz, *qw])
                .ok_or_else(|| CalibrationError::ZeroQuaternion(v.to_vec()).into())
        }
        _ => Err(CalibrationError::TruthLength(v.len()).into()),
    }
}
