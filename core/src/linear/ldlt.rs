//! Sparse LDLᵀ on the same symbolic analysis as [`SparseCholesky`](super::SparseCholesky).

use faer::Par;

use super::cholesky::{Kind, Ordering, SymbolicFactor, sparse_direct_solver};
use super::{JacobianSystem, LinearSolver, LinearSolverError, SparseSystem};

sparse_direct_solver! {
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
    SparseLdlt,
    Kind::Ldlt,
    "sparse-ldlt"
}
