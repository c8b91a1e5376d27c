//! Sparse QR on the (damped) Jacobian, avoiding the squared condition number of JᵀJ.

use std::fmt;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::qr::{QrSymbolicParams, SymbolicQr, factorize_symbolic_qr};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, MatMut, Par};

use super::cholesky::{check_compressed_columns, check_damping, faer_error, scratch};
use super::{JacobianSystem, LinearSolver, LinearSolverError, SparseSystem};

/// Sparse QR least-squares solver working on the whitened Jacobian instead of the normal
/// equations, with faer (COLAMD column ordering, simplicial or supernodal Householder QR).
///
/// Each [`solve`](LinearSolver::solve) returns x = argmin ‖[J; diag(√d)] x + [r; 0]‖², i.e.
/// the solution of (JᵀJ + diag(d)) x = −Jᵀr, computed without forming JᵀJ, so its accuracy
/// depends on cond(J) rather than cond(J)². The `rhs` argument is therefore ignored (the
/// trait allows this for solvers that [need the Jacobian](LinearSolver::needs_jacobian)):
/// the right-hand side is always −Jᵀr from the [`JacobianSystem`]. H is not read either.
///
/// The n damping rows diag(√d) are part of the analysed pattern whether or not the damping
/// is zero (a zero row changes neither R nor the solution), so the augmented pattern, and
/// hence the symbolic factorisation, stays the same across LM iterations; it also keeps the
/// matrix at least as tall as wide, so an under-determined J can be solved once damped. The
/// symbolic analysis is done once in [`analyze`](LinearSolver::analyze); each solve
/// refactorises numerically into preallocated buffers.
///
/// A rank-deficient undamped J gives non-finite entries in x; they are reported as
/// [`LinearSolverError::Singular`] with the first such column (a best-effort location: QR
/// without pivoting does not say which column is dependent).
pub struct SparseQr {
    par: Par,
    m: usize,
    n: usize,
    /// The analysed Jacobian pattern, to check later Jacobians against.
    j_col_ptr: Vec<usize>,
    j_row_idx: Vec<usize>,
    /// Pattern of [J; I], with the identity rows at m..m + n.
    augmented: Option<SymbolicSparseColMat<usize>>,
    augmented_values: Vec<f64>,
    symbolic: Option<SymbolicQr<usize>>,
    qr_indices: Vec<usize>,
    qr_values: Vec<f64>,
    /// [−r; 0] on entry to the solve, x in its first n entries after it.
    rhs: Vec<f64>,
    mem: MemBuffer,
}

impl fmt::Debug for SparseQr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SparseQr")
            .field("par", &self.par)
            .field("m", &self.m)
            .field("n", &self.n)
            .field("analysed", &self.symbolic.is_some())
            .finish_non_exhaustive()
    }
}

impl Default for SparseQr {
    fn default() -> Self {
        Self::new()
    }
}

/// Checks the invariants documented on [`JacobianSystem`].
fn check_jacobian(j: &JacobianSystem) -> Result<(), LinearSolverError> {
    let (m, n) = (j.m, j.n);
    let invalid = |msg: String| Err(LinearSolverError::Invalid(msg));
    check_compressed_columns("Jacobian ", n, &j.col_ptr, &j.row_idx, &j.values)?;
    if j.residual.len() != m {
        return invalid(format!(
            "residual has length {}, expected m = {m}",
            j.residual.len()
        ));
    }
    for c in 0..n {
        let (start, end) = (j.col_ptr[c], j.col_ptr[c + 1]);
        let rows = &j.row_idx[start..end];
        if rows.windows(2).any(|w| w[0] >= w[1]) || rows.last().is_some_and(|&i| i >= m) {
            return invalid(format!(
                "Jacobian column {c} has unsorted, repeated or out-of-range rows"
            ));
        }
    }
    Ok(())
}

impl SparseQr {
    /// A sequential ([`Par::Seq`]) solver.
    pub fn new() -> Self {
        Self {
            par: Par::Seq,
            m: 0,
            n: 0,
            j_col_ptr: Vec::new(),
            j_row_idx: Vec::new(),
            augmented: None,
            augmented_values: Vec::new(),
            symbolic: None,
            qr_indices: Vec::new(),
            qr_values: Vec::new(),
            rhs: Vec::new(),
            mem: MemBuffer::new(StackReq::EMPTY),
        }
    }

    /// Sets faer's parallelism for the numeric factorisation and solve; the default is
    /// [`Par::Seq`]. Takes effect at the next [`analyze`](LinearSolver::analyze).
    #[must_use]
    pub fn with_parallelism(mut self, par: Par) -> Self {
        self.par = par;
        self.symbolic = None;
        self
    }

    /// The parallelism in use.
    pub fn parallelism(&self) -> Par {
        self.par
    }
}

impl LinearSolver for SparseQr {
    fn name(&self) -> &'static str {
        "sparse-qr"
    }

    fn needs_jacobian(&self) -> bool {
        true
    }

    fn analyze(
        &mut self,
        _h: &SparseSystem,
        j: Option<&JacobianSystem>,
    ) -> Result<(), LinearSolverError> {
        self.symbolic = None;
        self.augmented = None;
        let j = j.ok_or_else(|| {
            LinearSolverError::Invalid("sparse QR needs the Jacobian, but none was given".into())
        })?;
        check_jacobian(j)?;
        let (m, n) = (j.m, j.n);
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::with_capacity(j.row_idx.len() + n);
        col_ptr.push(0);
        for c in 0..n {
            row_idx.extend_from_slice(&j.row_idx[j.col_ptr[c]..j.col_ptr[c + 1]]);
            row_idx.push(m + c);
            col_ptr.push(row_idx.len());
        }
        let augmented = SymbolicSparseColMat::new_checked(m + n, n, col_ptr, None, row_idx);
        let params = QrSymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::AUTO,
            ..Default::default()
        };
        let symbolic = factorize_symbolic_qr(augmented.as_ref(), params).map_err(faer_error)?;
        self.mem = scratch(StackReq::any_of(&[
            symbolic.factorize_numeric_qr_scratch::<f64>(self.par, Default::default()),
            symbolic.solve_in_place_scratch::<f64>(1, self.par),
        ]))?;
        self.qr_indices = vec![0; symbolic.len_idx()];
        self.qr_values = vec![0.0; symbolic.len_val()];
        self.augmented_values = vec![0.0; augmented.row_idx().len()];
        self.rhs = vec![0.0; m + n];
        self.j_col_ptr = j.col_ptr.clone();
        self.j_row_idx = j.row_idx.clone();
        self.m = m;
        self.n = n;
        self.augmented = Some(augmented);
        self.symbolic = Some(symbolic);
        Ok(())
    }

    /// Ignores `h` and `rhs`; see the [type-level docs](SparseQr).
    fn solve(
        &mut self,
        _h: &SparseSystem,
        j: Option<&JacobianSystem>,
        damping: &[f64],
        _rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        let j = j.ok_or_else(|| {
            LinearSolverError::Invalid("sparse QR needs the Jacobian, but none was given".into())
        })?;
        let (Some(augmented), Some(symbolic)) = (&self.augmented, &self.symbolic) else {
            return Err(LinearSolverError::Invalid(
                "solve called before analyze".into(),
            ));
        };
        let (m, n) = (self.m, self.n);
        if j.m != m
            || j.n != n
            || j.col_ptr != self.j_col_ptr
            || j.row_idx != self.j_row_idx
            || j.values.len() != j.row_idx.len()
            || j.residual.len() != m
        {
            return Err(LinearSolverError::Invalid(
                "the Jacobian's pattern differs from the analysed one; call analyze again".into(),
            ));
        }
        if x.len() != n {
            return Err(LinearSolverError::Invalid(format!(
                "x has length {}, expected n = {n}",
                x.len()
            )));
        }
        check_damping(n, damping)?;
        if let Some(c) = damping.iter().position(|&d| d < 0.0) {
            return Err(LinearSolverError::Invalid(format!(
                "damping[{c}] = {} is negative, which QR cannot represent as √d",
                damping[c]
            )));
        }
        for (c, (src, &dst)) in j.col_ptr.windows(2).zip(augmented.col_ptr()).enumerate() {
            let len = src[1] - src[0];
            self.augmented_values[dst..dst + len].copy_from_slice(&j.values[src[0]..src[1]]);
            self.augmented_values[dst + len] = damping.get(c).map_or(0.0, |d| d.sqrt());
        }
        for (b, r) in self.rhs.iter_mut().zip(&j.residual) {
            *b = -r;
        }
        self.rhs[m..].fill(0.0);
        let qr = symbolic.factorize_numeric_qr::<f64>(
            &mut self.qr_indices,
            &mut self.qr_values,
            SparseColMatRef::new(augmented.as_ref(), &self.augmented_values),
            self.par,
            MemStack::new(&mut self.mem),
            Default::default(),
        );
        qr.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut self.rhs, m + n, 1),
            self.par,
            MemStack::new(&mut self.mem),
        );
        x.copy_from_slice(&self.rhs[..n]);
        if let Some(column) = x.iter().position(|v| !v.is_finite()) {
            return Err(LinearSolverError::Singular { column });
        }
        Ok(())
    }
}
