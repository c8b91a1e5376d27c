//! The robust-kernel hook: a loss ρ applied to the squared whitened residual norm s.
//!
//! The kernels themselves live in `sextant-robust`; this module defines the trait and how the
//! optimiser folds ρ into the least-squares system.

use core::fmt::Debug;

/// A robust loss ρ(s) of the squared whitened residual norm s = ‖R r‖², with ρ(0) = 0,
/// ρ′(0) = 1 and ρ′ ≥ 0 (Ceres `LossFunction`; g2o `RobustKernel`).
///
/// The cost of a factor becomes ½ρ(s) instead of ½s.
pub trait RobustKernel: Debug + Send + Sync {
    /// [ρ(s), ρ′(s), ρ″(s)].
    fn evaluate(&self, s: f64) -> [f64; 3];
}

/// How a kernel enters the Gauss-Newton system.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RobustMode {
    /// Triggs et al. (2000), "Bundle adjustment — a modern synthesis", §4.3, as Ceres applies it
    /// (`internal/ceres/corrector.cc`): residual and Jacobian are rescaled so that the
    /// Gauss-Newton Hessian includes the ρ″ curvature term where ρ″ > 0; in the outlier region
    /// (ρ″ ≤ 0) only the √ρ′ weight is applied.
    #[default]
    Triggs,
    /// Iteratively reweighted least squares: both scaled by √ρ′, the curvature term dropped.
    Irls,
    /// Kernels are not applied: every factor enters with its plain information and the cost
    /// is ½Σs. For [`Marginals`](crate::Marginals) that ignore the robust fit's weights, or
    /// an optimiser solving the non-robust problem.
    Ignore,
}

/// Folds the kernel into a whitened residual `r` and its column-major Jacobian `j`
/// (`r.len()` rows); returns ρ(s) (s itself, `r` and `j` untouched, in
/// [`RobustMode::Ignore`]).
pub(crate) fn robustify(
    kernel: &dyn RobustKernel,
    mode: RobustMode,
    r: &mut [f64],
    j: Option<&mut [f64]>,
) -> f64 {
    let s: f64 = r.iter().map(|v| v * v).sum();
    if mode == RobustMode::Ignore {
        return s;
    }
    let [rho, rho1, rho2] = kernel.evaluate(s);
    let sqrt_rho1 = rho1.max(0.0).sqrt();
    let (scaling, alpha_over_s) = if mode == RobustMode::Irls || s == 0.0 || rho2 <= 0.0 {
        (sqrt_rho1, 0.0)
    } else {
        let d = 1.0 + 2.0 * s * rho2 / rho1;
        let alpha = 1.0 - d.sqrt();
        (sqrt_rho1 / (1.0 - alpha), alpha / s)
    };
    if let Some(j) = j {
        let m = r.len();
        for col in j.chunks_exact_mut(m) {
            // J ← √ρ′ (I − α r rᵀ / s) J
            let dot: f64 = col.iter().zip(r.iter()).map(|(a, b)| a * b).sum();
            let c = alpha_over_s * dot;
            for (a, b) in col.iter_mut().zip(r.iter()) {
                *a = sqrt_rho1 * (*a - c * b);
            }
        }
    }
    r.iter_mut().for_each(|v| *v *= scaling);
    rho
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cauchy, ρ(s) = log(1 + s): a kernel with both signs of ρ″... (negative everywhere).
    #[derive(Debug)]
    struct Cauchy;
    impl RobustKernel for Cauchy {
        fn evaluate(&self, s: f64) -> [f64; 3] {
            [
                (1.0 + s).ln(),
                1.0 / (1.0 + s),
                -1.0 / ((1.0 + s) * (1.0 + s)),
            ]
        }
    }

    /// ρ(s) = s + s²/10: convex, so the Triggs correction is active.
    #[derive(Debug)]
    struct Convex;
    impl RobustKernel for Convex {
        fn evaluate(&self, s: f64) -> [f64; 3] {
            [s + 0.1 * s * s, 1.0 + 0.2 * s, 0.2]
        }
    }

    /// The corrected system's gradient Jᵀr equals ρ′ J₀ᵀ r₀, the true gradient of ½ρ(‖r₀‖²),
    /// and with ρ″ > 0 the Hessian JᵀJ equals J₀ᵀ(ρ′ I + 2ρ″ r₀ r₀ᵀ)J₀.
    #[test]
    fn corrected_system_has_the_right_gradient_and_curvature() {
        let r0 = [0.5, -1.5];
        let j0 = [1.0, 2.0, -0.5, 0.3, 0.0, 1.0]; // 2 × 3 column-major
        for (kernel, mode) in [
            (&Cauchy as &dyn RobustKernel, RobustMode::Triggs),
            (&Convex, RobustMode::Triggs),
            (&Convex, RobustMode::Irls),
        ] {
            let (mut r, mut j) = (r0, j0);
            let rho = robustify(kernel, mode, &mut r, Some(&mut j));
            let s = r0[0] * r0[0] + r0[1] * r0[1];
            let [rho_ref, rho1, rho2] = kernel.evaluate(s);
            assert_eq!(rho, rho_ref);
            for c in 0..3 {
                let g: f64 = (0..2).map(|i| j[2 * c + i] * r[i]).sum();
                let g0: f64 = (0..2).map(|i| j0[2 * c + i] * r0[i]).sum();
                assert!((g - rho1 * g0).abs() < 1e-12, "gradient");
            }
            if mode == RobustMode::Triggs && rho2 > 0.0 {
                for a in 0..3 {
                    for b in 0..3 {
                        let h: f64 = (0..2).map(|i| j[2 * a + i] * j[2 * b + i]).sum();
                        let ja: f64 = (0..2).map(|i| j0[2 * a + i] * r0[i]).sum();
                        let jb: f64 = (0..2).map(|i| j0[2 * b + i] * r0[i]).sum();
                        let h0: f64 = (0..2).map(|i| j0[2 * a + i] * j0[2 * b + i]).sum();
                        let want = rho1 * h0 + 2.0 * rho2 * ja * jb;
                        assert!((h - want).abs() < 1e-12, "curvature {h} vs {want}");
                    }
                }
            }
        }
    }

    /// `Ignore` leaves the whitened residual and Jacobian as they are and costs s.
    #[test]
    fn ignore_leaves_the_system_unweighted() {
        let (mut r, mut j) = ([3.0, -4.0], [1.0, 2.0, -0.5, 0.3]);
        let rho = robustify(&Cauchy, RobustMode::Ignore, &mut r, Some(&mut j));
        assert_eq!((rho, r, j), (25.0, [3.0, -4.0], [1.0, 2.0, -0.5, 0.3]));
        let rho = robustify(&Cauchy, RobustMode::Irls, &mut r, Some(&mut j));
        assert!((rho - 26f64.ln()).abs() < 1e-15 && r[0] < 3.0);
    }
}
