//! The error models of Pfeifer, Lange & Protzel, "Dynamic Covariance Estimation — A parameter
//! free approach to robust Sensor Fusion" (MFI 2017), compared on libRSF's public datasets
//! (the robust sensor fusion library of TU Chemnitz, <https://github.com/TUC-ProAut/libRSF>):
//! Gaussian least squares, dynamic covariance estimation (DCE) and its closed form (cDCE),
//! switchable constraints (SC; Sünderhauf & Protzel, IROS 2012) and dynamic covariance scaling
//! (DCS; Agarwal et al., ICRA 2013), each applied to the measurements that carry the
//! non-Gaussian errors only, the odometry staying Gaussian.
//!
//! ```text
//! cargo run --release -p sextant-examples --bin librsf_robust -- --out examples/results/librsf
//! ```
//!
//! Prints one markdown table on stdout, a progress line per run on stderr, and writes
//! `results.md` (the table with the notes on each dataset) and `runs.csv` to `--out`. Nothing
//! of the data is written: the SLAM set is CC BY-NC-SA 4.0 (P. Neubert, S. Schubert, TU
//! Chemnitz; Neubert, Schubert & Protzel, RA-L 2019) and the ranging set CC BY-SA 4.0
//! (T. Pfeifer, TU Chemnitz), so both are only read from `--data-dir`
//! (`../shared/datasets/librsf/{Ranging_Simulation,SLAM}`).
//!
//! # The problems
//!
//! **Time association** (checked on the files): in the ranging simulation `odom2` is stamped
//! t = 1 … 3499, `range2` (8 per stamp, one per UWB module) and the ground truth `point2`
//! t = 0 … 3499; in the SLAM runs `odom2` comes at about 10 Hz from t = 0, the ground truth at
//! 5 Hz on its own clock, and the `loop` stamps match no odometry stamp exactly (median 0.037 s
//! off). One SE(2) pose is created per odometry stamp, plus one at the start of the data when
//! it precedes the first odometry (t = 0 of the ranging set). The `odom2` at tₖ covers
//! (tₖ₋₁, tₖ], as libRSF's applications use it (`App_Ranging_2D.cpp` takes the odometry at or
//! before the new state's time); an `odom2` at the very start covers nothing and is not used.
//! Ranges, loop candidates and ground-truth points go to the pose nearest in time when it is
//! within half the median odometry period; the others are skipped and counted.
//!
//! **Odometry**: a `Between<Se2, LogChart>` between consecutive poses measuring
//! z = Se2::new(vx·Δt, vy·Δt, ω·Δt), i.e. the translation (vx·Δt, vy·Δt) in the first pose's
//! frame followed by the rotation ω·Δt (forward Euler; libRSF's `OdometryFactor2D` predicts
//! P₂ = P₁ + R₁ v Δt, ψ₂ = ψ₁ + ω Δt), with covariance Δt²·diag(σ²_vx, σ²_vy, σ²_ω) (the
//! readme's variances are of the velocities). `--odometry exp` measures z = Exp(vx·Δt, vy·Δt,
//! ω·Δt) instead; on the ranging set, whose steps turn by up to π/2, that does not fit the data
//! (the notes print the per-step mismatch of both against the ground truth's step lengths).
//! libRSF measures the error in the first pose's frame before the rotation, the Log chart after
//! it; the two differ by the rotation ω·Δt of the translation error, which matters only
//! through σ_vx ≠ σ_vy.
//!
//! **Ranging** (M3500 with heavy-tailed, multimodal or skewed range noise): every `range2` is a
//! `Range<Se2>` factor from the pose at its stamp to its module, a constant `Vector2` variable
//! per module id at the position the records give (all records of an id must agree), with
//! σ² the record's variance. The readme's "pseudorange" has no bias or offset term, and
//! libRSF's `RangeFactor.h` is the plain distance, so none is modelled. The modules fix the
//! frame, so there is no prior. The initial guess is dead reckoning from the ground truth's
//! first position, with the heading that turns the first odometry step onto the ground
//! truth's first step (π here, the `angle` record's value too). The metric is the position
//! RMSE against the ground truth without alignment: the estimate is in the modules' frame,
//! which is the ground truth's (the odometry frame, started at the identity, is not: it is
//! turned by π).
//!
//! **SLAM** (Corridor and Lecture_Hall): the odometry chain, a prior (σ 1 mm, 1 mrad) holding
//! the first pose at the identity, and every `loop` candidate with similarity at or above a
//! threshold a factor saying the two poses' positions coincide, residual p(t₁) − p(t₂),
//! written as a `Residual<6, 2>` over (Se2, Se2) and differentiated by `AutoDiff`, isotropic
//! σ = `--loop-sigma`. Each run is solved once per threshold of `--min-similarity`, by default
//! 0 (every candidate) and 0.43 (libRSF's `config/Default_SLAM_2D.yaml`). The readme gives no
//! loop σ, so the default is 1 m (that libRSF configuration uses 0.5 m). The initial guess is
//! dead reckoning. The metric is the ATE (translational RMSE after an SE(2) Umeyama alignment)
//! against the ground truth's positions matched by time.
//!
//! **Error models**, on the range or loop factors only: `gaussian` (plain least squares),
//! `dce` (one covariance variable per factor, starting at the record's covariance), `cdce`,
//! `sc` (linear switch, initial 1, prior mean 1, σ 1) and `dcs` (Φ = 1). libRSF's configs use
//! other parameters for SC and DCS (`parameter: 1e-2` and `1e3`); these are the values of the
//! original papers. Everything is solved with Levenberg-Marquardt, at most `--max-iterations`
//! (200) iterations, single threaded by default.
//!
//! **Rows that are not one of the five models**: `initial (dead reckoning)` scores the initial
//! guess; `X (from cDCE's solution)` solves model X again started at cDCE's solution
//! (`--restart-from`, off with `--no-restart`), which tells a model's own optimum from a local
//! minimum it reached from dead reckoning; and in the SLAM runs `reference: Gaussian on the …`
//! keeps only the candidates whose ends are at most `--reference-distance` (1 m) apart in the
//! ground truth. That row uses the ground truth to drop the false candidates: it is a yardstick
//! for what the loop factors can give, not a method.

#![allow(clippy::print_stdout)]

use sextant_core::Optimizer as _;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Parser, ValueEnum};
use nalgebra::{SVector, Vector2, Vector3};
use sextant_core::{
    AutoDiff, Factor, Key, LevenbergMarquardt, NoiseModel, Options, Problem, Residual, Termination,
};
use sextant_factors::{Between, LogChart, Prior, Range};
use sextant_manifolds::{LieGroup, Real, Se2, Se3};
use sextant_robust::{Robustify, SwitchFunction, attach};
use sextant_slam::io::librsf::{LibRsfData, Odometry2, read_librsf};
use sextant_slam::io::{se2_to_se3, write_atomically};
use sextant_slam::metrics::{Alignment, evaluate};

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

#[derive(Parser, Debug)]
#[command(about = "Gaussian, DCE, cDCE, SC and DCS on libRSF's ranging and SLAM datasets")]
struct Args {
    /// The folder holding `librsf/Ranging_Simulation` and `librsf/SLAM`.
    #[arg(long, default_value = "../shared/datasets")]
    data_dir: PathBuf,
    /// Output directory for `results.md` and `runs.csv`.
    #[arg(long, default_value = "examples/results/librsf")]
    out: PathBuf,
    /// Error models on the range and loop factors.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "gaussian,dce,cdce,sc,dcs"
    )]
    models: Vec<Model>,
    /// Range noise variants of the M3500 ranging simulation (empty for none).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "heavy-tailed,multimodal,skewed"
    )]
    ranging: Vec<String>,
    /// SLAM runs (empty for none).
    #[arg(long, value_delimiter = ',', default_value = "Corridor,Lecture_Hall")]
    slam: Vec<String>,
    /// Standard deviation of a loop candidate's position residual [m].
    #[arg(long, default_value_t = 1.0)]
    loop_sigma: f64,
    /// Similarity thresholds: the SLAM runs are solved once per value with the loop
    /// candidates at or above it (0: all; libRSF's configuration uses 0.43).
    #[arg(long, value_delimiter = ',', default_value = "0,0.43")]
    min_similarity: Vec<f64>,
    /// The reference row of each SLAM run keeps the candidates whose ends are at most this far
    /// apart in the ground truth [m].
    #[arg(long, default_value_t = 1.0)]
    reference_distance: f64,
    /// How an odometry record becomes a relative pose.
    #[arg(long, value_enum, default_value = "euler")]
    odometry: Discretisation,
    /// Levenberg-Marquardt's iteration limit.
    #[arg(long, default_value_t = 200)]
    max_iterations: usize,
    /// Threads of the linearisation (0: all cores).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Solve the other models a second time, started at this model's solution (telling a
    /// model's optimum from a local minimum reached from dead reckoning).
    #[arg(long, value_enum, default_value = "cdce")]
    restart_from: Model,
    /// Do not solve from `--restart-from`'s solution.
    #[arg(long)]
    no_restart: bool,
    /// Print every solve's iteration table to stderr.
    #[arg(long)]
    verbose: bool,
}

/// How the range or loop factors' errors are modelled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
enum Model {
    /// Plain least squares with the record's covariance.
    Gaussian,
    /// Dynamic covariance estimation: a covariance variable per factor.
    Dce,
    /// DCE's closed form.
    Cdce,
    /// Switchable constraints, linear switch, prior σ 1.
    Sc,
    /// Dynamic covariance scaling, Φ = 1.
    Dcs,
}

impl Model {
    /// What the model attaches to a range or loop factor; `None` for plain least squares.
    /// SC is the paper's: linear switch, initial value 1, prior mean 1, σ 1.
    fn robustify(self) -> Option<Robustify> {
        match self {
            Model::Gaussian => None,
            Model::Dce => Some(Robustify::dce()),
            Model::Cdce => Some(Robustify::ClosedFormDce),
            Model::Sc => Some(Robustify::switchable(SwitchFunction::Linear)),
            Model::Dcs => Some(Robustify::dcs(1.0)),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Model::Gaussian => "Gaussian",
            Model::Dce => "DCE",
            Model::Cdce => "cDCE",
            Model::Sc => "SC",
            Model::Dcs => "DCS",
        }
    }
}

/// The relative pose measured by an odometry record over Δt.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Discretisation {
    /// Translation (vx, vy)·Δt in the first pose's frame, then the rotation ω·Δt.
    Euler,
    /// Exp((vx, vy, ω)·Δt): constant velocities along an arc.
    Exp,
}

impl Discretisation {
    fn motion(self, o: &Odometry2, dt: f64) -> Se2 {
        match self {
            Discretisation::Euler => Se2::new(o.vx * dt, o.vy * dt, o.turn_rate * dt),
            Discretisation::Exp => Se2::exp(&Vector3::new(o.vx * dt, o.vy * dt, o.turn_rate * dt)),
        }
    }
}

/// p(t₁) − p(t₂): a loop candidate's claim that the robot was at the same place twice.
struct SamePosition;

impl Residual<6, 2> for SamePosition {
    type Vars = (Se2, Se2);
    fn residual<T: Real>(&self, (a, b): (Se2<T>, Se2<T>)) -> SVector<T, 2> {
        a.translation() - b.translation()
    }
}

fn x(k: usize) -> Key {
    Key::new('x', k as u64)
}

/// The poses' stamps and the odometry between consecutive ones.
struct Timeline {
    times: Vec<f64>,
    /// Step k joins pose k and k + 1: the measured motion and its σ (x, y, θ).
    steps: Vec<(Se2, [f64; 3])>,
    /// Half the median odometry period: how far a stamp may be from its pose.
    tolerance: f64,
}

impl Timeline {
    /// Poses at the odometry stamps, preceded by one at `start` when the data begin before
    /// the first odometry (see the module docs).
    fn new(odometry: &[Odometry2], start: f64, model: Discretisation) -> Result<Self> {
        let first = odometry.first().ok_or("the input has no odometry")?;
        let mut times = Vec::with_capacity(odometry.len() + 1);
        let mut records = odometry;
        if first.time > start {
            times.push(start);
        } else {
            times.push(first.time);
            records = &odometry[1..];
        }
        let mut steps = Vec::with_capacity(records.len());
        for o in records {
            let prev = times[times.len() - 1];
            let dt = o.time - prev;
            if dt <= 0.0 {
                return Err(format!(
                    "odometry on line {} at t = {} does not follow t = {prev}",
                    o.line, o.time
                )
                .into());
            }
            let sigmas = o.variance.map(|v| v.sqrt() * dt);
            steps.push((model.motion(o, dt), sigmas));
            times.push(o.time);
        }
        let mut periods: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        periods.sort_by(f64::total_cmp);
        let tolerance = 0.5 * periods.get(periods.len() / 2).copied().unwrap_or(1.0);
        Ok(Self {
            times,
            steps,
            tolerance,
        })
    }

    /// The pose nearest to `t`, if within the tolerance.
    fn pose_at(&self, t: f64) -> Option<usize> {
        let i = self.times.partition_point(|&s| s < t);
        let best = [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter(|&k| k < self.times.len())
            .min_by(|&a, &b| {
                (self.times[a] - t)
                    .abs()
                    .total_cmp(&(self.times[b] - t).abs())
            })?;
        ((self.times[best] - t).abs() <= self.tolerance).then_some(best)
    }

    /// Dead reckoning from `start`.
    fn dead_reckoning(&self, start: Se2) -> Vec<Se2> {
        let mut poses = Vec::with_capacity(self.times.len());
        poses.push(start);
        for (z, _) in &self.steps {
            let next = poses[poses.len() - 1].compose(z);
            poses.push(next);
        }
        poses
    }

    /// The poses, at `initial`, and the odometry factors.
    fn add_to(&self, problem: &mut Problem, initial: &[Se2]) -> Result<()> {
        for (k, pose) in initial.iter().enumerate() {
            problem.add_variable(x(k), *pose);
        }
        for (k, (z, sigmas)) in self.steps.iter().enumerate() {
            let noise = NoiseModel::from_sigmas(sigmas)?;
            problem.add_factor(Between::<Se2, LogChart>::new(x(k), x(k + 1), *z), noise)?;
        }
        Ok(())
    }
}

/// Adds `factor` with minimum noise `noise` under the error model `model`.
fn add_with_model<F: Factor + 'static>(
    problem: &mut Problem,
    factor: F,
    noise: NoiseModel,
    model: Model,
) -> Result<()> {
    match model.robustify() {
        None => {
            problem.add_factor(factor, noise)?;
        }
        Some(method) => {
            attach(problem, &method, Box::new(factor), noise)?;
        }
    }
    Ok(())
}

/// The poses after solving.
fn poses(problem: &Problem, n: usize) -> Result<Vec<Se2>> {
    (0..n)
        .map(|k| Ok(*problem.values().get::<Se2>(x(k))?))
        .collect()
}

/// Position RMSE of the poses `estimate[k]` against the matched truth `(k, p)`.
fn position_error(
    estimate: &[Se2],
    truth: &[(usize, Vector2<f64>)],
    align: Alignment,
) -> Result<f64> {
    let (e, t): (Vec<Se3>, Vec<Se3>) = truth
        .iter()
        .map(|(k, p)| {
            (
                se2_to_se3(&estimate[*k]),
                se2_to_se3(&Se2::new(p.x, p.y, 0.0)),
            )
        })
        .unzip();
    Ok(evaluate(&e, &t, align)?.ate.rmse)
}

/// Ground-truth positions matched to poses, and how many matched none.
fn match_truth(gt: &LibRsfData, timeline: &Timeline) -> (Vec<(usize, Vector2<f64>)>, usize) {
    let mut matched = Vec::with_capacity(gt.points.len());
    let mut unmatched = 0;
    for p in &gt.points {
        match timeline.pose_at(p.time) {
            Some(k) => matched.push((k, p.position)),
            None => unmatched += 1,
        }
    }
    (matched, unmatched)
}

/// One solve's outcome.
#[derive(Clone, Debug)]
struct Row {
    experiment: &'static str,
    dataset: String,
    model: String,
    /// Position RMSE without alignment (ranging), `None` where the frames differ (SLAM).
    rmse: Option<f64>,
    /// ATE after an SE(2) alignment.
    ate: f64,
    iterations: usize,
    seconds: f64,
    termination: String,
}

fn optimizer(args: &Args) -> LevenbergMarquardt {
    LevenbergMarquardt::new(Options {
        max_iterations: args.max_iterations,
        num_threads: args.threads,
        ..Default::default()
    })
}

/// What a solve is scored against and how it is labelled.
struct Scoring<'a> {
    experiment: &'static str,
    dataset: &'a str,
    /// Number of poses (`x(0)` … `x(n − 1)`).
    n: usize,
    truth: &'a [(usize, Vector2<f64>)],
    /// Whether the estimate is in the ground truth's frame (then the unaligned RMSE is
    /// reported too).
    same_frame: bool,
}

impl Scoring<'_> {
    /// The scores of the poses `estimate`.
    fn row(&self, model: String, estimate: &[Se2]) -> Result<Row> {
        Ok(Row {
            experiment: self.experiment,
            dataset: self.dataset.to_owned(),
            model,
            rmse: if self.same_frame {
                Some(position_error(estimate, self.truth, Alignment::None)?)
            } else {
                None
            },
            ate: position_error(estimate, self.truth, Alignment::Se2)?,
            iterations: 0,
            seconds: 0.0,
            termination: "–".to_owned(),
        })
    }

    /// Solves `problem` and scores it; returns the row and the poses.
    fn solve(&self, args: &Args, mut problem: Problem, model: String) -> Result<(Row, Vec<Se2>)> {
        let start = Instant::now();
        let summary = optimizer(args).optimize(&mut problem)?;
        let seconds = start.elapsed().as_secs_f64();
        if args.verbose {
            eprintln!("{summary}");
        }
        let estimate = poses(&problem, self.n)?;
        let row = Row {
            iterations: summary.iterations.len(),
            seconds,
            termination: termination_name(summary.termination).to_owned(),
            ..self.row(model, &estimate)?
        };
        eprintln!(
            "{} {} {}: {}ATE {:.3} m, {} iterations, {:.2} s, {}",
            self.experiment,
            self.dataset,
            row.model,
            row.rmse
                .map(|r| format!("RMSE {r:.3} m, "))
                .unwrap_or_default(),
            row.ate,
            row.iterations,
            row.seconds,
            row.termination
        );
        Ok((row, estimate))
    }

    /// The initial guess's row, one solve per model from `initial` (the problem built by
    /// `build`), and with `--restart-from` the other models again from that model's solution.
    fn run(
        &self,
        args: &Args,
        initial: &[Se2],
        build: &dyn Fn(Model, &[Se2]) -> Result<Problem>,
    ) -> Result<Vec<Row>> {
        let mut rows = vec![self.row("initial (dead reckoning)".to_owned(), initial)?];
        let mut restart = None;
        for &model in &args.models {
            let (row, estimate) =
                self.solve(args, build(model, initial)?, model.name().to_owned())?;
            rows.push(row);
            if !args.no_restart && args.restart_from == model {
                restart = Some(estimate);
            }
        }
        if let Some(start) = restart {
            let from = args.restart_from;
            for &model in args.models.iter().filter(|&&m| m != from) {
                let name = format!("{} (from {}'s solution)", model.name(), from.name());
                rows.push(self.solve(args, build(model, &start)?, name)?.0);
            }
        }
        Ok(rows)
    }
}

fn termination_name(t: Termination) -> &'static str {
    match t {
        Termination::FunctionTolerance => "function tolerance",
        Termination::AbsoluteTolerance => "absolute tolerance",
        Termination::GradientTolerance => "gradient tolerance",
        Termination::ParameterTolerance => "parameter tolerance",
        Termination::MaxIterations => "iteration limit",
        Termination::NoProgress => "no progress",
        Termination::UserRequested => "stopped",
        Termination::NoVariables => "no variables",
    }
}

/// RMS over the steps of (‖ground truth step‖ − ‖measured translation‖), for both
/// discretisations: a check of the odometry model that needs no ground-truth heading.
fn step_length_mismatch(
    odometry: &[Odometry2],
    timeline: &Timeline,
    truth: &[(usize, Vector2<f64>)],
) -> Result<[f64; 2]> {
    let by_pose: BTreeMap<usize, Vector2<f64>> = truth.iter().copied().collect();
    let t0 = Timeline::new(odometry, timeline.times[0], Discretisation::Euler)?;
    let t1 = Timeline::new(odometry, timeline.times[0], Discretisation::Exp)?;
    let mut sums = [0.0; 2];
    let mut n = 0usize;
    for k in 0..t0.steps.len() {
        let (Some(a), Some(b)) = (by_pose.get(&k), by_pose.get(&(k + 1))) else {
            continue;
        };
        let gt = (b - a).norm();
        for (s, t) in sums.iter_mut().zip([&t0, &t1]) {
            let d = gt - t.steps[k].0.translation().norm();
            *s += d * d;
        }
        n += 1;
    }
    let n = n.max(1) as f64;
    Ok(sums.map(|s| (s / n).sqrt()))
}

fn ranging(args: &Args, noise: &str, notes: &mut String) -> Result<Vec<Row>> {
    let dir = args.data_dir.join("librsf/Ranging_Simulation");
    let input = read_librsf(&dir.join(format!("M3500_{noise}_Input.txt")))?;
    let gt = read_librsf(&dir.join("M3500_GT.txt"))?;
    let start = input
        .odometry
        .iter()
        .map(|o| o.time)
        .chain(input.ranges.iter().map(|r| r.time))
        .fold(f64::INFINITY, f64::min);
    let timeline = Timeline::new(&input.odometry, start, args.odometry)?;
    let n = timeline.times.len();

    let mut modules: BTreeMap<u64, Vector2<f64>> = BTreeMap::new();
    for r in &input.ranges {
        let at = *modules.entry(r.module_id).or_insert(r.module);
        if (at - r.module).norm() > 1e-9 {
            return Err(format!(
                "line {}: module {} at ({}, {}), elsewhere at ({}, {})",
                r.line, r.module_id, r.module.x, r.module.y, at.x, at.y
            )
            .into());
        }
    }
    let (truth, unmatched_truth) = match_truth(&gt, &timeline);

    // The heading that turns the first odometry step that moves onto the ground truth's step
    // between the same poses, carried back to the first pose through the odometry's turns.
    let by_pose: BTreeMap<usize, Vector2<f64>> = truth.iter().copied().collect();
    let p0 = *by_pose.get(&0).ok_or("no ground truth at the first pose")?;
    let relative = timeline.dead_reckoning(Se2::identity());
    let heading = (0..timeline.steps.len())
        .find_map(|k| {
            let d = by_pose.get(&(k + 1))? - by_pose.get(&k)?;
            let m = timeline.steps[k].0.translation();
            (d.norm() > 1e-6 && m.norm() > 1e-6)
                .then(|| d.y.atan2(d.x) - m.y.atan2(m.x) - relative[k].angle())
        })
        .ok_or("the ground truth and the odometry never move together: no initial heading")?;
    let heading = Se2::new(0.0, 0.0, heading).angle();
    let start_pose = Se2::new(p0.x, p0.y, heading);
    let initial = timeline.dead_reckoning(start_pose);

    let mut ranges = Vec::with_capacity(input.ranges.len());
    let mut unmatched_ranges = 0;
    for r in &input.ranges {
        match timeline.pose_at(r.time) {
            Some(k) => ranges.push((k, r)),
            None => unmatched_ranges += 1,
        }
    }
    let mismatch = step_length_mismatch(&input.odometry, &timeline, &truth)?;
    let dataset = format!("M3500 {noise}");
    let _ = writeln!(
        notes,
        "- **{dataset}**: {n} poses (t = {} … {}), {} odometry factors, {} range factors to {} \
         modules ({unmatched_ranges} ranges without a pose), {} ground-truth points matched \
         ({unmatched_truth} not). Start pose ({:.3}, {:.3}, θ = {:.4}) from the ground truth; \
         the modules fix the frame, so no prior and no alignment. Odometry step length vs \
         the ground truth's, RMS: Euler {:.4} m, Exp {:.4} m.",
        timeline.times[0],
        timeline.times[n - 1],
        timeline.steps.len(),
        ranges.len(),
        modules.len(),
        truth.len(),
        p0.x,
        p0.y,
        heading,
        mismatch[0],
        mismatch[1],
    );

    let build = |model: Model, start: &[Se2]| -> Result<Problem> {
        let mut problem = Problem::new();
        timeline.add_to(&mut problem, start)?;
        for (&id, &m) in &modules {
            let key = Key::new('l', id);
            problem.add_variable(key, m);
            problem.set_constant(key, true)?;
        }
        for (k, r) in &ranges {
            let factor = AutoDiff::new(
                [x(*k), Key::new('l', r.module_id)],
                Range::<Se2>::new(r.range),
            );
            let noise = NoiseModel::isotropic(1, r.variance.sqrt())?;
            add_with_model(&mut problem, factor, noise, model)?;
        }
        Ok(problem)
    };
    let scoring = Scoring {
        experiment: "ranging",
        dataset: &dataset,
        n,
        truth: &truth,
        same_frame: true,
    };
    scoring.run(args, &initial, &build)
}

/// The SLAM problem: odometry, the prior on the first pose, and the loop factors between the
/// pose pairs `loops` under `model`.
fn slam_problem(
    timeline: &Timeline,
    start: &[Se2],
    loops: &[(usize, usize)],
    model: Model,
    sigma: f64,
) -> Result<Problem> {
    let mut problem = Problem::new();
    timeline.add_to(&mut problem, start)?;
    problem.add_factor(
        Prior::new(x(0), Se2::identity()),
        NoiseModel::from_sigmas(&[1e-3, 1e-3, 1e-3])?,
    )?;
    for &(a, b) in loops {
        let factor = AutoDiff::new([x(a), x(b)], SamePosition);
        add_with_model(
            &mut problem,
            factor,
            NoiseModel::isotropic(2, sigma)?,
            model,
        )?;
    }
    Ok(problem)
}

/// The ground-truth position nearest in time to `t` (`points` sorted by time), if within
/// `tolerance`.
fn truth_at(points: &[(f64, Vector2<f64>)], t: f64, tolerance: f64) -> Option<Vector2<f64>> {
    let i = points.partition_point(|p| p.0 < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|k| points.get(k))
        .filter(|p| (p.0 - t).abs() <= tolerance)
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
        .map(|p| p.1)
}

fn slam(args: &Args, name: &str, notes: &mut String) -> Result<Vec<Row>> {
    let dir = args.data_dir.join("librsf/SLAM");
    let input = read_librsf(&dir.join(format!("{name}_Input.txt")))?;
    let gt = read_librsf(&dir.join(format!("{name}_GT.txt")))?;
    let start = input
        .odometry
        .iter()
        .map(|o| o.time)
        .chain(input.loops.iter().flat_map(|l| [l.time, l.time_ref]))
        .fold(f64::INFINITY, f64::min);
    let timeline = Timeline::new(&input.odometry, start, args.odometry)?;
    let n = timeline.times.len();
    let initial = timeline.dead_reckoning(Se2::identity());
    let (truth, unmatched_truth) = match_truth(&gt, &timeline);
    let mut gt_points: Vec<(f64, Vector2<f64>)> =
        gt.points.iter().map(|p| (p.time, p.position)).collect();
    gt_points.sort_by(|a, b| a.0.total_cmp(&b.0));
    let gt_period = gt_points
        .windows(2)
        .map(|w| w[1].0 - w[0].0)
        .fold(f64::INFINITY, f64::min);

    let mut rows = Vec::new();
    for &threshold in &args.min_similarity {
        let candidates: Vec<_> = input
            .loops
            .iter()
            .filter(|l| l.similarity >= threshold)
            .collect();
        let mut loops = Vec::with_capacity(candidates.len());
        let mut true_loops = Vec::new();
        let (mut unmatched, mut same) = (0, 0);
        for l in &candidates {
            match (timeline.pose_at(l.time), timeline.pose_at(l.time_ref)) {
                (Some(a), Some(b)) if a != b => {
                    loops.push((a, b));
                    let apart = truth_at(&gt_points, l.time, gt_period)
                        .zip(truth_at(&gt_points, l.time_ref, gt_period))
                        .map(|(p, q)| (p - q).norm());
                    if apart.is_some_and(|d| d <= args.reference_distance) {
                        true_loops.push((a, b));
                    }
                }
                (Some(_), Some(_)) => same += 1,
                _ => unmatched += 1,
            }
        }
        let dataset = if threshold > 0.0 {
            format!("{name}, similarity ≥ {threshold}")
        } else {
            format!("{name}, all candidates")
        };
        let _ = writeln!(
            notes,
            "- **{dataset}**: {n} poses (t = {:.1} … {:.1} s), {} odometry factors; {} of {} \
             loop candidates, {} used ({} of them with ends ≤ {} m apart in the ground truth), \
             {unmatched} skipped (a stamp with no pose within {:.3} s), {same} skipped (both \
             ends on one pose); loop σ {} m; {} ground-truth points matched \
             ({unmatched_truth} not). First pose held at the identity by a prior; ATE after \
             SE(2) alignment.",
            timeline.times[0],
            timeline.times[n - 1],
            timeline.steps.len(),
            candidates.len(),
            input.loops.len(),
            loops.len(),
            true_loops.len(),
            args.reference_distance,
            timeline.tolerance,
            args.loop_sigma,
            truth.len(),
        );
        let scoring = Scoring {
            experiment: "SLAM",
            dataset: &dataset,
            n,
            truth: &truth,
            same_frame: false,
        };
        let build = |model: Model, start: &[Se2]| {
            slam_problem(&timeline, start, &loops, model, args.loop_sigma)
        };
        let mut these = scoring.run(args, &initial, &build)?;
        // A reference, not a method: it uses the ground truth to drop the false candidates.
        let reference = slam_problem(
            &timeline,
            &initial,
            &true_loops,
            Model::Gaussian,
            args.loop_sigma,
        )?;
        let label = format!(
            "reference: Gaussian on the {} candidates ≤ {} m apart in the ground truth",
            true_loops.len(),
            args.reference_distance
        );
        let (row, _) = scoring.solve(args, reference, label)?;
        these.insert(1.min(these.len()), row);
        rows.extend(these);
    }
    Ok(rows)
}

fn table(rows: &[Row]) -> String {
    let mut md = String::from(
        "| experiment | dataset | error model | RMSE, no alignment [m] | ATE, SE(2)-aligned [m] | iterations | solve [s] | stopped by |\n\
         |---|---|---|---:|---:|---:|---:|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {:.3} | {} | {:.2} | {} |",
            r.experiment,
            r.dataset,
            r.model,
            r.rmse
                .map(|v| format!("{v:.3}"))
                .unwrap_or_else(|| "–".into()),
            r.ate,
            r.iterations,
            r.seconds,
            r.termination
        );
    }
    md
}

fn csv(rows: &[Row]) -> String {
    let mut out = String::from(
        "experiment,dataset,model,rmse_unaligned,ate_se2,iterations,seconds,termination\n",
    );
    for r in rows {
        let _ = writeln!(
            out,
            "{},{},{},{},{:.6},{},{:.4},{}",
            r.experiment,
            r.dataset,
            r.model,
            r.rmse.map(|v| format!("{v:.6}")).unwrap_or_default(),
            r.ate,
            r.iterations,
            r.seconds,
            r.termination
        );
    }
    out
}

fn run(args: &Args) -> Result<()> {
    if !(args.loop_sigma > 0.0 && args.loop_sigma.is_finite()) {
        return Err(format!("--loop-sigma must be positive, not {}", args.loop_sigma).into());
    }
    let total = Instant::now();
    let mut rows = Vec::new();
    let mut notes = String::new();
    for noise in args.ranging.iter().filter(|s| !s.is_empty()) {
        rows.extend(ranging(args, noise, &mut notes)?);
    }
    for name in args.slam.iter().filter(|s| !s.is_empty()) {
        rows.extend(slam(args, name, &mut notes)?);
    }
    let table = table(&rows);
    println!("{table}");
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let md = format!(
        "# libRSF datasets: Gaussian, DCE, cDCE, SC and DCS\n\n\
         Generated by `cargo run --release -p sextant-examples --bin librsf_robust` \
         (odometry model {:?}, at most {} Levenberg-Marquardt iterations, {} thread(s); \
         {:.0} s in all). The models apply to the range factors (ranging) or the loop \
         factors (SLAM) only. See the program's documentation for how the problems are \
         built.\n\n{table}\n## Datasets\n\n{notes}",
        args.odometry,
        args.max_iterations,
        args.threads,
        total.elapsed().as_secs_f64()
    );
    write_file(&args.out.join("results.md"), &md)?;
    write_file(&args.out.join("runs.csv"), &csv(&rows))?;
    eprintln!(
        "wrote {} and runs.csv in {:.0} s",
        args.out.join("results.md").display(),
        total.elapsed().as_secs_f64()
    );
    Ok(())
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    write_atomically(path, |w| w.write_all(text.as_bytes()))?;
    Ok(())
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
