//! M-estimators for the core's [`RobustKernel`] hook.
//!
//! Every kernel is a function ρ(s) of the squared whitened residual norm s = ‖R r‖², scaled so
//! that ρ(s) ≈ s near zero (ρ(0) = 0, ρ′(0) = 1) and the factor's cost is ½ρ(s). The width `k`
//! is in whitened units, i.e. a residual norm (Ceres' and g2o's convention): a residual of
//! norm √s < k is treated (nearly) as in least squares. Formulas follow Zhang, "Parameter
//! estimation techniques: a tutorial with application to conic fitting" (1997), table 1,
//! rewritten in s.
//!
//! # Units and defaults
//! Every width is in units of the whitened residual, i.e. of the noise model's σ: a factor
//! whose residual norm is below k standard deviations is treated (nearly) as in least squares.
//! [`Default`] gives the width of 95% asymptotic efficiency at the normal distribution, the
//! criterion of Holland & Welsch, "Robust regression using iteratively reweighted
//! least-squares" (1977), whose values these are for Huber (1.345), Cauchy (2.3849), Tukey
//! (4.6851) and Welsch (2.9846); for Geman-McClure (3.7874) and pseudo-Huber (1.2871) the
//! same criterion, (E ψ′)² / E ψ² = 0.95 with ψ(x) = x ρ′(x²) and x ~ N(0, 1), solved
//! numerically. [`Dcs`]'s Φ is in χ² units (σ²) and defaults to 1 (Agarwal et al. 2013).

use sextant_core::RobustKernel;

/// Huber: ρ(s) = s for s ≤ k², 2k√s − k² beyond (quadratic, then linear in the norm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Huber {
    /// The width k, in units of the whitened residual (σ of the noise model).
    pub k: f64,
}

impl Huber {
    /// The kernel of width `k` > 0, in units of the whitened residual (σ).
    pub const fn new(k: f64) -> Self {
        Self { k }
    }
}

/// k = 1.345, 95% asymptotic efficiency at the normal distribution (Holland & Welsch 1977).
/// The width is in units of the whitened residual: residuals below k σ are treated nearly as
/// in least squares.
impl Default for Huber {
    fn default() -> Self {
        Self::new(1.345)
    }
}

/// Pseudo-Huber (Charbonnier): ρ(s) = 2k²(√(1 + s/k²) − 1), a smooth Huber.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PseudoHuber {
    /// The width k, in units of the whitened residual (σ of the noise model).
    pub k: f64,
}

impl PseudoHuber {
    /// The kernel of width `k` > 0, in units of the whitened residual (σ).
    pub const fn new(k: f64) -> Self {
        Self { k }
    }
}

/// k = 1.2871, 95% asymptotic efficiency at the normal distribution (the 95% criterion of Holland & Welsch 1977, solved numerically for this kernel).
/// The width is in units of the whitened residual: residuals below k σ are treated nearly as
/// in least squares.
impl Default for PseudoHuber {
    fn default() -> Self {
        Self::new(1.2871)
    }
}

/// Cauchy (Lorentzian): ρ(s) = k² ln(1 + s/k²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cauchy {
    /// The width k, in units of the whitened residual (σ of the noise model).
    pub k: f64,
}

impl Cauchy {
    /// The kernel of width `k` > 0, in units of the whitened residual (σ).
    pub const fn new(k: f64) -> Self {
        Self { k }
    }
}

/// k = 2.3849, 95% asymptotic efficiency at the normal distribution (Holland & Welsch 1977).
/// The width is in units of the whitened residual: residuals below k σ are treated nearly as
/// in least squares.
impl Default for Cauchy {
    fn default() -> Self {
        Self::new(2.3849)
    }
}

/// Geman-McClure: ρ(s) = k² s / (k² + s), bounded by k².
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GemanMcClure {
    /// The width k, in units of the whitened residual (σ of the noise model).
    pub k: f64,
}

impl GemanMcClure {
    /// The kernel of width `k` > 0, in units of the whitened residual (σ).
    pub const fn new(k: f64) -> Self {
        Self { k }
    }
}

/// k = 3.7874, 95% asymptotic efficiency at the normal distribution (the 95% criterion of Holland & Welsch 1977, solved numerically for this kernel).
/// The width is in units of the whitened residual: residuals below k σ are treated nearly as
/// in least squares.
impl Default for GemanMcClure {
    fn default() -> Self {
        Self::new(3.7874)
    }
}

/// Tukey's biweight: ρ(s) = k²/3 (1 − (1 − s/k²)³) for s ≤ k², k²/3 beyond (outliers get
/// weight zero).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tukey {
    /// The width k, in units of the whitened residual (σ of the noise model).
    pub k: f64,
}

impl Tukey {
    /// The kernel of width `k` > 0, in units of the whitened residual (σ).
    pub const fn new(k: f64) -> Self {
        Self { k }
    }
}

/// k = 4.6851, 95% asymptotic efficiency at the normal distribution (Holland & Welsch 1977).
/// The width is in units of the whitened residual: residuals below k σ are treated nearly as
/// in least squares.
impl Default for Tukey {
    fn default() -> Self {
        Self::new(4.6851)
    }
}

/// Welsch (Leclerc): ρ(s) = k²(1 − exp(−s/k²)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Welsch {
    /// The width k, in units of the whitened residual (σ of the noise model).
    pub k: f64,
}

impl Welsch {
    /// The kernel of width `k` > 0, in units of the whitened residual (σ).
    pub const fn new(k: f64) -> Self {
        Self { k }
    }
}

/// k = 2.9846, 95% asymptotic efficiency at the normal distribution (Holland & Welsch 1977).
/// The width is in units of the whitened residual: residuals below k σ are treated nearly as
/// in least squares.
impl Default for Welsch {
    fn default() -> Self {
        Self::new(2.9846)
    }
}

/// Barron's general and adaptive loss (Barron, "A general and adaptive robust loss function",
/// CVPR 2019, eq. 1), ρ(s) = 2c² (|α − 2|/α) ((s / (c²|α − 2|) + 1)^{α/2} − 1).
///
/// Barron's ρ is ½(x/c)² near zero; it is multiplied by 2c² here so that ρ(s) ≈ s like every
/// kernel of this module. α = 2 is least squares, α = 1 pseudo-Huber (k = c), α = 0 Cauchy (k² = 2c²), α = −2 Geman-McClure (k² = 4c²), α → −∞ Welsch
/// (k² = 2c²). Those limits are evaluated in closed form.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Barron {
    /// The shape α (any real, `f64::NEG_INFINITY` allowed).
    pub alpha: f64,
    /// The scale c, in units of the whitened residual (σ).
    pub c: f64,
}

impl Barron {
    /// The loss of shape `alpha` and scale `c` > 0 (whitened units, σ).
    pub const fn new(alpha: f64, c: f64) -> Self {
        Self { alpha, c }
    }
}

/// α = 1, c = 1: the initial shape and scale of Barron's reference implementation
/// (`robust_loss_pytorch.adaptive.AdaptiveLossFunction`, α initialised midway in its default
/// range (0.001, 1.999), scale initialised at 1); α = 1 is pseudo-Huber of width c.
impl Default for Barron {
    fn default() -> Self {
        Self::new(1.0, 1.0)
    }
}

/// Dynamic covariance scaling (Agarwal, Tipaldi, Spinello, Stachniss & Burgard, "Robust map
/// optimization using dynamic covariance scaling", ICRA 2013), in the paper's form.
///
/// The paper scales a constraint's residual by s = min(1, 2Φ/(Φ + χ²)) (its eq. 15), i.e. its
/// information by s², recomputed at every iteration from the current χ² and held fixed while
/// the step is solved: an iteratively reweighted least squares with weight s². This kernel is
/// the M-estimator whose IRLS weight ρ′(χ²) is exactly that s²:
///
/// ρ(χ²) = χ² for χ² ≤ Φ,  ρ(χ²) = 3Φ − 4Φ²/(Φ + χ²) beyond,
///
/// so the normal equations at every iteration are the paper's (ρ″ < 0 beyond Φ, where the
/// core's Triggs correction applies the √ρ′ = s scaling alone), and the cost the optimisers
/// monitor is the integral of the weight, a bounded cost with ρ → 3Φ, which the reweighting
/// really does decrease. That is why it converges under Gauss-Newton, Levenberg-Marquardt and
/// Dogleg alike.
///
/// Two other forms circulate:
/// - g2o's `RobustKernelDCS` reports ρ = s²χ² (the scaled residual's χ²) with ρ′ its true
///   derivative 4Φ²(Φ − χ²)/(Φ + χ²)³, negative beyond Φ. That ρ is not the integral of the
///   paper's weight (it even decreases towards 0 as χ² → ∞), and its weight is not s². An
///   optimiser that accepts only steps lowering s²χ² can stall at the initial guess.
/// - GTSAM's `noiseModel::mEstimator::DCS` uses the paper's weight s² (as here) but reports
///   the loss (Φ²χ² + Φχ⁴)/(Φ + χ²)², the switchable-constraint cost s̃²χ² + Φ(1 − s̃)² at
///   its minimiser s̃ = Φ/(Φ + χ²) (the paper's eq. 9), for every χ²: that loss is not the
///   integral of the clamped weight either, so its gradient and its weights disagree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dcs {
    /// Φ, in χ² units (default 1).
    pub phi: f64,
}

/// Φ = 1, the value Agarwal et al. (2013) use throughout their evaluation.
impl Default for Dcs {
    fn default() -> Self {
        Self::new(1.0)
    }
}

impl Dcs {
    /// The kernel with threshold `phi` > 0, in χ² units (σ²).
    pub const fn new(phi: f64) -> Self {
        Self { phi }
    }

    /// The paper's scale s = min(1, 2Φ/(Φ + χ²)) at the squared norm `chi2`.
    pub fn scale(&self, chi2: f64) -> f64 {
        (2.0 * self.phi / (self.phi + chi2)).min(1.0)
    }
}

/// A fixed weight w: ρ(s) = w·s. Graduated non-convexity sets one per factor between solves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scaled {
    /// The weight w ≥ 0 (dimensionless).
    pub weight: f64,
}

impl Scaled {
    /// The fixed weight `weight` ≥ 0.
    pub const fn new(weight: f64) -> Self {
        Self { weight }
    }
}

/// w = 1: least squares.
impl Default for Scaled {
    fn default() -> Self {
        Self::new(1.0)
    }
}

impl RobustKernel for Huber {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let b = self.k * self.k;
        if s <= b {
            [s, 1.0, 0.0]
        } else {
            let r = s.sqrt();
            [2.0 * self.k * r - b, self.k / r, -self.k / (2.0 * s * r)]
        }
    }
}

impl RobustKernel for PseudoHuber {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let b = self.k * self.k;
        let a = (1.0 + s / b).sqrt();
        [2.0 * b * (a - 1.0), 1.0 / a, -1.0 / (2.0 * b * a * a * a)]
    }
}

/// ρ(s) = b ln(1 + s/b), shared by Cauchy and Barron's α = 0.
fn log_kernel(b: f64, s: f64) -> [f64; 3] {
    let q = 1.0 + s / b;
    [b * q.ln(), 1.0 / q, -1.0 / (b * q * q)]
}

/// ρ(s) = b(1 − exp(−s/b)), shared by Welsch and Barron's α = −∞.
fn exp_kernel(b: f64, s: f64) -> [f64; 3] {
    let e = (-s / b).exp();
    [b * (1.0 - e), e, -e / b]
}

impl RobustKernel for Cauchy {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        log_kernel(self.k * self.k, s)
    }
}

impl RobustKernel for GemanMcClure {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let b = self.k * self.k;
        let d = b + s;
        [b * s / d, b * b / (d * d), -2.0 * b * b / (d * d * d)]
    }
}

impl RobustKernel for Tukey {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let b = self.k * self.k;
        if s <= b {
            let t = 1.0 - s / b;
            [b / 3.0 * (1.0 - t * t * t), t * t, -2.0 * t / b]
        } else {
            [b / 3.0, 0.0, 0.0]
        }
    }
}

impl RobustKernel for Welsch {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        exp_kernel(self.k * self.k, s)
    }
}

impl RobustKernel for Barron {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let (alpha, c2) = (self.alpha, self.c * self.c);
        if alpha == 2.0 {
            return [s, 1.0, 0.0];
        }
        if alpha == 0.0 {
            return log_kernel(2.0 * c2, s);
        }
        if alpha == f64::NEG_INFINITY {
            return exp_kernel(2.0 * c2, s);
        }
        let a = (alpha - 2.0).abs();
        let q = s / (c2 * a) + 1.0;
        let h = alpha / 2.0;
        [
            2.0 * c2 * a / alpha * (q.powf(h) - 1.0),
            q.powf(h - 1.0),
            (h - 1.0) * q.powf(h - 2.0) / (c2 * a),
        ]
    }
}

impl RobustKernel for Dcs {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let phi = self.phi;
        if s <= phi {
            [s, 1.0, 0.0]
        } else {
            let d = phi + s;
            let p2 = 4.0 * phi * phi;
            [3.0 * phi - p2 / d, p2 / (d * d), -2.0 * p2 / (d * d * d)]
        }
    }
}

impl RobustKernel for Scaled {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        [self.weight * s, self.weight, 0.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all() -> Vec<(&'static str, Box<dyn RobustKernel>)> {
        let mut v: Vec<(&'static str, Box<dyn RobustKernel>)> = vec![
            ("huber", Box::new(Huber { k: 1.3 })),
            ("pseudo-huber", Box::new(PseudoHuber { k: 0.7 })),
            ("cauchy", Box::new(Cauchy { k: 2.0 })),
            ("geman-mcclure", Box::new(GemanMcClure { k: 1.5 })),
            ("tukey", Box::new(Tukey { k: 2.5 })),
            ("welsch", Box::new(Welsch { k: 1.1 })),
            ("dcs", Box::new(Dcs { phi: 2.0 })),
        ];
        for alpha in [2.0, 1.0, 0.5, 0.0, -2.0, -7.0, f64::NEG_INFINITY] {
            v.push(("barron", Box::new(Barron { alpha, c: 0.8 })));
        }
        v
    }

    /// ρ′ and ρ″ against central differences of ρ and ρ′, away from the kinks of Huber,
    /// Tukey and DCS; ρ(0) = 0, ρ′(0) = 1, ρ′ ≥ 0.
    #[test]
    fn derivatives_match_numeric_differences() {
        for (name, k) in all() {
            let [r0, d0, _] = k.evaluate(0.0);
            assert_eq!(r0, 0.0, "{name}");
            assert!((d0 - 1.0).abs() < 1e-12, "{name}: rho'(0) = {d0}");
            for s in [0.01f64, 0.3, 1.0, 1.9, 3.7, 10.0, 55.0, 400.0] {
                let h = 1e-6 * s.max(1.0);
                let [_, d1, d2] = k.evaluate(s);
                let [rp, dp, _] = k.evaluate(s + h);
                let [rm, dm, _] = k.evaluate(s - h);
                let nd1 = (rp - rm) / (2.0 * h);
                let nd2 = (dp - dm) / (2.0 * h);
                assert!(d1 >= 0.0, "{name}: rho' < 0 at {s}");
                assert!(
                    (d1 - nd1).abs() <= 1e-6 * nd1.abs().max(1.0),
                    "{name} rho' at {s}: {d1} vs {nd1}"
                );
                assert!(
                    (d2 - nd2).abs() <= 1e-5 * nd2.abs().max(1.0),
                    "{name} rho'' at {s}: {d2} vs {nd2}"
                );
            }
        }
    }

    #[test]
    fn barron_reaches_its_named_special_cases() {
        let c: f64 = 0.8;
        let c2 = c * c;
        let cases: [(f64, Box<dyn RobustKernel>); 3] = [
            (
                1e-9,
                Box::new(Cauchy {
                    k: (2.0 * c2).sqrt(),
                }),
            ),
            (
                -2.0,
                Box::new(GemanMcClure {
                    k: (4.0 * c2).sqrt(),
                }),
            ),
            (
                -1e9,
                Box::new(Welsch {
                    k: (2.0 * c2).sqrt(),
                }),
            ),
        ];
        for (alpha, reference) in cases {
            for s in [0.1, 1.0, 7.0] {
                let a = Barron { alpha, c }.evaluate(s)[0];
                let b = reference.evaluate(s)[0];
                assert!(
                    (a - b).abs() < 1e-6 * b.max(1.0),
                    "alpha {alpha} s {s}: {a} vs {b}"
                );
            }
        }
    }

    /// The constructors and defaults give the published widths.
    #[test]
    fn defaults_are_the_95_percent_efficiency_widths() {
        assert_eq!(Huber::default(), Huber::new(1.345));
        assert_eq!(Cauchy::default().k, 2.3849);
        assert_eq!(Tukey::default().k, 4.6851);
        assert_eq!(Welsch::default().k, 2.9846);
        assert_eq!(GemanMcClure::default().k, 3.7874);
        assert_eq!(PseudoHuber::default().k, 1.2871);
        assert_eq!(Dcs::default(), Dcs::new(1.0));
        assert_eq!(Barron::default(), Barron::new(1.0, 1.0));
        assert_eq!(Scaled::default().evaluate(2.0), [2.0, 1.0, 0.0]);
        // Barron's default is pseudo-Huber of width c
        let (a, b) = (
            Barron::default().evaluate(3.0),
            PseudoHuber::new(1.0).evaluate(3.0),
        );
        assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12);
    }

    /// The DCS weight ρ′ is the paper's s², and its cost is continuous at Φ.
    #[test]
    fn dcs_weight_is_the_papers_scale_squared() {
        let k = Dcs { phi: 1.5 };
        for chi2 in [0.2, 1.5, 2.0, 9.0, 100.0] {
            let s = k.scale(chi2);
            assert!((k.evaluate(chi2)[1] - s * s).abs() < 1e-15, "at {chi2}");
        }
        let below = k.evaluate(1.5 - 1e-12)[0];
        let above = k.evaluate(1.5 + 1e-12)[0];
        assert!((below - above).abs() < 1e-9);
        assert!(k.evaluate(1e12)[0] < 3.0 * 1.5);
    }
}
