//! Switchable constraints (Sünderhauf & Protzel, "Switchable constraints for robust pose
//! graph SLAM", IROS 2012).
//!
//! A wrapped factor's residual r is multiplied by ψ(s), a function of a switch variable s
//! that the optimiser estimates with the poses; a prior pulls s towards "on". The cost of one
//! switchable constraint is (the paper's eq. 6)
//!
//! ‖ψ(s) r‖²_Σ + ‖s − γ‖²_Ξ,
//!
//! so an outlier can lower its cost by switching itself off, at the price of the prior.

use nalgebra::Vector1;
use sextant_core::{Error, Factor, Key, NoiseModel, Variable, downcast};
use sextant_factors::Prior;

/// The switch function ψ.
///
/// The linear switch variable is left unbounded rather than clamped to [0, 1]: the cost
/// ψ²χ² + (1 − s)²/σ² is smallest at s = 1/(1 + σ²χ²) ∈ (0, 1] whatever the clamp, and without
/// it the problem stays smooth, so a step's predicted and actual decrease agree (measured on
/// M3500 with 100 outliers: the same solution as a clamped variable, and a clamped argument
/// with ψ′ = 0 outside [0, 1] stalled at 14 m ATE). The sigmoid's argument is clamped to
/// [−10, 10], where it is flat anyway.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SwitchFunction {
    /// ψ(s) = s: the form Vertigo ships and the paper recommends (initial value 1, prior mean
    /// 1, prior σ 1).
    #[default]
    Linear,
    /// ψ(s) = 1 / (1 + e⁻ˢ) with s clamped to [−10, 10]: the paper's first form (initial
    /// value 10, prior mean 10, prior σ 20).
    Sigmoid,
}

impl SwitchFunction {
    /// ψ(s) and ψ′(s).
    pub fn apply(self, s: f64) -> (f64, f64) {
        match self {
            Self::Linear => (s, 1.0),
            Self::Sigmoid if (-10.0..=10.0).contains(&s) => {
                let p = 1.0 / (1.0 + (-s).exp());
                (p, p * (1.0 - p))
            }
            Self::Sigmoid => (1.0 / (1.0 + (-s.clamp(-10.0, 10.0)).exp()), 0.0),
        }
    }

    /// The paper's initial value, which is also the prior's mean.
    pub fn initial(self) -> f64 {
        match self {
            Self::Linear => 1.0,
            Self::Sigmoid => 10.0,
        }
    }

    /// The paper's prior standard deviation.
    pub fn prior_sigma(self) -> f64 {
        match self {
            Self::Linear => 1.0,
            Self::Sigmoid => 20.0,
        }
    }

    /// A switch variable at `value`.
    pub fn variable(self, value: f64) -> Vector1<f64> {
        Vector1::new(value)
    }

    /// The prior factor on the switch `key` with mean `mean` and its noise model (σ).
    pub fn prior(
        self,
        key: Key,
        mean: f64,
        sigma: f64,
    ) -> Result<(Prior<Vector1<f64>>, NoiseModel), Error> {
        Ok((
            Prior::new(key, self.variable(mean)),
            NoiseModel::isotropic(1, sigma)?,
        ))
    }
}

/// A factor F whose residual is scaled by ψ(s) of the switch variable s (a scalar
/// `Vector1`, see [`SwitchFunction::variable`]), keyed after F's own keys.
///
/// The noise model stays F's: a scalar factor commutes with whitening, so ‖R ψ r‖² = ψ²‖R r‖².
/// Jacobian: [ψ ∂r/∂x, ψ′(s) r], the switch column last.
#[derive(Clone, Debug)]
pub struct Switchable<F> {
    inner: F,
    keys: Vec<Key>,
    function: SwitchFunction,
}

impl<F: Factor> Switchable<F> {
    /// `inner` governed by the switch variable `switch`.
    pub fn new(inner: F, switch: Key, function: SwitchFunction) -> Self {
        let mut keys = inner.keys().to_vec();
        keys.push(switch);
        Self {
            inner,
            keys,
            function,
        }
    }

    /// The switch variable's key.
    pub fn switch(&self) -> Key {
        self.keys[self.keys.len() - 1]
    }

    /// The switch function.
    pub fn function(&self) -> SwitchFunction {
        self.function
    }

    /// The wrapped factor.
    pub fn inner(&self) -> &F {
        &self.inner
    }
}

impl<F: Factor> Factor for Switchable<F> {
    fn keys(&self) -> &[Key] {
        &self.keys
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
        let n = vars.len() - 1;
        let switch = downcast::<Vector1<f64>>(self.switch(), vars[n])?;
        let (psi, dpsi) = self.function.apply(switch.x);
        let m = residual.len();
        match jacobian {
            Some(j) => {
                let (inner_j, switch_col) = j.split_at_mut(j.len() - m);
                self.inner.evaluate(&vars[..n], residual, Some(inner_j))?;
                inner_j.iter_mut().for_each(|v| *v *= psi);
                for (c, r) in switch_col.iter_mut().zip(residual.iter()) {
                    *c = dpsi * r;
                }
            }
            None => self.inner.evaluate(&vars[..n], residual, None)?,
        }
        residual.iter_mut().for_each(|v| *v *= psi);
        Ok(())
    }
    fn name(&self) -> String {
        format!("Switchable<{}>", self.inner.name())
    }
    /// ψ(s), the factor the switch multiplies the residual by.
    fn residual_scale(&self, vars: &[&dyn Variable]) -> Result<Option<f64>, Error> {
        let last = vars.last().ok_or(Error::MissingKey(self.switch()))?;
        let switch = downcast::<Vector1<f64>>(self.switch(), *last)?;
        Ok(Some(self.function.apply(switch.x).0))
    }
}
