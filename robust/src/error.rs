//! What can go wrong when attaching a robust method or reading its verdict.

use sextant_core::{FactorId, Key};

/// An error of this crate's attach API ([`attach`](crate::attach), [`Attached`](crate::Attached),
/// [`Gnc`](crate::Gnc)).
#[derive(Debug, thiserror::Error)]
pub enum RobustError {
    /// The problem refused a factor or a variable, or evaluating one failed.
    #[error(transparent)]
    Core(#[from] sextant_core::Error),
    /// A noise model (a switch prior's, a mixture component's) could not be built.
    #[error(transparent)]
    Noise(#[from] sextant_core::NoiseError),
    /// An auxiliary variable given by key (a shared switch or covariance) is not in the
    /// problem.
    #[error("auxiliary variable {0} is not in the problem")]
    MissingVariable(Key),
    /// A shared covariance variable does not have the length the factor needs: m numbers for
    /// a diagonal covariance of a residual of dimension m, m(m+1)/2 for a full one.
    #[error("covariance variable {key} holds {found} numbers, the factor needs {expected}")]
    CovarianceLength {
        /// The covariance variable.
        key: Key,
        /// The length the factor needs.
        expected: usize,
        /// The length it has.
        found: usize,
    },
    /// The factor of an [`Attached`](crate::Attached) handle was removed from the problem.
    #[error("factor {} is not in the problem", .0.0)]
    MissingFactor(FactorId),
    /// A switch named by its id in the data (a Vertigo file's switch) was never defined.
    #[error("switch {0} is not defined")]
    UndefinedSwitch(u64),
    /// [`Gnc::attached`](crate::Gnc::attached) was given a factor attached with another
    /// method.
    #[error("factor {} was not attached for graduated non-convexity", .0.0)]
    NotGnc(FactorId),
    /// A method's parameter is out of its range.
    #[error("{0}")]
    InvalidParameter(String),
}
