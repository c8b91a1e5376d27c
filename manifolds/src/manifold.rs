//! The [`Manifold`] trait and its implementation for vector spaces.

use core::fmt::Debug;
use core::ops::{Add, Neg, Sub};

use nalgebra::{DVector, SVector};

use crate::real::{Real, lit, real_part};

/// A vector in the tangent space of a manifold: `SVector<T, N>` for static manifolds,
/// `DVector<T>` for dynamic ones.
///
/// The optimiser moves tangent vectors in and out of its global step vector through
/// [`as_slice`](TangentVector::as_slice) and [`from_slice`](TangentVector::from_slice).
pub trait TangentVector<T: Real>:
    Clone
    + Debug
    + PartialEq
    + Send
    + Sync
    + Neg<Output = Self>
    + Add<Output = Self>
    + Sub<Output = Self>
{
    /// The zero vector of dimension `dim` (`dim` is ignored by static vectors).
    fn zeros(dim: usize) -> Self;
    /// A vector copied from `values`.
    ///
    /// # Panics
    /// For a static vector, when `values.len()` differs from its dimension.
    fn from_slice(values: &[T]) -> Self;
    /// The coordinates, in order.
    fn as_slice(&self) -> &[T];
}

impl<T: Real, const N: usize> TangentVector<T> for SVector<T, N> {
    #[inline]
    fn zeros(_dim: usize) -> Self {
        SVector::zeros()
    }
    #[inline]
    fn from_slice(values: &[T]) -> Self {
        SVector::from_column_slice(values)
    }
    #[inline]
    fn as_slice(&self) -> &[T] {
        nalgebra::Matrix::as_slice(self)
    }
}

impl<T: Real> TangentVector<T> for DVector<T> {
    #[inline]
    fn zeros(dim: usize) -> Self {
        DVector::zeros(dim)
    }
    #[inline]
    fn from_slice(values: &[T]) -> Self {
        DVector::from_column_slice(values)
    }
    #[inline]
    fn as_slice(&self) -> &[T] {
        nalgebra::Matrix::as_slice(self)
    }
}

/// A smooth manifold with a local parameterisation by its tangent space.
///
/// `plus` (written x ⊕ τ, also called retraction) moves a point along a tangent vector and
/// `minus` (y ⊖ x, the local coordinates) gives the tangent vector between two points. For Lie
/// groups sextant uses the *right* perturbation of Solà, Deray & Atchuthan (2018), "A micro Lie
/// theory for state estimation in robotics", eqs. (25)-(26):
///
/// x ⊕ τ = x ∘ Exp(τ),  y ⊖ x = Log(x⁻¹ ∘ y).
///
/// # Contract
/// Every implementation satisfies, up to rounding (GTSAM's `GTSAM-Concepts.md` states the same
/// contract for `retract` and `localCoordinates`):
/// - x ⊕ 0 = x and x ⊖ x = 0;
/// - (x ⊕ τ) ⊖ x = τ for every τ inside the injectivity radius (|rotation angle| < π);
/// - x ⊕ (y ⊖ x) = y;
/// - `dim()` equals `DIM` whenever `DIM` is `Some`.
///
/// # Generic scalars
/// `Scalar` is any [`Real`]; [`Alias<U>`](Manifold::Alias) is the same manifold over another
/// scalar, reached with [`cast`](Manifold::cast), which is how the optimiser lifts a value into
/// dual numbers to differentiate a residual.
pub trait Manifold: Clone + Debug + Send + Sync + 'static {
    /// The scalar type of the coordinates.
    type Scalar: Real;
    /// The tangent vector type.
    type Tangent: TangentVector<Self::Scalar>;
    /// This manifold over the scalar `U`.
    type Alias<U: Real>: Manifold<Scalar = U>;
    /// The tangent dimension when it is known at compile time, `None` for dynamic manifolds.
    const DIM: Option<usize>;

    /// The tangent dimension of this point.
    fn dim(&self) -> usize;
    /// x ⊕ τ.
    fn plus(&self, delta: &Self::Tangent) -> Self;
    /// `self ⊖ other`, the tangent vector τ with `other ⊕ τ = self`.
    fn minus(&self, other: &Self) -> Self::Tangent;
    /// The same point over the scalar `U`; a dual number gets zero derivative parts.
    fn cast<U: Real>(&self) -> Self::Alias<U>;
    /// ∂((self ⊕ δ) ⊖ other)/∂δ at δ = 0, written column-major (dim × dim) into `out`:
    /// the identity for vector spaces, J_r⁻¹(self ⊖ other) for Lie groups (Ceres' `Manifold`
    /// asks for the same, as `MinusJacobian`).
    fn minus_jacobian(&self, other: &Self, out: &mut [Self::Scalar]);
    /// The point over `U` whose every stored coordinate s is `lift(s, ∂s(self ⊕ δ)/∂δ|₀)`, the
    /// derivative being a row of `dim()` numbers.
    ///
    /// With `lift` making a dual number of value s and that derivative (placed in the lanes
    /// of this variable's δ), the result is self ⊕ δ over dual numbers at δ = 0, its
    /// derivative the ⊕ Jacobian at 0 computed in plain arithmetic: this is how
    /// `sextant_core::AutoDiff` seeds its variables. The default evaluates ⊕ in `U`, with
    /// each δₖ lifted from 0 and the unit row eₖ; the groups here override it with the
    /// Jacobian written out, which spares the dual arithmetic of Exp and a product.
    fn lift_linearised<U: Real>(
        &self,
        mut lift: impl FnMut(Self::Scalar, &[Self::Scalar]) -> U,
    ) -> Self::Alias<U> {
        let n = self.dim();
        let (zero, one) = (lit::<Self::Scalar>(0.0), lit::<Self::Scalar>(1.0));
        let mut row = vec![zero; n];
        let delta: Vec<U> = (0..n)
            .map(|k| {
                row[k] = one;
                let d = lift(zero, &row);
                row[k] = zero;
                d
            })
            .collect();
        let step = <<Self::Alias<U> as Manifold>::Tangent as TangentVector<U>>::from_slice(&delta);
        self.cast::<U>().plus(&step)
    }
    /// The point with its storage projected back onto the manifold after rounding drift (the
    /// unit complex number of SO(2), the unit quaternion of SO(3)); the identity elsewhere.
    ///
    /// `plus` does not renormalise, which keeps dual-number differentiation through ⊕ cheap;
    /// the optimiser renormalises after every step it takes.
    fn renormalised(self) -> Self {
        self
    }
}

/// Writes the n × n identity, column-major, into `out`.
pub(crate) fn write_identity<T: Real>(n: usize, out: &mut [T]) {
    for (i, v) in out.iter_mut().enumerate() {
        *v = if i % (n + 1) == 0 {
            T::one()
        } else {
            T::zero()
        };
    }
}

/// Casts a scalar between two [`Real`] types through its `f64` value.
#[inline(always)]
pub(crate) fn cast_scalar<T: Real, U: Real>(x: T) -> U {
    lit(real_part(x))
}

/// The Euclidean space Rⁿ with a static dimension: ⊕ and ⊖ are `+` and `−`.
impl<T: Real, const N: usize> Manifold for SVector<T, N> {
    type Scalar = T;
    type Tangent = SVector<T, N>;
    type Alias<U: Real> = SVector<U, N>;
    const DIM: Option<usize> = Some(N);

    #[inline]
    fn dim(&self) -> usize {
        N
    }
    #[inline]
    fn plus(&self, delta: &Self::Tangent) -> Self {
        self + delta
    }
    #[inline]
    fn minus(&self, other: &Self) -> Self::Tangent {
        self - other
    }
    #[inline]
    fn cast<U: Real>(&self) -> SVector<U, N> {
        self.map(cast_scalar)
    }
    fn minus_jacobian(&self, _other: &Self, out: &mut [T]) {
        write_identity(N, out);
    }
    /// x + δ: coordinate i has the unit row eᵢ.
    #[inline]
    fn lift_linearised<U: Real>(&self, mut lift: impl FnMut(T, &[T]) -> U) -> SVector<U, N> {
        let mut row = [T::zero(); N];
        SVector::from_fn(|i, _| {
            row[i] = T::one();
            let v = lift(self[i], &row);
            row[i] = T::zero();
            v
        })
    }
}

/// The Euclidean space Rⁿ with a dimension chosen at run time (`DIM` is `None`).
///
/// ⊕ and ⊖ are `+` and `−`.
///
/// # Panics
/// `plus` and `minus` panic when the two vectors differ in length, as nalgebra's `+` does.
impl<T: Real> Manifold for DVector<T> {
    type Scalar = T;
    type Tangent = DVector<T>;
    type Alias<U: Real> = DVector<U>;
    const DIM: Option<usize> = None;

    #[inline]
    fn dim(&self) -> usize {
        self.len()
    }
    #[inline]
    fn plus(&self, delta: &Self::Tangent) -> Self {
        self + delta
    }
    #[inline]
    fn minus(&self, other: &Self) -> Self::Tangent {
        self - other
    }
    #[inline]
    fn cast<U: Real>(&self) -> DVector<U> {
        self.map(cast_scalar)
    }
    fn minus_jacobian(&self, _other: &Self, out: &mut [T]) {
        write_identity(self.len(), out);
    }
    /// x + δ: coordinate i has the unit row eᵢ.
    fn lift_linearised<U: Real>(&self, mut lift: impl FnMut(T, &[T]) -> U) -> DVector<U> {
        let mut row = vec![T::zero(); self.len()];
        DVector::from_fn(self.len(), |i, _| {
            row[i] = T::one();
            let v = lift(self[i], &row);
            row[i] = T::zero();
            v
        })
    }
}
