//! A test kit for factors (compiled with the `testing` feature): a factor's Jacobian, analytic
//! or by dual numbers, against central differences at given values, as a typed result
//! ([`check_factor`]) or an assertion ([`assert_jacobians`]); and, for a [`Residual`] with a
//! hand-written Jacobian, that Jacobian against its dual-number one ([`check_analytic`]).
//!
//! The test kit for manifolds is re-exported as [`manifold`] (`sextant_manifolds::testing`).
//!
//! ```
//! use sextant_core::testing::assert_jacobians;
//! use sextant_core::{AutoDiff, Residual, Values, symbols::X};
//! use sextant_manifolds::{Real, Se2};
//! use nalgebra::SVector;
//!
//! struct Heading;
//! impl Residual<3, 1> for Heading {
//!     type Vars = (Se2,);
//!     fn residual<T: Real>(&self, (x,): (Se2<T>,)) -> SVector<T, 1> {
//!         SVector::from([x.angle().sin()])
//!     }
//! }
//! let mut values = Values::new();
//! values.insert(X(0), Se2::new(1.0, 2.0, 0.5));
//! assert_jacobians(&AutoDiff::new([X(0)], Heading), &values, 1e-8);
//! ```

use nalgebra::DMatrix;

use crate::autodiff::{AutoDiff, Residual};
use crate::error::Error;
use crate::factor::Factor;
use crate::numeric::{JacobianCheck, check_jacobians};
use crate::values::Values;

pub use sextant_manifolds::testing as manifold;

/// Why a factor's Jacobian check failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FactorCheckError {
    /// The factor could not be evaluated at the values.
    #[error("evaluating the factor: {0}")]
    Evaluation(#[from] Error),
    /// Its Jacobian differs from the reference.
    #[error(transparent)]
    Mismatch(Box<JacobianMismatch>),
}

/// A factor's Jacobian that differs from the reference one.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(
    "factor {factor}: its Jacobian differs from the {reference} one by {error:e} (relative) \
     at row {row}, column {column}, above the tolerance {tolerance:e}\n\
     its own:\n{own}\n{reference}:\n{expected}"
)]
pub struct JacobianMismatch {
    /// The factor's name.
    pub factor: String,
    /// What it was compared with: "numeric" or "dual".
    pub reference: &'static str,
    /// max |J − J_ref| / max(1, max |J_ref|).
    pub error: f64,
    /// The tolerance exceeded.
    pub tolerance: f64,
    /// The row of the largest difference.
    pub row: usize,
    /// The column of the largest difference (the variables' tangent coordinates in key
    /// order).
    pub column: usize,
    /// The factor's Jacobian.
    pub own: DMatrix<f64>,
    /// The reference Jacobian.
    pub expected: DMatrix<f64>,
}

/// The mismatch of `own` against `expected`, if above `tolerance`.
fn mismatch(
    factor: String,
    reference: &'static str,
    own: DMatrix<f64>,
    expected: DMatrix<f64>,
    tolerance: f64,
) -> Result<(), FactorCheckError> {
    let diff = (&own - &expected).abs();
    let (mut row, mut column, mut worst) = (0, 0, 0.0);
    for c in 0..diff.ncols() {
        for r in 0..diff.nrows() {
            if diff[(r, c)] > worst {
                (row, column, worst) = (r, c, diff[(r, c)]);
            }
        }
    }
    let error = worst / expected.amax().max(1.0);
    if error <= tolerance {
        return Ok(());
    }
    Err(FactorCheckError::Mismatch(Box::new(JacobianMismatch {
        factor,
        reference,
        error,
        tolerance,
        row,
        column,
        own,
        expected,
    })))
}

/// The factor's Jacobian at `values` against central differences (step 1e-6, as
/// [`check_jacobians`]); `Ok` with the comparison when the relative error is at most
/// `tolerance` (1e-7 suits residuals of unit scale; 1e-6 for ones of large curvature).
pub fn check_factor(
    factor: &dyn Factor,
    values: &Values,
    tolerance: f64,
) -> Result<JacobianCheck, FactorCheckError> {
    let check = check_jacobians(factor, values)?;
    mismatch(
        factor.name(),
        "numeric",
        check.analytic.clone(),
        check.numeric.clone(),
        tolerance,
    )?;
    Ok(check)
}

/// [`check_factor`], panicking with the failure (the factor, the worst entry and both
/// matrices).
///
/// # Panics
/// When the check fails: that is its purpose, in a test.
pub fn assert_jacobians(factor: &dyn Factor, values: &Values, tolerance: f64) {
    if let Err(e) = check_factor(factor, values, tolerance) {
        panic!("{e}");
    }
}

/// A residual's hand-written Jacobian ([`Residual::analytic`]) against its dual-number one
/// ([`AutoDiff::dual_jacobian`]) at `vars`: both exact, so `tolerance` can be ~1e-12. A
/// residual without an analytic Jacobian passes.
pub fn check_analytic<R: Residual<IN, OUT>, const IN: usize, const OUT: usize>(
    factor: &AutoDiff<R, IN, OUT>,
    vars: &R::Vars,
    tolerance: f64,
) -> Result<(), FactorCheckError> {
    let Some((_, analytic)) = factor.inner().analytic(vars) else {
        return Ok(());
    };
    let (_, dual) = factor.dual_jacobian(vars);
    let m = |j: &nalgebra::SMatrix<f64, OUT, IN>| DMatrix::from_column_slice(OUT, IN, j.as_slice());
    mismatch(factor.name(), "dual", m(&analytic), m(&dual), tolerance)
}
