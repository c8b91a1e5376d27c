//! Covariances as variables: dynamic covariance estimation (Pfeifer, Lange & Protzel,
//! "Dynamic covariance estimation — a parameter free approach to robust sensor fusion",
//! MFI 2017) and its closed form.
//!
//! # The cost
//! A factor with residual e, minimum covariance Σ_min = R⁻¹R⁻ᵀ (R its square-root
//! information, what the factor's noise model holds) and an estimated covariance C ⪰ Σ_min
//! costs the negative log-likelihood of a Gaussian with covariance C, shifted to be zero at
//! the minimum:
//!
//! eᵀC⁻¹e + ln det C − ln det Σ_min.
//!
//! C is diagonal in whitened coordinates: with u = R e, C = R⁻¹ diag(c) R⁻ᵀ, c ≥ 1, so the cost
//! is Σᵢ uᵢ²/cᵢ + ln cᵢ (for a diagonal Σ_min, C is the paper's diagonal covariance with
//! Cᵢᵢ ≥ Σ_min,ᵢᵢ). Each cᵢ = exp(vᵢ²) is stored as an unconstrained vᵢ: the square keeps
//! C ⪰ Σ_min and the exponential keeps it positive, by construction and without bounds on
//! the variable (a clamped variable would make the optimiser's predicted and actual decrease
//! disagree at every step in which an inlier's covariance sits at its bound, and stall it).
//!
//! # Why it is a valid least-squares term
//! Each component contributes two residuals: the data residual uᵢ e^{−vᵢ²/2} (uᵢ whitened by
//! the estimated covariance) and the regulariser vᵢ, whose square is ln cᵢ ≥ 0 (and
//! Σᵢ ln cᵢ = ln det C − ln det Σ_min). Their squares add up to exactly the
//! cost above, the Jacobians are smooth everywhere (the regulariser is even linear), and the
//! wrapped factor's dimension m becomes 2m. (Writing the regulariser as √(ln det C −
//! ln det Σ_min) in C itself would have an infinite slope at C = Σ_min, where it starts.)
//!
//! v = 0 is a stationary point of uᵢ²e^{−v²} + v² for every uᵢ, so the variable starts at
//! v₀ = 10⁻² (c = 1.0001, C = Σ_min to 10⁻⁴) rather than exactly at Σ_min: from there an
//! outlier's v grows by about a factor uᵢ² per Gauss-Newton step, an inlier's (|uᵢ| < 1)
//! shrinks by uᵢ².
//!
//! # Closed form (cDCE)
//! For fixed u, fᵢ is minimised by wᵢ* = max(0, ln uᵢ²), i.e. cᵢ = max(1, uᵢ²), leaving
//! fᵢ* = uᵢ² for |uᵢ| ≤ 1 and 1 + ln uᵢ² beyond: a per-component M-estimator that needs no
//! extra variable ([`ClosedFormDce`]); its residual is sign(uᵢ)√fᵢ*.

use nalgebra::{DMatrix, DVector};
use sextant_core::{Error, Factor, Key, NoiseModel, Variable, downcast};

/// The starting v₀ of a covariance variable (see the [module docs](self)).
pub const INITIAL_V: f64 = 1e-2;

/// The closed-form residual sign(u)√f*(u), f* = u² for |u| ≤ 1 and 1 + ln u² beyond, and its
/// derivative.
fn closed_form(u: f64) -> (f64, f64) {
    let q = u * u;
    if q <= 1.0 {
        (u, 1.0)
    } else {
        let root = (1.0 + q.ln()).sqrt();
        (u.signum() * root, 1.0 / (u.abs() * root))
    }
}

/// The optimal log-covariance w* = max(0, ln u²) of one whitened component.
fn optimal_log_covariance(u: f64) -> f64 {
    (u * u).ln().max(0.0)
}

/// A new covariance variable for a residual of dimension `dim`: C = Σ_min to 10⁻⁴ (v = v₀).
pub fn covariance_variable(dim: usize) -> DVector<f64> {
    DVector::from_element(dim, INITIAL_V)
}

/// The covariance C = R⁻¹ diag(exp vᵢ²) R⁻ᵀ that the variable `v` stands for, with R the
/// square-root information of Σ_min (`minimum`).
pub fn covariance(v: &[f64], minimum: &NoiseModel) -> DMatrix<f64> {
    let r_inv = minimum
        .sqrt_information()
        .try_inverse()
        .unwrap_or_else(|| DMatrix::zeros(minimum.dim(), minimum.dim()));
    let d = DMatrix::from_diagonal(&DVector::from_iterator(
        v.len(),
        v.iter().map(|v| (v * v).exp()),
    ));
    &r_inv * d * r_inv.transpose()
}

/// The mean residual scale exp(−ln c̄/2) = (det C / det Σ_min)^{−1/(2n)} of a covariance
/// variable `v`: 1 for an inlier, small for a constraint whose covariance had to grow (what
/// outlier reports threshold).
pub fn scale(v: &[f64]) -> f64 {
    log_scale(&v.iter().map(|v| v * v).collect::<Vec<_>>())
}

/// [`scale`] from the log-covariances ln cᵢ.
fn log_scale(log_c: &[f64]) -> f64 {
    if log_c.is_empty() {
        return 1.0;
    }
    let mean = log_c.iter().sum::<f64>() / log_c.len() as f64;
    (-0.5 * mean).exp()
}

/// Evaluates the inner factor and whitens it: u = R e and, when asked, R ∂e/∂x.
fn whitened<F: Factor>(
    inner: &F,
    noise: &NoiseModel,
    vars: &[&dyn Variable],
    u: &mut [f64],
    jacobian: Option<&mut [f64]>,
) -> Result<(), Error> {
    match jacobian {
        Some(j) => {
            inner.evaluate(vars, u, Some(&mut *j))?;
            noise.whiten_jacobian(j);
        }
        None => inner.evaluate(vars, u, None)?,
    }
    noise.whiten(u);
    Ok(())
}

/// Dynamic covariance estimation on a factor F: F's residual with a covariance variable
/// (see the [module docs](self)), keyed after F's keys; the minimum covariance is F's noise
/// model, which this wrapper applies itself, so it is added to a problem with
/// [`NoiseModel::unit`] of F's dimension ([`Dce::unit_noise`]).
///
/// A covariance variable may be shared by several factors (one per sensor instead of one per
/// constraint): they must then have the same dimension and minimum covariance.
#[derive(Clone, Debug)]
pub struct Dce<F>(Wrapped<F>);

/// What the diagonal and the full covariance wrappers share: the factor, its minimum
/// covariance, and the keys with the covariance variable's last.
#[derive(Clone, Debug)]
struct Wrapped<F> {
    inner: F,
    noise: NoiseModel,
    keys: Vec<Key>,
}

impl<F: Factor> Wrapped<F> {
    fn new(inner: F, minimum: NoiseModel, covariance: Key) -> Result<Self, Error> {
        check_dim(&inner, &minimum)?;
        let mut keys = inner.keys().to_vec();
        keys.push(covariance);
        Ok(Self {
            inner,
            noise: minimum,
            keys,
        })
    }

    fn covariance_key(&self) -> Key {
        self.keys[self.keys.len() - 1]
    }

    /// The covariance variable (the last of `vars`), checked to hold `len` numbers; `name`
    /// gives the factor's name for the error (formatted only then: this runs in every
    /// evaluation).
    fn variable<'a>(
        &self,
        vars: &[&'a dyn Variable],
        len: usize,
        name: impl FnOnce() -> String,
    ) -> Result<&'a DVector<f64>, Error> {
        let v = downcast::<DVector<f64>>(self.covariance_key(), vars[vars.len() - 1])?;
        if v.len() != len {
            return Err(Error::FactorDimension {
                factor: name(),
                keys: self.keys.clone(),
                expected: len,
                found: v.len(),
            });
        }
        Ok(v)
    }
}

impl<F: Factor> Dce<F> {
    /// `inner` with minimum covariance `minimum` and its covariance variable at `covariance`
    /// (create it with [`covariance_variable`]).
    pub fn new(inner: F, minimum: NoiseModel, covariance: Key) -> Result<Self, Error> {
        Wrapped::new(inner, minimum, covariance).map(Self)
    }

    /// The covariance variable's key.
    pub fn covariance_key(&self) -> Key {
        self.0.covariance_key()
    }

    /// The minimum covariance's noise model.
    pub fn minimum(&self) -> &NoiseModel {
        &self.0.noise
    }

    /// The noise model to add this factor with.
    pub fn unit_noise(&self) -> NoiseModel {
        NoiseModel::unit(2 * self.0.inner.residual_dim())
    }
}

fn check_dim<F: Factor>(inner: &F, noise: &NoiseModel) -> Result<(), Error> {
    if noise.dim() != inner.residual_dim() {
        return Err(Error::NoiseDimension {
            factor: inner.name(),
            keys: inner.keys().to_vec(),
            noise: noise.dim(),
            residual: inner.residual_dim(),
        });
    }
    Ok(())
}

impl<F: Factor> Factor for Dce<F> {
    fn keys(&self) -> &[Key] {
        &self.0.keys
    }
    fn residual_dim(&self) -> usize {
        2 * self.0.inner.residual_dim()
    }
    fn evaluate(
        &self,
        vars: &[&dyn Variable],
        residual: &mut [f64],
        jacobian: Option<&mut [f64]>,
    ) -> Result<(), Error> {
        let n = vars.len() - 1;
        let w = &self.0;
        let m = w.inner.residual_dim();
        let v = w.variable(vars, m, || self.name())?;
        let (data, regulariser) = residual.split_at_mut(m);
        let scales: Vec<f64> = v.iter().map(|v| (-0.5 * v * v).exp()).collect();
        match jacobian {
            Some(j) => {
                // Column-major 2m × (Σ dim + m): F's columns first, then one per vᵢ.
                let inner_cols = j.len() / (2 * m) - m;
                let mut inner_j = vec![0.0; m * inner_cols];
                whitened(&w.inner, &w.noise, &vars[..n], data, Some(&mut inner_j))?;
                j.iter_mut().for_each(|x| *x = 0.0);
                for (out, col) in j.chunks_exact_mut(2 * m).zip(inner_j.chunks_exact(m)) {
                    for i in 0..m {
                        out[i] = scales[i] * col[i];
                    }
                }
                for i in 0..m {
                    let out = &mut j[(inner_cols + i) * 2 * m..(inner_cols + i + 1) * 2 * m];
                    out[i] = -v[i] * scales[i] * data[i];
                    out[m + i] = 1.0;
                }
            }
            None => whitened(&w.inner, &w.noise, &vars[..n], data, None)?,
        }
        for i in 0..m {
            data[i] *= scales[i];
            regulariser[i] = v[i];
        }
        Ok(())
    }
    fn name(&self) -> String {
        format!("Dce<{}>", self.0.inner.name())
    }
    /// The mean residual scale of the covariance ([`scale`]).
    fn residual_scale(&self, vars: &[&dyn Variable]) -> Result<Option<f64>, Error> {
        let v = self
            .0
            .variable(vars, self.0.inner.residual_dim(), || self.name())?;
        Ok(Some(scale(v.as_slice())))
    }
}

/// The whitened Cholesky factor K of a full covariance variable `p` of a residual of
/// dimension `n`: C = R⁻¹ K Kᵀ R⁻ᵀ, K lower-triangular with Kᵢᵢ = exp(vᵢ²/2) (vᵢ = `p[i]`) and
/// the entries below the diagonal `p[n..]` row by row.
pub fn full_factor(p: &[f64], n: usize) -> DMatrix<f64> {
    let mut k = DMatrix::zeros(n, n);
    let mut next = n;
    for i in 0..n {
        k[(i, i)] = (0.5 * p[i] * p[i]).exp();
        for j in 0..i {
            k[(i, j)] = p[next];
            next += 1;
        }
    }
    k
}

/// A new full covariance variable for a residual of dimension `dim`: n(n+1)/2 numbers, the
/// diagonal's vᵢ = v₀ (K = I to 10⁻⁴) and zero correlations.
pub fn full_covariance_variable(dim: usize) -> DVector<f64> {
    let mut p = DVector::zeros(dim * (dim + 1) / 2);
    p.rows_mut(0, dim).fill(INITIAL_V);
    p
}

/// The covariance C = R⁻¹ K Kᵀ R⁻ᵀ a full covariance variable `p` stands for.
pub fn full_covariance(p: &[f64], minimum: &NoiseModel) -> DMatrix<f64> {
    let n = minimum.dim();
    let r_inv = minimum
        .sqrt_information()
        .try_inverse()
        .unwrap_or_else(|| DMatrix::zeros(n, n));
    let k = r_inv * full_factor(p, n);
    &k * k.transpose()
}

/// Dynamic covariance estimation with a full covariance, through its Cholesky factor: in
/// whitened coordinates u = R e, C̃ = K Kᵀ with K lower-triangular, Kᵢᵢ = exp(vᵢ²/2) (see
/// [`full_factor`]). The cost uᵀC̃⁻¹u + ln det C̃ is the sum of squares of the data residual
/// K⁻¹u and the regulariser v (ln det C̃ = 2 Σ ln Kᵢᵢ = Σ vᵢ²), so it is a valid least-squares
/// term as in the diagonal case. C is positive definite by construction and its determinant
/// is bounded below by Σ_min's (det C̃ ≥ 1); unlike the diagonal form, the full form bounds the
/// determinant, not every direction, since correlations can trade one variance for another.
#[derive(Clone, Debug)]
pub struct FullDce<F>(Wrapped<F>);

impl<F: Factor> FullDce<F> {
    /// `inner` with minimum covariance `minimum` and its full covariance variable at
    /// `covariance` (create it with [`full_covariance_variable`]).
    pub fn new(inner: F, minimum: NoiseModel, covariance: Key) -> Result<Self, Error> {
        Wrapped::new(inner, minimum, covariance).map(Self)
    }

    /// The noise model to add this factor with.
    pub fn unit_noise(&self) -> NoiseModel {
        NoiseModel::unit(2 * self.0.inner.residual_dim())
    }
}

impl<F: Factor> Factor for FullDce<F> {
    fn keys(&self) -> &[Key] {
        &self.0.keys
    }
    fn residual_dim(&self) -> usize {
        2 * self.0.inner.residual_dim()
    }
    fn evaluate(
        &self,
        vars: &[&dyn Variable],
        residual: &mut [f64],
        jacobian: Option<&mut [f64]>,
    ) -> Result<(), Error> {
        let n = vars.len() - 1;
        let w = &self.0;
        let m = w.inner.residual_dim();
        let p = w.variable(vars, m * (m + 1) / 2, || self.name())?;
        let k = full_factor(p.as_slice(), m);
        let solve = |b: &mut [f64]| {
            // Forward substitution K y = b in place (K has a positive diagonal).
            for i in 0..m {
                let s: f64 = (0..i).map(|j| k[(i, j)] * b[j]).sum();
                b[i] = (b[i] - s) / k[(i, i)];
            }
        };
        let (data, regulariser) = residual.split_at_mut(m);
        let mut inner_j = jacobian
            .as_ref()
            .map(|j| vec![0.0; m * (j.len() / (2 * m) - p.len())]);
        whitened(&w.inner, &w.noise, &vars[..n], data, inner_j.as_deref_mut())?;
        solve(data);
        regulariser.copy_from_slice(&p.as_slice()[..m]);
        if let (Some(j), Some(mut ij)) = (jacobian, inner_j) {
            j.iter_mut().for_each(|x| *x = 0.0);
            let inner_cols = ij.len() / m;
            for (out, col) in j.chunks_exact_mut(2 * m).zip(ij.chunks_exact_mut(m)) {
                solve(col);
                out[..m].copy_from_slice(col);
            }
            // d(K⁻¹u) = −K⁻¹ dK y with y = K⁻¹u: an entry (i, j) of K moves the data residual
            // along −y_j K⁻¹ eᵢ.
            let y: Vec<f64> = data.to_vec();
            let mut entry = |col: usize, i: usize, scale: f64| {
                let mut e = vec![0.0; m];
                e[i] = 1.0;
                solve(&mut e);
                for (out, e) in j[col * 2 * m..col * 2 * m + m].iter_mut().zip(&e) {
                    *out = -scale * e;
                }
            };
            let mut next = m;
            for i in 0..m {
                entry(inner_cols + i, i, y[i] * p[i] * k[(i, i)]);
                for &yj in &y[..i] {
                    entry(inner_cols + next, i, yj);
                    next += 1;
                }
            }
            for i in 0..m {
                j[(inner_cols + i) * 2 * m + m + i] = 1.0;
            }
        }
        Ok(())
    }
    fn name(&self) -> String {
        format!("FullDce<{}>", self.0.inner.name())
    }
    /// The mean residual scale (det C̃)^{−1/(2m)} = exp(−Σ vᵢ²/(2m)) of the covariance, as
    /// [`scale`] of its diagonal's vᵢ (ln det C̃ = Σ vᵢ², see the type's docs).
    fn residual_scale(&self, vars: &[&dyn Variable]) -> Result<Option<f64>, Error> {
        let m = self.0.inner.residual_dim();
        let p = self.0.variable(vars, m * (m + 1) / 2, || self.name())?;
        Ok(Some(scale(&p.as_slice()[..m])))
    }
}

/// The closed form of dynamic covariance estimation (cDCE): the covariance eliminated at its
/// optimum cᵢ = max(1, uᵢ²) per whitened component (see the [module docs](self)); no extra
/// variable. Added with [`NoiseModel::unit`] ([`ClosedFormDce::unit_noise`]), since it
/// whitens with F's noise model itself.
#[derive(Clone, Debug)]
pub struct ClosedFormDce<F> {
    inner: F,
    noise: NoiseModel,
}

impl<F: Factor> ClosedFormDce<F> {
    /// `inner` with minimum covariance `minimum`.
    pub fn new(inner: F, minimum: NoiseModel) -> Result<Self, Error> {
        check_dim(&inner, &minimum)?;
        Ok(Self {
            inner,
            noise: minimum,
        })
    }

    /// The noise model to add this factor with.
    pub fn unit_noise(&self) -> NoiseModel {
        NoiseModel::unit(self.inner.residual_dim())
    }

    /// The residual scale ([`scale`]) of the optimal covariance at `vars`.
    pub fn scale(&self, vars: &[&dyn Variable]) -> Result<f64, Error> {
        let mut u = vec![0.0; self.inner.residual_dim()];
        whitened(&self.inner, &self.noise, vars, &mut u, None)?;
        Ok(log_scale(
            &u.into_iter()
                .map(optimal_log_covariance)
                .collect::<Vec<_>>(),
        ))
    }
}

impl<F: Factor> Factor for ClosedFormDce<F> {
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
        let m = residual.len();
        let mut jacobian = jacobian;
        whitened(
            &self.inner,
            &self.noise,
            vars,
            residual,
            jacobian.as_deref_mut(),
        )?;
        for i in 0..m {
            let (r, dr_du) = closed_form(residual[i]);
            residual[i] = r;
            if let Some(j) = jacobian.as_deref_mut() {
                for col in j.chunks_exact_mut(m) {
                    col[i] *= dr_du;
                }
            }
        }
        Ok(())
    }
    fn name(&self) -> String {
        format!("ClosedFormDce<{}>", self.inner.name())
    }
    /// [`ClosedFormDce::scale`].
    fn residual_scale(&self, vars: &[&dyn Variable]) -> Result<Option<f64>, Error> {
        self.scale(vars).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form is the minimum over w of the split form's cost u²e^{−w} + w.
    #[test]
    fn closed_form_is_the_minimum_over_the_covariance() {
        for u in [-3.0f64, -0.4, 0.0, 0.7, 2.5, 40.0] {
            let (r, _) = closed_form(u);
            let w_star = optimal_log_covariance(u);
            let best = u * u * (-w_star).exp() + w_star;
            assert!((r * r - best).abs() < 1e-12, "u {u}");
            for w in [0.0f64, 0.1, 1.0, 3.0, 8.0] {
                assert!(u * u * (-w).exp() + w >= best - 1e-12, "u {u} w {w}");
            }
            let h = 1e-6;
            let numeric = (closed_form(u + h).0 - closed_form(u - h).0) / (2.0 * h);
            if (u.abs() - 1.0).abs() > 1e-3 {
                assert!((closed_form(u).1 - numeric).abs() < 1e-6, "u {u}");
            }
        }
    }
}
