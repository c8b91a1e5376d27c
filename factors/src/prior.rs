//! [`Prior`]: a measurement of one variable.

use sextant_core::{Error, Factor, Key, Variable, downcast};
use sextant_manifolds::{Manifold, TangentVector};

/// A direct measurement z of a variable on any manifold: e = x ⊖ z, with the Jacobian the
/// manifold supplies ([`Manifold::minus_jacobian`]).
#[derive(Clone, Debug)]
pub struct Prior<M> {
    keys: [Key; 1],
    measured: M,
}

impl<M: Manifold<Scalar = f64>> Prior<M> {
    /// The prior `measured` on `key`.
    pub fn new(key: Key, measured: M) -> Self {
        Self {
            keys: [key],
            measured,
        }
    }

    /// The measurement z.
    pub fn measured(&self) -> &M {
        &self.measured
    }
}

impl<M: Manifold<Scalar = f64>> Factor for Prior<M> {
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
        let x = downcast::<M>(self.keys[0], vars[0])?;
        if x.dim() != self.measured.dim() {
            return Err(Error::FactorDimension {
                factor: self.name(),
                keys: self.keys.to_vec(),
                expected: self.measured.dim(),
                found: x.dim(),
            });
        }
        residual.copy_from_slice(x.minus(&self.measured).as_slice());
        if let Some(j) = jacobian {
            x.minus_jacobian(&self.measured, j);
        }
        Ok(())
    }
}
