//! # sextant-robust
//!
//! Robust back-ends: what keeps a least-squares solution from bending when some factors are
//! wrong (false loop closures, multipath ranges, mismatched features). Every method applies
//! to any [`Factor`](sextant_core::Factor), and only to the factors chosen (loop closures,
//! say), the others staying Gaussian.
//!
//! | item | method | source |
//! | --- | --- | --- |
//! | [`Huber`], [`PseudoHuber`], [`Cauchy`], [`GemanMcClure`], [`Tukey`], [`Welsch`], [`Barron`] | M-estimators through the core's kernel hook | Zhang 1997; Barron, CVPR 2019 |
//! | [`Dcs`] | dynamic covariance scaling | Agarwal et al., ICRA 2013 |
//! | [`Switchable`], [`SwitchFunction`] | switchable constraints | Sünderhauf & Protzel, IROS 2012 |
//! | [`Dce`], [`FullDce`], [`ClosedFormDce`], [`covariance_variable`] | covariances as variables, diagonal or full through a Cholesky factor (DCE), and the closed form (cDCE) | Pfeifer, Lange & Protzel, MFI 2017 |
//! | [`MaxMixture`] | max-mixtures with a null hypothesis | Olson & Agarwal, RSS 2012 |
//! | [`Gnc`] | graduated non-convexity (TLS, Geman-McClure) around any [`Optimizer`](sextant_core::Optimizer) | Yang et al., RA-L 2020 |
//!
//! [`attach`] puts any of them on a factor in one call, with the auxiliary variables and
//! priors the method needs, and returns a handle ([`Attached`]) that reports the factor's
//! residual scale and whether it is rejected; [`RobustMethod`] names the methods as the
//! `sextant` program spells them.
//!
//! ```
//! use sextant_core::{NoiseModel, Problem, symbols::X};
//! use sextant_factors::Prior;
//! use sextant_robust::{RobustMethod, attach};
//! use nalgebra::Vector2;
//!
//! let mut problem = Problem::new();
//! problem.add_variable(X(0), Vector2::new(0.0, 0.0));
//! let method: RobustMethod = "dcs:1".parse().unwrap();
//! let robust = method.robustify().unwrap();
//! let noise = NoiseModel::isotropic(2, 0.1).unwrap();
//! let near = attach(&mut problem, &robust, Box::new(Prior::new(X(0), Vector2::new(0.05, 0.0))), noise.clone()).unwrap();
//! let far = attach(&mut problem, &robust, Box::new(Prior::new(X(0), Vector2::new(5.0, 0.0))), noise).unwrap();
//! assert_eq!(near.scale(&problem).unwrap(), 1.0);
//! assert!(far.rejected(&problem).unwrap());
//! ```

mod attach;
pub mod covariance;
mod error;
mod gnc;
mod kernels;
mod maxmix;
mod method;
mod switchable;

pub use attach::{
    Attached, CovarianceForm, Mixand, REJECTED_BELOW, Robustify, Switch, SwitchVariable, Whitening,
    add_switch, add_whitened, attach,
};
pub use error::RobustError;
pub use method::{MethodError, ROBUST_SYNTAX, RobustMethod};

pub use covariance::{ClosedFormDce, Dce, FullDce, covariance_variable, full_covariance_variable};
pub use gnc::{Gnc, GncLoss, GncOptions, GncSummary, chi2_quantile, chi2_quantile_99};
pub use kernels::{Barron, Cauchy, Dcs, GemanMcClure, Huber, PseudoHuber, Scaled, Tukey, Welsch};
pub use maxmix::{Component, MaxMixture};
pub use switchable::{SwitchFunction, Switchable};

/// What a program that makes factors robust needs, in one import:
/// `use sextant_robust::prelude::*;`.
pub mod prelude {
    pub use sextant_factors::prelude::*;

    pub use crate::{
        Attached, Barron, Cauchy, CovarianceForm, Dcs, GemanMcClure, Gnc, GncLoss, GncOptions,
        Huber, Mixand, PseudoHuber, RobustError, RobustMethod, Robustify, Switch, SwitchFunction,
        Tukey, Welsch, add_switch, attach,
    };
}
