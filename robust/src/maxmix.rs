//! Max-mixtures (Olson & Agarwal, "Inference on networks of mixtures for robust robot
//! mapping", RSS 2012).
//!
//! A measurement's likelihood is a mixture of Gaussians, approximated by its best component:
//! p(z | x) ≈ maxₖ wₖ N(e(x); 0, Λₖ⁻¹). Its negative log is, for the winning component k,
//!
//! ½ eᵀΛₖe + ℓₖ,  ℓₖ = −ln wₖ − ½ ln det Λₖ,
//!
//! one Gaussian at a time, so the problem stays a least-squares problem. The constant is
//! carried as an extra residual √(2(ℓₖ − minⱼ ℓⱼ)) ≥ 0 with zero Jacobian, so the cost the
//! optimiser compares across steps is the true one even when the winning component changes.

use nalgebra::DMatrix;
use sextant_core::{Error, Factor, Key, NoiseModel, Variable};

/// One Gaussian of a mixture: its weight and its noise model (information Λₖ).
#[derive(Clone, Debug)]
pub struct Component {
    /// The mixture weight wₖ > 0 (weights need not sum to one: only ratios matter).
    pub weight: f64,
    /// The component's noise model.
    pub noise: NoiseModel,
}

/// A factor F whose residual's noise is a max-mixture. F's residual is whitened here by the
/// winning component, so the factor is added with [`NoiseModel::unit`] of dimension
/// F's + 1 ([`MaxMixture::unit_noise`]).
#[derive(Clone, Debug)]
pub struct MaxMixture<F> {
    inner: F,
    components: Vec<Component>,
    /// √(2(ℓₖ − minⱼ ℓⱼ)) per component.
    offsets: Vec<f64>,
}

fn log_det_information(noise: &NoiseModel) -> f64 {
    let r: DMatrix<f64> = noise.sqrt_information();
    2.0 * r.diagonal().iter().map(|d| d.abs().ln()).sum::<f64>()
}

impl<F: Factor> MaxMixture<F> {
    /// `inner` with the mixture `components` (at least one, each of F's dimension, weights
    /// positive and finite).
    pub fn new(inner: F, components: Vec<Component>) -> Result<Self, Error> {
        if components.is_empty() {
            return Err(Error::InvalidOption(format!(
                "max-mixture on {}: no components",
                inner.name()
            )));
        }
        for c in &components {
            if c.noise.dim() != inner.residual_dim() {
                return Err(Error::NoiseDimension {
                    factor: inner.name(),
                    keys: inner.keys().to_vec(),
                    noise: c.noise.dim(),
                    residual: inner.residual_dim(),
                });
            }
            if !(c.weight > 0.0 && c.weight.is_finite()) {
                return Err(Error::InvalidOption(format!(
                    "max-mixture on {}: component weight {} is not positive and finite",
                    inner.name(),
                    c.weight
                )));
            }
        }
        let ell: Vec<f64> = components
            .iter()
            .map(|c| -c.weight.ln() - 0.5 * log_det_information(&c.noise))
            .collect();
        let min = ell.iter().copied().fold(f64::INFINITY, f64::min);
        let offsets = ell.iter().map(|l| (2.0 * (l - min)).sqrt()).collect();
        Ok(Self {
            inner,
            components,
            offsets,
        })
    }

    /// The usual robust pair: the measurement's own Gaussian `noise` with weight 1 − `w`, and a
    /// null hypothesis with weight `w` and the information scaled by `scale` (≪ 1), which
    /// explains an outlier at a constant cost instead of a quadratic one.
    pub fn with_null_hypothesis(
        inner: F,
        noise: NoiseModel,
        w: f64,
        scale: f64,
    ) -> Result<Self, Error> {
        if !(w > 0.0 && w < 1.0 && scale > 0.0 && scale <= 1.0) {
            return Err(Error::InvalidOption(format!(
                "max-mixture null hypothesis: weight {w} must be in (0, 1) and the information \
                 scale {scale} in (0, 1]"
            )));
        }
        let null = NoiseModel::from_information(noise.information() * scale)?;
        Self::new(
            inner,
            vec![
                Component {
                    weight: 1.0 - w,
                    noise,
                },
                Component {
                    weight: w,
                    noise: null,
                },
            ],
        )
    }

    /// The noise model to add this factor with.
    pub fn unit_noise(&self) -> NoiseModel {
        NoiseModel::unit(self.inner.residual_dim() + 1)
    }

    /// The index of the winning component at `vars` (0 is the first given: the measurement's
    /// own Gaussian for [`with_null_hypothesis`](Self::with_null_hypothesis)).
    pub fn active(&self, vars: &[&dyn Variable]) -> Result<usize, Error> {
        let mut e = vec![0.0; self.inner.residual_dim()];
        self.inner.evaluate(vars, &mut e, None)?;
        Ok(self.best(&e, &mut e.clone()))
    }

    /// The component of least cost for the raw residual `e`; `scratch` has e's length.
    fn best(&self, e: &[f64], scratch: &mut [f64]) -> usize {
        let mut best = (0, f64::INFINITY);
        for (k, c) in self.components.iter().enumerate() {
            scratch.copy_from_slice(e);
            c.noise.whiten(scratch);
            let cost = scratch.iter().map(|v| v * v).sum::<f64>() + self.offsets[k].powi(2);
            if cost < best.1 {
                best = (k, cost);
            }
        }
        best.0
    }
}

impl<F: Factor> Factor for MaxMixture<F> {
    fn keys(&self) -> &[Key] {
        self.inner.keys()
    }
    fn residual_dim(&self) -> usize {
        self.inner.residual_dim() + 1
    }
    fn evaluate(
        &self,
        vars: &[&dyn Variable],
        residual: &mut [f64],
        jacobian: Option<&mut [f64]>,
    ) -> Result<(), Error> {
        let m = self.inner.residual_dim();
        let mut e = vec![0.0; m];
        let mut inner_j = jacobian.as_ref().map(|j| vec![0.0; j.len() / (m + 1) * m]);
        self.inner.evaluate(vars, &mut e, inner_j.as_deref_mut())?;
        let k = self.best(&e, &mut residual[..m]);
        let noise = &self.components[k].noise;
        residual[..m].copy_from_slice(&e);
        noise.whiten(&mut residual[..m]);
        residual[m] = self.offsets[k];
        if let (Some(j), Some(mut ij)) = (jacobian, inner_j) {
            noise.whiten_jacobian(&mut ij);
            for (out, col) in j.chunks_exact_mut(m + 1).zip(ij.chunks_exact(m)) {
                out[..m].copy_from_slice(col);
                out[m] = 0.0;
            }
        }
        Ok(())
    }
    fn name(&self) -> String {
        format!("MaxMixture<{}>", self.inner.name())
    }
    /// 1 when the first component wins (the measurement's own Gaussian for
    /// [`with_null_hypothesis`](Self::with_null_hypothesis)), 0 when another does.
    fn residual_scale(&self, vars: &[&dyn Variable]) -> Result<Option<f64>, Error> {
        Ok(Some(if self.active(vars)? == 0 { 1.0 } else { 0.0 }))
    }
}
