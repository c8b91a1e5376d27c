//! The scalar bound shared by every type in this crate, and the series that keep the
//! trigonometric coefficients of the Lie-group formulas exact near zero.

use nalgebra::{Const, RealField, SMatrix};
use num_dual::{Derivative, Dual, Dual2, Dual2Vec, Dual3, DualVec, HyperDual, HyperDualVec};

use crate::jet::Jet;

/// The scalar type of every manifold in sextant.
///
/// It is implemented for `f64`, `f32`, sextant's [`Jet`] and num-dual's dual numbers of fixed
/// size over them (`Dual`, `DualVec` with a `Const` dimension, `Dual2`, `Dual2Vec`, `Dual3`,
/// `HyperDual`, `HyperDualVec`), which implement nalgebra's [`RealField`], so one generic
/// function serves evaluation and automatic differentiation alike. Generic user code writes
/// the bound as
///
/// ```
/// use sextant_manifolds::{Real, Se2, LieGroup};
/// fn relative<T: Real>(a: &Se2<T>, b: &Se2<T>) -> Se2<T> {
///     a.inverse().compose(b)
/// }
/// # let a = Se2::new(1.0, 2.0, 0.3_f64);
/// # assert!((relative(&a, &a).angle()).abs() < 1e-15);
/// ```
///
/// Comparisons (`<`, `>`) on dual numbers compare their real parts, which is what the
/// small-angle branches below rely on.
///
/// # First-order dual numbers
/// For the first-order dual numbers over `f64` ([`Jet`], the scalar of
/// `sextant_core::AutoDiff`, and num-dual's `Dual<f64>` and `DualVec<f64, Const<N>>`)
/// [`FIRST_ORDER`](Real::FIRST_ORDER) is true and the
/// group operations whose dual arithmetic is costly (Exp, Log, quaternion products and
/// rotations) compute their value in `f64` and the derivative parts by the chain rule through
/// their Jacobian ([`push_forward`](Real::push_forward)), the forward-mode rule of each
/// primitive instead of a replay of its scalar code in duals. Both give the same derivative
/// to rounding; for second-order duals only the replay is exact, so they keep it.
pub trait Real: RealField + Copy + Send + Sync + 'static {
    /// Whether this is a first-order dual number over `f64`, for which
    /// [`push_forward`](Real::push_forward) is the chain rule.
    const FIRST_ORDER: bool = false;

    /// y = f(x) over this scalar from f's value `value` and Jacobian `jacobian` (∂yₒ/∂xᵢ at
    /// the real parts of x): each yₒ has the value `value[o]` and the derivative
    /// Σᵢ J[o, i] ∂xᵢ. Only meaningful when [`FIRST_ORDER`](Real::FIRST_ORDER); otherwise
    /// (the default) the values without derivative.
    ///
    /// The outputs are returned as any `R` built from the array (`[Self; O]` itself, or
    /// `Vector3<Self>`, ...), so that a caller's vector is built where the lanes are computed
    /// instead of being copied there: for [`Jet`] the outputs' copy into `Vector3` cost 64
    /// instructions per rotation (SE(3) between factor, g2o chart: 4647 → 4502 per
    /// evaluation).
    #[inline]
    fn push_forward<const I: usize, const O: usize, R: From<[Self; O]>>(
        inputs: [&Self; I],
        value: [f64; O],
        jacobian: &SMatrix<f64, O, I>,
    ) -> R {
        let _ = (inputs, jacobian);
        R::from(value.map(lit))
    }
}

impl Real for f64 {}
impl Real for f32 {}

/// A scalar dual number: the derivative is one number.
impl Real for Dual<f64> {
    const FIRST_ORDER: bool = true;
    #[inline]
    fn push_forward<const I: usize, const O: usize, R: From<[Self; O]>>(
        inputs: [&Self; I],
        value: [f64; O],
        jacobian: &SMatrix<f64, O, I>,
    ) -> R {
        let eps = SMatrix::<f64, I, 1>::from_fn(|i, _| inputs[i].eps);
        let d = jacobian * eps;
        R::from(core::array::from_fn(|o| Dual::new(value[o], d[o])))
    }
}

/// num-dual stores the derivative as an `Option` (`None` for constants): inputs without one
/// are skipped, and the outputs' derivatives are built by rank-one updates, one per input
/// and nonzero Jacobian entry.
impl<const N: usize> Real for DualVec<f64, Const<N>> {
    const FIRST_ORDER: bool = true;
    #[inline]
    fn push_forward<const I: usize, const O: usize, R: From<[Self; O]>>(
        inputs: [&Self; I],
        value: [f64; O],
        jacobian: &SMatrix<f64, O, I>,
    ) -> R {
        let eps = inputs.map(|x| x.eps.0.as_ref().map(|e| &e.data.0[0]));
        if eps.iter().all(Option::is_none) {
            return R::from(value.map(|v| DualVec::new(v, Derivative::none())));
        }
        pulp::Arch::new().dispatch(Lanes {
            eps,
            value,
            jacobian,
            _out: core::marker::PhantomData,
        })
    }
}

/// The jet's derivative is always present: every input takes part.
impl<const N: usize> Real for Jet<N> {
    const FIRST_ORDER: bool = true;
    #[inline]
    fn push_forward<const I: usize, const O: usize, R: From<[Self; O]>>(
        inputs: [&Self; I],
        value: [f64; O],
        jacobian: &SMatrix<f64, O, I>,
    ) -> R {
        pulp::Arch::new().dispatch(Lanes {
            eps: inputs.map(|x| Some(&x.eps)),
            value,
            jacobian,
            _out: core::marker::PhantomData,
        })
    }
}

/// A first-order dual number built from its value and `N` derivative lanes.
trait FromLanes<const N: usize> {
    /// The number of value `re` and derivative `eps`.
    fn from_lanes(re: f64, eps: [f64; N]) -> Self;
}

impl<const N: usize> FromLanes<N> for DualVec<f64, Const<N>> {
    #[inline(always)]
    fn from_lanes(re: f64, eps: [f64; N]) -> Self {
        DualVec::new(re, Derivative::some(eps.into()))
    }
}

impl<const N: usize> FromLanes<N> for Jet<N> {
    #[inline(always)]
    fn from_lanes(re: f64, eps: [f64; N]) -> Self {
        Jet::new(re, eps)
    }
}

/// The derivative lanes of [`Real::push_forward`], Σᵢ J[o, i] ∂xᵢ for every output o, as an
/// operation for [`pulp::Arch::dispatch`]: compiled for the widest vectors the machine has
/// (AVX2 and FMA where present, chosen at run time; x86-64's baseline is SSE2), so that a
/// lane update of an N-wide derivative can take N / 4 fused multiply-adds instead of N / 2
/// multiplications and as many additions. The outputs (`D`) are built here, so that they
/// leave the dispatched code in one copy. Measured in `core/src/autodiff.rs`'s module docs.
struct Lanes<'a, const I: usize, const O: usize, const N: usize, D, R> {
    /// Each input's derivative, `None` for a constant.
    eps: [Option<&'a [f64; N]>; I],
    value: [f64; O],
    jacobian: &'a SMatrix<f64, O, I>,
    _out: core::marker::PhantomData<(D, R)>,
}

impl<const I: usize, const O: usize, const N: usize, D: FromLanes<N>, R: From<[D; O]>>
    pulp::WithSimd for Lanes<'_, I, O, N, D, R>
{
    type Output = R;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) -> Self::Output {
        // Input-major keeps all O accumulators in registers while an input's lanes are
        // loaded once; beyond 48 lanes of accumulators (12 of AVX2's 16 registers) they
        // spill, and output-major, one accumulator at a time, costs less: the gyroscope
        // factor (N = 16) 5723 → 5217 instructions per evaluation, SE(3) rows unchanged or
        // better; the threshold at 40 took the SE(3) between factor from 4647 to 5853.
        if O * N > 48 {
            return R::from(core::array::from_fn(|o| {
                let mut a = [0.0; N];
                for (i, e) in self.eps.iter().enumerate() {
                    let Some(e) = e else { continue };
                    let j = self.jacobian[(o, i)];
                    for (a, e) in a.iter_mut().zip(e.iter()) {
                        *a += e * j;
                    }
                }
                D::from_lanes(self.value[o], a)
            }));
        }
        let mut acc = [[0.0; N]; O];
        for (i, e) in self.eps.iter().enumerate() {
            let Some(e) = e else { continue };
            for (o, a) in acc.iter_mut().enumerate() {
                // The Jacobians of the group products are sparse: a zero costs a
                // comparison instead of N multiply-adds.
                let j = self.jacobian[(o, i)];
                if j != 0.0 {
                    for (a, e) in a.iter_mut().zip(e.iter()) {
                        *a += e * j;
                    }
                }
            }
        }
        R::from(core::array::from_fn(|o| {
            D::from_lanes(self.value[o], acc[o])
        }))
    }
}

impl Real for Dual<f32> {}
impl<const N: usize> Real for DualVec<f32, Const<N>> {}
impl Real for Dual2<f64> {}
impl Real for Dual2<f32> {}
impl<const N: usize> Real for Dual2Vec<f64, Const<N>> {}
impl<const N: usize> Real for Dual2Vec<f32, Const<N>> {}
impl Real for Dual3<f64> {}
impl Real for Dual3<f32> {}
impl Real for HyperDual<f64> {}
impl Real for HyperDual<f32> {}
impl<const M: usize, const N: usize> Real for HyperDualVec<f64, Const<M>, Const<N>> {}
impl<const M: usize, const N: usize> Real for HyperDualVec<f32, Const<M>, Const<N>> {}

/// The real parts of `x`.
#[inline(always)]
pub(crate) fn reals<T: Real, const I: usize>(x: [&T; I]) -> [f64; I] {
    x.map(|v| real_part(*v))
}

/// Lifts an `f64` constant into the scalar type `T` (a dual number gets zero derivative).
#[inline(always)]
pub fn lit<T: Real>(x: f64) -> T {
    nalgebra::convert(x)
}

/// The real part of a scalar as `f64` (drops the derivative part of a dual number).
#[inline(always)]
pub fn real_part<T: Real>(x: T) -> f64 {
    nalgebra::convert_unchecked(x)
}

/// Below this squared angle the coefficients are evaluated by their Taylor series. It is large
/// enough that `(θ − sin θ)/θ³`-type expressions never lose more than a few digits to
/// cancellation in the closed form, and the series carry enough terms (truncation below
/// 1e-17 relative at θ = 0.1) to be exact to rounding within it.
const SERIES_THETA2: f64 = 1e-2;

/// Evaluates `Σ c_k x^k` by Horner's rule.
#[inline(always)]
fn horner<T: Real>(x: T, coeffs: &[f64]) -> T {
    let mut acc = T::zero();
    for &c in coeffs.iter().rev() {
        acc = acc * x + lit::<T>(c);
    }
    acc
}

/// The coefficients of the closed forms of Exp and its Jacobians on SO(3), SE(2) and SE(3), as
/// functions of θ² so that they stay differentiable at θ = 0 (where √ is not).
///
/// With θ the rotation angle (Barfoot 2017, §7.1; Solà et al. 2018, App. A-B):
/// - `a = sin θ / θ`
/// - `b = (1 − cos θ) / θ²`
/// - `c = (θ − sin θ) / θ³`
/// - `d = (1 − (θ/2) cot(θ/2)) / θ²`, the φ^² coefficient of the inverse right Jacobian.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RotationCoeffs<T> {
    pub a: T,
    pub b: T,
    pub c: T,
    theta2: T,
}

impl<T: Real> RotationCoeffs<T> {
    /// Coefficients for the squared angle `theta2`.
    #[inline]
    pub fn new(theta2: T) -> Self {
        if theta2 < lit(SERIES_THETA2) {
            // a = Σ (−θ²)^k/(2k+1)!, b = Σ (−θ²)^k/(2k+2)!, c = Σ (−θ²)^k/(2k+3)!
            let a = horner(
                theta2,
                &[1.0, -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362_880.0],
            );
            let b = horner(
                theta2,
                &[
                    0.5,
                    -1.0 / 24.0,
                    1.0 / 720.0,
                    -1.0 / 40_320.0,
                    1.0 / 3_628_800.0,
                ],
            );
            let c = horner(
                theta2,
                &[
                    1.0 / 6.0,
                    -1.0 / 120.0,
                    1.0 / 5040.0,
                    -1.0 / 362_880.0,
                    1.0 / 39_916_800.0,
                ],
            );
            Self { a, b, c, theta2 }
        } else {
            let theta = theta2.sqrt();
            let s = theta.sin();
            let a = s / theta;
            // 1 − cos θ = 2 sin²(θ/2), free of the cancellation of the direct form.
            let half = theta * lit::<T>(0.5);
            let sh = half.sin() / half;
            let b = sh * sh * lit::<T>(0.5);
            let c = (theta - s) / (theta2 * theta);
            Self { a, b, c, theta2 }
        }
    }

    /// `d = (1 − (θ/2) cot(θ/2)) / θ²`; finite on [0, 2π), equal to 1/π² at θ = π.
    #[inline]
    pub fn d(&self) -> T {
        if self.theta2 < lit(SERIES_THETA2) {
            horner(
                self.theta2,
                &[1.0 / 12.0, 1.0 / 720.0, 1.0 / 30_240.0, 1.0 / 1_209_600.0],
            )
        } else {
            let half = self.theta2.sqrt() * lit(0.5);
            let (s, co) = half.sin_cos();
            (T::one() - half * co / s) / self.theta2
        }
    }

    /// The two coefficients of Barfoot's Q matrix (SE(3) Jacobians) beyond `c`:
    /// `(θ² + 2cos θ − 2)/(2θ⁴) = (1/2 − b)/θ²` and
    /// `(2θ − 3 sin θ + θ cos θ)/(2θ⁵) = (3c − b)/(2θ²)`.
    #[inline]
    pub fn q_coeffs(&self) -> (T, T) {
        // The closed forms cancel to ~1e-11 near θ = 0.1, so the series (ten terms,
        // truncation below 1e-25 at θ = 1) covers θ < 1, where the closed forms are exact.
        if self.theta2 < T::one() {
            // Σ (−θ²)^k/(2k+4)! and Σ (k+1)(−θ²)^k/(2k+5)!
            let c2 = horner(
                self.theta2,
                &[
                    1.0 / 24.0,
                    -1.0 / 720.0,
                    1.0 / 40320.0,
                    -1.0 / 3628800.0,
                    1.0 / 479001600.0,
                    -1.0 / 87178291200.0,
                    1.0 / 20922789888000.0,
                    -1.0 / 6402373705728000.0,
                    1.0 / 2432902008176640000.0,
                    -1.0 / 1124000727777607680000.0,
                ],
            );
            let c3 = horner(
                self.theta2,
                &[
                    1.0 / 120.0,
                    -2.0 / 5040.0,
                    3.0 / 362880.0,
                    -4.0 / 39916800.0,
                    5.0 / 6227020800.0,
                    -6.0 / 1307674368000.0,
                    7.0 / 355687428096000.0,
                    -8.0 / 121645100408832000.0,
                    9.0 / 51090942171709440000.0,
                    -10.0 / 25852016738884976640000.0,
                ],
            );
            (c2, c3)
        } else {
            let c2 = (lit::<T>(0.5) - self.b) / self.theta2;
            let c3 = (lit::<T>(3.0) * self.c - self.b) / (lit::<T>(2.0) * self.theta2);
            (c2, c3)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Σ_k sign^k x^k / (m + n k)! style reference series, summed to 20 terms in f64.
    fn series(theta2: f64, term: impl Fn(u32) -> f64) -> f64 {
        (0..20).map(|k| term(k) * theta2.powi(k as i32)).sum()
    }

    fn fact(n: u32) -> f64 {
        (1..=n).map(f64::from).product()
    }

    /// The coefficients agree with 20-term series (accurate to rounding below θ = 1) on both
    /// sides of the switch, and with the closed forms far from zero.
    #[test]
    fn coefficients_match_references() {
        let sgn = |k: u32| if k.is_multiple_of(2) { 1.0 } else { -1.0 };
        for theta in [1e-3_f64, 0.0999, 0.1001, 0.3, 0.6, 0.999, 1.001] {
            let t2 = theta * theta;
            let k = RotationCoeffs::new(t2);
            let a = series(t2, |k| sgn(k) / fact(2 * k + 1));
            let b = series(t2, |k| sgn(k) / fact(2 * k + 2));
            let c = series(t2, |k| sgn(k) / fact(2 * k + 3));
            let c2 = series(t2, |k| sgn(k) / fact(2 * k + 4));
            let c3 = series(t2, |k| sgn(k) * f64::from(k + 1) / fact(2 * k + 5));
            let (q2, q3) = k.q_coeffs();
            // d = (1 − x cot x)/θ², x = θ/2: 1 − x cot x = Σ 2^{2n} |B_{2n}| x^{2n}/(2n)!
            let bern = [
                1.0 / 6.0,
                1.0 / 30.0,
                1.0 / 42.0,
                1.0 / 30.0,
                5.0 / 66.0,
                691.0 / 2730.0,
                7.0 / 6.0,
            ];
            let x2 = t2 / 4.0;
            let closed_d = (1.0 - (theta / 2.0) / (theta / 2.0).tan()) / t2;
            let series_d: f64 = bern
                .iter()
                .enumerate()
                .map(|(i, bn)| {
                    let n = i as i32 + 1;
                    4f64.powi(n) * bn * x2.powi(n) / fact(2 * n as u32)
                })
                .sum::<f64>()
                / t2;
            let d = if theta < 0.5 { series_d } else { closed_d };
            for (x, y, name) in [
                (k.a, a, "a"),
                (k.b, b, "b"),
                (k.c, c, "c"),
                (k.d(), d, "d"),
                (q2, c2, "c2"),
                (q3, c3, "c3"),
            ] {
                assert!(
                    (x - y).abs() < 1e-12 * y.abs(),
                    "θ={theta} {name}: {x} vs {y}"
                );
            }
        }
        for theta in [1.0_f64, 2.0, 3.0] {
            let k = RotationCoeffs::new(theta * theta);
            let (s, c) = theta.sin_cos();
            let d = 1.0 / (theta * theta) - (1.0 + c) / (2.0 * theta * s);
            let c2 = (theta * theta + 2.0 * c - 2.0) / (2.0 * theta.powi(4));
            let c3 = (2.0 * theta - 3.0 * s + theta * c) / (2.0 * theta.powi(5));
            let (q2, q3) = k.q_coeffs();
            let refs = [
                (k.a, s / theta),
                (k.b, (1.0 - c) / (theta * theta)),
                (k.c, (theta - s) / theta.powi(3)),
                (k.d(), d),
                (q2, c2),
                (q3, c3),
            ];
            for (x, y) in refs {
                assert!((x - y).abs() < 1e-13 * y.abs(), "θ={theta}: {x} vs {y}");
            }
        }
    }

    #[test]
    fn coefficients_at_zero() {
        let k = RotationCoeffs::new(0.0_f64);
        assert_eq!((k.a, k.b, k.c), (1.0, 0.5, 1.0 / 6.0));
        assert_eq!(k.d(), 1.0 / 12.0);
        assert_eq!(k.q_coeffs(), (1.0 / 24.0, 1.0 / 120.0));
    }
}
