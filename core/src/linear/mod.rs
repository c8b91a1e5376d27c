//! Linear solvers for the normal equations (H + D) x = b of one optimiser iteration.
//!
//! The problem assembles the lower triangle of the Gauss-Newton Hessian H = JᵀJ (whitened,
//! robustified) into a [`SparseSystem`] whose pattern stays fixed while the problem's structure
//! does; solvers analyse the pattern once in [`LinearSolver::analyze`] and refactorise the values
//! in every [`LinearSolver::solve`]. A solver that works on the Jacobian itself (QR) asks for it
//! with [`LinearSolver::needs_jacobian`] and receives a [`JacobianSystem`] too. A solver that
//! eliminates blocks (the Schur solvers) names them in [`LinearSolver::split_blocks`], and
//! their couplings to the other blocks arrive as dense blocks in [`SparseSystem::split`]
//! instead of in the compressed columns: in bundle adjustment that is most of H, stored
//! without a row index per entry.

mod block;
mod cholesky;
mod dense;
mod ldlt;
mod pcg;
mod qr;
mod schur;

pub use cholesky::{Ordering, SparseCholesky};
pub use dense::DenseCholesky;
pub use ldlt::SparseLdlt;
pub use pcg::ConjugateGradient;
pub use qr::SparseQr;
pub use schur::{DenseSchur, IterativeSchur, SchurOrdering, SparseSchur};

/// The solvers by name, for programs that let the user choose. The Schur solvers eliminate
/// by [`SchurOrdering::Auto`] (landmarks next to poses, points next to cameras); a program
/// that names the blocks builds them itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LinearSolverKind {
    /// [`SparseCholesky`] with AMD (the default).
    #[default]
    Cholesky,
    /// [`SparseLdlt`].
    Ldlt,
    /// [`SparseQr`].
    Qr,
    /// [`DenseCholesky`].
    Dense,
    /// [`ConjugateGradient`].
    Pcg,
    /// [`DenseSchur`].
    DenseSchur,
    /// [`SparseSchur`].
    SparseSchur,
    /// [`IterativeSchur`].
    IterativeSchur,
}

impl LinearSolverKind {
    /// The solver, its factorisation run on `threads` threads where it can (0: rayon's pool,
    /// 1: sequential).
    pub fn build(self, threads: usize) -> Box<dyn LinearSolver> {
        let par = match threads {
            1 => faer::Par::Seq,
            n => faer::Par::rayon(n),
        };
        match self {
            Self::Cholesky => Box::new(SparseCholesky::default().with_parallelism(par)),
            Self::Ldlt => Box::new(SparseLdlt::default()),
            Self::Qr => Box::new(SparseQr::default()),
            Self::Dense => Box::new(DenseCholesky::default()),
            Self::Pcg => Box::new(ConjugateGradient::default()),
            Self::DenseSchur => Box::new(DenseSchur::default()),
            Self::SparseSchur => Box::new(SparseSchur::default()),
            Self::IterativeSchur => Box::new(IterativeSchur::default()),
        }
    }
}

/// The lower triangle (diagonal included) of a symmetric n × n matrix in compressed sparse
/// column form, partitioned into variable blocks.
///
/// Every diagonal entry is present in the pattern, even when its value is zero, so damping can
/// be added. Row indices within a column are sorted.
#[derive(Clone, Debug, Default)]
pub struct SparseSystem {
    /// The dimension n.
    pub n: usize,
    /// Column pointers (length n + 1).
    pub col_ptr: Vec<usize>,
    /// Row indices of the stored entries, sorted within each column, all ≥ the column.
    pub row_idx: Vec<usize>,
    /// The values of the stored entries.
    pub values: Vec<f64>,
    /// `diag[j]` is the index in `values` of entry (j, j).
    pub diag: Vec<usize>,
    /// Offsets of the variable blocks: block k spans `block_offsets[k]..block_offsets[k + 1]`.
    pub block_offsets: Vec<usize>,
    /// The off-diagonal blocks of the split blocks, kept outside the compressed columns
    /// (empty unless the solver asked for them with [`LinearSolver::split_blocks`]).
    pub split: SplitBlocks,
}

/// Off-diagonal blocks of H stored block by block instead of in the compressed columns: every
/// block H[p, e] between a *split* block e and another block p (itself not split), for the
/// solvers that eliminate the split blocks ([`DenseSchur`], [`SparseSchur`],
/// [`IterativeSchur`]).
///
/// In bundle adjustment these are the couplings W between points and cameras, most of H's
/// entries: stored as dense blocks they need no row index each (half of their memory in the
/// compressed columns), and a point's blocks are one contiguous slice that the Schur
/// solvers read in place.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SplitBlocks {
    /// The split blocks, increasing.
    pub blocks: Vec<usize>,
    /// Split block `blocks[k]`'s couplings are `ptr[k]..ptr[k + 1]` (length `blocks.len() + 1`
    /// when not empty).
    pub ptr: Vec<usize>,
    /// The other block p of each coupling, increasing within a split block.
    pub partners: Vec<usize>,
    /// Where each coupling's H[p, e] (dim(p) × dim(e), column-major) starts in `values`
    /// (length `partners.len() + 1`: the last entry is `values.len()`).
    pub starts: Vec<usize>,
    /// The blocks' values, one coupling after the other.
    pub values: Vec<f64>,
}

impl SplitBlocks {
    /// Whether no block is split.
    pub fn is_empty(&self) -> bool {
        self.blocks.is_empty()
    }

    /// The couplings: (split block e, other block p, H[p, e]'s values).
    pub fn couplings(&self) -> impl Iterator<Item = (usize, usize, &[f64])> + '_ {
        self.blocks.iter().enumerate().flat_map(move |(k, &e)| {
            (self.ptr[k]..self.ptr[k + 1]).map(move |c| {
                (
                    e,
                    self.partners[c],
                    &self.values[self.starts[c]..self.starts[c + 1]],
                )
            })
        })
    }
}

/// The block structure of a problem's H, for [`LinearSolver::split_blocks`]: the blocks'
/// dimensions and, for every block b, the blocks a > b that share a factor with it.
#[derive(Clone, Copy, Debug)]
pub struct BlockPattern<'a> {
    /// The tangent dimension of each block.
    pub dims: &'a [usize],
    /// `below[b]`: the blocks a > b with an entry H[a, b], increasing.
    pub below: &'a [Vec<usize>],
}

impl SparseSystem {
    /// y = A x for the symmetric matrix whose lower triangle this is.
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        y.iter_mut().for_each(|v| *v = 0.0);
        for j in 0..self.n {
            for p in self.col_ptr[j]..self.col_ptr[j + 1] {
                let i = self.row_idx[p];
                let v = self.values[p];
                y[i] += v * x[j];
                if i != j {
                    y[j] += v * x[i];
                }
            }
        }
        for (col, rows, b) in self.split_columns() {
            let mut back = 0.0;
            for ((yi, xi), v) in y[rows.clone()].iter_mut().zip(&x[rows]).zip(b) {
                *yi += v * x[col];
                back += v * xi;
            }
            y[col] += back;
        }
    }

    /// The columns of the split blocks: for each coupling H[p, e] and each scalar column c of
    /// e, (c, the scalar rows of p, the column's values).
    fn split_columns(&self) -> impl Iterator<Item = (usize, std::ops::Range<usize>, &[f64])> {
        let offs = &self.block_offsets;
        self.split.couplings().flat_map(move |(e, p, block)| {
            let rows = offs[p]..offs[p + 1];
            let dp = rows.len();
            (offs[e]..offs[e + 1])
                .zip(block.chunks_exact(dp))
                .map(move |(col, b)| (col, rows.clone(), b))
        })
    }

    /// xᵀ A x for the symmetric matrix whose lower triangle this is: one pass over the stored
    /// entries that only reads, instead of [`mul_vec`](Self::mul_vec) and a dot product.
    pub fn quadratic_form(&self, x: &[f64]) -> f64 {
        let mut diagonal = 0.0;
        let mut off = 0.0;
        for (j, &xj) in x.iter().enumerate().take(self.n) {
            let (first, last) = (self.col_ptr[j], self.col_ptr[j + 1]);
            let mut column = 0.0;
            for (&i, &v) in self.row_idx[first..last]
                .iter()
                .zip(&self.values[first..last])
            {
                column += v * x[i];
            }
            // The column's diagonal entry is counted once, the others twice (symmetry).
            let d = self.values[self.diag[j]] * x[j];
            diagonal += d * xj;
            off += (column - d) * xj;
        }
        for (col, rows, b) in self.split_columns() {
            let column: f64 = b.iter().zip(&x[rows]).map(|(v, xi)| v * xi).sum();
            off += column * x[col];
        }
        diagonal + 2.0 * off
    }
}

/// The whitened Jacobian J (m × n, compressed sparse column) and residual r of the current
/// linearisation, for solvers that factorise J instead of JᵀJ.
#[derive(Clone, Debug, Default)]
pub struct JacobianSystem {
    /// Rows m.
    pub m: usize,
    /// Columns n.
    pub n: usize,
    /// Column pointers (length n + 1).
    pub col_ptr: Vec<usize>,
    /// Row indices, sorted within each column.
    pub row_idx: Vec<usize>,
    /// Values.
    pub values: Vec<f64>,
    /// The whitened residual r (length m).
    pub residual: Vec<f64>,
}

/// Why a linear solve failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinearSolverError {
    /// The matrix is not positive definite; `column` is the first failing pivot, in the
    /// original (unpermuted) numbering.
    #[error("the system matrix is not positive definite (pivot of column {column} failed)")]
    NotPositiveDefinite {
        /// The column whose pivot failed, in the original order.
        column: usize,
    },
    /// The matrix is singular (a zero pivot in an LDLᵀ factorisation).
    #[error("the system matrix is singular (zero pivot at column {column})")]
    Singular {
        /// The column of the zero pivot, in the original order.
        column: usize,
    },
    /// An iterative solver stopped before reaching its tolerance.
    #[error(
        "conjugate gradients did not converge: relative residual {residual:e} after {iterations} iterations"
    )]
    NotConverged {
        /// Iterations taken.
        iterations: usize,
        /// ‖b − A x‖ / ‖b‖ at the end.
        residual: f64,
    },
    /// The solver needs the Jacobian but none was given, or the pattern is malformed.
    #[error("invalid linear system: {0}")]
    Invalid(String),
}

/// A solver for (H + diag(d)) x = b, where H is a [`SparseSystem`].
///
/// [`analyze`](LinearSolver::analyze) is called whenever the pattern changes (and before the
/// first solve); [`solve`](LinearSolver::solve) many times with new values and damping on the
/// same pattern. Implement it to plug in your own solver.
pub trait LinearSolver: Send {
    /// A short name for logs and summaries.
    fn name(&self) -> &'static str;
    /// Whether [`solve`](LinearSolver::solve) needs the [`JacobianSystem`].
    fn needs_jacobian(&self) -> bool {
        false
    }
    /// The blocks whose off-diagonal blocks this solver reads from [`SparseSystem::split`]
    /// rather than from the compressed columns, chosen from the problem's block `pattern`
    /// when its structure is built, before [`analyze`](LinearSolver::analyze). None (the
    /// default) for solvers that factorise H as it is; the Schur solvers split the blocks
    /// they eliminate.
    fn split_blocks(&self, pattern: &BlockPattern<'_>) -> Vec<usize> {
        let _ = pattern;
        Vec::new()
    }
    /// Analyses the sparsity pattern (ordering, symbolic factorisation).
    fn analyze(
        &mut self,
        h: &SparseSystem,
        j: Option<&JacobianSystem>,
    ) -> Result<(), LinearSolverError>;
    /// The number of values the analysed factor stores, for solvers that factorise (the
    /// optimisers compare it before and after leaving weak blocks out of H). `None` by default.
    fn factor_len(&self) -> Option<usize> {
        None
    }
    /// The number of values the factor of `h`'s pattern would store, counted without
    /// analysing it, for solvers that can (the sparse Cholesky and LDLᵀ with AMD count it by
    /// blocks). With it the optimisers analyse only the pattern they keep after leaving the
    /// first linearisation's weak blocks out of H, rather than the full one first. `None` by
    /// default.
    fn factor_len_of(&self, h: &SparseSystem) -> Option<usize> {
        let _ = h;
        None
    }
    /// Whether [`solve_again`](LinearSolver::solve_again) is supported. Only then do the
    /// optimisers leave weak blocks out of H's pattern (see `Options::weak_coupling`).
    fn solves_again(&self) -> bool {
        false
    }
    /// Solves again with the matrix of the last successful [`solve`](LinearSolver::solve),
    /// for a new right-hand side: `rhs` on entry, the solution on return. The default, for
    /// solvers that keep no factorisation, is [`LinearSolverError::Invalid`].
    fn solve_again(&mut self, rhs: &mut [f64]) -> Result<(), LinearSolverError> {
        let _ = rhs;
        Err(LinearSolverError::Invalid(format!(
            "{} keeps no factorisation to solve again with",
            self.name()
        )))
    }
    /// Solves (H + diag(damping)) x = rhs into `x`.
    ///
    /// A solver that [needs the Jacobian](LinearSolver::needs_jacobian) may instead return the
    /// minimiser of ‖[J; diag(√damping)] x + [r; 0]‖², which is the same x for the right-hand
    /// side −Jᵀr that the optimisers pass.
    fn solve(
        &mut self,
        h: &SparseSystem,
        j: Option<&JacobianSystem>,
        damping: &[f64],
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError>;
}
