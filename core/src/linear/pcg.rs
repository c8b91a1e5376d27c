//! Preconditioned conjugate gradients with a block-Jacobi preconditioner.

use super::cholesky::{check_damping, check_rhs, check_system};
use super::{JacobianSystem, LinearSolver, LinearSolverError, SparseSystem};

/// The default cap on iterations (Ceres Solver's default `max_linear_solver_iterations`).
const DEFAULT_MAX_ITERATIONS: usize = 500;
/// The default relative residual: tight enough that LM's predicted decrease, computed from
/// the step, matches what a direct solver would give to about nine digits.
const DEFAULT_TOLERANCE: f64 = 1e-9;

/// Matrix-free iterative solver for (H + diag(d)) x = b: preconditioned conjugate gradients
/// (Saad, *Iterative Methods for Sparse Linear Systems*, 2nd ed., SIAM 2003, Algorithm 9.1)
/// with a block-Jacobi preconditioner.
///
/// The preconditioner takes the damped diagonal blocks given by
/// [`SparseSystem::block_offsets`] (one per variable; scalar Jacobi if `block_offsets` is
/// empty), factorises each with a small dense Cholesky, and falls back to the scalar diagonal
/// of a block that is not positive definite. Each iteration costs one
/// [`SparseSystem::mul_vec`]; nothing is factorised globally, so memory stays O(nnz).
///
/// It starts from x = 0 and stops when ‖b − (H + D) x‖ ≤ `tolerance` · ‖b‖, checked on the
/// true residual (not only the recurrence). When it cannot reach that within
/// `max_iterations`, or the matrix turns out not to be positive definite (a direction with
/// pᵀ(H + D)p ≤ 0), [`solve`](LinearSolver::solve) returns
/// [`LinearSolverError::NotConverged`] and leaves the last iterate in `x`, which a caller
/// that accepts inexact steps may still use.
#[derive(Clone, Debug)]
pub struct ConjugateGradient {
    max_iterations: usize,
    tolerance: f64,
    n: usize,
    /// Block k spans `blocks[k]..blocks[k + 1]`.
    blocks: Vec<usize>,
    /// Start of block k's column-major factor in `factors`.
    factor_offsets: Vec<usize>,
    factors: Vec<f64>,
    /// Whether block k's Cholesky succeeded; otherwise `inv_diag` is used on it.
    block_ok: Vec<bool>,
    inv_diag: Vec<f64>,
    work: CgWork,
    last_iterations: usize,
}

impl Default for ConjugateGradient {
    fn default() -> Self {
        Self::new()
    }
}

impl ConjugateGradient {
    /// A solver with the defaults: at most 500 iterations, relative residual 1e-9.
    pub fn new() -> Self {
        Self {
            max_iterations: DEFAULT_MAX_ITERATIONS,
            tolerance: DEFAULT_TOLERANCE,
            n: 0,
            blocks: Vec::new(),
            factor_offsets: Vec::new(),
            factors: Vec::new(),
            block_ok: Vec::new(),
            inv_diag: Vec::new(),
            work: CgWork::default(),
            last_iterations: 0,
        }
    }

    /// Sets the maximum number of iterations (default 500).
    #[must_use]
    pub fn with_max_iterations(mut self, max_iterations: usize) -> Self {
        self.max_iterations = max_iterations;
        self
    }

    /// Sets the relative residual ‖b − A x‖ / ‖b‖ at which to stop (default 1e-9). A value
    /// that is not positive makes every solve run to `max_iterations` and fail.
    #[must_use]
    pub fn with_tolerance(mut self, tolerance: f64) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// The maximum number of iterations.
    pub fn max_iterations(&self) -> usize {
        self.max_iterations
    }

    /// The relative residual tolerance.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// The number of iterations of the last solve.
    pub fn last_iterations(&self) -> usize {
        self.last_iterations
    }

    /// Factorises the damped diagonal blocks of H + diag(damping) into `factors`.
    fn build_preconditioner(&mut self, h: &SparseSystem, damping: &[f64]) {
        let d = |j: usize| damping.get(j).copied().unwrap_or(0.0);
        for k in 0..self.blocks.len() - 1 {
            let (start, end) = (self.blocks[k], self.blocks[k + 1]);
            let s = end - start;
            let a = &mut self.factors[self.factor_offsets[k]..self.factor_offsets[k] + s * s];
            a.fill(0.0);
            for j in start..end {
                for p in h.col_ptr[j]..h.col_ptr[j + 1] {
                    let i = h.row_idx[p];
                    if i >= end {
                        break;
                    }
                    a[(j - start) * s + (i - start)] = h.values[p];
                }
                a[(j - start) * s + (j - start)] += d(j);
            }
            self.block_ok[k] = cholesky_in_place(a, s).is_ok();
            for j in start..end {
                let diag = h.values[h.diag[j]] + d(j);
                // Any positive scaling keeps M positive definite; 1 is the neutral choice
                // where the diagonal itself is unusable.
                self.inv_diag[j] = if diag > 0.0 && diag.is_finite() {
                    1.0 / diag
                } else {
                    1.0
                };
            }
        }
    }

    /// z = M⁻¹ r.
    fn precondition(&self, r: &[f64], z: &mut [f64]) {
        for k in 0..self.blocks.len() - 1 {
            let (start, end) = (self.blocks[k], self.blocks[k + 1]);
            let s = end - start;
            let z = &mut z[start..end];
            let r = &r[start..end];
            if self.block_ok[k] {
                z.copy_from_slice(r);
                let l = &self.factors[self.factor_offsets[k]..self.factor_offsets[k] + s * s];
                cholesky_solve(l, s, z);
            } else {
                for ((zi, ri), w) in z.iter_mut().zip(r).zip(&self.inv_diag[start..end]) {
                    *zi = ri * w;
                }
            }
        }
    }

    /// y = (H + diag(damping)) x.
    fn apply(h: &SparseSystem, damping: &[f64], x: &[f64], y: &mut [f64]) {
        h.mul_vec(x, y);
        for ((yi, xi), d) in y.iter_mut().zip(x).zip(damping) {
            *yi += d * xi;
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Lower Cholesky of the column-major s × s matrix `a` in place (lower triangle read and
/// overwritten); on a pivot that is not positive, `Err` with its 0-based index.
pub(super) fn cholesky_in_place(a: &mut [f64], s: usize) -> Result<(), usize> {
    for j in 0..s {
        let mut d = a[j * s + j];
        for k in 0..j {
            d -= a[k * s + j] * a[k * s + j];
        }
        if !(d > 0.0 && d.is_finite()) {
            return Err(j);
        }
        let ljj = d.sqrt();
        a[j * s + j] = ljj;
        for i in j + 1..s {
            let mut v = a[j * s + i];
            for k in 0..j {
                v -= a[k * s + i] * a[k * s + j];
            }
            a[j * s + i] = v / ljj;
        }
    }
    Ok(())
}

/// z ← L⁻¹ z with the factor from [`cholesky_in_place`].
#[inline]
pub(super) fn forward_substitute(l: &[f64], s: usize, z: &mut [f64]) {
    for j in 0..s {
        z[j] /= l[j * s + j];
        for i in j + 1..s {
            z[i] -= l[j * s + i] * z[j];
        }
    }
}

/// z ← L⁻ᵀ z with the factor from [`cholesky_in_place`].
#[inline]
pub(super) fn backward_substitute(l: &[f64], s: usize, z: &mut [f64]) {
    for j in (0..s).rev() {
        for i in j + 1..s {
            z[j] -= l[j * s + i] * z[i];
        }
        z[j] /= l[j * s + j];
    }
}

/// Solves L Lᵀ z = z in place with the factor from [`cholesky_in_place`].
#[inline]
pub(super) fn cholesky_solve(l: &[f64], s: usize, z: &mut [f64]) {
    forward_substitute(l, s, z);
    backward_substitute(l, s, z);
}

/// How a run of [`conjugate_gradients`] ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum CgOutcome {
    /// ‖b − A x‖ ≤ tolerance · ‖b‖ (checked on the true residual) after this many iterations.
    Converged(usize),
    /// The iteration cap was reached, or a direction with pᵀAp ≤ 0 stopped it (A is not
    /// positive definite); x holds the last iterate.
    Stopped {
        /// Iterations taken.
        iterations: usize,
        /// ‖b − A x‖ / ‖b‖ at the end.
        residual: f64,
        /// Whether it stopped on a direction of non-positive curvature.
        breakdown: bool,
    },
}

/// The vectors of one conjugate-gradient run, kept between solves to avoid allocating.
#[derive(Clone, Debug, Default)]
pub(super) struct CgWork {
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    ap: Vec<f64>,
}

impl CgWork {
    pub(super) fn new(n: usize) -> Self {
        Self {
            r: vec![0.0; n],
            z: vec![0.0; n],
            p: vec![0.0; n],
            ap: vec![0.0; n],
        }
    }
}

/// Preconditioned conjugate gradients (Saad, *Iterative Methods for Sparse Linear Systems*,
/// 2nd ed., SIAM 2003, Algorithm 9.1) for A x = b from x = 0, with `apply(x, y)`: y = A x and
/// `precondition(r, z)`: z = M⁻¹ r. Every iterate lowers the quadratic model ½xᵀAx − bᵀx of
/// a positive definite A, so a stopped run's x is still a descent step.
pub(super) fn conjugate_gradients(
    mut apply: impl FnMut(&[f64], &mut [f64]),
    mut precondition: impl FnMut(&[f64], &mut [f64]),
    rhs: &[f64],
    x: &mut [f64],
    tolerance: f64,
    max_iterations: usize,
    work: &mut CgWork,
) -> CgOutcome {
    let CgWork { r, z, p, ap } = work;
    x.fill(0.0);
    let b_norm = dot(rhs, rhs).sqrt();
    if b_norm == 0.0 {
        return CgOutcome::Converged(0);
    }
    r.copy_from_slice(rhs);
    precondition(r, z);
    p.copy_from_slice(z);
    let mut rz = dot(r, z);
    let mut iterations = 0;
    let mut breakdown = false;
    while iterations < max_iterations {
        iterations += 1;
        apply(p, ap);
        let p_ap = dot(p, ap);
        if !(p_ap > 0.0 && p_ap.is_finite()) {
            breakdown = true;
            break;
        }
        let alpha = rz / p_ap;
        for (xi, pi) in x.iter_mut().zip(p.iter()) {
            *xi += alpha * pi;
        }
        for (ri, api) in r.iter_mut().zip(ap.iter()) {
            *ri -= alpha * api;
        }
        if dot(r, r).sqrt() <= tolerance * b_norm {
            // The recurrence drifts from the true residual in floating point; accept only
            // when b − A x itself is small, else restart from the true residual.
            apply(x, ap);
            for ((ri, bi), api) in r.iter_mut().zip(rhs).zip(ap.iter()) {
                *ri = bi - api;
            }
            if dot(r, r).sqrt() <= tolerance * b_norm {
                return CgOutcome::Converged(iterations);
            }
            precondition(r, z);
            p.copy_from_slice(z);
            rz = dot(r, z);
            continue;
        }
        precondition(r, z);
        let rz_next = dot(r, z);
        let beta = rz_next / rz;
        rz = rz_next;
        for (pi, zi) in p.iter_mut().zip(z.iter()) {
            *pi = zi + beta * *pi;
        }
    }
    apply(x, ap);
    let residual = rhs
        .iter()
        .zip(ap.iter())
        .map(|(b, a)| (b - a) * (b - a))
        .sum::<f64>()
        .sqrt()
        / b_norm;
    CgOutcome::Stopped {
        iterations,
        residual,
        breakdown,
    }
}

impl LinearSolver for ConjugateGradient {
    fn name(&self) -> &'static str {
        "pcg-block-jacobi"
    }

    fn analyze(
        &mut self,
        h: &SparseSystem,
        _j: Option<&JacobianSystem>,
    ) -> Result<(), LinearSolverError> {
        self.n = 0;
        self.blocks.clear();
        check_system(h)?;
        let n = h.n;
        let blocks: Vec<usize> = if h.block_offsets.is_empty() {
            (0..=n).collect()
        } else {
            h.block_offsets.clone()
        };
        let valid = blocks.first() == Some(&0)
            && blocks.last() == Some(&n)
            && blocks.windows(2).all(|w| w[0] < w[1]);
        if !valid && n > 0 {
            return Err(LinearSolverError::Invalid(
                "block_offsets must increase strictly from 0 to n".into(),
            ));
        }
        self.factor_offsets.clear();
        let mut len = 0;
        for w in blocks.windows(2) {
            self.factor_offsets.push(len);
            len += (w[1] - w[0]) * (w[1] - w[0]);
        }
        self.factors = vec![0.0; len];
        self.block_ok = vec![false; blocks.len().saturating_sub(1)];
        self.blocks = if n == 0 { vec![0] } else { blocks };
        self.inv_diag = vec![0.0; n];
        self.work = CgWork::new(n);
        self.n = n;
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
        check_system(h)?;
        if h.n != self.n || self.blocks.last() != Some(&h.n) {
            return Err(LinearSolverError::Invalid(
                "the system's size differs from the analysed one; call analyze again".into(),
            ));
        }
        check_damping(h.n, damping)?;
        check_rhs(h.n, rhs, x)?;
        self.last_iterations = 0;
        self.build_preconditioner(h, damping);
        let mut work = std::mem::take(&mut self.work);
        let outcome = conjugate_gradients(
            |x, y| Self::apply(h, damping, x, y),
            |r, z| self.precondition(r, z),
            rhs,
            x,
            self.tolerance,
            self.max_iterations,
            &mut work,
        );
        self.work = work;
        match outcome {
            CgOutcome::Converged(iterations) => {
                self.last_iterations = iterations;
                Ok(())
            }
            CgOutcome::Stopped {
                iterations,
                residual,
                ..
            } => {
                self.last_iterations = iterations;
                Err(LinearSolverError::NotConverged {
                    iterations,
                    residual,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_cholesky_solves() {
        // [[4, 2, 0], [2, 5, 1], [0, 1, 3]] (column-major, lower part used).
        let m = [4.0, 2.0, 0.0, 2.0, 5.0, 1.0, 0.0, 1.0, 3.0];
        let mut l = m;
        assert!(cholesky_in_place(&mut l, 3).is_ok());
        let b = [1.0, -2.0, 0.5];
        let mut z = b;
        cholesky_solve(&l, 3, &mut z);
        for i in 0..3 {
            let row: f64 = (0..3).map(|j| m[j * 3 + i] * z[j]).sum();
            assert!((row - b[i]).abs() < 1e-14, "row {i}: {row} vs {}", b[i]);
        }
        let mut indefinite = [1.0, 2.0, 2.0, 1.0];
        assert_eq!(cholesky_in_place(&mut indefinite, 2), Err(1));
    }
}
