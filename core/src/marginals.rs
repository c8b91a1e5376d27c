//! Marginal covariances of chosen variables from a sparse Cholesky factorisation of the
//! information matrix H = JᵀWJ at the current values (W: the noise models' information and the
//! robust kernels' weights), without forming H⁻¹.

use nalgebra::DMatrix;

use crate::error::Error;
use crate::key::Key;
use crate::linear::{LinearSolver, LinearSolverError, SparseCholesky};
use crate::linearize::Structure;
use crate::problem::Problem;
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

    /// The joint covariance of `keys`, blocks in the order given.
    pub fn joint_covariance(&mut self, keys: &[Key]) -> Result<DMatrix<f64>, Error> {
        let offs = &self.structure.h.block_offsets;
        let mut ranges = Vec::with_capacity(keys.len());
        for &key in keys {
            let b = self
                .structure
                .keys
                .iter()
                .position(|k| *k == key)
                .ok_or(Error::NotOptimised(key))?;
            ranges.push(offs[b]..offs[b + 1]);
        }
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
}
