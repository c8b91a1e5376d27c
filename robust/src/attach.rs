//! One call to make any factor robust: [`attach`] adds the factor with a method
//! ([`Robustify`]) and the method's auxiliary variables and priors, and returns a handle
//! ([`Attached`]) that answers the one question every method answers the same way: by what
//! factor did the method end up multiplying the factor's whitened residual, and is the
//! factor therefore rejected?
//!
//! That scale is √ρ′(s) for a kernel (the DCS scale s of Agarwal et al. for [`Dcs`]), ψ(s)
//! for a switch, exp(−w̄/2) for an estimated covariance (w̄ the mean log-covariance in
//! whitened coordinates), √w for a GNC weight, 1 or 0 for the winning max-mixture
//! component. A factor is rejected when its scale is below [`REJECTED_BELOW`].
//!
//! ```
//! use sextant_core::{NoiseModel, Problem, symbols::X};
//! use sextant_factors::Prior;
//! use sextant_robust::{Robustify, attach};
//! use nalgebra::Vector2;
//!
//! let mut problem = Problem::new();
//! problem.add_variable(X(0), Vector2::new(0.0, 0.0));
//! let noise = NoiseModel::isotropic(2, 0.1).unwrap();
//! let far = Box::new(Prior::new(X(0), Vector2::new(5.0, 0.0)));
//! let dcs = attach(&mut problem, &Robustify::dcs(1.0), far, noise).unwrap();
//! assert!(dcs.rejected(&problem).unwrap()); // χ² = 2500: scale 2/2501
//! ```

use std::sync::Arc;

use nalgebra::DVector;
use sextant_core::{Factor, FactorId, Key, NoiseModel, Problem, RobustKernel, Variable};

use crate::covariance::{covariance_variable, full_covariance_variable};
use crate::error::RobustError;
use crate::gnc::GncWeight;
use crate::{ClosedFormDce, Component, Dce, Dcs, FullDce, MaxMixture, SwitchFunction, Switchable};

/// A factor is rejected when its residual scale ([`Attached::scale`]) ends below this.
pub const REJECTED_BELOW: f64 = 0.5;

/// A robust method for one factor, as [`attach`] puts it on.
#[derive(Clone, Debug)]
pub enum Robustify {
    /// An M-estimator through the core's kernel hook (any [`RobustKernel`]: [`Dcs`],
    /// [`Huber`](crate::Huber), ...).
    Kernel(Arc<dyn RobustKernel>),
    /// A switchable constraint ([`Switchable`]).
    Switchable {
        /// The switch function ψ.
        function: SwitchFunction,
        /// Which switch variable governs the factor.
        switch: Switch,
    },
    /// Dynamic covariance estimation ([`Dce`], [`FullDce`]), the factor's noise model being
    /// the minimum covariance.
    Dce {
        /// Diagonal or full covariance.
        form: CovarianceForm,
        /// The covariance variable: `None` for a new one of this factor's own, at Σ_min
        /// ([`covariance_variable`], [`full_covariance_variable`]); `Some(key)` for one in the
        /// problem already, shared by several factors of the same dimension and minimum
        /// covariance (one per sensor, say) or started elsewhere.
        covariance: Option<Key>,
    },
    /// The closed form of DCE ([`ClosedFormDce`]): no extra variable.
    ClosedFormDce,
    /// A max-mixture ([`MaxMixture`]) of Gaussians around the factor's own noise model, the
    /// first component the one a factor that is kept wins.
    MaxMixture(Vec<Mixand>),
    /// Graduated non-convexity: the factor is added plain, for a [`Gnc`](crate::Gnc) built
    /// from its handle ([`Gnc::attached`](crate::Gnc::attached)) to reweight.
    Gnc,
}

/// The switch variable of a [`Robustify::Switchable`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Switch {
    /// A new switch variable of the factor's own at the function's initial value, with a
    /// prior of that mean and standard deviation `prior_sigma` (Sünderhauf & Protzel's
    /// prior, [`SwitchFunction::prior_sigma`]).
    New {
        /// The prior's standard deviation.
        prior_sigma: f64,
    },
    /// A switch variable in the problem already (shared by several factors, or read from a
    /// file with its own value and prior: see [`add_switch`]).
    Existing(Key),
}

/// The form of an estimated covariance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum CovarianceForm {
    /// Diagonal in whitened coordinates ([`Dce`]).
    #[default]
    Diagonal,
    /// Full, through its Cholesky factor ([`FullDce`]).
    Full,
}

impl CovarianceForm {
    /// The length of the covariance variable of a residual of dimension `dim`.
    pub fn len(self, dim: usize) -> usize {
        match self {
            Self::Diagonal => dim,
            Self::Full => dim * (dim + 1) / 2,
        }
    }

    /// A new covariance variable at Σ_min for a residual of dimension `dim`.
    pub fn variable(self, dim: usize) -> DVector<f64> {
        match self {
            Self::Diagonal => covariance_variable(dim),
            Self::Full => full_covariance_variable(dim),
        }
    }
}

/// One component of a [`Robustify::MaxMixture`], relative to the factor's noise model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mixand {
    /// Its weight wₖ > 0 (only ratios matter).
    pub weight: f64,
    /// The factor's information is multiplied by this (1 for the measurement's own
    /// Gaussian, ≪ 1 for a null hypothesis).
    pub information_scale: f64,
}

impl Robustify {
    /// An M-estimator.
    pub fn kernel(kernel: impl RobustKernel + 'static) -> Self {
        Self::Kernel(Arc::new(kernel))
    }

    /// Dynamic covariance scaling with Φ = `phi` (χ² units).
    pub fn dcs(phi: f64) -> Self {
        Self::kernel(Dcs { phi })
    }

    /// A switchable constraint on a new switch variable with the paper's prior for
    /// `function` (linear: initial value 1, prior σ 1).
    pub fn switchable(function: SwitchFunction) -> Self {
        Self::Switchable {
            function,
            switch: Switch::New {
                prior_sigma: function.prior_sigma(),
            },
        }
    }

    /// A switchable constraint on the existing switch variable `key`.
    pub fn on_switch(key: Key, function: SwitchFunction) -> Self {
        Self::Switchable {
            function,
            switch: Switch::Existing(key),
        }
    }

    /// DCE with a new diagonal covariance variable of the factor's own.
    pub fn dce() -> Self {
        Self::Dce {
            form: CovarianceForm::Diagonal,
            covariance: None,
        }
    }

    /// A max-mixture of the factor's Gaussian (weight 1 − `weight`) and a null hypothesis
    /// (weight `weight`, information scaled by `scale`), as
    /// [`MaxMixture::with_null_hypothesis`].
    pub fn null_hypothesis(weight: f64, scale: f64) -> Self {
        Self::MaxMixture(vec![
            Mixand {
                weight: 1.0 - weight,
                information_scale: 1.0,
            },
            Mixand {
                weight,
                information_scale: scale,
            },
        ])
    }
}

/// A factor that applies its noise model itself (the covariance estimators and
/// max-mixtures), so that the problem must add it with a unit noise model of its residual's
/// dimension: [`add_whitened`] does.
pub trait Whitening: Factor {
    /// The noise model to add the factor with.
    fn unit_noise(&self) -> NoiseModel;
}

impl<F: Factor> Whitening for Dce<F> {
    fn unit_noise(&self) -> NoiseModel {
        Dce::unit_noise(self)
    }
}

impl<F: Factor> Whitening for FullDce<F> {
    fn unit_noise(&self) -> NoiseModel {
        FullDce::unit_noise(self)
    }
}

impl<F: Factor> Whitening for ClosedFormDce<F> {
    fn unit_noise(&self) -> NoiseModel {
        ClosedFormDce::unit_noise(self)
    }
}

impl<F: Factor> Whitening for MaxMixture<F> {
    fn unit_noise(&self) -> NoiseModel {
        MaxMixture::unit_noise(self)
    }
}

/// Adds a self-whitening factor with its unit noise model.
pub fn add_whitened(
    problem: &mut Problem,
    factor: impl Whitening + 'static,
) -> Result<FactorId, sextant_core::Error> {
    let unit = factor.unit_noise();
    problem.add_entry(Box::new(factor), unit, None)
}

/// A switch variable added by [`add_switch`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SwitchVariable {
    /// Its key (allocated: it collides with no other variable).
    pub key: Key,
    /// Its prior factor, if it has one.
    pub prior: Option<FactorId>,
}

/// Adds a switch variable for `function` at `value` with, when given, a prior of
/// (mean, standard deviation) `prior`: a switch for factors attached with
/// [`Switch::Existing`], such as one a file defines with its own value and prior and shares
/// between edges.
pub fn add_switch(
    problem: &mut Problem,
    function: SwitchFunction,
    value: f64,
    prior: Option<(f64, f64)>,
) -> Result<SwitchVariable, RobustError> {
    let key = problem.allocate_keys(1).key(0);
    problem.add_variable(key, function.variable(value));
    let prior = match prior {
        Some((mean, sigma)) => {
            let (factor, noise) = function.prior(key, mean, sigma)?;
            Some(problem.add_factor(factor, noise)?)
        }
        None => None,
    };
    Ok(SwitchVariable { key, prior })
}

/// How an [`Attached`] factor's scale is read.
#[derive(Clone, Debug)]
enum Verdict {
    /// √ρ′(s) of this kernel at the factor's squared whitened norm.
    Kernel(Arc<dyn RobustKernel>),
    /// The wrapper's own [`Factor::residual_scale`].
    Wrapper,
    /// √w of the GNC weight.
    Gnc(Arc<GncWeight>),
}

/// A factor made robust by [`attach`]: its id, the auxiliary variables and prior added for
/// it, and its verdict.
///
/// The verdict is one scale per factor, the factor by which the method ended up multiplying
/// its whitened residual: √ρ′(s) for a kernel (the DCS scale s of Agarwal et al. for
/// [`Dcs`]), ψ(s) for a switch, exp(−w̄/2) for an estimated covariance (w̄ the mean
/// log-covariance in whitened coordinates), √w for a GNC weight, 1 or 0 for the winning
/// max-mixture component. The factor is rejected when it is below [`REJECTED_BELOW`].
#[derive(Clone, Debug)]
pub struct Attached {
    id: FactorId,
    verdict: Verdict,
    switch: Option<Key>,
    covariance: Option<Key>,
    prior: Option<FactorId>,
}

impl Attached {
    /// The factor's id in the problem (the wrapper's, for the methods that wrap it).
    pub fn id(&self) -> FactorId {
        self.id
    }

    /// The switch variable governing the factor (switchable constraints).
    pub fn switch(&self) -> Option<Key> {
        self.switch
    }

    /// The covariance variable of the factor (DCE).
    pub fn covariance(&self) -> Option<Key> {
        self.covariance
    }

    /// The prior added with the factor's own switch.
    pub fn prior(&self) -> Option<FactorId> {
        self.prior
    }

    pub(crate) fn gnc_weight(&self) -> Option<Arc<GncWeight>> {
        match &self.verdict {
            Verdict::Gnc(w) => Some(w.clone()),
            _ => None,
        }
    }

    /// The factor by which the method multiplies the factor's whitened residual at the
    /// problem's current values (see [`Attached`]); 1 for a GNC factor before its
    /// [`Gnc`](crate::Gnc) has run.
    ///
    /// # Errors
    /// [`RobustError::MissingFactor`] when the factor was removed; a variable missing or of
    /// the wrong type.
    pub fn scale(&self, problem: &Problem) -> Result<f64, RobustError> {
        let factor = problem
            .factor(self.id)
            .ok_or(RobustError::MissingFactor(self.id))?;
        Ok(match &self.verdict {
            Verdict::Kernel(kernel) => kernel.evaluate(problem.squared_norm(self.id)?)[1]
                .max(0.0)
                .sqrt(),
            Verdict::Wrapper => {
                let values = problem.values();
                let vars = factor
                    .keys()
                    .iter()
                    .map(|key| values.get_dyn(*key))
                    .collect::<Result<Vec<&dyn Variable>, _>>()?;
                factor.residual_scale(&vars)?.unwrap_or(1.0)
            }
            Verdict::Gnc(weight) => weight.get().sqrt(),
        })
    }

    /// Whether the factor is rejected: its [`scale`](Self::scale) is below
    /// [`REJECTED_BELOW`].
    pub fn rejected(&self, problem: &Problem) -> Result<bool, RobustError> {
        Ok(self.scale(problem)? < REJECTED_BELOW)
    }
}

/// Adds `factor` with noise model `noise` to `problem` under `method`, with the method's
/// auxiliary variables (a switch with its prior, a covariance) on allocated keys
/// ([`Problem::allocate_keys`]), and returns its handle. Wrappers that whiten the residual
/// themselves are added with their unit noise model; `noise` is then their minimum
/// covariance or mixture base.
///
/// # Errors
/// A factor or noise model the problem refuses; an existing switch or covariance variable
/// that is not in the problem or has the wrong length; an invalid mixture.
pub fn attach(
    problem: &mut Problem,
    method: &Robustify,
    factor: Box<dyn Factor>,
    noise: NoiseModel,
) -> Result<Attached, RobustError> {
    let mut out = Attached {
        id: FactorId(usize::MAX),
        verdict: Verdict::Wrapper,
        switch: None,
        covariance: None,
        prior: None,
    };
    out.id = match method {
        Robustify::Kernel(kernel) => {
            out.verdict = Verdict::Kernel(kernel.clone());
            problem.add_entry(factor, noise, Some(kernel.clone()))?
        }
        Robustify::Switchable { function, switch } => {
            let key = match *switch {
                Switch::New { prior_sigma } => {
                    let initial = function.initial();
                    let added =
                        add_switch(problem, *function, initial, Some((initial, prior_sigma)))?;
                    out.prior = added.prior;
                    added.key
                }
                Switch::Existing(key) if problem.values().contains(key) => key,
                Switch::Existing(key) => return Err(RobustError::MissingVariable(key)),
            };
            out.switch = Some(key);
            let wrapped = Switchable::new(factor, key, *function);
            problem.add_entry(Box::new(wrapped), noise, None)?
        }
        Robustify::Dce { form, covariance } => {
            let key = covariance_key(problem, *form, *covariance, factor.residual_dim())?;
            out.covariance = Some(key);
            match form {
                CovarianceForm::Diagonal => add_whitened(problem, Dce::new(factor, noise, key)?)?,
                CovarianceForm::Full => add_whitened(problem, FullDce::new(factor, noise, key)?)?,
            }
        }
        Robustify::ClosedFormDce => add_whitened(problem, ClosedFormDce::new(factor, noise)?)?,
        Robustify::MaxMixture(mixands) => {
            let components = mixands
                .iter()
                .map(|m| {
                    Ok(Component {
                        weight: m.weight,
                        noise: NoiseModel::from_information(
                            noise.information() * m.information_scale,
                        )?,
                    })
                })
                .collect::<Result<Vec<_>, RobustError>>()?;
            add_whitened(problem, MaxMixture::new(factor, components)?)?
        }
        Robustify::Gnc => {
            out.verdict = Verdict::Gnc(Arc::new(GncWeight::new(1.0)));
            problem.add_entry(factor, noise, None)?
        }
    };
    Ok(out)
}

/// The covariance variable of a DCE factor of dimension `dim`: `given`, checked, or a new
/// one at Σ_min.
fn covariance_key(
    problem: &mut Problem,
    form: CovarianceForm,
    given: Option<Key>,
    dim: usize,
) -> Result<Key, RobustError> {
    let expected = form.len(dim);
    match given {
        Some(key) => {
            let found = problem
                .values()
                .get::<DVector<f64>>(key)
                .map_err(|_| RobustError::MissingVariable(key))?
                .len();
            if found != expected {
                return Err(RobustError::CovarianceLength {
                    key,
                    expected,
                    found,
                });
            }
            Ok(key)
        }
        None => {
            let key = problem.allocate_keys(1).key(0);
            problem.add_variable(key, form.variable(dim));
            Ok(key)
        }
    }
}
