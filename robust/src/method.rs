//! The robust methods by name, as `sextant optimize --robust` spells them, and what each
//! attaches to a single factor ([`RobustMethod::robustify`]).

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use crate::attach::{Robustify, Switch};
use crate::{Cauchy, Dcs, GemanMcClure, GncLoss, GncOptions, Huber, SwitchFunction, Tukey};

/// A robust method, as `sextant optimize --robust` names it.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum RobustMethod {
    /// Least squares (edges tagged robust in the file keep their tags).
    #[default]
    None,
    /// `huber:K`.
    Huber(f64),
    /// `cauchy:K`.
    Cauchy(f64),
    /// `gm:K`, Geman-McClure.
    GemanMcClure(f64),
    /// `tukey:K`.
    Tukey(f64),
    /// `dcs:PHI`, dynamic covariance scaling.
    Dcs(f64),
    /// `sc[:SIGMA]`, switchable constraints with the linear switch function and prior σ.
    Switchable(f64),
    /// `sc-sigmoid`, switchable constraints with the sigmoid switch function.
    SwitchableSigmoid,
    /// `dce`, dynamic covariance estimation (a covariance variable per edge).
    Dce,
    /// `cdce`, its closed form.
    ClosedFormDce,
    /// `maxmix:W[:S]`, max-mixture with a null hypothesis of weight W and information scaled
    /// by S (default 1e-8: a null hypothesis much wider than the loop closures' initial
    /// errors, so that true loop closures far off at the initial guess still win).
    MaxMixture {
        /// The null hypothesis' weight.
        weight: f64,
        /// Its information scale.
        scale: f64,
    },
    /// `gnc-tls[:C]`, graduated non-convexity towards truncated least squares, with the
    /// threshold c̄² = C in χ² units (default: the χ² 0.99 quantile of each edge's dimension).
    GncTls(Option<f64>),
    /// `gnc-gm[:C]`, graduated non-convexity towards Geman-McClure, threshold as for TLS.
    GncGm(Option<f64>),
    /// `auto`: dynamic covariance scaling (Φ = 1), robust to the start, then least squares
    /// on the edges it keeps (a pose-graph strategy, `sextant_slam::robust::solve`); on a
    /// single factor it attaches as DCS with Φ = 1. No parameter.
    Auto,
}

/// The syntax `--robust` accepts, for error messages.
pub const ROBUST_SYNTAX: &str = "none|auto|huber:K|cauchy:K|gm:K|tukey:K|dcs:PHI|sc[:SIGMA]|sc-sigmoid|\
                                 dce|cdce|maxmix:W[:S]|gnc-tls[:C]|gnc-gm[:C]";

/// Why a text is not a robust method ([`RobustMethod`]'s `FromStr`).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MethodError {
    /// The name is none of [`ROBUST_SYNTAX`].
    #[error("unknown robust method `{text}` ({ROBUST_SYNTAX})")]
    Unknown {
        /// The text given.
        text: String,
    },
    /// A parameter is not a finite positive number.
    #[error("robust method `{text}`: parameter `{parameter}` is not a positive number")]
    NotPositive {
        /// The text given.
        text: String,
        /// The parameter.
        parameter: String,
    },
    /// The method needs a parameter and has none.
    #[error("robust method `{text}` needs a parameter ({ROBUST_SYNTAX})")]
    MissingParameter {
        /// The text given.
        text: String,
    },
    /// More parameters than the method takes.
    #[error("robust method `{text}`: too many parameters ({ROBUST_SYNTAX})")]
    TooManyParameters {
        /// The text given.
        text: String,
    },
    /// A max-mixture's null-hypothesis weight is not below 1.
    #[error("robust method `{text}`: the weight must be below 1")]
    WeightNotBelowOne {
        /// The text given.
        text: String,
    },
    /// A max-mixture's information scale is above 1.
    #[error("robust method `{text}`: the scale must be at most 1")]
    ScaleAboveOne {
        /// The text given.
        text: String,
    },
}

impl FromStr for RobustMethod {
    type Err = MethodError;
    fn from_str(text: &str) -> Result<Self, MethodError> {
        let mut parts = text.split(':');
        let name = parts.next().unwrap_or_default();
        let args: Vec<&str> = parts.collect();
        let owned = || text.to_string();
        let number = |i: usize, default: Option<f64>| -> Result<f64, MethodError> {
            match args.get(i) {
                Some(a) => match a.parse::<f64>() {
                    Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
                    _ => Err(MethodError::NotPositive {
                        text: owned(),
                        parameter: a.to_string(),
                    }),
                },
                None => default.ok_or_else(|| MethodError::MissingParameter { text: owned() }),
            }
        };
        let max_args = match name {
            "none" | "auto" | "sc-sigmoid" | "dce" | "cdce" => 0,
            "maxmix" => 2,
            _ => 1,
        };
        if args.len() > max_args {
            return Err(MethodError::TooManyParameters { text: owned() });
        }
        Ok(match name {
            "none" => Self::None,
            "auto" => Self::Auto,
            "huber" => Self::Huber(number(0, None)?),
            "cauchy" => Self::Cauchy(number(0, None)?),
            "gm" => Self::GemanMcClure(number(0, None)?),
            "tukey" => Self::Tukey(number(0, None)?),
            "dcs" => Self::Dcs(number(0, Some(1.0))?),
            "sc" => Self::Switchable(number(0, Some(1.0))?),
            "sc-sigmoid" => Self::SwitchableSigmoid,
            "dce" => Self::Dce,
            "cdce" => Self::ClosedFormDce,
            "maxmix" => {
                let weight = number(0, None)?;
                if weight >= 1.0 {
                    return Err(MethodError::WeightNotBelowOne { text: owned() });
                }
                let scale = number(1, Some(1e-8))?;
                if scale > 1.0 {
                    return Err(MethodError::ScaleAboveOne { text: owned() });
                }
                Self::MaxMixture { weight, scale }
            }
            "gnc-tls" => Self::GncTls(args.first().map(|_| number(0, None)).transpose()?),
            "gnc-gm" => Self::GncGm(args.first().map(|_| number(0, None)).transpose()?),
            _ => return Err(MethodError::Unknown { text: owned() }),
        })
    }
}

impl fmt::Display for RobustMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::None => write!(f, "none"),
            Self::Auto => write!(f, "auto"),
            Self::Huber(k) => write!(f, "huber:{k}"),
            Self::Cauchy(k) => write!(f, "cauchy:{k}"),
            Self::GemanMcClure(k) => write!(f, "gm:{k}"),
            Self::Tukey(k) => write!(f, "tukey:{k}"),
            Self::Dcs(phi) => write!(f, "dcs:{phi}"),
            Self::Switchable(sigma) => write!(f, "sc:{sigma}"),
            Self::SwitchableSigmoid => write!(f, "sc-sigmoid"),
            Self::Dce => write!(f, "dce"),
            Self::ClosedFormDce => write!(f, "cdce"),
            Self::MaxMixture { weight, scale } => write!(f, "maxmix:{weight}:{scale}"),
            Self::GncTls(None) => write!(f, "gnc-tls"),
            Self::GncTls(Some(c)) => write!(f, "gnc-tls:{c}"),
            Self::GncGm(None) => write!(f, "gnc-gm"),
            Self::GncGm(Some(c)) => write!(f, "gnc-gm:{c}"),
        }
    }
}

impl RobustMethod {
    /// What the method attaches to one factor ([`attach`](crate::attach)): `None` for least
    /// squares. [`RobustMethod::Auto`] attaches as DCS with Φ = 1 (its refit is a strategy
    /// over a whole pose graph); the GNC methods attach their factors plain, for a
    /// [`Gnc`](crate::Gnc) built with [`gnc_options`](Self::gnc_options) to reweight.
    pub fn robustify(self) -> Option<Robustify> {
        let kernel = |k: Arc<dyn sextant_core::RobustKernel>| Some(Robustify::Kernel(k));
        match self {
            Self::None => None,
            Self::Huber(k) => kernel(Arc::new(Huber { k })),
            Self::Cauchy(k) => kernel(Arc::new(Cauchy { k })),
            Self::GemanMcClure(k) => kernel(Arc::new(GemanMcClure { k })),
            Self::Tukey(k) => kernel(Arc::new(Tukey { k })),
            Self::Dcs(phi) => kernel(Arc::new(Dcs { phi })),
            Self::Auto => kernel(Arc::new(Dcs { phi: 1.0 })),
            Self::Switchable(prior_sigma) => Some(Robustify::Switchable {
                function: SwitchFunction::Linear,
                switch: Switch::New { prior_sigma },
            }),
            Self::SwitchableSigmoid => Some(Robustify::Switchable {
                function: SwitchFunction::Sigmoid,
                switch: Switch::New {
                    prior_sigma: SwitchFunction::Sigmoid.prior_sigma(),
                },
            }),
            Self::Dce => Some(Robustify::dce()),
            Self::ClosedFormDce => Some(Robustify::ClosedFormDce),
            Self::MaxMixture { weight, scale } => Some(Robustify::null_hypothesis(weight, scale)),
            Self::GncTls(_) | Self::GncGm(_) => Some(Robustify::Gnc),
        }
    }

    /// The options of graduated non-convexity for `gnc-tls` and `gnc-gm` (their threshold,
    /// the other options at their defaults); `None` for the other methods.
    pub fn gnc_options(self) -> Option<GncOptions> {
        let (loss, threshold) = match self {
            Self::GncTls(t) => (GncLoss::TruncatedLeastSquares, t),
            Self::GncGm(t) => (GncLoss::GemanMcClure, t),
            _ => return None,
        };
        Some(GncOptions {
            loss,
            threshold,
            ..GncOptions::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_syntax_round_trips() {
        for text in [
            "none",
            "huber:1.5",
            "cauchy:2",
            "gm:1",
            "tukey:4.685",
            "dcs:1",
            "sc:1",
            "sc-sigmoid",
            "dce",
            "cdce",
            "maxmix:0.01:0.0001",
            "gnc-tls",
            "gnc-gm",
        ] {
            let m: RobustMethod = text.parse().unwrap();
            assert_eq!(m.to_string().parse::<RobustMethod>().unwrap(), m, "{text}");
        }
        assert_eq!(
            "sc".parse::<RobustMethod>().unwrap(),
            RobustMethod::Switchable(1.0)
        );
        assert_eq!(
            "dcs".parse::<RobustMethod>().unwrap(),
            RobustMethod::Dcs(1.0)
        );
        let text = |t: &str| t.to_string();
        for (bad, why) in [
            (
                "huber",
                MethodError::MissingParameter {
                    text: text("huber"),
                },
            ),
            (
                "huber:-1",
                MethodError::NotPositive {
                    text: text("huber:-1"),
                    parameter: text("-1"),
                },
            ),
            (
                "huber:x",
                MethodError::NotPositive {
                    text: text("huber:x"),
                    parameter: text("x"),
                },
            ),
            (
                "maxmix:2",
                MethodError::WeightNotBelowOne {
                    text: text("maxmix:2"),
                },
            ),
            (
                "maxmix:0.1:2",
                MethodError::ScaleAboveOne {
                    text: text("maxmix:0.1:2"),
                },
            ),
            (
                "dce:3",
                MethodError::TooManyParameters {
                    text: text("dce:3"),
                },
            ),
            (
                "gm:1:2",
                MethodError::TooManyParameters {
                    text: text("gm:1:2"),
                },
            ),
            (
                "magic",
                MethodError::Unknown {
                    text: text("magic"),
                },
            ),
        ] {
            assert_eq!(bad.parse::<RobustMethod>(), Err(why), "{bad}");
        }
        let e = "huber".parse::<RobustMethod>().unwrap_err();
        assert!(e.to_string().contains("needs a parameter"), "{e}");
    }

    #[test]
    fn auto_attaches_as_dcs_and_gnc_attaches_plain() {
        let Some(Robustify::Kernel(k)) = RobustMethod::Auto.robustify() else {
            panic!("auto is a kernel on one factor");
        };
        let dcs = Dcs { phi: 1.0 };
        for s in [0.5, 3.0, 40.0] {
            assert_eq!(k.evaluate(s), sextant_core::RobustKernel::evaluate(&dcs, s));
        }
        assert!(matches!(
            RobustMethod::GncTls(None).robustify(),
            Some(Robustify::Gnc)
        ));
        assert_eq!(
            RobustMethod::GncGm(Some(2.0))
                .gnc_options()
                .map(|o| (o.loss, o.threshold)),
            Some((GncLoss::GemanMcClure, Some(2.0)))
        );
        assert!(RobustMethod::None.robustify().is_none());
        assert!(RobustMethod::Dcs(1.0).gnc_options().is_none());
    }
}
