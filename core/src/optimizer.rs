//! Gauss-Newton, Levenberg-Marquardt and Powell's Dogleg, with their options, per-iteration
//! records and summary.

use core::fmt;
use std::time::Instant;

use crate::error::Error;
use crate::linear::{LinearSolver, LinearSolverError, LinearSolverKind, SparseCholesky};
use crate::linearize::{Evaluation, Structure};
use crate::problem::Problem;
use crate::robust::RobustMode;

/// Options shared by every optimiser. The defaults follow Ceres' `Solver::Options`.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// Stop after this many iterations (accepted or not). Default 100.
    pub max_iterations: usize,
    /// Stop when an accepted step changes the cost by at most this fraction of it
    /// (|ΔF| ≤ ε F). Default 1e-6.
    pub function_tolerance: f64,
    /// Stop when an accepted step changes the cost by at most this much (|ΔF| ≤ ε).
    /// Default 1e-20, which matters only for zero-residual problems.
    pub absolute_tolerance: f64,
    /// Stop when the gradient's largest entry is at most this. Default 1e-10.
    pub gradient_tolerance: f64,
    /// Stop when the step's root-mean-square entry is at most this. Default 1e-10.
    pub parameter_tolerance: f64,
    /// Threads for the linearisation; 0 uses rayon's global pool (all cores). Default 0.
    /// The result is the same for any number of threads.
    pub num_threads: usize,
    /// How robust kernels enter the system. Default [`RobustMode::Triggs`].
    pub robust_mode: RobustMode,
    /// Leave out of H's pattern the couplings of a factor with a variable of whose
    /// information it holds less than this share ε (see `Structure::prune` in the source):
    /// the near-zero couplings of the loop closures a robust method has rejected, whose fill
    /// otherwise costs what trusted ones do. The step is refined to the full system's by
    /// conjugate gradients preconditioned with the pruned factorisation, so iterations and
    /// optimum stay those of the full H. Only solvers that can solve again with their factor
    /// ([`LinearSolver::solves_again`]: the sparse Cholesky and LDLᵀ) prune; Schur and QR
    /// structures never do. Default 1e-5; 0 keeps every block.
    ///
    /// Measured on City10000 and M3500 with 1000 random outliers under switchable
    /// constraints, DCS and `auto` (the README's defaults section): 2.4–3.4× faster, the
    /// same iterations and χ².
    pub weak_coupling: f64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            function_tolerance: 1e-6,
            absolute_tolerance: 1e-20,
            gradient_tolerance: 1e-10,
            parameter_tolerance: 1e-10,
            num_threads: 0,
            robust_mode: RobustMode::Triggs,
            weak_coupling: 1e-5,
        }
    }
}

/// What happened in one iteration.
#[derive(Clone, Debug, PartialEq)]
pub struct IterationRecord {
    /// 1-based iteration number.
    pub iteration: usize,
    /// The cost ½Σρ after the iteration (the old one when the step was rejected).
    pub cost: f64,
    /// The cost change of the step tried (negative is a decrease), 0 when none was tried.
    pub cost_change: f64,
    /// ‖δ‖ of the step tried.
    pub step_norm: f64,
    /// max |gᵢ| at the start of the iteration.
    pub gradient_norm: f64,
    /// λ for Levenberg-Marquardt, the trust-region radius for Dogleg, 0 for Gauss-Newton.
    pub damping: f64,
    /// Whether the step was accepted.
    pub accepted: bool,
    /// Seconds spent evaluating and linearising.
    pub linearize_seconds: f64,
    /// Seconds spent in the linear solver.
    pub solve_seconds: f64,
}

/// Why an optimiser stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// The relative cost change fell below `function_tolerance`.
    FunctionTolerance,
    /// The absolute cost change fell below `absolute_tolerance`.
    AbsoluteTolerance,
    /// The gradient fell below `gradient_tolerance`.
    GradientTolerance,
    /// The step fell below `parameter_tolerance`.
    ParameterTolerance,
    /// `max_iterations` were used up.
    MaxIterations,
    /// Levenberg-Marquardt's damping or Dogleg's radius reached its limit without a step
    /// that lowers the cost: the point is a minimum to working precision, or the model is
    /// wrong.
    NoProgress,
    /// The observer asked to stop.
    UserRequested,
    /// Nothing to optimise: no variable is free.
    NoVariables,
}

impl Termination {
    /// Whether the result is a converged solution (Ceres' `IsSolutionUsable` is broader: it
    /// also accepts `MaxIterations`).
    pub fn converged(self) -> bool {
        matches!(
            self,
            Self::FunctionTolerance
                | Self::AbsoluteTolerance
                | Self::GradientTolerance
                | Self::ParameterTolerance
                | Self::NoVariables
        )
    }
}

/// The report of one optimisation.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// The optimiser's name.
    pub optimizer: &'static str,
    /// The linear solver's name.
    pub linear_solver: &'static str,
    /// The cost ½Σρ at the start.
    pub initial_cost: f64,
    /// The cost at the end.
    pub final_cost: f64,
    /// Σ‖Rr‖² (unrobustified) at the start.
    pub initial_chi2: f64,
    /// Σ‖Rr‖² at the end.
    pub final_chi2: f64,
    /// One record per iteration.
    pub iterations: Vec<IterationRecord>,
    /// Why it stopped.
    pub termination: Termination,
    /// Free variables and their total tangent dimension.
    pub variables: (usize, usize),
    /// Factors and residual rows.
    pub residuals: (usize, usize),
    /// Seconds spent building the structure and in the solver's symbolic analysis (zero when
    /// a cached structure was reused).
    pub setup_seconds: f64,
    /// Seconds in all (structure, analysis, iterations).
    pub total_seconds: f64,
    /// Blocks of factors left out of H's pattern at the end ([`Options::weak_coupling`]).
    pub weak_blocks: usize,
}

impl Summary {
    /// Accepted steps.
    pub fn accepted_steps(&self) -> usize {
        self.iterations.iter().filter(|r| r.accepted).count()
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} with {}", self.optimizer, self.linear_solver)?;
        writeln!(
            f,
            "{:>4} {:>14} {:>11} {:>10} {:>10} {:>10} {:>9} {:>9}",
            "iter", "cost", "change", "|step|", "|grad|", "damping", "lin [s]", "solve [s]"
        )?;
        for r in &self.iterations {
            writeln!(
                f,
                "{:>4} {:>14.6e} {:>11.3e} {:>10.3e} {:>10.3e} {:>10.2e} {:>9.4} {:>9.4}{}",
                r.iteration,
                r.cost,
                r.cost_change,
                r.step_norm,
                r.gradient_norm,
                r.damping,
                r.linearize_seconds,
                r.solve_seconds,
                if r.accepted { "" } else { "  rejected" }
            )?;
        }
        write!(
            f,
            "cost {:.6e} -> {:.6e} in {} iterations ({:.3} s): {:?}",
            self.initial_cost,
            self.final_cost,
            self.iterations.len(),
            self.total_seconds,
            self.termination
        )
    }
}

/// A callback run after every iteration; returning `false` stops the optimiser.
pub type Observer = Box<dyn FnMut(&IterationRecord) -> bool + Send>;

/// What the three optimisers share: options, the linear solver, an observer and the cached
/// structure, which is reused while the problem's structure does not change.
struct Core {
    options: Options,
    solver: Box<dyn LinearSolver>,
    observer: Option<Observer>,
    cache: Option<(u64, u64, Structure)>,
}

impl Core {
    fn new(options: Options) -> Self {
        Self {
            options,
            solver: Box::new(SparseCholesky::default()),
            observer: None,
            cache: None,
        }
    }
}

/// One optimisation run: the problem, its structure, timings and the iteration log.
struct Run<'a> {
    problem: &'a mut Problem,
    structure: Structure,
    solver: &'a mut dyn LinearSolver,
    observer: Option<&'a mut Observer>,
    options: &'a Options,
    pool: Option<rayon::ThreadPool>,
    records: Vec<IterationRecord>,
    setup_seconds: f64,
    /// Storage for x ⊕ δ, a copy of the values made once per run.
    candidate: crate::Values,
    start: Instant,
    initial: Evaluation,
    current: Evaluation,
    lin_seconds: f64,
    /// Linearisations so far, the first one whose weak blocks may be left out of H, the
    /// length of the last pause of pruning, whether the solver is yet to analyse H's pattern
    /// (until the first pruning), and the factor's size for the full H.
    linearizations: usize,
    prune_after: usize,
    pause: usize,
    unanalysed: bool,
    full_len: Option<usize>,
    /// Whether `full_len` is the solver's count without analysis
    /// ([`LinearSolver::factor_len_of`]) rather than the analysed factor's.
    estimated_full: bool,
    /// Whether the last step's refinement took more than [`Run::SLOW_REFINEMENT`] iterations.
    slow_refinement: bool,
}

impl<'a> Run<'a> {
    fn start(core: &'a mut Core, problem: &'a mut Problem) -> Result<Self, Error> {
        let start = Instant::now();
        for w in problem.gauge_warnings() {
            log::warn!("{w}");
        }
        let with_jac = core.solver.needs_jacobian();
        let mut full_len = None;
        let structure = match core.cache.take() {
            Some((uid, rev, s))
                if uid == problem.uid
                    && rev == problem.revision
                    && s.jacobian.is_some() == with_jac =>
            {
                s
            }
            _ => {
                let s = Structure::for_solver(problem, with_jac, Some(&*core.solver))?;
                // When the first linearisation may leave weak blocks out of H (a robust kernel
                // scales far-off factors down) and the solver can count the full factor
                // without analysing it, only the pattern kept is analysed ([`Run::prune`]):
                // with far-off loop closures under a kernel the full factor is the costly one
                // (M3500 with 1000 random outliers: 3.6 million values, against 0.15 million
                // pruned). Without a kernel the count would be spent for nothing (car route:
                // 3 % more instructions).
                let kernels = problem.factors.iter().flatten().any(|e| e.kernel.is_some());
                full_len =
                    (kernels && core.solver.solves_again() && core.options.weak_coupling > 0.0)
                        .then(|| core.solver.factor_len_of(&s.h))
                        .flatten();
                if full_len.is_none() {
                    core.solver.analyze(&s.h, s.jacobian.as_ref())?;
                }
                s
            }
        };
        if !structure.unobserved.is_empty() {
            log::warn!(
                "{} variable(s) are on no factor and stay at their values (first: {})",
                structure.unobserved.len(),
                structure.unobserved[0]
            );
        }
        let mut structure = structure;
        structure.parallel = core.options.num_threads != 1;
        let pool = match core.options.num_threads {
            0 | 1 => None,
            n => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(|e| Error::InvalidOption(format!("num_threads = {n}: {e}")))?,
            ),
        };
        let setup_seconds = start.elapsed().as_secs_f64();
        let candidate = problem.values.clone();
        let mut run = Run {
            problem,
            structure,
            solver: core.solver.as_mut(),
            observer: core.observer.as_mut(),
            options: &core.options,
            pool,
            records: Vec::new(),
            setup_seconds,
            candidate,
            start,
            initial: Evaluation::default(),
            current: Evaluation::default(),
            lin_seconds: 0.0,
            linearizations: 0,
            prune_after: 0,
            pause: 0,
            unanalysed: full_len.is_some(),
            estimated_full: full_len.is_some(),
            full_len,
            slow_refinement: false,
        };
        run.current = run.linearize()?;
        run.initial = run.current;
        Ok(run)
    }

    fn in_pool<T: Send>(pool: &Option<rayon::ThreadPool>, f: impl FnOnce() -> T + Send) -> T {
        match pool {
            Some(p) => p.install(f),
            None => f(),
        }
    }

    fn linearize(&mut self) -> Result<Evaluation, Error> {
        let t = Instant::now();
        let (structure, problem, mode) = (
            &mut self.structure,
            &*self.problem,
            self.options.robust_mode,
        );
        let e = Self::in_pool(&self.pool, || structure.linearize(problem, mode))?;
        self.lin_seconds += t.elapsed().as_secs_f64();
        self.prune()?;
        Ok(e)
    }

    /// After a linearisation: leaves H's weak couplings out ([`Options::weak_coupling`]), and
    /// analyses H's pattern again when that changed it. Pruning pauses after an attempt that
    /// did not pay: a factor not at least a third smaller than the full H's, or a step whose
    /// refinement did not converge. Each pause is twice the last, so a problem whose weak
    /// blocks do not pay stops trying within a few attempts.
    fn prune(&mut self) -> Result<(), Error> {
        let t = Instant::now();
        self.linearizations += 1;
        let weak = if self.solver.solves_again() && self.linearizations >= self.prune_after {
            self.options.weak_coupling
        } else {
            0.0
        };
        if !self.structure.has_weak() {
            self.full_len = self.full_len.or_else(|| self.solver.factor_len());
        }
        let unanalysed = core::mem::take(&mut self.unanalysed);
        let eager = core::mem::take(&mut self.slow_refinement);
        if self.structure.prune(weak, eager)? || unanalysed {
            let s = &self.structure;
            self.solver.analyze(&s.h, s.jacobian.as_ref())?;
            let (len, full) = (self.solver.factor_len(), self.full_len);
            log::debug!(
                "{} weak blocks left out of H ({} stored entries; factor {len:?} of {full:?})",
                s.weak_blocks_len(),
                s.h.values.len(),
            );
            if !s.has_weak() {
                self.full_len = len.or(full);
                self.estimated_full = false;
            } else if let (Some(len), Some(full)) = (len, full)
                && 3 * len > 2 * full
            {
                self.restore()?;
                if core::mem::take(&mut self.estimated_full) {
                    // The count by blocks leaves out the padding of faer's supernodes
                    // (edges-only Parking Garage with 500 outliers: 2.39 against 3.46 million
                    // values): the full pattern, analysed now, judges.
                    self.full_len = self.solver.factor_len();
                    if self.full_len.is_some_and(|exact| 3 * len <= 2 * exact)
                        && self.structure.prune(weak, true)?
                    {
                        let s = &self.structure;
                        self.solver.analyze(&s.h, s.jacobian.as_ref())?;
                        self.lin_seconds += t.elapsed().as_secs_f64();
                        return Ok(());
                    }
                }
                self.pause();
            }
        }
        self.lin_seconds += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// Keeps H in full for the next linearisations, twice as many as the last pause.
    fn pause(&mut self) {
        self.pause = (2 * self.pause).max(Self::FIRST_PAUSE);
        self.prune_after = self.linearizations + self.pause;
        log::debug!("weak blocks: H in full for {} linearisations", self.pause);
    }

    /// The first pause of pruning, in linearisations.
    const FIRST_PAUSE: usize = 2;

    /// Solves (H + diag(d)) δ = −g.
    fn solve(&mut self, damping: &[f64]) -> (Result<Vec<f64>, LinearSolverError>, f64) {
        let t = Instant::now();
        let mut r = self.solve_once(damping);
        if matches!(r, Ok((_, false))) {
            // The left-out blocks together were no small correction (many loop closures
            // far from agreeing, as from a drifted start): this step with the full H.
            self.pause();
            r = self.restore().and_then(|()| self.solve_once(damping));
        }
        (r.map(|(x, _)| x), t.elapsed().as_secs_f64())
    }

    /// Solves once; the solution and whether it solves the full system (false only when
    /// the refinement of a pruned H did not converge).
    fn solve_once(&mut self, damping: &[f64]) -> Result<(Vec<f64>, bool), LinearSolverError> {
        let rhs: Vec<f64> = self.structure.gradient.iter().map(|v| -v).collect();
        let mut x = vec![0.0; rhs.len()];
        let (s, solver) = (&self.structure, &mut *self.solver);
        // Inside the pool, so a solver that runs on rayon (faer with `Par::Rayon`) uses the
        // optimiser's threads.
        let refined = Self::in_pool(&self.pool, || {
            solver.solve(&s.h, s.jacobian.as_ref(), damping, &rhs, &mut x)?;
            match s.has_weak() {
                true => refine(s, &mut *solver, damping, &rhs, &mut x),
                false => Ok(Some(0)),
            }
        })?;
        self.slow_refinement = refined.is_some_and(|it| it > Self::SLOW_REFINEMENT);
        Ok((x, refined.is_some()))
    }

    /// Refinement iterations above which the next linearisation's weak blocks are left out
    /// anew for any change ([`Structure::prune`]'s `eager`): the left-out set has grown
    /// stale, and each iteration costs about a factorisation's solve and a product with H
    /// (two milliseconds on M3500), a new analysis a few. Switchable constraints on M3500
    /// with 1000 random outliers kept the set of their tenth iteration while their last five
    /// steps took 41–48 iterations each.
    const SLOW_REFINEMENT: usize = 20;

    /// Puts every left-out block back into H's pattern and analyses it.
    fn restore(&mut self) -> Result<(), LinearSolverError> {
        let changed = self
            .structure
            .prune(0.0, false)
            .map_err(|e| LinearSolverError::Invalid(e.to_string()))?;
        if changed {
            let s = &self.structure;
            self.solver.analyze(&s.h, s.jacobian.as_ref())?;
        }
        Ok(())
    }

    /// Sets the candidate to x ⊕ δ.
    fn propose(&mut self, delta: &[f64]) {
        self.structure
            .retract_into(&self.problem.values, delta, &mut self.candidate);
    }

    /// The cost at x ⊕ δ with the factors' Jacobians evaluated there too (left in the
    /// candidate and the structure's buffers, H and g untouched), for a step that is likely
    /// to be accepted: [`Run::accept_evaluated`] then needs no second evaluation. `Ok(None)`
    /// when the cost is not finite there.
    fn trial_with_jacobians(&mut self, delta: &[f64]) -> Result<Option<Evaluation>, Error> {
        let t = Instant::now();
        self.propose(delta);
        let (structure, problem, candidate, mode) = (
            &mut self.structure,
            &*self.problem,
            &self.candidate,
            self.options.robust_mode,
        );
        let e = Self::in_pool(&self.pool, || {
            structure.evaluate_with_jacobians(problem, candidate, mode)
        });
        self.lin_seconds += t.elapsed().as_secs_f64();
        match e {
            Ok(e) if e.cost.is_finite() => Ok(Some(e)),
            Ok(_) | Err(Error::NonFinite { .. }) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Accepts the candidate that [`Run::trial_with_jacobians`] evaluated as `e`: its
    /// Jacobians become the linearisation without evaluating the factors again.
    fn accept_evaluated(&mut self, e: Evaluation) -> Result<Evaluation, Error> {
        let t = Instant::now();
        core::mem::swap(&mut self.problem.values, &mut self.candidate);
        self.structure.scatter();
        self.current = e;
        self.lin_seconds += t.elapsed().as_secs_f64();
        self.prune()?;
        Ok(e)
    }

    /// −(gᵀδ + ½δᵀHδ), the decrease the quadratic model predicts.
    fn predicted(&self, delta: &[f64]) -> f64 {
        let gd: f64 = self
            .structure
            .gradient
            .iter()
            .zip(delta)
            .map(|(a, b)| a * b)
            .sum();
        -(gd + 0.5 * self.structure.quadratic_form(delta))
    }

    fn gradient_norm(&self) -> f64 {
        self.structure
            .gradient
            .iter()
            .fold(0.0, |m, v| m.max(v.abs()))
    }

    fn step_small(&self, delta: &[f64]) -> bool {
        let n = delta.len().max(1) as f64;
        (delta.iter().map(|v| v * v).sum::<f64>() / n).sqrt() <= self.options.parameter_tolerance
    }

    /// Makes the candidate the current values (the old ones become the next candidate's
    /// storage) and relinearises.
    fn accept(&mut self) -> Result<Evaluation, Error> {
        core::mem::swap(&mut self.problem.values, &mut self.candidate);
        self.current = self.linearize()?;
        Ok(self.current)
    }

    /// Logs the record, calls the observer; `Some` termination when the observer says stop.
    fn record(&mut self, r: IterationRecord) -> Option<Termination> {
        log::debug!(
            "iter {:>3} cost {:.6e} change {:.3e} |step| {:.3e} |g| {:.3e} damping {:.2e}{}",
            r.iteration,
            r.cost,
            r.cost_change,
            r.step_norm,
            r.gradient_norm,
            r.damping,
            if r.accepted { "" } else { " rejected" }
        );
        let keep_going = self.observer.as_mut().is_none_or(|o| o(&r));
        self.records.push(r);
        (!keep_going).then_some(Termination::UserRequested)
    }

    /// The termination for an accepted change of the cost from `old` to `new`.
    fn converged(&self, old: f64, new: f64) -> Option<Termination> {
        let change = (old - new).abs();
        if change <= self.options.absolute_tolerance {
            Some(Termination::AbsoluteTolerance)
        } else if change <= self.options.function_tolerance * old {
            Some(Termination::FunctionTolerance)
        } else {
            None
        }
    }

    fn indefinite(&self, e: LinearSolverError) -> Error {
        match e {
            LinearSolverError::NotPositiveDefinite { column }
            | LinearSolverError::Singular { column } => {
                match self.structure.key_of_column(column) {
                    Some(key) => Error::Indefinite { key, source: e },
                    None => Error::LinearSolver(e),
                }
            }
            other => Error::LinearSolver(other),
        }
    }

    /// The summary, and the structure with its key for the optimiser's cache.
    fn finish(
        self,
        optimizer: &'static str,
        termination: Termination,
        linear_solver: &'static str,
    ) -> (Summary, (u64, u64, Structure)) {
        let s = &self.structure;
        let summary = Summary {
            optimizer,
            linear_solver,
            initial_cost: self.initial.cost,
            final_cost: self.current.cost,
            initial_chi2: self.initial.chi2,
            final_chi2: self.current.chi2,
            iterations: self.records,
            termination,
            variables: (s.free.len(), s.h.n),
            residuals: (self.problem.num_factors(), s.num_residuals()),
            setup_seconds: self.setup_seconds,
            total_seconds: self.start.elapsed().as_secs_f64(),
            weak_blocks: s.weak_blocks_len(),
        };
        (
            summary,
            (self.problem.uid, self.problem.revision, self.structure),
        )
    }

    /// Takes back the lin/solve seconds accumulated since the last record.
    fn take_lin_seconds(&mut self) -> f64 {
        core::mem::take(&mut self.lin_seconds)
    }
}

/// Refines x, the solution of (H̃ + diag(d)) x = b with H̃ the pruned H whose factorisation
/// the solver holds, into that of the full (H + diag(d)) x = b by conjugate gradients
/// preconditioned with H̃ + diag(d) (Saad 2003, "Iterative Methods for Sparse Linear
/// Systems", alg. 9.1). The preconditioned matrix is I plus the left-out couplings relative
/// to H̃, so a few iterations reach the full step; each costs two triangular solves and a
/// product with H, against the factorisation that the left-out fill would have cost. Every
/// iterate lowers the error in H's energy norm, so stopping early still improves x. Returns
/// the iterations taken, `None` when it did not converge.
fn refine(
    s: &Structure,
    solver: &mut dyn LinearSolver,
    damping: &[f64],
    b: &[f64],
    x: &mut [f64],
) -> Result<Option<usize>, LinearSolverError> {
    /// Relative residual ‖b − A x‖ / ‖b‖ to stop at, and the iteration limit.
    const TOLERANCE: f64 = 1e-8;
    const MAX_ITERATIONS: usize = 50;
    let n = x.len();
    let apply = |v: &[f64], out: &mut [f64]| {
        s.mul_vec(v, out);
        for ((o, d), vi) in out.iter_mut().zip(damping).zip(v) {
            *o += d * vi;
        }
    };
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut q = vec![0.0; n];
    apply(x, &mut q);
    let mut r: Vec<f64> = b.iter().zip(&q).map(|(b, q)| b - q).collect();
    let stop = TOLERANCE * dot(b, b).sqrt();
    if dot(&r, &r).sqrt() <= stop {
        return Ok(Some(0));
    }
    let mut z = r.clone();
    solver.solve_again(&mut z)?;
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    for it in 0..MAX_ITERATIONS {
        apply(&p, &mut q);
        let pq = dot(&p, &q);
        if pq.is_nan() || pq <= 0.0 {
            return Ok(None);
        }
        let alpha = rz / pq;
        for ((xi, ri), (pi, qi)) in x.iter_mut().zip(r.iter_mut()).zip(p.iter().zip(&q)) {
            *xi += alpha * pi;
            *ri -= alpha * qi;
        }
        if dot(&r, &r).sqrt() <= stop {
            log::trace!("refinement: {} iterations", it + 1);
            return Ok(Some(it + 1));
        }
        z.copy_from_slice(&r);
        solver.solve_again(&mut z)?;
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        for (pi, zi) in p.iter_mut().zip(&z) {
            *pi = zi + beta * *pi;
        }
    }
    Ok(None)
}

/// An optimiser: anything that minimises a [`Problem`] in place and reports how it went.
///
/// [`GaussNewton`], [`LevenbergMarquardt`] and [`Dogleg`] implement it, and so does
/// graduated non-convexity in `sextant-robust`, around any of them; [`OptimizerSpec`] builds
/// the one a user chose by name.
pub trait Optimizer: Send {
    /// Optimises `problem` in place and reports how it went.
    fn optimize(&mut self, problem: &mut Problem) -> Result<Summary, Error>;
    /// The optimiser's name, as [`Summary::optimizer`] reports it.
    fn name(&self) -> &'static str;
}

impl<O: Optimizer + ?Sized> Optimizer for Box<O> {
    fn optimize(&mut self, problem: &mut Problem) -> Result<Summary, Error> {
        (**self).optimize(problem)
    }
    fn name(&self) -> &'static str {
        (**self).name()
    }
}

/// Shared plumbing of the three optimiser types.
macro_rules! optimizer_common {
    ($t:ident) => {
        impl $t {
            /// Uses `solver` for the linear systems (default: [`SparseCholesky`] with AMD).
            pub fn with_linear_solver(mut self, solver: Box<dyn LinearSolver>) -> Self {
                self.core.solver = solver;
                self.core.cache = None;
                self
            }
            /// Calls `observer` after every iteration; it returns `false` to stop.
            pub fn with_observer(
                mut self,
                observer: impl FnMut(&IterationRecord) -> bool + Send + 'static,
            ) -> Self {
                self.core.observer = Some(Box::new(observer));
                self
            }
            /// The options.
            pub fn options(&self) -> &Options {
                &self.core.options
            }
            /// The options, mutably.
            pub fn options_mut(&mut self) -> &mut Options {
                &mut self.core.options
            }
        }

        impl Optimizer for $t {
            fn optimize(&mut self, problem: &mut Problem) -> Result<Summary, Error> {
                let name = self.core.solver.name();
                let settings = self.settings();
                let mut run = Run::start(&mut self.core, problem)?;
                let termination = if run.structure.h.n == 0 {
                    Termination::NoVariables
                } else {
                    Self::iterate(settings, &mut run)?
                };
                let (summary, cache) = run.finish(Self::NAME, termination, name);
                self.core.cache = Some(cache);
                Ok(summary)
            }
            fn name(&self) -> &'static str {
                Self::NAME
            }
        }
    };
}

/// The optimisers by name, for programs that let the user choose.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OptimizerKind {
    /// [`GaussNewton`].
    GaussNewton,
    /// [`LevenbergMarquardt`] (the default).
    #[default]
    LevenbergMarquardt,
    /// [`Dogleg`].
    Dogleg,
}

/// Which optimiser, with which linear solver and options: builds any of them.
///
/// ```
/// use sextant_core::{Optimizer, OptimizerKind, OptimizerSpec, Options};
/// use sextant_core::linear::LinearSolverKind;
/// let spec = OptimizerSpec {
///     kind: OptimizerKind::GaussNewton,
///     linear_solver: LinearSolverKind::Ldlt,
///     options: Options::default(),
/// };
/// let optimizer = spec.build(None);
/// assert_eq!(optimizer.name(), "Gauss-Newton");
/// ```
#[derive(Clone, Debug, PartialEq, Default)]
pub struct OptimizerSpec {
    /// The optimiser.
    pub kind: OptimizerKind,
    /// The linear solver, built for `options.num_threads`.
    pub linear_solver: LinearSolverKind,
    /// The options.
    pub options: Options,
}

impl OptimizerSpec {
    /// The optimiser, calling `observer` (if any) after every iteration.
    pub fn build(&self, observer: Option<Observer>) -> Box<dyn Optimizer> {
        let solver = self.linear_solver.build(self.options.num_threads);
        let options = self.options.clone();
        macro_rules! make {
            ($t:ident) => {{
                let mut o = $t::new(options).with_linear_solver(solver);
                o.core.observer = observer;
                Box::new(o)
            }};
        }
        match self.kind {
            OptimizerKind::GaussNewton => make!(GaussNewton),
            OptimizerKind::LevenbergMarquardt => make!(LevenbergMarquardt),
            OptimizerKind::Dogleg => make!(Dogleg),
        }
    }
}

impl Summary {
    /// One summary of several solves of the same problem in a row (the rounds of graduated
    /// non-convexity, a staged solve): the first's start, `last`'s end, every iteration
    /// (renumbered from 1) and the sums of the times. `None` for no summaries.
    pub fn merge(summaries: &[Summary], last: usize) -> Option<Summary> {
        let first = summaries.first()?;
        let mut merged = summaries.get(last)?.clone();
        merged.initial_cost = first.initial_cost;
        merged.initial_chi2 = first.initial_chi2;
        merged.iterations = summaries
            .iter()
            .flat_map(|s| s.iterations.iter().cloned())
            .enumerate()
            .map(|(i, mut r)| {
                r.iteration = i + 1;
                r
            })
            .collect();
        merged.setup_seconds = summaries.iter().map(|s| s.setup_seconds).sum();
        merged.total_seconds = summaries.iter().map(|s| s.total_seconds).sum();
        Some(merged)
    }
}

/// Gauss-Newton: δ = −H⁻¹g, every step accepted. Fast near a good solution; fails on an
/// indefinite or singular system (gauge freedom), which Levenberg-Marquardt damps.
pub struct GaussNewton {
    core: Core,
}

impl Default for GaussNewton {
    fn default() -> Self {
        Self::new(Options::default())
    }
}

impl GaussNewton {
    const NAME: &'static str = "Gauss-Newton";

    /// A Gauss-Newton optimiser with `options`.
    pub fn new(options: Options) -> Self {
        Self {
            core: Core::new(options),
        }
    }

    fn settings(&self) {}

    fn iterate(_: (), run: &mut Run<'_>) -> Result<Termination, Error> {
        let zero = vec![0.0; run.structure.h.n];
        for iteration in 1..=run.options.max_iterations {
            let gradient_norm = run.gradient_norm();
            if gradient_norm <= run.options.gradient_tolerance {
                return Ok(Termination::GradientTolerance);
            }
            let (delta, solve_seconds) = run.solve(&zero);
            let delta = delta.map_err(|e| run.indefinite(e))?;
            let step_norm = norm(&delta);
            if run.step_small(&delta) {
                return Ok(Termination::ParameterTolerance);
            }
            let old = run.current.cost;
            run.propose(&delta);
            let new = run.accept()?.cost;
            let record = IterationRecord {
                iteration,
                cost: new,
                cost_change: new - old,
                step_norm,
                gradient_norm,
                damping: 0.0,
                accepted: true,
                linearize_seconds: run.take_lin_seconds(),
                solve_seconds,
            };
            if let Some(t) = run.record(record).or_else(|| run.converged(old, new)) {
                return Ok(t);
            }
        }
        Ok(Termination::MaxIterations)
    }
}

optimizer_common!(GaussNewton);

/// Levenberg-Marquardt: (H + λD) δ = −g with the gain-ratio update of λ from Nielsen (1999),
/// "Damping parameter in Marquardt's method", IMM-REP-1999-05: on success
/// λ ← λ max(1/10, 1 − (2ρ − 1)³), ν ← 2; on failure λ ← λν, ν ← 2ν. Nielsen bounds the
/// decrease by 1/3; 1/10 measured fewer iterations on the standard pose graphs.
///
/// **Gauss-Newton first.** By default λ starts at 0, so the first step is the Gauss-Newton
/// step, and λ returns to 0 once it has decayed below `collapse_lambda`. Only a step that
/// fails (the cost rises, or H is not positive definite) turns the damping on, at
/// `fallback_lambda`. A well-posed problem therefore takes Gauss-Newton's iterations and
/// pays no extra solve, and a hard one keeps Levenberg-Marquardt's safeguard. Measured on the
/// shared pose graphs and synthetic graphs with weakly informed chains: the damped
/// strategy with λ₀ = 1e-6 took 7–16 iterations where Gauss-Newton took 4–8 (parking-garage
/// 8 → 4, ringCity 16 → 8), reaching the same χ². When λ = 0 fails because H is singular
/// (gauge freedom), the damping never collapses again in that run, so each iteration solves
/// once. Set `initial_lambda` > 0 for the classic behaviour.
///
/// **Non-monotone Gauss-Newton steps.** An undamped step is accepted when its cost is below
/// the largest of the costs before the last four accepted steps, not only below the current
/// one: the non-monotone rule of Grippo, Lampariello & Lucidi (1986), "A nonmonotone line
/// search technique for Newton's method", SIAM J. Numer. Anal. 23(4), which Ceres offers as
/// `use_nonmonotonic_steps` (Conn, Gould & Toint 2000, "Trust-Region Methods", §10.1). On
/// City10000 from its vertices the third Gauss-Newton step raises χ² by 6 % and the next one
/// lowers it 300-fold; rejecting it cost three damped iterations (10 instead of 7). Damped
/// steps must lower the cost.
///
/// With `marquardt_scaling` (the default) D = diag(H) clamped to [1e-6, 1e32], as Ceres does;
/// without it D = I and λ is relative to max Hᵢᵢ. A rejected step changes only the diagonal,
/// so it costs a numeric refactorisation and no new symbolic analysis. Every trial point is
/// evaluated with its Jacobians, so an accepted step needs no second evaluation.
pub struct LevenbergMarquardt {
    core: Core,
    /// λ₀, relative to D. Default 0: start with Gauss-Newton steps.
    pub initial_lambda: f64,
    /// λ after a failed step taken with λ = 0. Default 1e-4 (Ceres' initial trust region
    /// radius of 1e4 is λ = 1e-4).
    pub fallback_lambda: f64,
    /// After a successful step, λ below this becomes 0 (Gauss-Newton). Default 1e-7; 0
    /// keeps the damping on for good.
    pub collapse_lambda: f64,
    /// Scale the damping by diag(H). Default true.
    pub marquardt_scaling: bool,
}

impl Default for LevenbergMarquardt {
    fn default() -> Self {
        Self::new(Options::default())
    }
}

/// The damping settings of one Levenberg-Marquardt run.
#[derive(Clone, Copy)]
struct Damping {
    initial: f64,
    fallback: f64,
    collapse: f64,
    marquardt: bool,
}

impl LevenbergMarquardt {
    const NAME: &'static str = "Levenberg-Marquardt";
    const MAX_LAMBDA: f64 = 1e32;

    /// A Levenberg-Marquardt optimiser with `options`.
    pub fn new(options: Options) -> Self {
        Self {
            core: Core::new(options),
            initial_lambda: 0.0,
            fallback_lambda: 1e-4,
            collapse_lambda: 1e-7,
            marquardt_scaling: true,
        }
    }

    fn settings(&self) -> Damping {
        Damping {
            initial: self.initial_lambda.max(0.0),
            fallback: self.fallback_lambda.max(f64::MIN_POSITIVE),
            collapse: self.collapse_lambda.max(0.0),
            marquardt: self.marquardt_scaling,
        }
    }

    fn iterate(settings: Damping, run: &mut Run<'_>) -> Result<Termination, Error> {
        let n = run.structure.h.n;
        let mut scale = if settings.marquardt {
            diag_of(run)
        } else {
            vec![scale_max(&diag_of(run)); n]
        };
        let mut schedule = Schedule::new(&settings);
        let mut damping = vec![0.0; n];
        let mut recent = RecentCosts::default();
        for iteration in 1..=run.options.max_iterations {
            let gradient_norm = run.gradient_norm();
            if gradient_norm <= run.options.gradient_tolerance {
                return Ok(Termination::GradientTolerance);
            }
            let lambda = schedule.lambda;
            for (d, s) in damping.iter_mut().zip(&scale) {
                *d = lambda * s;
            }
            let (delta, solve_seconds) = run.solve(&damping);
            let mut record = IterationRecord {
                iteration,
                cost: run.current.cost,
                cost_change: 0.0,
                step_norm: 0.0,
                gradient_norm,
                damping: lambda,
                accepted: false,
                linearize_seconds: 0.0,
                solve_seconds,
            };
            let outcome = match delta {
                Ok(delta) => {
                    record.step_norm = norm(&delta);
                    if run.step_small(&delta) {
                        return Ok(Termination::ParameterTolerance);
                    }
                    let predicted = run.predicted(&delta);
                    run.trial_with_jacobians(&delta)?.map(|e| (e, predicted))
                }
                Err(LinearSolverError::NotPositiveDefinite { .. }) => {
                    if lambda == 0.0 {
                        schedule.floor = settings.fallback;
                    }
                    None
                }
                Err(e) => return Err(run.indefinite(e)),
            };
            let old = run.current.cost;
            let mut stop = None;
            // A Gauss-Newton step may raise the cost for a while (non-monotone acceptance).
            let reference = recent.reference(old);
            match outcome {
                Some((e, predicted))
                    if predicted > 0.0
                        && (old - e.cost > 0.0 || (lambda == 0.0 && e.cost < reference)) =>
                {
                    let rho = (old - e.cost) / predicted;
                    recent.push(old);
                    let new = run.accept_evaluated(e)?.cost;
                    schedule.accepted(rho, &settings);
                    if settings.marquardt {
                        scale = diag_of(run);
                    }
                    record.accepted = true;
                    record.cost = new;
                    record.cost_change = new - old;
                    stop = run.converged(old, new);
                }
                other => {
                    record.cost_change = other.map_or(0.0, |(e, _)| e.cost - old);
                    if schedule.rejected(&settings) > Self::MAX_LAMBDA {
                        stop = Some(Termination::NoProgress);
                    }
                }
            }
            record.linearize_seconds = run.take_lin_seconds();
            if let Some(t) = run.record(record).or(stop) {
                return Ok(t);
            }
        }
        Ok(Termination::MaxIterations)
    }
}

/// The costs before the last accepted steps, for the non-monotone acceptance of
/// Gauss-Newton steps (Grippo, Lampariello & Lucidi 1986) in [`LevenbergMarquardt`] and
/// [`Dogleg`].
#[derive(Default)]
struct RecentCosts(Vec<f64>);

impl RecentCosts {
    /// How many earlier costs a Gauss-Newton step may be measured against.
    const WINDOW: usize = 4;

    /// The cost a Gauss-Newton step from `current` must stay below: the largest of `current`
    /// and the remembered costs.
    fn reference(&self, current: f64) -> f64 {
        self.0.iter().fold(current, |m, c| m.max(*c))
    }

    /// Remembers the cost before an accepted step, forgetting the oldest beyond the window.
    fn push(&mut self, cost: f64) {
        if self.0.len() == Self::WINDOW {
            self.0.remove(0);
        }
        self.0.push(cost);
    }
}

/// The damping diagonal's scale: H's diagonal, clamped away from 0 and ∞.
fn diag_of(run: &Run<'_>) -> Vec<f64> {
    let h = &run.structure.h;
    h.diag
        .iter()
        .map(|&p| h.values[p].clamp(1e-6, 1e32))
        .collect()
}

/// Levenberg-Marquardt's λ over a run: after an accepted step with gain ratio ρ, λ is
/// multiplied by max(1/10, 1 − (2ρ − 1)³), and after a rejected one by ν, which doubles with
/// every rejection in a row (Madsen, Nielsen & Tingleff 2004, "Methods for non-linear least
/// squares problems", eq. 3.16, with a smallest factor of 1/10 instead of 1/3); λ drops to 0
/// (Gauss-Newton) below the collapse threshold unless a singular H set a floor.
struct Schedule {
    lambda: f64,
    /// Set once λ = 0 met a singular or indefinite H: from then on λ stays positive.
    floor: f64,
    nu: f64,
}

impl Schedule {
    fn new(settings: &Damping) -> Self {
        Self {
            lambda: settings.initial,
            floor: 0.0,
            nu: 2.0,
        }
    }

    fn accepted(&mut self, rho: f64, settings: &Damping) {
        self.lambda *= (1.0 / 10.0f64).max(1.0 - (2.0 * rho - 1.0).powi(3));
        if self.lambda < settings.collapse {
            self.lambda = 0.0;
        }
        self.lambda = self.lambda.max(self.floor);
        self.nu = 2.0;
    }

    /// Grows λ after a rejected step and returns it.
    fn rejected(&mut self, settings: &Damping) -> f64 {
        self.lambda = if self.lambda == 0.0 {
            settings.fallback
        } else {
            self.lambda * self.nu
        };
        self.nu *= 2.0;
        self.lambda
    }
}

optimizer_common!(LevenbergMarquardt);

/// The Gauss-Newton step, the Cauchy step, the scaling D and the solve time of one dogleg
/// linearisation.
type DoglegSteps = (Vec<f64>, Vec<f64>, Vec<f64>, f64);

/// Powell's dogleg trust-region method (Nocedal & Wright 2006, "Numerical Optimization",
/// §4.1), in the variables scaled by D = √diag(H) as Ceres does: the step is the Gauss-Newton
/// step when it lies inside the trust region ‖Dδ‖ ≤ Δ, else the steepest-descent (Cauchy) step
/// cut at Δ, else the point where the path between them leaves the region. A rejected step
/// reuses both steps and costs no solve.
///
/// **Non-monotone Gauss-Newton steps**, as in [`LevenbergMarquardt`]: a full Gauss-Newton
/// step (inside the region) is also accepted when its cost is below the largest of the costs
/// before the last four accepted steps, and the radius then stays. Switchable constraints on
/// City10000 with 1000 grouped outliers (`sextant corrupt --mode group --seed 1`) raise the
/// cost on every other Gauss-Newton step; the monotone rule rejected each, halved the radius
/// and crawled (100 iterations, 4.2 m off the optimum), the non-monotone one took 24, as
/// Gauss-Newton does.
pub struct Dogleg {
    core: Core,
    /// The initial radius Δ₀ in scaled variables. Default 1e4.
    pub initial_radius: f64,
}

impl Default for Dogleg {
    fn default() -> Self {
        Self::new(Options::default())
    }
}

impl Dogleg {
    const NAME: &'static str = "Dogleg";
    const MIN_RADIUS: f64 = 1e-32;
    const MAX_RADIUS: f64 = 1e16;

    /// A dogleg optimiser with `options`.
    pub fn new(options: Options) -> Self {
        Self {
            core: Core::new(options),
            initial_radius: 1e4,
        }
    }

    /// The Gauss-Newton step (damped by μD² only if H is not positive definite), the Cauchy
    /// step and the scaling D, with the seconds the solves took.
    fn steps(run: &mut Run<'_>) -> Result<DoglegSteps, Error> {
        let h = &run.structure.h;
        let d2: Vec<f64> = h
            .diag
            .iter()
            .map(|&p| h.values[p].clamp(1e-6, 1e32))
            .collect();
        let mut mu = 0.0;
        let mut seconds = 0.0;
        let gn = loop {
            let damping: Vec<f64> = d2.iter().map(|v| mu * v).collect();
            let (r, s) = run.solve(&damping);
            seconds += s;
            match r {
                Ok(x) => break x,
                Err(LinearSolverError::NotPositiveDefinite { .. }) if mu < 1e8 => {
                    mu = (mu * 10.0).max(1e-8);
                }
                Err(e) => return Err(run.indefinite(e)),
            }
        };
        // Steepest descent in y = Dδ: −α D⁻¹g with α = ‖D⁻¹g‖² / (D⁻²g)ᵀH(D⁻²g).
        let g = &run.structure.gradient;
        let dg: Vec<f64> = g.iter().zip(&d2).map(|(g, d)| g / d).collect();
        let num: f64 = g.iter().zip(&dg).map(|(a, b)| a * b).sum();
        let den = run.structure.quadratic_form(&dg);
        let alpha = if den > 0.0 { num / den } else { 0.0 };
        let cauchy: Vec<f64> = dg.iter().map(|v| -alpha * v).collect();
        let scale: Vec<f64> = d2.iter().map(|v| v.sqrt()).collect();
        Ok((gn, cauchy, scale, seconds))
    }

    fn settings(&self) -> f64 {
        self.initial_radius
    }

    fn iterate(initial_radius: f64, run: &mut Run<'_>) -> Result<Termination, Error> {
        let mut radius = initial_radius;
        let mut steps = None;
        let mut recent = RecentCosts::default();
        for iteration in 1..=run.options.max_iterations {
            let gradient_norm = run.gradient_norm();
            if gradient_norm <= run.options.gradient_tolerance {
                return Ok(Termination::GradientTolerance);
            }
            let mut solve_seconds = 0.0;
            if steps.is_none() {
                let (gn, cauchy, scale, s) = Self::steps(run)?;
                solve_seconds = s;
                steps = Some((gn, cauchy, scale));
            }
            let Some((gn, cauchy, scale)) = steps.as_ref() else {
                unreachable!("computed above")
            };
            let scaled = |v: &[f64]| {
                v.iter()
                    .zip(scale)
                    .map(|(a, d)| (a * d).powi(2))
                    .sum::<f64>()
                    .sqrt()
            };
            let (gn_norm, sd_norm) = (scaled(gn), scaled(cauchy));
            let full_step = gn_norm <= radius;
            let delta: Vec<f64> = if full_step {
                gn.clone()
            } else if sd_norm >= radius {
                cauchy.iter().map(|v| v * radius / sd_norm).collect()
            } else {
                // β with ‖a + β(b − a)‖ = Δ, a = D δ_sd, b = D δ_gn.
                let a: Vec<f64> = cauchy.iter().zip(scale).map(|(v, d)| v * d).collect();
                let ba: Vec<f64> = gn
                    .iter()
                    .zip(cauchy)
                    .zip(scale)
                    .map(|((g, c), d)| (g - c) * d)
                    .collect();
                let c: f64 = a.iter().zip(&ba).map(|(x, y)| x * y).sum();
                let bb: f64 = ba.iter().map(|v| v * v).sum();
                let aa: f64 = a.iter().map(|v| v * v).sum();
                let beta = (-c + (c * c + bb * (radius * radius - aa)).max(0.0).sqrt()) / bb;
                cauchy
                    .iter()
                    .zip(gn)
                    .map(|(c, g)| c + beta * (g - c))
                    .collect()
            };
            let step_norm = norm(&delta);
            if run.step_small(&delta) {
                return Ok(Termination::ParameterTolerance);
            }
            let scaled_norm = scaled(&delta);
            let predicted = run.predicted(&delta);
            let old = run.current.cost;
            let mut record = IterationRecord {
                iteration,
                cost: old,
                cost_change: 0.0,
                step_norm,
                gradient_norm,
                damping: radius,
                accepted: false,
                linearize_seconds: 0.0,
                solve_seconds,
            };
            let mut stop = None;
            let trial = run.trial_with_jacobians(&delta)?;
            let rho = match &trial {
                Some(e) if predicted > 0.0 => (old - e.cost) / predicted,
                _ => -1.0,
            };
            // A full Gauss-Newton step may raise the cost for a while (non-monotone
            // acceptance, as in Levenberg-Marquardt); the radius then stays as it is.
            let reference = recent.reference(old);
            let nonmonotone = matches!(&trial, Some(e) if full_step && rho <= 1e-3
                && predicted > 0.0 && e.cost < reference);
            match trial {
                Some(e) if rho > 1e-3 || nonmonotone => {
                    recent.push(old);
                    let new = run.accept_evaluated(e)?.cost;
                    steps = None;
                    record.accepted = true;
                    record.cost = new;
                    record.cost_change = new - old;
                    stop = run.converged(old, new);
                }
                other => record.cost_change = other.map_or(0.0, |e| e.cost - old),
            }
            if rho > 0.75 {
                radius = radius.max(3.0 * scaled_norm).min(Self::MAX_RADIUS);
            } else if rho < 0.25 && !nonmonotone {
                radius = 0.5 * radius.min(scaled_norm);
                if radius < Self::MIN_RADIUS {
                    stop = stop.or(Some(Termination::NoProgress));
                }
            }
            record.linearize_seconds = run.take_lin_seconds();
            if let Some(t) = run.record(record).or(stop) {
                return Ok(t);
            }
        }
        Ok(Termination::MaxIterations)
    }
}

optimizer_common!(Dogleg);

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn scale_max(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(*x))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

    use nalgebra::{SVector, Vector2};
    use sextant_manifolds::{Real, lit};

    use std::sync::Arc;

    use super::*;
    use crate::linear::SparseSystem;
    use crate::symbols::X;
    use crate::{AutoDiff, NoiseModel, Residual};

    /// b − a − d: a step d from a to b in the plane.
    struct Step(Vector2<f64>);
    impl Residual<4, 2> for Step {
        type Vars = (Vector2<f64>, Vector2<f64>);
        fn residual<T: Real>(&self, (a, b): (Vector2<T>, Vector2<T>)) -> SVector<T, 2> {
            b - a - Vector2::new(lit(self.0.x), lit(self.0.y))
        }
    }

    /// x − z.
    struct At(Vector2<f64>);
    impl Residual<2, 2> for At {
        type Vars = (Vector2<f64>,);
        fn residual<T: Real>(&self, (x,): (Vector2<T>,)) -> SVector<T, 2> {
            x - Vector2::new(lit(self.0.x), lit(self.0.y))
        }
    }

    /// A chain of `n` points with unit steps from a prior on the first, all starting at 0, and
    /// `weak` closures from point 10 to later points whose information is 3e-6 of a step's:
    /// each is far below the 1e-5 share of a weak coupling, but the first step moves both
    /// their ends by up to 200 m, and the couplings' part of that, which an unrefined pruned
    /// step misses, moves the chain's end by more than 1e-5 m.
    fn chain(n: usize, weak: usize) -> Problem {
        let mut p = Problem::new();
        for i in 0..n {
            p.add_variable(X(i as u64), Vector2::new(0.0, 0.0));
        }
        p.add_factor(
            AutoDiff::new([X(0)], At(Vector2::zeros())),
            NoiseModel::unit(2),
        )
        .unwrap();
        for i in 1..n {
            let step = Step(Vector2::new(1.0, 0.0));
            p.add_factor(
                AutoDiff::new([X(i as u64 - 1), X(i as u64)], step),
                NoiseModel::unit(2),
            )
            .unwrap();
        }
        let closure = NoiseModel::isotropic(2, 10f64.powf(2.75)).unwrap();
        for k in 0..weak {
            let j = n - 1 - k * 7;
            // The closures say the chain is 1 m shorter than its steps.
            let z = Step(Vector2::new(j as f64 - 11.0, 0.0));
            p.add_factor(AutoDiff::new([X(10), X(j as u64)], z), closure.clone())
                .unwrap();
        }
        p
    }

    /// The solution of the full system by Cholesky, and whether any block was left out.
    fn solve_with(p: &Problem, weak: f64, refined: bool) -> (Vec<f64>, usize, usize) {
        let mut s = Structure::new(p, false).unwrap();
        s.linearize(p, RobustMode::Triggs).unwrap();
        let entries = s.h.values.len();
        assert!(s.prune(weak, false).unwrap() == (weak > 0.0));
        let mut solver = SparseCholesky::default();
        solver.analyze(&s.h, None).unwrap();
        let rhs: Vec<f64> = s.gradient.iter().map(|v| -v).collect();
        let mut x = vec![0.0; rhs.len()];
        let zero = vec![0.0; rhs.len()];
        solver.solve(&s.h, None, &zero, &rhs, &mut x).unwrap();
        if refined && s.has_weak() {
            assert!(
                refine(&s, &mut solver, &zero, &rhs, &mut x)
                    .unwrap()
                    .is_some()
            );
        }
        (x, entries - s.h.values.len(), s.weak_blocks_len())
    }

    fn max_diff(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
    }

    #[test]
    fn pruned_products_equal_the_full_ones() {
        let p = chain(200, 20);
        let mut full = Structure::new(&p, false).unwrap();
        full.linearize(&p, RobustMode::Triggs).unwrap();
        let mut pruned = Structure::new(&p, false).unwrap();
        pruned.linearize(&p, RobustMode::Triggs).unwrap();
        assert!(pruned.prune(1e-5, false).unwrap());
        assert_eq!(pruned.weak_blocks_len(), 20);
        assert!(pruned.h.values.len() < full.h.values.len());
        assert_eq!(pruned.gradient, full.gradient);
        let v: Vec<f64> = (0..full.h.n)
            .map(|i| ((i * 37) % 11) as f64 - 5.0)
            .collect();
        let (mut a, mut b) = (vec![0.0; v.len()], vec![0.0; v.len()]);
        full.mul_vec(&v, &mut a);
        pruned.mul_vec(&v, &mut b);
        assert!(max_diff(&a, &b) < 1e-12, "{}", max_diff(&a, &b));
        let (qa, qb) = (full.quadratic_form(&v), pruned.quadratic_form(&v));
        assert!((qa - qb).abs() < 1e-12 * qa.abs(), "{qa} {qb}");
        // Strong again: everything back in H's pattern.
        assert!(pruned.prune(0.0, false).unwrap());
        assert_eq!(pruned.h.values.len(), full.h.values.len());
        assert!(!pruned.has_weak());
    }

    #[test]
    fn refined_step_is_the_full_step() {
        let p = chain(200, 20);
        let (full, _, none) = solve_with(&p, 0.0, false);
        assert_eq!(none, 0);
        let (refined, saved, weak) = solve_with(&p, 1e-5, true);
        assert!(weak == 20 && saved > 0);
        let (unrefined, _, _) = solve_with(&p, 1e-5, false);
        // The test can fail: without the refinement the step misses the closures' pull.
        assert!(
            max_diff(&full, &unrefined) > 1e-5,
            "{}",
            max_diff(&full, &unrefined)
        );
        assert!(
            max_diff(&full, &refined) < 1e-9,
            "{}",
            max_diff(&full, &refined)
        );
    }

    #[test]
    fn optimisers_reach_the_same_point_with_and_without_pruning() {
        fn make(kind: usize, o: Options) -> Box<dyn Optimizer> {
            match kind {
                0 => Box::new(GaussNewton::new(o)),
                1 => Box::new(LevenbergMarquardt::new(o)),
                _ => Box::new(Dogleg::new(o)),
            }
        }
        for kind in 0..3 {
            let mut end = Vec::new();
            for weak in [0.0, 1e-5] {
                let mut p = chain(200, 20);
                let options = Options {
                    weak_coupling: weak,
                    ..Options::default()
                };
                let s = make(kind, options).optimize(&mut p).unwrap();
                assert!(s.termination.converged(), "{s}");
                end.push(p.values.get::<Vector2<f64>>(X(199)).unwrap().x);
            }
            assert!((end[0] - end[1]).abs() < 1e-9, "{end:?}");
        }
    }

    /// ρ(s) = w s: a constant weight, as the refit gives the edges it leaves out.
    #[derive(Debug)]
    struct Weight(f64);
    impl crate::RobustKernel for Weight {
        fn evaluate(&self, s: f64) -> [f64; 3] {
            [self.0 * s, self.0, 0.0]
        }
    }

    /// A sparse Cholesky that records the largest factor it analysed, and counts the full
    /// factor without analysing it only when `count`.
    struct Recording {
        inner: SparseCholesky,
        count: bool,
        largest: Arc<std::sync::atomic::AtomicUsize>,
    }

    impl LinearSolver for Recording {
        fn name(&self) -> &'static str {
            "recording"
        }
        fn analyze(
            &mut self,
            h: &SparseSystem,
            j: Option<&crate::linear::JacobianSystem>,
        ) -> Result<(), LinearSolverError> {
            self.inner.analyze(h, j)?;
            let len = self.inner.factor_len().unwrap_or(0);
            self.largest
                .fetch_max(len, std::sync::atomic::Ordering::Relaxed);
            Ok(())
        }
        fn factor_len(&self) -> Option<usize> {
            self.inner.factor_len()
        }
        fn factor_len_of(&self, h: &SparseSystem) -> Option<usize> {
            self.count.then(|| self.inner.factor_len_of(h)).flatten()
        }
        fn solves_again(&self) -> bool {
            true
        }
        fn solve_again(&mut self, rhs: &mut [f64]) -> Result<(), LinearSolverError> {
            self.inner.solve_again(rhs)
        }
        fn solve(
            &mut self,
            h: &SparseSystem,
            j: Option<&crate::linear::JacobianSystem>,
            damping: &[f64],
            rhs: &[f64],
            x: &mut [f64],
        ) -> Result<(), LinearSolverError> {
            self.inner.solve(h, j, damping, rhs, x)
        }
    }

    #[test]
    fn the_full_pattern_of_a_robust_problem_is_not_analysed_when_its_weak_blocks_go() {
        let (mut end, mut largest) = (Vec::new(), Vec::new());
        for count in [false, true] {
            // Outliers between poses far apart, scaled to nothing: their fill is the costly
            // part of the full factor.
            let mut p = chain(200, 0);
            let kernel: Arc<dyn crate::RobustKernel> = Arc::new(Weight(1e-9));
            for k in 0..40u64 {
                let (a, b) = ((k * 37) % 200, (k * 101 + 50) % 200);
                let z = Step(Vector2::new(b as f64 - a as f64 + 5.0, 0.0));
                let factor = Box::new(AutoDiff::new([X(a), X(b)], z));
                p.add_entry(factor, NoiseModel::unit(2), Some(kernel.clone()))
                    .unwrap();
            }
            let record = Arc::new(std::sync::atomic::AtomicUsize::new(0));
            let solver = Recording {
                inner: SparseCholesky::default(),
                count,
                largest: Arc::clone(&record),
            };
            let s = LevenbergMarquardt::new(Options::default())
                .with_linear_solver(Box::new(solver))
                .optimize(&mut p)
                .unwrap();
            assert!(s.termination.converged(), "{s}");
            end.push(p.values.get::<Vector2<f64>>(X(199)).unwrap().x);
            largest.push(record.load(std::sync::atomic::Ordering::Relaxed));
        }
        assert!((end[0] - end[1]).abs() < 1e-9, "{end:?}");
        // Counted, the closures' fill is never analysed.
        assert!(3 * largest[1] < 2 * largest[0], "{largest:?}");
    }
}
