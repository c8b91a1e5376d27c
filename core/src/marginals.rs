//! Marginal covariances of chosen variables from a sparse Cholesky factorisation of the
//! information matrix H = JᵀWJ at the current values (W: the noise models' information and the
//! robust kernels' weights), without forming H⁻¹.

use std::ops::Range;

use nalgebra::{DMatrix, DVector};

use crate::error::Error;
use crate::key::Key;
use crate::linear::{LinearSolver, LinearSolverError, SparseCholesky};
use crate::linearize::Structure;
use crate::problem::{FactorId, Problem};
use crate::robust::RobustMode;

/// Marginal covariances at the problem's current values (usually its optimum).
///
/// The covariance of the variables K is the K×K block of H⁻¹, the Laplace approximation of
/// the posterior (GTSAM's `Marginals`), with the Gauss-Newton information
///
/// H = Σᵢ Jᵢᵀ Wᵢ Jᵢ,
///
/// Jᵢ the Jacobian of factor i (∂rᵢ(x ⊕ δ)/∂δ) and Wᵢ its weight. Without a kernel
/// Wᵢ = RᵢᵀRᵢ, the noise model's information. With a kernel ρ at sᵢ = ‖Rᵢrᵢ‖² the weight
/// depends on the [`RobustMode`] chosen ([`Marginals::with_robust_mode`]; [`Marginals::new`]
/// takes [`RobustMode::Triggs`]):
/// - [`Triggs`](RobustMode::Triggs): Wᵢ = Rᵢᵀ(ρ′ I + 2ρ″ R rrᵀRᵀ)Rᵢ where ρ″ > 0, else
///   ρ′ RᵢᵀRᵢ (Triggs et al. 2000, §4.3; the system the optimisers solve by default);
/// - [`Irls`](RobustMode::Irls): Wᵢ = ρ′ RᵢᵀRᵢ, the reweighted information;
/// - [`Ignore`](RobustMode::Ignore): Wᵢ = RᵢᵀRᵢ, as if the factor had no kernel, so a
///   down-weighted outlier still counts in full.
///
/// ρ′ and ρ″ are taken at the current values: [`Problem::kernel_weights`] lists the ρ′.
///
/// It is computed by solving H X = E_K for the columns of K with the factorisation, so its
/// cost is |K| triangular solves. No damping enters, so a problem with gauge freedom (a
/// component with no prior and no constant variable, free to move as a whole) has a singular
/// H and no covariance: that is reported as [`Error::Indefinite`] naming a variable.
/// Covariances are in the tangent space of each variable at its value (right perturbation:
/// x ⊕ δ, δ ~ N(0, Σ)).
pub struct Marginals {
    structure: Structure,
    cholesky: SparseCholesky,
}

impl Marginals {
    /// Linearises `problem` at its values and factorises the information matrix, with the
    /// robust kernels' Triggs weights ([`RobustMode::Triggs`]).
    pub fn new(problem: &Problem) -> Result<Self, Error> {
        Self::with_robust_mode(problem, RobustMode::Triggs)
    }

    /// [`new`](Marginals::new) with the kernels' weights entering as `mode` says (see the
    /// [type's documentation](Marginals)).
    pub fn with_robust_mode(problem: &Problem, mode: RobustMode) -> Result<Self, Error> {
        let mut structure = Structure::new(problem, false)?;
        structure.linearize(problem, mode)?;
        let mut cholesky = SparseCholesky::default();
        cholesky.analyze(&structure.h, None)?;
        let zero = vec![0.0; structure.h.n];
        cholesky
            .factorize(&structure.h, &zero)
            .map_err(|e| match e {
                LinearSolverError::NotPositiveDefinite { column } => {
                    match structure.key_of_column(column) {
                        Some(key) => Error::Indefinite { key, source: e },
                        None => Error::LinearSolver(e),
                    }
                }
                other => Error::LinearSolver(other),
            })?;
        Ok(Self {
            structure,
            cholesky,
        })
    }

    /// The covariance of one variable.
    pub fn covariance(&mut self, key: Key) -> Result<DMatrix<f64>, Error> {
        self.joint_covariance(&[key])
    }

    /// The columns of H that `key`'s tangent coordinates occupy.
    fn columns(&self, key: Key) -> Result<Range<usize>, Error> {
        let offs = &self.structure.h.block_offsets;
        let b = self
            .structure
            .keys
            .iter()
            .position(|k| *k == key)
            .ok_or(Error::NotOptimised(key))?;
        Ok(offs[b]..offs[b + 1])
    }

    /// The joint covariance of `keys`, blocks in the order given.
    pub fn joint_covariance(&mut self, keys: &[Key]) -> Result<DMatrix<f64>, Error> {
        let ranges = keys
            .iter()
            .map(|&key| self.columns(key))
            .collect::<Result<Vec<_>, _>>()?;
        let n = self.structure.h.n;
        let cols: Vec<usize> = ranges.iter().flat_map(|r| r.clone()).collect();
        let k = cols.len();
        let mut rhs = vec![0.0; n * k];
        for (j, &c) in cols.iter().enumerate() {
            rhs[j * n + c] = 1.0;
        }
        self.cholesky.solve_factored(&mut rhs, k)?;
        // the average of the two triangles, symmetric to rounding
        Ok(DMatrix::from_fn(k, k, |i, j| {
            0.5 * (rhs[j * n + cols[i]] + rhs[i * n + cols[j]])
        }))
    }

    /// The individual compatibility of factor `id` of `problem` with the others (Neira &
    /// Tardós 2001, "Data association in stochastic mapping using the joint compatibility
    /// test", IEEE T-RA 17(6), eq. 8), for a factor that does not enter the information these
    /// marginals were factorised from (it has weight 0 there, or was added since): the
    /// squared Mahalanobis norm of its whitened residual r against the covariance that the
    /// others predict for it,
    ///
    /// D² = rᵀ (I + J Σ Jᵀ)⁻¹ r,
    ///
    /// J its whitened Jacobian over its free variables and Σ their joint covariance. To first
    /// order it is the rise of the optimum's χ² if the factor were added, so D² is χ²
    /// distributed with as many degrees of freedom as r has when the factor agrees with the
    /// rest: the test for admitting a measurement that the current solution leaves far off
    /// (a loop closure that corrects a long drift). Costs one solve with the factorisation
    /// per residual row ([`compatibilities`](Self::compatibilities) shares the solves of
    /// many factors). Constant variables have no covariance and add nothing to Σ.
    ///
    /// # Errors
    /// [`Error::MissingFactor`] for an id that is not a factor, a missing variable or one of
    /// the wrong type, or a predicted covariance that is not positive definite.
    pub fn compatibility(&mut self, problem: &Problem, id: FactorId) -> Result<f64, Error> {
        Ok(self.compatibilities(problem, &[id])?[0])
    }

    /// [`compatibility`](Self::compatibility) of each of `ids`, in order, the solves of up to
    /// `COMPATIBILITY_BATCH` (384) residual rows made at once (one pass over the factor for many
    /// right-hand sides instead of one each).
    ///
    /// # Errors
    /// As [`compatibility`](Self::compatibility).
    pub fn compatibilities(
        &mut self,
        problem: &Problem,
        ids: &[FactorId],
    ) -> Result<Vec<f64>, Error> {
        let n = self.structure.h.n;
        let mut out = Vec::with_capacity(ids.len());
        let mut batch: Vec<Linearised> = Vec::new();
        let mut rows = 0;
        for (k, &id) in ids.iter().enumerate() {
            let one = self.linearised(problem, id)?;
            rows += one.r.len();
            batch.push(one);
            let last = k + 1 == ids.len();
            if !(last || rows >= COMPATIBILITY_BATCH) {
                continue;
            }
            // X = H⁻¹ Jᵀ, one column per residual row of the batch, then S = I + J X.
            let mut x = vec![0.0; n * rows];
            let mut first = 0;
            for f in &batch {
                let m = f.r.len();
                for (h, j0) in &f.blocks {
                    for row in 0..m {
                        for (t, c) in h.clone().enumerate() {
                            x[(first + row) * n + c] = f.jac[(row, j0 + t)];
                        }
                    }
                }
                first += m;
            }
            self.cholesky.solve_factored(&mut x, rows)?;
            let mut first = 0;
            for f in batch.drain(..) {
                let m = f.r.len();
                let xs = &x[first * n..(first + m) * n];
                out.push(f.statistic(xs, n)?);
                first += m;
            }
            rows = 0;
        }
        Ok(out)
    }

    /// Factor `id`'s whitened residual and Jacobian at the problem's values
    /// ([`Problem::whitened_linearization`]), with the columns of H and of its Jacobian that
    /// each free variable takes.
    fn linearised(&self, problem: &Problem, id: FactorId) -> Result<Linearised, Error> {
        let (r, jac, dims) = problem.whitened_linearization(id)?;
        let keys = problem.factor(id).ok_or(Error::MissingFactor(id.0))?.keys();
        let mut blocks = Vec::with_capacity(dims.len());
        let mut col = 0;
        for (&key, &dim) in keys.iter().zip(&dims) {
            if !problem.is_constant(key) {
                blocks.push((self.columns(key)?, col));
            }
            col += dim;
        }
        Ok(Linearised { r, jac, blocks })
    }
}

/// Residual rows whose solves [`Marginals::compatibilities`] makes at once: 64 loop closures
/// in 3D, a few megabytes of right-hand sides per 10 000 poses.
pub const COMPATIBILITY_BATCH: usize = 384;

/// A factor's whitened residual r and column-major Jacobian J, and per free variable the
/// columns of H it occupies and the first column of its block in J.
struct Linearised {
    r: DVector<f64>,
    jac: DMatrix<f64>,
    blocks: Vec<(Range<usize>, usize)>,
}

impl Linearised {
    /// D² = rᵀ (I + J X)⁻¹ r from X = H⁻¹ Jᵀ (`x`: one column of length `n` per residual
    /// row).
    fn statistic(&self, x: &[f64], n: usize) -> Result<f64, Error> {
        let m = self.r.len();
        let s = DMatrix::from_fn(m, m, |a, b| {
            let jx: f64 = self
                .blocks
                .iter()
                .flat_map(|(h, j0)| h.clone().enumerate().map(move |(t, c)| (j0 + t, c)))
                .map(|(jc, c)| self.jac[(a, jc)] * x[b * n + c])
                .sum();
            jx + f64::from(u8::from(a == b))
        });
        mahalanobis(&self.r, s)
    }
}

/// rᵀ S⁻¹ r for a symmetric positive definite S (symmetrised first, against rounding).
///
/// # Errors
/// [`Error::LinearSolver`] when S is not positive definite.
pub fn mahalanobis(r: &DVector<f64>, s: DMatrix<f64>) -> Result<f64, Error> {
    let s = (s.transpose() + &s) * 0.5;
    let cholesky = s.cholesky().ok_or(Error::LinearSolver(
        LinearSolverError::NotPositiveDefinite { column: 0 },
    ))?;
    Ok(r.dot(&cholesky.solve(r)))
}
