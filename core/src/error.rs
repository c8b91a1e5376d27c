//! The error type of sextant-core.

use crate::Key;
use crate::linear::LinearSolverError;
use crate::noise::NoiseError;

/// Everything that can go wrong while building or solving a problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A key that the container or problem does not hold.
    #[error("no variable with key {0}")]
    MissingKey(Key),
    /// A variable accessed as the wrong type.
    #[error("variable {key} is a {found}, not a {expected}")]
    WrongType {
        /// The key.
        key: Key,
        /// The type asked for.
        expected: &'static str,
        /// The type stored.
        found: &'static str,
    },
    /// A factor whose keys are empty or repeat a key.
    #[error("factor {factor}: its keys {keys:?} must be non-empty and distinct")]
    InvalidKeys {
        /// The factor's name.
        factor: String,
        /// Its keys.
        keys: Vec<Key>,
    },
    /// A noise model whose dimension differs from the residual's.
    #[error(
        "factor {factor} on {keys:?}: the noise model has dimension {noise}, the residual {residual}"
    )]
    NoiseDimension {
        /// The factor's name.
        factor: String,
        /// Its keys.
        keys: Vec<Key>,
        /// The noise model's dimension.
        noise: usize,
        /// The residual's dimension.
        residual: usize,
    },
    /// A factor whose variables' tangent dimensions do not add up to what it declares.
    #[error(
        "factor {factor} on {keys:?}: its variables have {found} tangent dimensions in all, it differentiates {expected}"
    )]
    FactorDimension {
        /// The factor's name.
        factor: String,
        /// Its keys.
        keys: Vec<Key>,
        /// What the factor declares.
        expected: usize,
        /// What its variables have.
        found: usize,
    },
    /// A residual or Jacobian with a NaN or infinite entry.
    #[error("factor #{factor} ({name}) on {keys:?} produced a non-finite {what}")]
    NonFinite {
        /// The factor's id.
        factor: usize,
        /// The factor's name.
        name: String,
        /// Its keys.
        keys: Vec<Key>,
        /// "residual" or "Jacobian".
        what: &'static str,
    },
    /// A variable that is held constant or on no factor, so it has no marginal covariance.
    #[error("variable {0} is not optimised (it is constant, missing, or on no factor)")]
    NotOptimised(Key),
    /// No factor with this id.
    #[error("no factor with id {0}")]
    MissingFactor(usize),
    /// An invalid noise model.
    #[error(transparent)]
    Noise(#[from] NoiseError),
    /// The linear system could not be solved at a point where damping cannot help.
    #[error(
        "the linearised system is not positive definite at variable {key} ({source}). \
         Usual causes: the problem is under-constrained (gauge freedom: add a prior or hold a \
         variable constant), a variable is not observed by its factors, or an information \
         matrix is not positive definite. Levenberg-Marquardt and Dogleg damp such systems; \
         Gauss-Newton and marginal covariances cannot"
    )]
    Indefinite {
        /// The variable at the failing pivot.
        key: Key,
        /// The solver's error.
        source: LinearSolverError,
    },
    /// Any other failure of the linear solver.
    #[error("linear solver failed: {0}")]
    LinearSolver(#[from] LinearSolverError),
    /// An invalid option value.
    #[error("invalid option: {0}")]
    InvalidOption(String),
}
