//! Dense Cholesky for small problems.

use std::fmt;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt;
use faer::linalg::cholesky::llt::factor::{LltError, LltRegularization};
use faer::{Conj, MatMut, MatRef, Par};

use super::cholesky::{check_damping, check_rhs, check_system, scratch};
use super::{JacobianSystem, LinearSolver, LinearSolverError, SparseSystem};

/// Dense Cholesky factorisation of H + diag(d), for small problems (up to a few hundred
/// unknowns), where the sparse machinery costs more than it saves.
///
/// It expands the lower triangle into a preallocated column-major n × n buffer (n² values of
/// memory, n³/3 flops per solve) and factorises it in place with faer's dense LLᵀ, without
/// reordering, so a failing pivot is reported as
/// [`LinearSolverError::NotPositiveDefinite`] with its exact column.
pub struct DenseCholesky {
    n: usize,
    /// Column-major n × n; the lower triangle holds L after a successful factorisation.
    a: Vec<f64>,
    mem: MemBuffer,
    mem_rhs_cols: usize,
    factored: bool,
}

impl fmt::Debug for DenseCholesky {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DenseCholesky")
            .field("n", &self.n)
            .field("factored", &self.factored)
            .finish_non_exhaustive()
    }
}

impl Default for DenseCholesky {
    fn default() -> Self {
        Self::new()
    }
}

impl DenseCholesky {
    /// A solver with no storage yet; [`analyze`](LinearSolver::analyze) allocates it.
    pub fn new() -> Self {
        Self {
            n: 0,
            a: Vec::new(),
            mem: MemBuffer::new(StackReq::EMPTY),
            mem_rhs_cols: 0,
            factored: false,
        }
    }

    fn scratch_req(n: usize, rhs_cols: usize) -> StackReq {
        StackReq::any_of(&[
            llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default()),
            llt::solve::solve_in_place_scratch::<f64>(n, rhs_cols, Par::Seq),
        ])
    }

    /// Factorises H + diag(`damping`) (`damping` empty for none) and keeps the factor for
    /// [`solve_factored`](Self::solve_factored).
    ///
    /// # Errors
    /// [`LinearSolverError::NotPositiveDefinite`] with the failing column;
    /// [`LinearSolverError::Invalid`] if `h` is malformed or its size differs from the
    /// analysed one.
    pub fn factorize(
        &mut self,
        h: &SparseSystem,
        damping: &[f64],
    ) -> Result<(), LinearSolverError> {
        self.factored = false;
        // Only the size is analysed, so any valid pattern of that size is accepted.
        check_system(h)?;
        let n = self.n;
        if h.n != n || self.a.len() != n * n {
            return Err(LinearSolverError::Invalid(format!(
                "the system has n = {}, but the solver was analysed for n = {n}",
                h.n
            )));
        }
        check_damping(n, damping)?;
        self.a.fill(0.0);
        for j in 0..n {
            for p in h.col_ptr[j]..h.col_ptr[j + 1] {
                self.a[j * n + h.row_idx[p]] = h.values[p];
            }
        }
        for (j, d) in damping.iter().enumerate() {
            self.a[j * n + j] += d;
        }
        self.factor_in_place()
    }

    /// For a caller that assembles the matrix itself (the dense Schur complement): sizes the
    /// scratch for n × n and keeps no matrix of its own (see
    /// [`factorize_swapped`](Self::factorize_swapped)).
    pub(super) fn prepare(&mut self, n: usize) -> Result<(), LinearSolverError> {
        self.factored = false;
        self.n = n;
        self.a = Vec::new();
        self.mem = scratch(Self::scratch_req(n, 1))?;
        self.mem_rhs_cols = 1;
        Ok(())
    }

    /// Factorises the column-major n × n matrix `a` (its lower triangle) where it is, by
    /// swapping it in as the solver's matrix; `a` receives the solver's previous buffer.
    /// [`release`](Self::release) swaps it back out: one n × n buffer instead of a copy.
    ///
    /// # Errors
    /// As [`factorize`](Self::factorize); `a` must have n² entries.
    pub(super) fn factorize_swapped(&mut self, a: &mut Vec<f64>) -> Result<(), LinearSolverError> {
        self.factored = false;
        if Some(a.len()) != self.n.checked_mul(self.n) {
            return Err(LinearSolverError::Invalid(format!(
                "the matrix has {} entries, expected n² for n = {}",
                a.len(),
                self.n
            )));
        }
        std::mem::swap(&mut self.a, a);
        self.factor_in_place()
    }

    /// Swaps the buffer given to [`factorize_swapped`](Self::factorize_swapped) back into
    /// `a` (the factor is gone with it).
    pub(super) fn release(&mut self, a: &mut Vec<f64>) {
        std::mem::swap(&mut self.a, a);
        self.factored = false;
    }

    /// LLᵀ of `a` in place.
    fn factor_in_place(&mut self) -> Result<(), LinearSolverError> {
        let n = self.n;
        let a = MatMut::from_column_major_slice_mut(&mut self.a, n, n);
        llt::factor::cholesky_in_place(
            a,
            LltRegularization::default(),
            Par::Seq,
            MemStack::new(&mut self.mem),
            Default::default(),
        )
        .map_err(|LltError::NonPositivePivot { index }| {
            LinearSolverError::NotPositiveDefinite { column: index }
        })?;
        self.factored = true;
        Ok(())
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
        let n = self.n;
        if !self.factored {
            return Err(LinearSolverError::Invalid(
                "no successful factorisation to solve with".into(),
            ));
        }
        if Some(rhs.len()) != n.checked_mul(ncols) {
            return Err(LinearSolverError::Invalid(format!(
                "rhs has length {}, expected n × ncols = {n} × {ncols}",
                rhs.len()
            )));
        }
        if ncols > self.mem_rhs_cols {
            self.mem = scratch(Self::scratch_req(n, ncols))?;
            self.mem_rhs_cols = ncols;
        }
        llt::solve::solve_in_place_with_conj(
            MatRef::from_column_major_slice(&self.a, n, n),
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, n, ncols),
            Par::Seq,
            MemStack::new(&mut self.mem),
        );
        Ok(())
    }
}

impl LinearSolver for DenseCholesky {
    fn name(&self) -> &'static str {
        "dense-cholesky"
    }

    fn analyze(
        &mut self,
        h: &SparseSystem,
        _j: Option<&JacobianSystem>,
    ) -> Result<(), LinearSolverError> {
        self.factored = false;
        check_system(h)?;
        let n = h.n;
        let len = n.checked_mul(n).ok_or_else(|| {
            LinearSolverError::Invalid(format!("n = {n} is too large for a dense matrix"))
        })?;
        self.n = n;
        self.a = vec![0.0; len];
        self.mem = scratch(Self::scratch_req(n, 1))?;
        self.mem_rhs_cols = 1;
        Ok(())
    }

    fn solve(
        &mut self,
        h: &SparseSystem,
        _j: Option<&JacobianSystem>,
        damping: &[f64],
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        check_rhs(h.n, rhs, x)?;
        self.factorize(h, damping)?;
        x.copy_from_slice(rhs);
        self.solve_factored(x, 1)
    }
}
