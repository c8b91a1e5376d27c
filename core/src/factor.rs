//! The [`Factor`] trait: a residual over some variables, with its Jacobian.

use crate::error::Error;
use crate::key::Key;
use crate::values::Variable;

/// A residual r(x₁, …, x_k) of dimension m over the variables named by [`keys`](Factor::keys).
///
/// This is the object-safe trait the problem stores. Most factors are written as a
/// [`Residual`](crate::Residual) and wrapped in [`AutoDiff`](crate::AutoDiff), which supplies the
/// Jacobian by dual numbers; implement `Factor` directly for dynamic sizes or hand-written
/// Jacobians of any shape.
///
/// The Jacobian is with respect to the variables' tangent spaces at the current point
/// (∂r(x ⊕ δ)/∂δ at δ = 0), column-major, m rows and Σ dim(xᵢ) columns, the variables' column
/// blocks in key order. The residual is *not* whitened: the problem applies the noise model.
pub trait Factor: Send + Sync {
    /// The keys of the variables, in the order `evaluate` receives them.
    fn keys(&self) -> &[Key];
    /// The residual dimension m.
    fn residual_dim(&self) -> usize;
    /// Writes r into `residual` (length m) and, when asked, ∂r/∂δ into `jacobian`
    /// (m × Σ dim, column-major). `vars` are in key order.
    fn evaluate(
        &self,
        vars: &[&dyn Variable],
        residual: &mut [f64],
        jacobian: Option<&mut [f64]>,
    ) -> Result<(), Error>;
    /// A short name for messages; the type name by default.
    fn name(&self) -> String {
        short_type_name(core::any::type_name::<Self>())
    }
    /// For a wrapper that scales another factor's whitened residual by a factor it decides
    /// itself (the robust back-ends of `sextant-robust`: a switch, an estimated covariance,
    /// a max-mixture), that factor at `vars`, so that its verdict can be read from the
    /// problem that stores it; `None`, the default, for every other factor.
    fn residual_scale(&self, vars: &[&dyn Variable]) -> Result<Option<f64>, Error> {
        let _ = vars;
        Ok(None)
    }
}

/// A boxed factor is a factor, so wrappers generic over `F: Factor` (robust kernels'
/// switchable or mixture forms, for instance) also take `Box<dyn Factor>`.
impl<F: Factor + ?Sized> Factor for Box<F> {
    fn keys(&self) -> &[Key] {
        (**self).keys()
    }
    fn residual_dim(&self) -> usize {
        (**self).residual_dim()
    }
    fn evaluate(
        &self,
        vars: &[&dyn Variable],
        residual: &mut [f64],
        jacobian: Option<&mut [f64]>,
    ) -> Result<(), Error> {
        (**self).evaluate(vars, residual, jacobian)
    }
    fn name(&self) -> String {
        (**self).name()
    }
    fn residual_scale(&self, vars: &[&dyn Variable]) -> Result<Option<f64>, Error> {
        (**self).residual_scale(vars)
    }
}

/// A type name with its module paths removed: `AutoDiff<Between<Se2>, 6, 3>`.
pub(crate) fn short_type_name(full: &str) -> String {
    let mut out = String::with_capacity(full.len());
    let mut ident = String::new();
    let mut chars = full.chars().peekable();
    while let Some(c) = chars.next() {
        if c == ':' && chars.peek() == Some(&':') {
            chars.next();
            ident.clear();
        } else if c.is_alphanumeric() || c == '_' {
            ident.push(c);
        } else {
            out.push_str(&ident);
            ident.clear();
            out.push(c);
        }
    }
    out.push_str(&ident);
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn short_names() {
        assert_eq!(
            super::short_type_name("a::b::AutoDiff<c::Between<d::Se2<f64>>, 6, 3>"),
            "AutoDiff<Between<Se2<f64>>, 6, 3>"
        );
    }
}
