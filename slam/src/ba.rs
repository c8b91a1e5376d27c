//! Bundle adjustment: a [`BalProblem`] as a least-squares problem over Snavely cameras and
//! points, solved with the Schur complement solvers, its reprojection statistics, and
//! synthetic problems with a known truth for tests and benchmarks.
//!
//! ```no_run
//! use std::path::Path;
//! use sextant_slam::ba::{BaOptions, solve_bal};
//! use sextant_slam::io::bal::read_bal;
//!
//! let bal = read_bal(Path::new("problem-49-7776-pre.txt"))?;
//! let (solved, report) = solve_bal(&bal, &BaOptions::default())?;
//! eprintln!("{} -> {} (RMS {} px)", report.initial_cost, report.final_cost, report.final_rms);
//! # Ok::<(), sextant_slam::SlamError>(())
//! ```

use sextant_core::Optimizer as _;
use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};
use rand::RngExt;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use sextant_core::linear::{DenseSchur, IterativeSchur, LinearSolver, SparseCholesky, SparseSchur};
use sextant_core::symbols::{P, X};
use sextant_core::{
    Dogleg, GaussNewton, Key, LevenbergMarquardt, NoiseModel, Options, Problem, Residual,
    RobustKernel, Summary,
};
use sextant_factors::{Snavely, SnavelyCamera, SnavelyFactor};
use sextant_manifolds::{LieGroup, So3};
use sextant_robust::{Cauchy, Huber};

use crate::SlamError;
use crate::io::bal::{BalObservation, BalProblem};
use crate::robust::RobustMethod;

/// The key of camera `i`: `x<i>`.
pub fn camera_key(i: usize) -> Key {
    X(i as u64)
}

/// The key of point `j`: `p<j>`.
pub fn point_key(j: usize) -> Key {
    P(j as u64)
}

/// The linear solver of a bundle adjustment run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BaLinearSolver {
    /// [`DenseSchur`]: points eliminated, the reduced camera system dense.
    DenseSchur,
    /// [`SparseSchur`]: points eliminated, the reduced camera system sparse.
    SparseSchur,
    /// [`IterativeSchur`]: conjugate gradients on the implicit reduced system.
    IterativeSchur,
    /// [`SparseCholesky`] on the whole system, no elimination.
    Cholesky,
}

impl BaLinearSolver {
    /// The cameras up to which [`for_cameras`](Self::for_cameras) picks the dense reduced
    /// system.
    pub const DENSE_SCHUR_MAX_CAMERAS: usize = 200;

    /// The default by problem size, as Ceres' documentation advises ("Solving Non-linear Least
    /// Squares", linear solver choice): DENSE_SCHUR for up to a couple of hundred cameras,
    /// SPARSE_SCHUR beyond. Ceres keeps ITERATIVE_SCHUR for problems too large to factorise;
    /// it is chosen only when asked, as its inexact steps usually take more iterations.
    pub fn for_cameras(cameras: usize) -> Self {
        if cameras <= Self::DENSE_SCHUR_MAX_CAMERAS {
            Self::DenseSchur
        } else {
            Self::SparseSchur
        }
    }

    /// The solver, eliminating the points by the automatic rule (3-dim blocks next to 9-dim
    /// cameras).
    pub fn build(self) -> Box<dyn LinearSolver> {
        match self {
            Self::DenseSchur => Box::new(DenseSchur::default()),
            Self::SparseSchur => Box::new(SparseSchur::default()),
            Self::IterativeSchur => Box::new(IterativeSchur::default()),
            Self::Cholesky => Box::new(SparseCholesky::default()),
        }
    }

    /// The name `sextant ba --linear-solver` takes.
    pub fn name(self) -> &'static str {
        match self {
            Self::DenseSchur => "dense-schur",
            Self::SparseSchur => "sparse-schur",
            Self::IterativeSchur => "iterative-schur",
            Self::Cholesky => "cholesky",
        }
    }
}

/// The optimiser of a bundle adjustment run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BaOptimizer {
    /// Levenberg-Marquardt.
    #[default]
    Lm,
    /// Gauss-Newton (needs a gauge-free problem: BAL problems are not).
    Gn,
    /// Powell's dogleg.
    Dogleg,
}

/// The loss on each observation's squared reprojection error.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum BaLoss {
    /// Least squares.
    #[default]
    None,
    /// Huber of width k pixels.
    Huber(f64),
    /// Cauchy of width k pixels.
    Cauchy(f64),
}

impl BaLoss {
    /// Parses `none`, `huber:K` or `cauchy:K` (the syntax of `sextant optimize --robust`).
    ///
    /// # Errors
    /// A message naming what is wrong.
    pub fn parse(text: &str) -> Result<Self, String> {
        match text.parse::<RobustMethod>().map_err(|e| e.to_string())? {
            RobustMethod::None => Ok(Self::None),
            RobustMethod::Huber(k) => Ok(Self::Huber(k)),
            RobustMethod::Cauchy(k) => Ok(Self::Cauchy(k)),
            _ => Err(format!(
                "robust method `{text}`: bundle adjustment takes none, huber:K or cauchy:K"
            )),
        }
    }

    fn kernel(self) -> Option<Arc<dyn RobustKernel>> {
        match self {
            Self::None => None,
            Self::Huber(k) => Some(Arc::new(Huber { k })),
            Self::Cauchy(k) => Some(Arc::new(Cauchy { k })),
        }
    }
}

/// Levenberg-Marquardt's λ₀ for bundle adjustment: Ceres' initial trust region radius of 1e4
/// as a damping 1/radius. A damping of 1e-6, tuned for pose graphs, spent four rejected steps
/// early on problem-49-7776. The damping never collapses to Gauss-Newton's λ = 0 here
/// (`collapse_lambda = 0`), as in Ceres: a bundle adjustment problem has the gauge freedom of
/// a similarity, so its undamped system is singular.
const LM_INITIAL_LAMBDA: f64 = 1e-4;

/// How to solve a bundle adjustment problem.
#[derive(Clone, Debug, PartialEq)]
pub struct BaOptions {
    /// The optimiser. Default Levenberg-Marquardt.
    pub optimizer: BaOptimizer,
    /// The linear solver; `None` (the default) picks [`BaLinearSolver::for_cameras`].
    pub linear_solver: Option<BaLinearSolver>,
    /// The loss. Default none.
    pub loss: BaLoss,
    /// Iterations at most. Default 50 (Ceres' `max_num_iterations`).
    pub max_iterations: usize,
    /// Threads for the linearisation (0: all). Default 0.
    pub threads: usize,
}

impl Default for BaOptions {
    fn default() -> Self {
        Self {
            optimizer: BaOptimizer::Lm,
            linear_solver: None,
            loss: BaLoss::None,
            max_iterations: 50,
            threads: 0,
        }
    }
}

/// What a bundle adjustment run did.
#[derive(Clone, Debug, PartialEq)]
pub struct BaReport {
    /// Cameras.
    pub cameras: usize,
    /// Points.
    pub points: usize,
    /// Observations.
    pub observations: usize,
    /// ½ Σ ρ(‖r‖²) at the start (½ Σ ‖r‖² without a loss), Ceres' cost.
    pub initial_cost: f64,
    /// The same at the end.
    pub final_cost: f64,
    /// √(Σ ‖r‖² / observations) at the start: the RMS reprojection error in pixels.
    pub initial_rms: f64,
    /// The same at the end.
    pub final_rms: f64,
    /// The linear solver used.
    pub linear_solver: BaLinearSolver,
    /// Seconds in the optimiser alone.
    pub solve_seconds: f64,
    /// The optimiser's summary (iterations, termination, timings).
    pub summary: Summary,
}

/// The least-squares problem of `bal`: a `SnavelyCamera` per camera (`camera_key`), a
/// point per point (`point_key`), one [`SnavelyFactor`] per observation with unit noise
/// (pixels) and `loss`. Nothing is held constant: as in Ceres' `bundle_adjuster`, the gauge
/// (a similarity of the whole scene) is left to the damping of Levenberg-Marquardt.
///
/// The points are added before the cameras, as Ceres orders its eliminated blocks first:
/// H's lower triangle then keeps a point's block of C and its couplings W to the cameras that
/// see it in the point's own three columns, so the linearisation writes and the Schur
/// solvers read each point's entries together instead of scattering them over the camera
/// columns (problem-49-7776, sparse Schur: 3.2 → 2.0 s, 32 iterations either way).
///
/// # Errors
/// [`SlamError::Core`] if a factor cannot be added (it cannot for a parsed file).
pub fn build_problem(bal: &BalProblem, loss: BaLoss) -> Result<Problem, SlamError> {
    let mut problem = Problem::new();
    for (j, p) in bal.points.iter().enumerate() {
        problem.add_variable(point_key(j), *p);
    }
    for (i, c) in bal.cameras.iter().enumerate() {
        problem.add_variable(camera_key(i), *c);
    }
    let kernel = loss.kernel();
    for o in &bal.observations {
        let factor = SnavelyFactor::new(camera_key(o.camera), point_key(o.point), o.pixel);
        problem.add_entry(Box::new(factor), NoiseModel::unit(2), kernel.clone())?;
    }
    Ok(problem)
}

/// ½ Σ ‖r‖² and the RMS reprojection error √(Σ ‖r‖² / observations) of `bal`, in pixels.
pub fn reprojection_error(bal: &BalProblem) -> (f64, f64) {
    let mut sum = 0.0;
    for o in &bal.observations {
        let (Some(c), Some(p)) = (bal.cameras.get(o.camera), bal.points.get(o.point)) else {
            continue;
        };
        sum += Snavely::new(o.pixel)
            .residual::<f64>((*c, *p))
            .norm_squared();
    }
    let rms = (sum / bal.observations.len().max(1) as f64).sqrt();
    (0.5 * sum, rms)
}

/// `bal` with the cameras and points of `problem`'s values.
///
/// # Errors
/// [`SlamError::Core`] if a camera or point is missing from the problem or of another type.
pub fn solution(problem: &Problem, bal: &BalProblem) -> Result<BalProblem, SlamError> {
    let values = problem.values();
    let cameras = (0..bal.cameras.len())
        .map(|i| values.get::<SnavelyCamera>(camera_key(i)).copied())
        .collect::<Result<_, _>>()?;
    let points = (0..bal.points.len())
        .map(|j| values.get::<Vector3<f64>>(point_key(j)).copied())
        .collect::<Result<_, _>>()?;
    Ok(BalProblem {
        cameras,
        points,
        observations: bal.observations.clone(),
    })
}

/// Solves `bal` as `options` say; returns the solved problem and the report.
///
/// # Errors
/// [`SlamError::Core`] when the optimiser fails (a non-finite residual, for instance, from a
/// point on a camera's image plane).
pub fn solve_bal(
    bal: &BalProblem,
    options: &BaOptions,
) -> Result<(BalProblem, BaReport), SlamError> {
    let mut problem = build_problem(bal, options.loss)?;
    let linear_solver = options
        .linear_solver
        .unwrap_or_else(|| BaLinearSolver::for_cameras(bal.cameras.len()));
    let opts = Options {
        max_iterations: options.max_iterations,
        num_threads: options.threads,
        ..Options::default()
    };
    let solver = linear_solver.build();
    let start = Instant::now();
    let summary = match options.optimizer {
        BaOptimizer::Lm => {
            let mut lm = LevenbergMarquardt::new(opts).with_linear_solver(solver);
            lm.initial_lambda = LM_INITIAL_LAMBDA;
            lm.collapse_lambda = 0.0;
            lm.optimize(&mut problem)?
        }
        BaOptimizer::Gn => GaussNewton::new(opts)
            .with_linear_solver(solver)
            .optimize(&mut problem)?,
        BaOptimizer::Dogleg => Dogleg::new(opts)
            .with_linear_solver(solver)
            .optimize(&mut problem)?,
    };
    let solve_seconds = start.elapsed().as_secs_f64();
    let solved = solution(&problem, bal)?;
    let (_, initial_rms) = reprojection_error(bal);
    let (_, final_rms) = reprojection_error(&solved);
    let report = BaReport {
        cameras: bal.cameras.len(),
        points: bal.points.len(),
        observations: bal.observations.len(),
        initial_cost: summary.initial_cost,
        final_cost: summary.final_cost,
        initial_rms,
        final_rms,
        linear_solver,
        solve_seconds,
        summary,
    };
    Ok((solved, report))
}

/// The size and noise of a synthetic bundle adjustment problem ([`synthetic_bal`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SyntheticBa {
    /// Cameras, evenly spaced on a circle around the scene, looking at its centre.
    pub cameras: usize,
    /// Points, uniform in the cube [−1, 1]³.
    pub points: usize,
    /// Cameras that see each point, from a random start on the circle: consecutive ones, or
    /// drawn from an arc (`view_arc`).
    pub views_per_point: usize,
    /// The arc of the circle (radians) over which each point's cameras spread: they are
    /// `views_per_point` distinct cameras at random among the consecutive ones that span it.
    /// 0, the default, or an arc of no more cameras than `views_per_point`, takes consecutive
    /// cameras. With consecutive views a point's baseline shrinks as 1/cameras and the camera
    /// graph is a chain, so the problem grows worse conditioned with its size; a fixed arc
    /// keeps both the same at any size (for scale benchmarks).
    pub view_arc: f64,
    /// The circle's radius.
    pub radius: f64,
    /// The cameras' focal length f in pixels (k1 = −0.02, k2 = 0.001 for all).
    pub focal: f64,
    /// σ of the observations' pixel noise.
    pub pixel_sigma: f64,
    /// σ of the start's perturbation of each angle-axis coordinate (rad).
    pub rotation_sigma: f64,
    /// σ of the start's perturbation of each translation coordinate.
    pub translation_sigma: f64,
    /// σ of the start's perturbation of each point coordinate.
    pub point_sigma: f64,
    /// The seed.
    pub seed: u64,
}

impl Default for SyntheticBa {
    fn default() -> Self {
        Self {
            cameras: 10,
            points: 300,
            views_per_point: 4,
            view_arc: 0.0,
            radius: 6.0,
            focal: 500.0,
            pixel_sigma: 0.5,
            rotation_sigma: 0.01,
            translation_sigma: 0.05,
            point_sigma: 0.05,
            seed: 1,
        }
    }
}

impl SyntheticBa {
    /// Checks that the problem can be made and solved: at least two cameras and one point,
    /// each point seen by at least two cameras (one view leaves its depth free) and by no more
    /// than there are, a view arc from 0 to 2π, a radius that keeps the cube [−1, 1]³ (half-diagonal √3) in front of
    /// every camera, and a positive finite focal length. [`synthetic_bal`] itself clamps what
    /// it is given instead.
    ///
    /// # Errors
    /// [`SlamError::InvalidOption`] naming the field as `sextant generate bal` names it.
    pub fn validate(&self) -> Result<(), SlamError> {
        let invalid = |option: &'static str, value: String, reason: &str| {
            Err(SlamError::InvalidOption {
                option,
                value,
                reason: reason.into(),
            })
        };
        if self.cameras < 2 {
            return invalid(
                "--cameras",
                self.cameras.to_string(),
                "bundle adjustment needs at least two cameras",
            );
        }
        if self.points == 0 {
            return invalid("--points", "0".into(), "a problem needs at least one point");
        }
        if self.views_per_point < 2 || self.views_per_point > self.cameras {
            let reason = format!(
                "each point needs at least two views (one leaves its depth free) and at most \
                 one per camera ({})",
                self.cameras
            );
            return invalid(
                "--views-per-point",
                self.views_per_point.to_string(),
                &reason,
            );
        }
        if !(0.0..=std::f64::consts::TAU).contains(&self.view_arc) {
            let reason = "the arc of a point's views is from 0 to 360 degrees";
            return invalid("--view-arc", self.view_arc.to_degrees().to_string(), reason);
        }
        if !(self.radius > 3f64.sqrt() && self.radius.is_finite()) {
            let reason = "the cameras' circle must be finite and hold the cube [-1, 1]^3 \
                          (radius > sqrt 3)";
            return invalid("radius", self.radius.to_string(), reason);
        }
        if !(self.focal > 0.0 && self.focal.is_finite()) {
            let reason = "the focal length must be positive and finite";
            return invalid("focal", self.focal.to_string(), reason);
        }
        Ok(())
    }
}

/// A synthetic bundle adjustment problem: returns the perturbed start (with the noisy
/// observations) and the truth (with the same observations). Camera i sits at angle
/// 2πi/n on a circle of `radius` in the xy plane, at height 0.3 sin(3·2πi/n) so the cameras
/// are not coplanar, with its −z axis (the BAL viewing direction) towards the origin.
pub fn synthetic_bal(options: &SyntheticBa) -> (BalProblem, BalProblem) {
    let mut rng = StdRng::seed_from_u64(options.seed);
    let n = options.cameras.max(1);
    let mut truth = BalProblem {
        cameras: (0..n).map(|i| circle_camera(options, i, n)).collect(),
        points: Vec::with_capacity(options.points),
        observations: Vec::with_capacity(options.points * options.views_per_point),
    };
    let pixel = normal(options.pixel_sigma);
    let views = options.views_per_point.clamp(1, n);
    // the cameras the arc spans; the rounding is why an arc of a few cameras is consecutive
    let window = if options.view_arc.is_finite() && options.view_arc > 0.0 {
        let arc = options.view_arc.min(std::f64::consts::TAU);
        ((n as f64 * arc / std::f64::consts::TAU).round() as usize).clamp(views, n)
    } else {
        views
    };
    let mut offsets = Vec::with_capacity(views);
    for j in 0..options.points {
        let point = Vector3::from_fn(|_, _| 2.0 * rng.random::<f64>() - 1.0);
        truth.points.push(point);
        let first = rng.random_range(0..n);
        offsets.clear();
        if window > views {
            offsets.extend(rand::seq::index::sample(&mut rng, window, views));
            offsets.sort_unstable();
        } else {
            offsets.extend(0..views);
        }
        for &v in &offsets {
            let camera = (first + v) % n;
            let projected =
                Snavely::new(Vector2::zeros()).residual::<f64>((truth.cameras[camera], point));
            truth.observations.push(BalObservation {
                camera,
                point: j,
                pixel: projected + Vector2::new(pixel.sample(&mut rng), pixel.sample(&mut rng)),
            });
        }
    }
    let mut start = truth.clone();
    let (rot, trans, pt) = (
        normal(options.rotation_sigma),
        normal(options.translation_sigma),
        normal(options.point_sigma),
    );
    for c in &mut start.cameras {
        for k in 0..3 {
            c[k] += rot.sample(&mut rng);
            c[3 + k] += trans.sample(&mut rng);
        }
    }
    for p in &mut start.points {
        for k in 0..3 {
            p[k] += pt.sample(&mut rng);
        }
    }
    (start, truth)
}

/// Camera `i` of `n` of [`synthetic_bal`]: at angle 2πi/n on the circle, looking at the origin.
fn circle_camera(options: &SyntheticBa, i: usize, n: usize) -> SnavelyCamera {
    let angle = std::f64::consts::TAU * i as f64 / n as f64;
    let centre = Vector3::new(
        options.radius * angle.cos(),
        options.radius * angle.sin(),
        0.3 * (3.0 * angle).sin(),
    );
    let z = centre.normalize();
    let x = Vector3::z().cross(&z).normalize();
    let y = z.cross(&x);
    let world_to_camera = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    let q =
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(world_to_camera));
    let omega = So3::from_unit_quaternion(q).log();
    let t = -(world_to_camera * centre);
    SnavelyCamera::from([
        omega.x,
        omega.y,
        omega.z,
        t.x,
        t.y,
        t.z,
        options.focal,
        -0.02,
        0.001,
    ])
}

/// N(0, σ²); a σ that is negative counts by its size, one that is not finite as 0.
fn normal(sigma: f64) -> Normal<f64> {
    let sigma = if sigma.is_finite() { sigma.abs() } else { 0.0 };
    Normal::new(0.0, sigma).unwrap_or_else(|_| unreachable!("σ is finite and ≥ 0"))
}
