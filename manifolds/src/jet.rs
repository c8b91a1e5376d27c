//! A first-order jet: a value and its derivative along `N` directions, stored inline and
//! computed without branches. It is the scalar `sextant_core::AutoDiff` differentiates with.
//!
//! # Why not num-dual's `DualVec`
//! num-dual stores a derivative as an `Option` of a vector (`None` for a constant), so every
//! operation matches on two options and builds a new one: the wide derivative is copied
//! through the branches instead of staying in registers. A jet is a value and an array,
//! every operation one loop over the lanes; a constant carries zero lanes, which cost the
//! few operations that touch them but never a branch. Ceres' `Jet` (Agarwal, Mierle et al.,
//! "Ceres Solver", `jet.h`) is the same design. The instruction counts before and after are
//! in `core/src/autodiff.rs`'s module docs.
//!
//! Each elementary function applies its derivative by the chain rule,
//! f(x + ε) = f(x) + f′(x) ε; comparisons compare values, as they do for num-dual's numbers.
//! `Jet` implements nalgebra's [`RealField`] and [`Real`](crate::Real), so code written for
//! `T: Real` runs on it unchanged; code written against num-dual's `DualNum` keeps num-dual's
//! own types, which implement [`Real`](crate::Real) too.

use core::fmt;
use core::ops::{
    Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Rem, RemAssign, Sub, SubAssign,
};

use approx::{AbsDiffEq, RelativeEq, UlpsEq};
use nalgebra::{ComplexField, Field, RealField, SimdValue};
use num_traits::{FromPrimitive, Num, One, Signed, Zero};
use simba::scalar::SubsetOf;

/// A value `re` and its derivative `eps` along `N` directions.
///
/// ```
/// use nalgebra::RealField;
/// use sextant_manifolds::Jet;
///
/// // d/dx and d/dy of atan2(y, x) at (x, y) = (1, 1).
/// let (x, y) = (Jet::<2>::variable(1.0, 0), Jet::<2>::variable(1.0, 1));
/// let a = y.atan2(x);
/// assert!((a.re - core::f64::consts::FRAC_PI_4).abs() < 1e-15);
/// assert_eq!(a.eps, [-0.5, 0.5]);
/// ```
#[derive(Clone, Copy, Debug)]
pub struct Jet<const N: usize> {
    /// The value.
    pub re: f64,
    /// The derivative along each direction.
    pub eps: [f64; N],
}

impl<const N: usize> Jet<N> {
    /// The jet of value `re` and derivative `eps`.
    #[inline(always)]
    pub const fn new(re: f64, eps: [f64; N]) -> Self {
        Self { re, eps }
    }

    /// A constant: value `re`, zero derivative.
    #[inline(always)]
    pub const fn constant(re: f64) -> Self {
        Self { re, eps: [0.0; N] }
    }

    /// The `i`-th of `N` independent variables: value `re`, derivative 1 along direction `i`.
    ///
    /// # Panics
    /// When `i >= N`.
    pub fn variable(re: f64, i: usize) -> Self {
        let mut eps = [0.0; N];
        eps[i] = 1.0;
        Self { re, eps }
    }

    /// f(self) from f's value and derivative at `self.re`: the chain rule.
    #[inline(always)]
    fn chain(self, value: f64, derivative: f64) -> Self {
        Self::new(value, self.eps.map(|e| e * derivative))
    }

    /// a ∂self + b ∂other, with value `re`.
    #[inline(always)]
    fn combine(re: f64, a: f64, x: &Self, b: f64, y: &Self) -> Self {
        Self::new(re, core::array::from_fn(|k| a * x.eps[k] + b * y.eps[k]))
    }
}

impl<const N: usize> Add for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, rhs: Self) -> Self {
        Self::new(
            self.re + rhs.re,
            core::array::from_fn(|k| self.eps[k] + rhs.eps[k]),
        )
    }
}

impl<const N: usize> Sub for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, rhs: Self) -> Self {
        Self::new(
            self.re - rhs.re,
            core::array::from_fn(|k| self.eps[k] - rhs.eps[k]),
        )
    }
}

/// ∂(xy) = y ∂x + x ∂y.
impl<const N: usize> Mul for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, rhs: Self) -> Self {
        Self::combine(self.re * rhs.re, rhs.re, &self, self.re, &rhs)
    }
}

/// ∂(x/y) = (∂x − (x/y) ∂y) / y.
impl<const N: usize> Div for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, rhs: Self) -> Self {
        let inv = 1.0 / rhs.re;
        let q = self.re * inv;
        Self::combine(q, inv, &self, -q * inv, &rhs)
    }
}

/// x mod y = x − trunc(x/y) y, so ∂ = ∂x − trunc(x/y) ∂y (away from the jumps).
impl<const N: usize> Rem for Jet<N> {
    type Output = Self;
    #[inline]
    fn rem(self, rhs: Self) -> Self {
        let n = (self.re / rhs.re).trunc();
        Self::combine(self.re % rhs.re, 1.0, &self, -n, &rhs)
    }
}

impl<const N: usize> Neg for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self::new(-self.re, self.eps.map(|e| -e))
    }
}

macro_rules! assign_ops {
    ($($Trait:ident $method:ident $op:tt),+) => {$(
        impl<const N: usize> $Trait for Jet<N> {
            #[inline(always)]
            fn $method(&mut self, rhs: Self) {
                *self = *self $op rhs;
            }
        }
    )+};
}

assign_ops!(AddAssign add_assign +, SubAssign sub_assign -, MulAssign mul_assign *,
    DivAssign div_assign /, RemAssign rem_assign %);

/// Values compare; the derivatives do not take part.
impl<const N: usize> PartialEq for Jet<N> {
    #[inline(always)]
    fn eq(&self, other: &Self) -> bool {
        self.re == other.re
    }
}

/// Values order; the derivatives do not take part.
impl<const N: usize> PartialOrd for Jet<N> {
    #[inline(always)]
    fn partial_cmp(&self, other: &Self) -> Option<core::cmp::Ordering> {
        self.re.partial_cmp(&other.re)
    }
}

impl<const N: usize> fmt::Display for Jet<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.re)?;
        if self.eps.iter().any(|&e| e != 0.0) {
            write!(f, " + {:?}ε", self.eps)?;
        }
        Ok(())
    }
}

impl<const N: usize> Zero for Jet<N> {
    #[inline(always)]
    fn zero() -> Self {
        Self::constant(0.0)
    }
    fn is_zero(&self) -> bool {
        self.re == 0.0
    }
}

impl<const N: usize> One for Jet<N> {
    #[inline(always)]
    fn one() -> Self {
        Self::constant(1.0)
    }
}

impl<const N: usize> Num for Jet<N> {
    type FromStrRadixErr = <f64 as Num>::FromStrRadixErr;
    fn from_str_radix(s: &str, radix: u32) -> Result<Self, Self::FromStrRadixErr> {
        f64::from_str_radix(s, radix).map(Self::constant)
    }
}

impl<const N: usize> Signed for Jet<N> {
    #[inline]
    fn abs(&self) -> Self {
        if self.re < 0.0 { -*self } else { *self }
    }
    fn abs_sub(&self, other: &Self) -> Self {
        if self.re <= other.re {
            Self::zero()
        } else {
            *self - *other
        }
    }
    fn signum(&self) -> Self {
        Self::constant(self.re.signum())
    }
    fn is_positive(&self) -> bool {
        self.re > 0.0
    }
    fn is_negative(&self) -> bool {
        self.re < 0.0
    }
}

impl<const N: usize> FromPrimitive for Jet<N> {
    fn from_i64(n: i64) -> Option<Self> {
        f64::from_i64(n).map(Self::constant)
    }
    fn from_u64(n: u64) -> Option<Self> {
        f64::from_u64(n).map(Self::constant)
    }
    fn from_f64(n: f64) -> Option<Self> {
        Some(Self::constant(n))
    }
}

/// One lane: nalgebra's SIMD interface over a scalar type.
impl<const N: usize> SimdValue for Jet<N> {
    const LANES: usize = 1;
    type Element = Self;
    type SimdBool = bool;
    #[inline(always)]
    fn splat(val: Self) -> Self {
        val
    }
    #[inline(always)]
    fn extract(&self, _: usize) -> Self {
        *self
    }
    // simba declares the unchecked accessors `unsafe`; with one lane there is nothing to
    // check, and the bodies are safe code.
    #[allow(unsafe_code)]
    #[inline(always)]
    unsafe fn extract_unchecked(&self, _: usize) -> Self {
        *self
    }
    #[inline(always)]
    fn replace(&mut self, _: usize, val: Self) {
        *self = val;
    }
    #[allow(unsafe_code)]
    #[inline(always)]
    unsafe fn replace_unchecked(&mut self, _: usize, val: Self) {
        *self = val;
    }
    #[inline(always)]
    fn select(self, cond: bool, other: Self) -> Self {
        if cond { self } else { other }
    }
}

impl<const N: usize> Field for Jet<N> {}

impl<const N: usize> SubsetOf<Jet<N>> for Jet<N> {
    #[inline(always)]
    fn to_superset(&self) -> Jet<N> {
        *self
    }
    #[inline(always)]
    fn from_superset_unchecked(element: &Jet<N>) -> Self {
        *element
    }
    fn is_in_subset(_: &Jet<N>) -> bool {
        true
    }
}

macro_rules! float_subset {
    ($($F:ty),+) => {$(
        /// A float is a constant jet; a jet maps to its value.
        impl<const N: usize> SubsetOf<Jet<N>> for $F {
            #[inline(always)]
            fn to_superset(&self) -> Jet<N> {
                Jet::constant(f64::from(*self))
            }
            #[inline(always)]
            fn from_superset_unchecked(element: &Jet<N>) -> Self {
                element.re as $F
            }
            fn is_in_subset(element: &Jet<N>) -> bool {
                element.eps.iter().all(|&e| e == 0.0)
            }
        }
    )+};
}

float_subset!(f32, f64);

impl<const N: usize> AbsDiffEq for Jet<N> {
    type Epsilon = Self;
    fn default_epsilon() -> Self {
        Self::constant(f64::default_epsilon())
    }
    fn abs_diff_eq(&self, other: &Self, epsilon: Self) -> bool {
        self.re.abs_diff_eq(&other.re, epsilon.re)
    }
}

impl<const N: usize> RelativeEq for Jet<N> {
    fn default_max_relative() -> Self {
        Self::constant(f64::default_max_relative())
    }
    fn relative_eq(&self, other: &Self, epsilon: Self, max_relative: Self) -> bool {
        self.re.relative_eq(&other.re, epsilon.re, max_relative.re)
    }
}

impl<const N: usize> UlpsEq for Jet<N> {
    fn default_max_ulps() -> u32 {
        f64::default_max_ulps()
    }
    fn ulps_eq(&self, other: &Self, epsilon: Self, max_ulps: u32) -> bool {
        self.re.ulps_eq(&other.re, epsilon.re, max_ulps)
    }
}

/// The derivatives are the textbook ones (Abramowitz & Stegun 1964, §4.3–4.6).
impl<const N: usize> ComplexField for Jet<N> {
    type RealField = Self;

    #[inline(always)]
    fn from_real(re: Self) -> Self {
        re
    }
    #[inline(always)]
    fn real(self) -> Self {
        self
    }
    fn imaginary(self) -> Self {
        Self::zero()
    }
    #[inline]
    fn modulus(self) -> Self {
        Signed::abs(&self)
    }
    #[inline]
    fn modulus_squared(self) -> Self {
        self * self
    }
    fn argument(self) -> Self {
        Self::constant(if self.re < 0.0 {
            core::f64::consts::PI
        } else {
            0.0
        })
    }
    #[inline]
    fn norm1(self) -> Self {
        Signed::abs(&self)
    }
    #[inline]
    fn scale(self, factor: Self) -> Self {
        self * factor
    }
    #[inline]
    fn unscale(self, factor: Self) -> Self {
        self / factor
    }
    fn floor(self) -> Self {
        Self::constant(self.re.floor())
    }
    fn ceil(self) -> Self {
        Self::constant(self.re.ceil())
    }
    fn round(self) -> Self {
        Self::constant(self.re.round())
    }
    fn trunc(self) -> Self {
        Self::constant(self.re.trunc())
    }
    fn fract(self) -> Self {
        Self::new(self.re.fract(), self.eps)
    }
    #[inline]
    fn mul_add(self, a: Self, b: Self) -> Self {
        self * a + b
    }
    #[inline]
    fn abs(self) -> Self {
        Signed::abs(&self)
    }
    /// ∂√(x² + y²) = (x ∂x + y ∂y) / √(x² + y²).
    #[inline]
    fn hypot(self, other: Self) -> Self {
        let h = self.re.hypot(other.re);
        Self::combine(h, self.re / h, &self, other.re / h, &other)
    }
    #[inline]
    fn recip(self) -> Self {
        let r = 1.0 / self.re;
        self.chain(r, -r * r)
    }
    #[inline(always)]
    fn conjugate(self) -> Self {
        self
    }
    #[inline]
    fn sin(self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(s, c)
    }
    #[inline]
    fn cos(self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(c, -s)
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.re.sin_cos();
        (self.chain(s, c), self.chain(c, -s))
    }
    #[inline]
    fn tan(self) -> Self {
        let t = self.re.tan();
        self.chain(t, 1.0 + t * t)
    }
    #[inline]
    fn asin(self) -> Self {
        self.chain(self.re.asin(), 1.0 / (1.0 - self.re * self.re).sqrt())
    }
    #[inline]
    fn acos(self) -> Self {
        self.chain(self.re.acos(), -1.0 / (1.0 - self.re * self.re).sqrt())
    }
    #[inline]
    fn atan(self) -> Self {
        self.chain(self.re.atan(), 1.0 / (1.0 + self.re * self.re))
    }
    #[inline]
    fn sinh(self) -> Self {
        self.chain(self.re.sinh(), self.re.cosh())
    }
    #[inline]
    fn cosh(self) -> Self {
        self.chain(self.re.cosh(), self.re.sinh())
    }
    #[inline]
    fn tanh(self) -> Self {
        let t = self.re.tanh();
        self.chain(t, 1.0 - t * t)
    }
    #[inline]
    fn asinh(self) -> Self {
        self.chain(self.re.asinh(), 1.0 / (self.re * self.re + 1.0).sqrt())
    }
    #[inline]
    fn acosh(self) -> Self {
        self.chain(self.re.acosh(), 1.0 / (self.re * self.re - 1.0).sqrt())
    }
    #[inline]
    fn atanh(self) -> Self {
        self.chain(self.re.atanh(), 1.0 / (1.0 - self.re * self.re))
    }
    /// log_b x = ln x / ln b, both differentiated.
    #[inline]
    fn log(self, base: Self) -> Self {
        self.ln() / base.ln()
    }
    #[inline]
    fn log2(self) -> Self {
        self.chain(self.re.log2(), 1.0 / (self.re * core::f64::consts::LN_2))
    }
    #[inline]
    fn log10(self) -> Self {
        self.chain(self.re.log10(), 1.0 / (self.re * core::f64::consts::LN_10))
    }
    #[inline]
    fn ln(self) -> Self {
        self.chain(self.re.ln(), 1.0 / self.re)
    }
    #[inline]
    fn ln_1p(self) -> Self {
        self.chain(self.re.ln_1p(), 1.0 / (1.0 + self.re))
    }
    #[inline]
    fn sqrt(self) -> Self {
        let s = self.re.sqrt();
        self.chain(s, 0.5 / s)
    }
    #[inline]
    fn exp(self) -> Self {
        let e = self.re.exp();
        self.chain(e, e)
    }
    #[inline]
    fn exp2(self) -> Self {
        let e = self.re.exp2();
        self.chain(e, e * core::f64::consts::LN_2)
    }
    #[inline]
    fn exp_m1(self) -> Self {
        self.chain(self.re.exp_m1(), self.re.exp())
    }
    /// ∂xⁿ = n xⁿ⁻¹ ∂x (zero for n = 0, also at x = 0).
    #[inline]
    fn powi(self, n: i32) -> Self {
        match n {
            0 => Self::one(),
            1 => self,
            2 => self * self,
            _ => self.chain(self.re.powi(n), f64::from(n) * self.re.powi(n - 1)),
        }
    }
    /// ∂xⁿ = n xⁿ⁻¹ ∂x + xⁿ ln x ∂n; the second term only where n has a derivative, so that a
    /// constant exponent of a non-positive base stays finite.
    #[inline]
    fn powf(self, n: Self) -> Self {
        let value = self.re.powf(n.re);
        let dx = n.re * self.re.powf(n.re - 1.0);
        if n.eps.iter().all(|&e| e == 0.0) {
            self.chain(value, dx)
        } else {
            Self::combine(value, dx, &self, value * self.re.ln(), &n)
        }
    }
    #[inline]
    fn powc(self, n: Self) -> Self {
        self.powf(n)
    }
    #[inline]
    fn cbrt(self) -> Self {
        let c = self.re.cbrt();
        self.chain(c, 1.0 / (3.0 * c * c))
    }
    fn is_finite(&self) -> bool {
        self.re.is_finite()
    }
    fn try_sqrt(self) -> Option<Self> {
        (self.re >= 0.0).then(|| ComplexField::sqrt(self))
    }
}

macro_rules! constants {
    ($($name:ident),+) => {$(
        #[inline(always)]
        fn $name() -> Self {
            Self::constant(f64::$name())
        }
    )+};
}

impl<const N: usize> RealField for Jet<N> {
    fn is_sign_positive(&self) -> bool {
        self.re.is_sign_positive()
    }
    fn is_sign_negative(&self) -> bool {
        self.re.is_sign_negative()
    }
    /// |x| with the sign of `sign`.
    fn copysign(self, sign: Self) -> Self {
        if self.re.is_sign_negative() == sign.re.is_sign_negative() {
            self
        } else {
            -self
        }
    }
    #[inline]
    fn max(self, other: Self) -> Self {
        if other.re > self.re || self.re.is_nan() {
            other
        } else {
            self
        }
    }
    #[inline]
    fn min(self, other: Self) -> Self {
        if other.re < self.re || self.re.is_nan() {
            other
        } else {
            self
        }
    }
    fn clamp(self, min: Self, max: Self) -> Self {
        RealField::min(RealField::max(self, min), max)
    }
    /// ∂ atan2(y, x) = (x ∂y − y ∂x) / (x² + y²), `self` being y.
    #[inline]
    fn atan2(self, other: Self) -> Self {
        let r2 = self.re * self.re + other.re * other.re;
        Self::combine(
            self.re.atan2(other.re),
            other.re / r2,
            &self,
            -self.re / r2,
            &other,
        )
    }
    fn min_value() -> Option<Self> {
        Some(Self::constant(f64::MIN))
    }
    fn max_value() -> Option<Self> {
        Some(Self::constant(f64::MAX))
    }
    constants!(
        pi,
        two_pi,
        frac_pi_2,
        frac_pi_3,
        frac_pi_4,
        frac_pi_6,
        frac_pi_8,
        frac_1_pi,
        frac_2_pi,
        frac_2_sqrt_pi,
        e,
        log2_e,
        log10_e,
        ln_2,
        ln_10
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use num_dual::{Dual64, DualNum};

    /// Every elementary function's jet derivative equals num-dual's (an independent
    /// implementation) at points inside each function's domain, in each of two directions.
    #[test]
    fn elementary_derivatives_match_num_dual() {
        type J = Jet<2>;
        /// A function's name, its jet and num-dual forms, and the point.
        type Case = (&'static str, fn(J) -> J, fn(Dual64) -> Dual64, f64);
        let unary: [Case; 22] = [
            ("sin", |x| x.sin(), |x| x.sin(), 0.7),
            ("cos", |x| x.cos(), |x| x.cos(), 0.7),
            ("tan", |x| x.tan(), |x| x.tan(), 0.7),
            ("asin", |x| x.asin(), |x| x.asin(), 0.3),
            ("acos", |x| x.acos(), |x| x.acos(), 0.3),
            ("atan", |x| x.atan(), |x| x.atan(), 0.3),
            ("sinh", |x| x.sinh(), |x| x.sinh(), 0.3),
            ("cosh", |x| x.cosh(), |x| x.cosh(), 0.3),
            ("tanh", |x| x.tanh(), |x| x.tanh(), 0.3),
            ("asinh", |x| x.asinh(), |x| x.asinh(), 0.3),
            ("acosh", |x| x.acosh(), |x| x.acosh(), 1.3),
            ("atanh", |x| x.atanh(), |x| x.atanh(), 0.3),
            ("ln", |x| x.ln(), |x| x.ln(), 1.3),
            ("log2", |x| x.log2(), |x| x.log2(), 1.3),
            ("log10", |x| x.log10(), |x| x.log10(), 1.3),
            ("ln_1p", |x| x.ln_1p(), |x| x.ln_1p(), 0.3),
            ("sqrt", |x| x.sqrt(), |x| x.sqrt(), 1.3),
            ("exp", |x| x.exp(), |x| x.exp(), 0.3),
            ("exp2", |x| x.exp2(), |x| x.exp2(), 0.3),
            ("exp_m1", |x| x.exp_m1(), |x| x.exp_m1(), 0.3),
            ("cbrt", |x| x.cbrt(), |x| x.cbrt(), 1.3),
            ("recip", |x| x.recip(), |x| x.recip(), 1.3),
        ];
        for (name, f, g, x) in unary {
            let jet = f(J::new(x, [1.0, -2.0]));
            let dual = g(Dual64::new(x, 1.0));
            assert!((jet.re - dual.re).abs() < 1e-15, "{name}");
            assert!((jet.eps[0] - dual.eps).abs() < 1e-14, "{name}");
            assert!((jet.eps[1] + 2.0 * dual.eps).abs() < 1e-14, "{name}");
        }
        // Binary functions, x along direction 0 and y along direction 1.
        let (x, y) = (J::variable(1.3, 0), J::variable(-0.4, 1));
        let (dx, dy) = (Dual64::new(1.3, 1.0), Dual64::new(-0.4, 1.0));
        let binary: [(&str, J, Dual64, Dual64); 7] = [
            (
                "mul",
                x * y,
                dx * Dual64::from(-0.4),
                Dual64::from(1.3) * dy,
            ),
            (
                "div",
                x / y,
                dx / Dual64::from(-0.4),
                Dual64::from(1.3) / dy,
            ),
            (
                "sub",
                x - y,
                dx - Dual64::from(-0.4),
                Dual64::from(1.3) - dy,
            ),
            (
                "atan2",
                y.atan2(x),
                Dual64::from(-0.4).atan2(dx),
                dy.atan2(Dual64::from(1.3)),
            ),
            (
                "hypot",
                ComplexField::hypot(x, y),
                (dx * dx + 0.16).sqrt(),
                (dy * dy + 1.69).sqrt(),
            ),
            (
                "powf",
                x.powf(y),
                dx.powd(Dual64::from(-0.4)),
                Dual64::from(1.3).powd(dy),
            ),
            (
                "powi",
                x.powi(3) * y,
                dx.powi(3) * -0.4,
                dy * 1.3f64.powi(3),
            ),
        ];
        for (name, jet, along_x, along_y) in binary {
            assert!((jet.re - along_x.re).abs() < 1e-14, "{name}");
            assert!((jet.eps[0] - along_x.eps).abs() < 1e-13, "{name} ∂x");
            assert!((jet.eps[1] - along_y.eps).abs() < 1e-13, "{name} ∂y");
        }
        // num-dual has no remainder: 1.3 mod −0.4 = 1.3 − 3 · 0.4, so ∂x = 1 and ∂y = 3.
        let r = x % y;
        assert!((r.re - 0.1).abs() < 1e-15);
        assert_eq!(r.eps, [1.0, 3.0]);
    }

    /// A constant exponent of a zero base keeps a finite derivative, and comparisons look at
    /// values only.
    #[test]
    fn edge_cases() {
        let x = Jet::<1>::variable(0.0, 0);
        let p = x.powf(Jet::constant(2.0));
        assert_eq!((p.re, p.eps), (0.0, [0.0]));
        assert_eq!(x.powi(0).eps, [0.0]);
        assert_eq!(Jet::<1>::new(1.0, [5.0]), Jet::constant(1.0));
        assert!(Jet::<1>::new(1.0, [5.0]) < Jet::constant(2.0));
        let a = Jet::<1>::new(-2.0, [1.0]);
        assert_eq!(Signed::abs(&a).eps, [-1.0]);
        assert_eq!(a.copysign(Jet::constant(1.0)).re, 2.0);
        let c: Jet<1> = nalgebra::convert(3.0);
        assert_eq!((c.re, c.eps), (3.0, [0.0]));
        assert_eq!(nalgebra::convert_unchecked::<Jet<1>, f64>(a), -2.0);
    }
}
