//! Sparse LDLᵀ on the same symbolic analysis as [`SparseCholesky`](super::SparseCholesky).

use faer::Par;

use super::cholesky::{Kind, Ordering, SymbolicFactor};
use super::{JacobianSystem, LinearSolver, LinearSolverError, SparseSystem};

/// Sparse LDLᵀ factorisation (H + diag(d)) = P L D Lᵀ Pᵀ with unit lower L and diagonal D,
/// with faer.
///
/// Unlike [`SparseCholesky`](super::SparseCholesky) it accepts symmetric indefinite matrices
/// (negative entries in D), e.g. for saddle-point systems or undamped Gauss-Newton on a
/// Hessian that is not positive definite. It does not pivot for stability: the elimination
/// order is the fill-reducing one, so only an exactly zero (or non-finite) pivot is detected,
/// and reported as [`LinearSolverError::Singular`] with the column in the original numbering;
/// a tiny pivot gives an inaccurate solution without an error. Analysis and buffers are
/// shared with the Cholesky solver: the pattern is analysed once and each solve refactorises
/// numerically into preallocated storage.
#[derive(Debug)]
pub struct SparseLdlt {
    ordering: Ordering,
    factor: SymbolicFactor,
}

impl Default for SparseLdlt {
    /// AMD ordering, sequential.
    fn default() -> Self {
        Self::new(Ordering::Amd)
    }
}

impl SparseLdlt {
    /// A solver that uses `ordering` and runs sequentially ([`Par::Seq`]).
    pub fn new(ordering: Ordering) -> Self {
        Self {
            ordering,
            factor: SymbolicFactor::new(Kind::Ldlt),
        }
    }

    /// Sets faer's parallelism for the numeric factorisation and solves; the default is
    /// [`Par::Seq`]. Takes effect at the next [`analyze`](LinearSolver::analyze).
    #[must_use]
    pub fn with_parallelism(mut self, par: Par) -> Self {
        self.factor.set_parallelism(par);
        self
    }

    /// The parallelism in use.
    pub fn parallelism(&self) -> Par {
        self.factor.parallelism()
    }

    /// The ordering in use.
    pub fn ordering(&self) -> &Ordering {
        &self.ordering
    }

    /// Factorises H + diag(`damping`) (`damping` empty for none) on the analysed pattern and
    /// keeps the factor for [`solve_factored`](Self::solve_factored).
    ///
    /// # Errors
    /// [`LinearSolverError::Singular`] on a zero pivot (original numbering);
    /// [`LinearSolverError::Invalid`] if [`analyze`](LinearSolver::analyze) was not called or
    /// `h`'s pattern differs from the analysed one.
    pub fn factorize(
        &mut self,
        h: &SparseSystem,
        damping: &[f64],
    ) -> Result<(), LinearSolverError> {
        self.factor.factorize(h, damping)
    }

    /// Solves with the last successful [`factorize`](Self::factorize) in place: `rhs` is the
    /// column-major n × `ncols` right-hand side on entry and the solution on return.
    ///
    /// # Errors
    /// [`LinearSolverError::Invalid`] if there is no successful factorisation or
    /// `rhs.len() != n * ncols`.
    pub fn solve_factored(
        &mut self,
        rhs: &mut [f64],
        ncols: usize,
    ) -> Result<(), LinearSolverError> {
        self.factor.solve_factored(rhs, ncols)
    }
}

impl LinearSolver for SparseLdlt {
    fn name(&self) -> &'static str {
        "sparse-ldlt"
    }

    fn analyze(
        &mut self,
        h: &SparseSystem,
        _j: Option<&JacobianSystem>,
    ) -> Result<(), LinearSolverError> {
        self.factor.analyze(h, &self.ordering)
    }

    fn solve(
        &mut self,
        h: &SparseSystem,
        _j: Option<&JacobianSystem>,
        damping: &[f64],
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        self.factor.solve(h, damping, rhs, x)
    }
}
