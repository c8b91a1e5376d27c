//! [`Bounded`]: a vector variable kept inside a box by its retraction.

use std::sync::Arc;

use nalgebra::DVector;
use sextant_manifolds::{Manifold, Real, lit, real_part};

/// A point of Rⁿ confined to the box [lower, upper], the bounds enforced by ⊕, which clamps:
/// x ⊕ δ = clamp(x + δ). This is how Vertigo's switch vertex keeps a switch in [0, 1]
/// (Sünderhauf & Protzel 2012, §III-C) and how a covariance variable stays above its minimum.
///
/// Inside the box ⊕ and ⊖ are `+` and `−`, so the [`Manifold`] contract holds for every step
/// that stays inside; a step across a bound is projected onto it (a projected Gauss-Newton
/// step), which is what keeps the bound without a constrained solver.
#[derive(Clone, Debug, PartialEq)]
pub struct Bounded<T: Real = f64> {
    value: DVector<T>,
    lower: Arc<[f64]>,
    upper: Arc<[f64]>,
}

impl Bounded<f64> {
    /// `value` in the box [lower, upper] (componentwise), clamped into it.
    ///
    /// # Panics
    /// When the three lengths differ or a lower bound exceeds its upper bound: bounds are
    /// fixed by code, never read from user data.
    pub fn new(value: DVector<f64>, lower: &[f64], upper: &[f64]) -> Self {
        assert!(
            value.len() == lower.len() && lower.len() == upper.len(),
            "Bounded: value and bounds differ in length"
        );
        assert!(
            lower.iter().zip(upper).all(|(l, u)| l <= u),
            "Bounded: a lower bound exceeds its upper bound"
        );
        let out = Self {
            value,
            lower: lower.into(),
            upper: upper.into(),
        };
        out.clamped()
    }

    /// A scalar in [lower, upper].
    pub fn scalar(value: f64, lower: f64, upper: f64) -> Self {
        Self::new(DVector::from_element(1, value), &[lower], &[upper])
    }
}

impl<T: Real> Bounded<T> {
    /// The coordinates.
    pub fn value(&self) -> &DVector<T> {
        &self.value
    }

    /// The lower bounds.
    pub fn lower(&self) -> &[f64] {
        &self.lower
    }

    /// The upper bounds.
    pub fn upper(&self) -> &[f64] {
        &self.upper
    }

    /// The first coordinate (the value of a scalar).
    pub fn first(&self) -> T {
        self.value[0]
    }

    fn clamped(mut self) -> Self {
        for ((v, &l), &u) in self
            .value
            .iter_mut()
            .zip(self.lower.iter())
            .zip(self.upper.iter())
        {
            let r = real_part(*v);
            if r < l {
                *v = lit(l);
            } else if r > u {
                *v = lit(u);
            }
        }
        self
    }
}

impl<T: Real> Manifold for Bounded<T> {
    type Scalar = T;
    type Tangent = DVector<T>;
    type Alias<U: Real> = Bounded<U>;
    const DIM: Option<usize> = None;

    fn dim(&self) -> usize {
        self.value.len()
    }
    fn plus(&self, delta: &DVector<T>) -> Self {
        Self {
            value: &self.value + delta,
            lower: self.lower.clone(),
            upper: self.upper.clone(),
        }
        .clamped()
    }
    fn minus(&self, other: &Self) -> DVector<T> {
        &self.value - &other.value
    }
    fn cast<U: Real>(&self) -> Bounded<U> {
        Bounded {
            value: self.value.map(|v| lit(real_part(v))),
            lower: self.lower.clone(),
            upper: self.upper.clone(),
        }
    }
    fn minus_jacobian(&self, _other: &Self, out: &mut [T]) {
        let n = self.value.len();
        for (i, v) in out.iter_mut().enumerate() {
            *v = if i % (n + 1) == 0 {
                T::one()
            } else {
                T::zero()
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retraction_clamps_and_is_exact_inside() {
        let x = Bounded::scalar(0.5, 0.0, 1.0);
        let y = x.plus(&DVector::from_element(1, 0.25));
        assert_eq!(y.first(), 0.75);
        assert_eq!(y.minus(&x)[0], 0.25);
        assert_eq!(x.plus(&DVector::from_element(1, 3.0)).first(), 1.0);
        assert_eq!(x.plus(&DVector::from_element(1, -3.0)).first(), 0.0);
        assert_eq!(Bounded::scalar(7.0, -1.0, 2.0).first(), 2.0);
        let v = Bounded::new(DVector::from_vec(vec![-1.0, 5.0]), &[0.0, 0.0], &[9.0, 9.0]);
        assert_eq!(v.value().as_slice(), &[0.0, 5.0]);
        assert_eq!(v.cast::<f64>(), v);
    }
}
