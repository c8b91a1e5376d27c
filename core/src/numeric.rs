//! Numeric differentiation, as a debugging aid, and [`check_jacobians`], which compares a
//! factor's Jacobian with it.

use nalgebra::DMatrix;

use crate::error::Error;
use crate::factor::Factor;
use crate::key::Key;
use crate::values::{Values, Variable};

/// The Jacobian of `factor` at `vars` by central differences with step `h` in each tangent
/// coordinate: (r(x ⊕ h eᵢ) − r(x ⊕ −h eᵢ)) / 2h.
pub fn numeric_jacobian(
    factor: &dyn Factor,
    vars: &[&dyn Variable],
    h: f64,
) -> Result<DMatrix<f64>, Error> {
    let m = factor.residual_dim();
    let dims: Vec<usize> = vars.iter().map(|v| v.tangent_dim()).collect();
    let n: usize = dims.iter().sum();
    let mut jac = DMatrix::zeros(m, n);
    let mut rp = vec![0.0; m];
    let mut rm = vec![0.0; m];
    let mut col = 0;
    for (k, &dim) in dims.iter().enumerate() {
        for i in 0..dim {
            let mut delta = vec![0.0; dim];
            for (sign, out) in [(1.0, &mut rp), (-1.0, &mut rm)] {
                delta[i] = sign * h;
                let mut moved = vars[k].clone_box();
                moved.retract(&delta);
                let mut args: Vec<&dyn Variable> = vars.to_vec();
                args[k] = moved.as_ref();
                factor.evaluate(&args, out, None)?;
            }
            for row in 0..m {
                jac[(row, col)] = (rp[row] - rm[row]) / (2.0 * h);
            }
            col += 1;
        }
    }
    Ok(jac)
}

/// The outcome of [`check_jacobians`].
#[derive(Clone, Debug)]
pub struct JacobianCheck {
    /// The factor's own Jacobian.
    pub analytic: DMatrix<f64>,
    /// The central-difference Jacobian.
    pub numeric: DMatrix<f64>,
    /// max |analytic − numeric|.
    pub max_abs_error: f64,
    /// max |analytic − numeric| / max(1, max |numeric|).
    pub max_rel_error: f64,
}

impl JacobianCheck {
    /// Whether the relative error is below `tolerance`.
    pub fn passes(&self, tolerance: f64) -> bool {
        self.max_rel_error <= tolerance
    }
}

/// Compares the Jacobian `factor` computes with central differences (step 1e-6) at `values`.
///
/// ```
/// # use sextant_core::{check_jacobians, AutoDiff, Residual, Values, symbols::X};
/// # use sextant_manifolds::{Real, Se2};
/// # use nalgebra::SVector;
/// struct Heading;
/// impl Residual<3, 1> for Heading {
///     type Vars = (Se2,);
///     fn residual<T: Real>(&self, (x,): (Se2<T>,)) -> SVector<T, 1> {
///         SVector::from([x.angle().sin()])
///     }
/// }
/// let mut values = Values::new();
/// values.insert(X(0), Se2::new(1.0, 2.0, 0.5));
/// let check = check_jacobians(&AutoDiff::new([X(0)], Heading), &values).unwrap();
/// assert!(check.passes(1e-8));
/// ```
pub fn check_jacobians(factor: &dyn Factor, values: &Values) -> Result<JacobianCheck, Error> {
    let vars = gather(factor.keys(), values)?;
    let m = factor.residual_dim();
    let n: usize = vars.iter().map(|v| v.tangent_dim()).sum();
    let mut r = vec![0.0; m];
    let mut j = vec![0.0; m * n];
    factor.evaluate(&vars, &mut r, Some(&mut j))?;
    let analytic = DMatrix::from_column_slice(m, n, &j);
    let numeric = numeric_jacobian(factor, &vars, 1e-6)?;
    let max_abs_error = (&analytic - &numeric).amax();
    let max_rel_error = max_abs_error / numeric.amax().max(1.0);
    Ok(JacobianCheck {
        analytic,
        numeric,
        max_abs_error,
        max_rel_error,
    })
}

/// The variables of `keys` in `values`.
pub(crate) fn gather<'a>(keys: &[Key], values: &'a Values) -> Result<Vec<&'a dyn Variable>, Error> {
    keys.iter().map(|&k| values.get_dyn(k)).collect()
}

/// A factor whose Jacobian is replaced by central differences of its residual: for debugging a
/// suspected wrong Jacobian, or for a residual that no other way differentiates.
pub struct NumericDiff<F> {
    inner: F,
    step: f64,
}

impl<F: Factor> NumericDiff<F> {
    /// Wraps `inner`, differencing with step `step` (1e-6 suits residuals of unit scale).
    pub fn new(inner: F, step: f64) -> Self {
        Self { inner, step }
    }
}

impl<F: Factor> Factor for NumericDiff<F> {
    fn keys(&self) -> &[Key] {
        self.inner.keys()
    }
    fn residual_dim(&self) -> usize {
        self.inner.residual_dim()
    }
    fn evaluate(
        &self,
        vars: &[&dyn Variable],
        residual: &mut [f64],
        jacobian: Option<&mut [f64]>,
    ) -> Result<(), Error> {
        self.inner.evaluate(vars, residual, None)?;
        if let Some(j) = jacobian {
            j.copy_from_slice(numeric_jacobian(&self.inner, vars, self.step)?.as_slice());
        }
        Ok(())
    }
    fn name(&self) -> String {
        format!("NumericDiff<{}>", self.inner.name())
    }
}
