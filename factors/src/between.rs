//! [`Between`]: the relative-pose factor on any Lie group.

use core::marker::PhantomData;

use sextant_core::{Error, Factor, Key, Variable, downcast};
use sextant_manifolds::{LieGroup, TangentVector};

use crate::chart::{Chart, LogChart};

/// The measurement z of xᵢ⁻¹ ∘ xⱼ, with error e = C(z⁻¹ ∘ xᵢ⁻¹ ∘ xⱼ) in the chart C
/// ([`LogChart`] by default, as GTSAM's `BetweenFactor`; [`G2oChart`](crate::G2oChart) for g2o
/// files' own convention).
///
/// `Between::new(X(0), X(1), z)` measures in the [`LogChart`]; another chart is given by value
/// to [`with_chart`](Between::with_chart): `Between::with_chart(X(0), X(1), z, G2oChart)`.
///
/// The Jacobians are analytic for every group. With Δ = z⁻¹ xᵢ⁻¹ xⱼ, right perturbations give
/// Δ(xⱼ ⊕ τ) = Δ ∘ Exp(τ) and Δ(xᵢ ⊕ τ) = Δ ∘ Exp(−Ad(xⱼ⁻¹ xᵢ) τ), so
/// ∂e/∂xⱼ = C′(Δ) and ∂e/∂xᵢ = −C′(Δ) Ad(xⱼ⁻¹ xᵢ).
#[derive(Clone, Debug)]
pub struct Between<G, C = LogChart> {
    keys: [Key; 2],
    measured: G,
    inverse: G,
    _chart: PhantomData<C>,
}

impl<G: LieGroup<Scalar = f64>> Between<G, LogChart> {
    /// The factor on (`from`, `to`) measuring `measured` ≈ x_from⁻¹ ∘ x_to, its error in the
    /// [`LogChart`] (the chart is inferred: no type annotation needed).
    ///
    /// ```
    /// use sextant_core::symbols::X;
    /// use sextant_factors::Between;
    /// use sextant_manifolds::Se2;
    ///
    /// let odometry = Between::new(X(0), X(1), Se2::new(1.0, 0.0, 0.1));
    /// ```
    pub fn new(from: Key, to: Key, measured: G) -> Self {
        Self::with_chart(from, to, measured, LogChart)
    }
}

impl<G: LieGroup<Scalar = f64>, C: Chart<G>> Between<G, C> {
    /// The factor on (`from`, `to`) measuring `measured` ≈ x_from⁻¹ ∘ x_to, its error in the
    /// chart `chart` (a unit type, e.g. [`G2oChart`](crate::G2oChart)).
    pub fn with_chart(from: Key, to: Key, measured: G, chart: C) -> Self {
        let _ = chart;
        Self {
            keys: [from, to],
            inverse: measured.inverse(),
            measured,
            _chart: PhantomData,
        }
    }

    /// The measurement z.
    pub fn measured(&self) -> &G {
        &self.measured
    }

    /// The error and its two Jacobians at (xᵢ, xⱼ).
    pub fn error_with_jacobians(&self, xi: &G, xj: &G) -> (G::Tangent, G::Jacobian, G::Jacobian) {
        let relative = xi.inverse().compose(xj);
        let delta = self.inverse.compose(&relative);
        let jc = C::jacobian(&delta);
        let ji = -(jc * relative.inverse().adjoint());
        (C::coordinates(&delta), ji, jc)
    }

    /// The error at (xᵢ, xⱼ).
    pub fn error(&self, xi: &G, xj: &G) -> G::Tangent {
        C::coordinates(&self.inverse.compose(&xi.inverse().compose(xj)))
    }
}

/// Copies an n × n Jacobian into the column block starting at column `col` of a column-major
/// matrix with `n` rows.
fn write_block<J: core::ops::Index<(usize, usize), Output = f64>>(
    j: &J,
    n: usize,
    col: usize,
    out: &mut [f64],
) {
    for c in 0..n {
        for r in 0..n {
            out[(col + c) * n + r] = j[(r, c)];
        }
    }
}

impl<G: LieGroup<Scalar = f64>, C: Chart<G>> Factor for Between<G, C> {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn residual_dim(&self) -> usize {
        self.measured.dim()
    }
    fn evaluate(
        &self,
        vars: &[&dyn Variable],
        residual: &mut [f64],
        jacobian: Option<&mut [f64]>,
    ) -> Result<(), Error> {
        let xi = downcast::<G>(self.keys[0], vars[0])?;
        let xj = downcast::<G>(self.keys[1], vars[1])?;
        match jacobian {
            None => residual.copy_from_slice(self.error(xi, xj).as_slice()),
            Some(out) => {
                let n = self.measured.dim();
                let (e, ji, jj) = self.error_with_jacobians(xi, xj);
                residual.copy_from_slice(e.as_slice());
                write_block(&ji, n, 0, out);
                write_block(&jj, n, n, out);
            }
        }
        Ok(())
    }
    fn name(&self) -> String {
        let g = core::any::type_name::<G>();
        let g = g.rsplit("::").next().unwrap_or(g);
        format!("Between<{g}, {}>", C::NAME)
    }
}
