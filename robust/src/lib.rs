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
//! | [`Gnc`] | graduated non-convexity (TLS, Geman-McClure) | Yang et al., RA-L 2020 |

pub mod covariance;
mod gnc;
mod kernels;
mod maxmix;
mod switchable;

pub use covariance::{ClosedFormDce, Dce, FullDce, covariance_variable, full_covariance_variable};
pub use gnc::{Gnc, GncLoss, GncOptions, GncSummary, chi2_quantile_99};
pub use kernels::{Barron, Cauchy, Dcs, GemanMcClure, Huber, PseudoHuber, Scaled, Tukey, Welsch};
pub use maxmix::{Component, MaxMixture};
pub use switchable::{SwitchFunction, Switchable};
