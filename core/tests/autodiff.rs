//! The dual-number seeding of `AutoDiff` (each variable lifted with the ⊕ Jacobian at 0) and
//! the first-order group primitives it runs into, against central differences through ⊕, at
//! points where ⊕ is far from the identity.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use nalgebra::{SVector, Vector2, Vector3, Vector6};
use sextant_core::symbols::X;
use sextant_core::{AutoDiff, Factor, Residual, Variable, numeric_jacobian};
use sextant_manifolds::{LieGroup, Real, Se2, Se3, So3};

/// Reads every stored coordinate of every variable (so that a wrong seeding row shows) and
/// runs them through Log, compose and rotate (the first-order primitives).
struct Everything;

impl Residual<14, 30> for Everything {
    type Vars = (Se3, Se2, So3, SVector<f64, 2>);
    fn residual<T: Real>(
        &self,
        (a, p, r, v): (Se3<T>, Se2<T>, So3<T>, SVector<T, 2>),
    ) -> SVector<T, 30> {
        let mut out = Vec::with_capacity(30);
        out.extend(a.to_translation_quaternion());
        out.extend(p.to_xyt());
        out.extend(r.to_xyzw());
        out.push(v.x * v.y);
        out.extend(a.log().iter().copied());
        out.extend(r.compose(a.rotation()).log().iter().copied());
        out.extend(p.log().iter().copied());
        out.extend(r.rotate(&Vector3::new(v.x, v.y, T::one())).iter().copied());
        SVector::from_column_slice(&out)
    }
}

#[test]
fn seeding_far_from_the_identity_matches_central_differences() {
    let a = Se3::exp(&Vector6::new(1.0, -2.0, 3.0, 1.6, -1.9, 1.2)); // angle 2.76 rad
    let p = Se2::new(-4.0, 2.5, 2.9);
    let r = So3::exp(&Vector3::new(-1.2, 0.4, 1.5));
    let v = Vector2::new(0.7, -1.3);
    let factor = AutoDiff::new([X(0), X(1), X(2), X(3)], Everything);
    let vars: [&dyn Variable; 4] = [&a, &p, &r, &v];
    let (value, dual) = factor.dual_jacobian(&(a, p, r, v));
    let plain = Everything.residual::<f64>((a, p, r, v));
    assert!(
        (value - plain).amax() < 1e-14,
        "values differ: {value} vs {plain}"
    );
    let numeric = numeric_jacobian(&factor, &vars, 1e-6).unwrap();
    let diff = (nalgebra::DMatrix::from_column_slice(30, 14, dual.as_slice()) - &numeric).amax();
    assert!(diff < 1e-7, "dual vs central differences: {diff:e}");
    // The Jacobian is not trivially zero where ⊕ is far from the identity.
    assert!(numeric.amax() > 0.5);
    let mut r_out = [0.0; 30];
    let mut j_out = [0.0; 30 * 14];
    factor
        .evaluate(&vars, &mut r_out, Some(&mut j_out))
        .unwrap();
    assert_eq!(&j_out[..], dual.as_slice());
}

/// A residual over a dynamic vector: its size is checked against the values by `try_new`.
struct Sum;
impl Residual<2, 1> for Sum {
    type Vars = (nalgebra::DVector<f64>,);
    fn residual<T: Real>(&self, (v,): (nalgebra::DVector<T>,)) -> SVector<T, 1> {
        SVector::from([v.sum()])
    }
}

#[test]
fn try_new_reports_size_errors() {
    use sextant_core::{Error, Values};
    let mut values = Values::new();
    values.insert(X(0), nalgebra::DVector::from_vec(vec![1.0, 2.0]));
    values.insert(X(1), nalgebra::DVector::from_vec(vec![1.0, 2.0, 3.0]));
    values.insert(X(2), Se2::identity());
    assert!(AutoDiff::try_new([X(0)], Sum, &values).is_ok());
    let wrong = AutoDiff::try_new([X(1)], Sum, &values).err();
    assert!(
        matches!(
            wrong,
            Some(Error::FactorDimension {
                expected: 2,
                found: 3,
                ..
            })
        ),
        "{wrong:?}"
    );
    assert!(matches!(
        AutoDiff::try_new([X(0), X(1)], Sum, &values).err(),
        Some(Error::InvalidKeys { .. })
    ));
    assert!(matches!(
        AutoDiff::try_new([X(2)], Sum, &values).err(),
        Some(Error::WrongType { .. })
    ));
    assert!(matches!(
        AutoDiff::try_new([X(9)], Sum, &values).err(),
        Some(Error::MissingKey(_))
    ));
}
