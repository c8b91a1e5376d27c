//! Residuals written once, generically over the scalar, and differentiated by forward-mode
//! dual numbers ([`sextant_manifolds::Jet`]).
//!
//! # How the dual path is made cheap, and what was measured
//! `cargo bench -p sextant-benches --bench autodiff` prints, per factor, the autodiff and the
//! analytic time of the same residual in the same run and their ratio; on a loaded machine the
//! callgrind instruction counts of its `SEXTANT_AUTODIFF_COUNT` mode decide.
//!
//! - **Seeding through the ⊕ Jacobian at 0** ([`VarTuple::seed`],
//!   [`Manifold::lift_linearised`]): each variable's stored coordinates become dual numbers
//!   whose derivative is ∂(x ⊕ δ)/∂δ at 0, computed in `f64`. The former `x.cast().plus(δ)`
//!   ran Exp (its series branch) and a group product in `IN`-wide duals, most of the cost: on
//!   the SE(3) between factor in the Lie chart autodiff took 20× the analytic time before.
//! - **First-order rules for Exp, Log, the quaternion product and the rotation**
//!   (`sextant_manifolds::Real::FIRST_ORDER`): for first-order duals they compute their value in
//!   `f64` and the derivative parts as J · ∂x, J the primitive's Jacobian, instead of replaying
//!   their scalar code (series, atan2, square roots, 16-product quaternion formulas) in duals.
//!   A residual written for `T: Real` gets this unchanged. The SE(2) product and inverse keep
//!   dual arithmetic: they are a few bilinear products, and the rule with its 4 × 8 Jacobian
//!   cost more (1149 → 1292 instructions on the SE(2) between factor).
//! - **A branch-free jet** ([`sextant_manifolds::Jet`], [`Dual`]): a value and an inline
//!   array of `IN` derivative lanes. num-dual's `DualVec`, used before, stores the derivative
//!   as an `Option` (`None` for constants), so every operation matched on two options and
//!   copied the wide derivative through the branches. Callgrind instructions per evaluation,
//!   autodiff with `DualVec` → with `Jet` (analytic): SE(2) between, Lie chart 1885 → 1600
//!   (749); g2o chart 1615 → 1313 (442); SE(3) between, Lie chart 7974 → 6775 (3427); g2o
//!   chart 5535 → 4502 (2101); range-bearing 759 → 593 (305); wheel odometry 4573 → 2704
//!   (1068); gyroscope 7410 → 5313 (1816); Snavely 3048 → 2335 (1010). A constant's zero
//!   lanes cost the few products that touch them; num-dual's numbers still implement
//!   `Real` for users who write against `DualNum`.
//! - **The lanes of the first-order rules run in the machine's widest vectors.**
//!   `Real::push_forward` is dispatched by `pulp` to code compiled for AVX2 and FMA when the
//!   processor has them (x86-64's baseline is SSE2) and builds its outputs there, in the
//!   caller's type (`Vector3`, ...) so that they are not copied again; it accumulates input by
//!   input with all outputs in registers, or output by output where the outputs' lanes would
//!   spill (more than 48). The rotation's rule writes its 3 × 7 Jacobian out entry by entry.
//!   With `DualVec`: output-major loops throughout, a branch-free loop over zero-substituted
//!   inputs, writing the derivative straight into the Jacobian slices, a second pass per
//!   variable with narrower duals (8593–11325 instructions on the gyroscope against 7410)
//!   all cost more. With `Jet`: a first-order rule for the SE(2) product (g2o chart
//!   1313 → 1685), output-major loops for every size (SE(3), g2o chart, 4647 → 6941),
//!   writing the outputs through a reference (4502 → 5005) and inlining the rules (Lie
//!   chart 7167 → 7395) cost more.
//! - **What remains** is the lane arithmetic itself: an SE(2) between factor is 22 products
//!   of 6-lane jets, and a dense group Jacobian is applied to every lane, also to lanes a
//!   variable does not touch (in a⁻¹ ∘ b half of each input's lanes are zero). Outside the
//!   first-order rules a jet operation runs in SSE2, two lanes per instruction, but that is
//!   not the limit: built with `-C target-cpu=native` the ratios stay within 12 % (SE(2) g2o
//!   chart 2.63, SE(3) 2.30), the analytic side gaining as much.
//! - **No per-variable lanes.** [`Factor::evaluate`] is not told which variables the problem
//!   holds constant, so every variable gets its lanes.

use core::marker::PhantomData;

use nalgebra::{SMatrix, SVector};
use sextant_manifolds::{Jet, Manifold, Real};

use crate::error::Error;
use crate::factor::{Factor, short_type_name};
use crate::key::Key;
use crate::values::{Values, Variable, downcast};

/// The dual number the Jacobian of a residual over `N` tangent coordinates is taken with.
pub type Dual<const N: usize> = Jet<N>;

/// A tuple of variable types, `(A,)` to `(A, B, C, D, E, F)`, each a [`Manifold`] over `f64`.
pub trait VarTuple: Clone + Send + Sync + 'static {
    /// The same tuple over the scalar `T`.
    type Alias<T: Real>;
    /// How many variables.
    const LEN: usize;
    /// The sum of the tangent dimensions when every variable's is known at compile time
    /// ([`Manifold::DIM`]), `None` when one is dynamic.
    const DIM: Option<usize> = None;
    /// The sum of the tangent dimensions known at compile time (the static variables').
    const KNOWN_DIM: usize = 0;
    /// The variables, downcast from trait objects (an error names a wrong type).
    fn fetch(keys: &[Key], vars: &[&dyn Variable]) -> Result<Self, Error>;
    /// The sum of the tangent dimensions.
    fn total_dim(&self) -> usize;
    /// The tuple over `T` (no derivative parts).
    fn lift<T: Real>(&self) -> Self::Alias<T>;
    /// Each variable xᵢ ⊕ δᵢ at δ = 0 over dual numbers: the value xᵢ, and derivative the ⊕
    /// Jacobian at 0 in the lanes of δᵢ (the variables' tangent coordinates in order), zero
    /// in the others ([`Manifold::lift_linearised`]).
    fn seed<const N: usize>(&self) -> Self::Alias<Dual<N>>;
}

/// The dual number of value `re` whose derivative is `row` in lanes `start..start + row.len()`
/// and zero elsewhere.
#[inline(always)]
fn lane<const N: usize>(re: f64, start: usize, row: &[f64]) -> Dual<N> {
    let mut eps = [0.0; N];
    eps[start..start + row.len()].copy_from_slice(row);
    Jet::new(re, eps)
}

/// The sum of `dims`, `None` if one is `None`.
const fn sum_dims(dims: &[Option<usize>]) -> Option<usize> {
    let (mut i, mut sum) = (0, 0);
    while i < dims.len() {
        match dims[i] {
            Some(d) => sum += d,
            None => return None,
        }
        i += 1;
    }
    Some(sum)
}

/// The sum of the `Some` entries of `dims`.
const fn known_dims(dims: &[Option<usize>]) -> usize {
    let (mut i, mut sum) = (0, 0);
    while i < dims.len() {
        if let Some(d) = dims[i] {
            sum += d;
        }
        i += 1;
    }
    sum
}

macro_rules! var_tuple {
    ($len:literal; $($T:ident $i:tt),+) => {
        impl<$($T: Manifold<Scalar = f64>),+> VarTuple for ($($T,)+) {
            type Alias<U: Real> = ($($T::Alias<U>,)+);
            const LEN: usize = $len;
            const DIM: Option<usize> = sum_dims(&[$(<$T as Manifold>::DIM),+]);
            const KNOWN_DIM: usize = known_dims(&[$(<$T as Manifold>::DIM),+]);
            fn fetch(keys: &[Key], vars: &[&dyn Variable]) -> Result<Self, Error> {
                Ok(($(downcast::<$T>(keys[$i], vars[$i])?.clone(),)+))
            }
            fn total_dim(&self) -> usize {
                0 $(+ self.$i.dim())+
            }
            fn lift<U: Real>(&self) -> Self::Alias<U> {
                ($(self.$i.cast::<U>(),)+)
            }
            fn seed<const N: usize>(&self) -> Self::Alias<Dual<N>> {
                let dims = [$(self.$i.dim()),+];
                let mut starts = [0usize; $len + 1];
                for k in 0..$len {
                    starts[k + 1] = starts[k] + dims[k];
                }
                ($(self.$i.lift_linearised(|re, row| lane::<N>(re, starts[$i], row)),)+)
            }
        }
    };
}

var_tuple!(1; A 0);
var_tuple!(2; A 0, B 1);
var_tuple!(3; A 0, B 1, C 2);
var_tuple!(4; A 0, B 1, C 2, D 3);
var_tuple!(5; A 0, B 1, C 2, D 3, E 4);
var_tuple!(6; A 0, B 1, C 2, D 3, E 4, F 5);

/// A residual of dimension `OUT` over the variables `Vars`, whose tangent dimensions add up to
/// `IN`, written once for any scalar.
///
/// ```
/// use nalgebra::{SVector, Vector2};
/// use sextant_core::{AutoDiff, Residual, symbols::{L, X}};
/// use sextant_manifolds::{LieGroup, Real, Se2};
///
/// /// The position of landmark l seen from pose x, against a measurement.
/// struct Seen { z: Vector2<f64> }
///
/// impl Residual<5, 2> for Seen {
///     type Vars = (Se2, Vector2<f64>);
///     fn residual<T: Real>(&self, (x, l): (Se2<T>, Vector2<T>)) -> SVector<T, 2> {
///         x.inverse().act(&l) - self.z.map(sextant_manifolds::lit)
///     }
/// }
/// let factor = AutoDiff::new([X(0), L(0)], Seen { z: Vector2::new(1.0, 2.0) });
/// ```
///
/// The residual is differentiated with [`Dual<IN>`] numbers, every variable seeded at once
/// with its ⊕ Jacobian at 0 (what that costs against an analytic Jacobian is measured in
/// `core/src/autodiff.rs`'s module comments and by `cargo bench -p sextant-benches --bench
/// autodiff`): each scalar operation carries an `IN`-wide derivative, except in the group
/// primitives, which apply their own Jacobians. For the most speed-critical factors provide
/// [`analytic`](Residual::analytic), as `sextant_factors::Between` does.
pub trait Residual<const IN: usize, const OUT: usize>: Send + Sync + 'static {
    /// The variable types, in key order.
    type Vars: VarTuple;
    /// The residual at `vars`, for any scalar.
    fn residual<T: Real>(&self, vars: <Self::Vars as VarTuple>::Alias<T>) -> SVector<T, OUT>;
    /// The residual and its Jacobian (∂r(x ⊕ δ)/∂δ at δ = 0) by hand, or `None` (the default)
    /// to use dual numbers.
    fn analytic(&self, vars: &Self::Vars) -> Option<(SVector<f64, OUT>, SMatrix<f64, OUT, IN>)> {
        let _ = vars;
        None
    }
}

/// A [`Residual`] bound to its keys: a [`Factor`] whose Jacobian comes from
/// [`Residual::analytic`] or, failing that, from dual numbers.
///
/// # Size errors
/// `IN` must be the sum of the variables' tangent dimensions. When every variable type has a
/// static dimension, [`AutoDiff::new`] checks it at compile time: a `Residual<2, 1>` over an
/// `Se2` (3 tangent coordinates) does not build (error E0080, "IN differs from ...").
///
/// ```compile_fail,E0080
/// use nalgebra::SVector;
/// use sextant_core::{AutoDiff, Residual, symbols::X};
/// use sextant_manifolds::{Real, Se2};
///
/// struct Heading;
/// impl Residual<2, 1> for Heading {
///     type Vars = (Se2,);
///     fn residual<T: Real>(&self, (x,): (Se2<T>,)) -> SVector<T, 1> {
///         SVector::from([x.angle()])
///     }
/// }
/// let factor = AutoDiff::new([X(0)], Heading);
/// ```
///
/// With a dynamic variable (`DVector`) the sizes are known only from the values:
/// [`AutoDiff::try_new`] checks them there and returns [`Error::FactorDimension`]; otherwise
/// the first linearisation does.
pub struct AutoDiff<R, const IN: usize, const OUT: usize> {
    keys: Vec<Key>,
    residual: R,
    _dims: PhantomData<([(); IN], [(); OUT])>,
}

impl<R: Residual<IN, OUT>, const IN: usize, const OUT: usize> AutoDiff<R, IN, OUT> {
    /// Evaluated (at compile time) by every constructor: `IN` equals the variables' tangent
    /// dimensions when they are all static, and is at least the static ones' sum otherwise.
    const SIZES_MATCH: () = match <R::Vars as VarTuple>::DIM {
        Some(dim) => assert!(
            dim == IN,
            "Residual<IN, OUT>: IN differs from the sum of the variables' tangent dimensions"
        ),
        None => assert!(
            <R::Vars as VarTuple>::KNOWN_DIM <= IN,
            "Residual<IN, OUT>: IN is below the sum of the static variables' tangent dimensions"
        ),
    };

    /// The factor `residual` on the variables `keys` (one per element of `R::Vars`).
    ///
    /// Fails to compile when the variables' tangent dimensions are static and do not add up
    /// to `IN` (see [Size errors](AutoDiff#size-errors)).
    ///
    /// # Panics
    /// When the number of keys differs from the number of variable types.
    pub fn new(keys: impl Into<Vec<Key>>, residual: R) -> Self {
        #[allow(clippy::let_unit_value)] // forces the compile-time check
        let () = Self::SIZES_MATCH;
        let keys = keys.into();
        assert_eq!(
            keys.len(),
            R::Vars::LEN,
            "AutoDiff::new: {} keys for {} variables",
            keys.len(),
            R::Vars::LEN
        );
        Self {
            keys,
            residual,
            _dims: PhantomData,
        }
    }

    /// [`new`](AutoDiff::new) with the sizes checked against `values` instead of a panic:
    /// the keys must be as many as the variable types, name variables of those types in
    /// `values`, and their tangent dimensions (dynamic ones included) must add up to `IN`.
    ///
    /// # Errors
    /// [`Error::InvalidKeys`] for a wrong number of keys, [`Error::MissingKey`] or
    /// [`Error::WrongType`] for a variable that is not in `values` as its type, and
    /// [`Error::FactorDimension`] when the dimensions do not add up to `IN`.
    pub fn try_new(keys: impl Into<Vec<Key>>, residual: R, values: &Values) -> Result<Self, Error> {
        #[allow(clippy::let_unit_value)] // forces the compile-time check
        let () = Self::SIZES_MATCH;
        let keys = keys.into();
        let name = || short_type_name(core::any::type_name::<R>());
        if keys.len() != R::Vars::LEN {
            return Err(Error::InvalidKeys {
                factor: name(),
                keys,
            });
        }
        let vars = crate::numeric::gather(&keys, values)?;
        let found = R::Vars::fetch(&keys, &vars)?.total_dim();
        if found != IN {
            return Err(Error::FactorDimension {
                factor: name(),
                keys,
                expected: IN,
                found,
            });
        }
        Ok(Self {
            keys,
            residual,
            _dims: PhantomData,
        })
    }

    /// The wrapped residual.
    pub fn inner(&self) -> &R {
        &self.residual
    }

    /// The residual and Jacobian by dual numbers, ignoring any analytic Jacobian (for checks
    /// and benchmarks).
    pub fn dual_jacobian(&self, vars: &R::Vars) -> (SVector<f64, OUT>, SMatrix<f64, OUT, IN>) {
        let out = self.residual.residual(vars.seed::<IN>());
        let mut r = SVector::<f64, OUT>::zeros();
        let mut j = SMatrix::<f64, OUT, IN>::zeros();
        for (row, v) in out.iter().enumerate() {
            r[row] = v.re;
            for (col, e) in v.eps.iter().enumerate() {
                j[(row, col)] = *e;
            }
        }
        (r, j)
    }
}

impl<R: Residual<IN, OUT>, const IN: usize, const OUT: usize> Factor for AutoDiff<R, IN, OUT> {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn residual_dim(&self) -> usize {
        OUT
    }
    fn evaluate(
        &self,
        vars: &[&dyn Variable],
        residual: &mut [f64],
        jacobian: Option<&mut [f64]>,
    ) -> Result<(), Error> {
        let x = R::Vars::fetch(&self.keys, vars)?;
        let Some(jacobian) = jacobian else {
            let r = self.residual.residual::<f64>(x.lift());
            residual.copy_from_slice(r.as_slice());
            return Ok(());
        };
        let found = x.total_dim();
        if found != IN {
            return Err(Error::FactorDimension {
                factor: self.name(),
                keys: self.keys.clone(),
                expected: IN,
                found,
            });
        }
        let (r, j) = match self.residual.analytic(&x) {
            Some(rj) => rj,
            None => self.dual_jacobian(&x),
        };
        residual.copy_from_slice(r.as_slice());
        jacobian.copy_from_slice(j.as_slice());
        Ok(())
    }
    fn name(&self) -> String {
        short_type_name(core::any::type_name::<R>())
    }
}
