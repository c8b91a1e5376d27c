//! Conversions to and from nalgebra's geometry types and g2o's pose forms.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use nalgebra::{
    Isometry2, Isometry3, Point2, Point3, Rotation2, Rotation3, UnitComplex, UnitQuaternion,
    Vector2, Vector3, Vector6,
};
use sextant_manifolds::{LieGroup, Se2, Se3, So2, So3};

#[test]
fn se2_matches_isometry2() {
    let a = Se2::new(1.0, -2.0, 0.7);
    let b = Se2::new(-0.5, 3.0, -2.9);
    let (ia, ib): (Isometry2<f64>, Isometry2<f64>) = (a.into(), b.into());
    let ab: Isometry2<f64> = a.compose(&b).into();
    assert!((ab.to_homogeneous() - (ia * ib).to_homogeneous()).amax() < 1e-14);
    assert!((a.inverse().matrix() - ia.inverse().to_homogeneous()).amax() < 1e-14);
    let p = Vector2::new(0.3, 0.4);
    assert!((a.act(&p) - (ia * Point2::from(p)).coords).norm() < 1e-14);
    let back = Se2::from(ia);
    assert_eq!(back.to_xyt(), [1.0, -2.0, 0.7]);
    let r: So2 = UnitComplex::new(0.3).into();
    assert!((r.angle() - 0.3).abs() < 1e-15);
    let rot: Rotation2<f64> = r.into();
    assert!((So2::from(rot).angle() - 0.3).abs() < 1e-15);
    assert!((UnitComplex::from(r).angle() - 0.3).abs() < 1e-15);
}

#[test]
fn se3_matches_isometry3() {
    let a = Se3::exp(&Vector6::new(1.0, 2.0, 3.0, 0.3, -0.2, 1.1));
    let b = Se3::exp(&Vector6::new(-1.0, 0.5, 0.0, -2.0, 0.4, 0.1));
    let (ia, ib): (Isometry3<f64>, Isometry3<f64>) = (a.into(), b.into());
    let ab: Isometry3<f64> = a.compose(&b).into();
    assert!((ab.to_homogeneous() - (ia * ib).to_homogeneous()).amax() < 1e-14);
    assert!((a.inverse().matrix() - ia.inverse().to_homogeneous()).amax() < 1e-14);
    let p = Vector3::new(0.3, 0.4, -2.0);
    assert!((a.act(&p) - (ia * Point3::from(p)).coords).norm() < 1e-13);
    assert!((Se3::from(ia).matrix() - a.matrix()).amax() < 1e-15);

    let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
    let r = So3::from(q);
    let m: Rotation3<f64> = r.into();
    assert!((So3::from(m).matrix() - q.to_rotation_matrix().into_inner()).amax() < 1e-15);
    assert_eq!(UnitQuaternion::from(r), q);
    assert!((r.matrix() * p - q * p).norm() < 1e-14);
}

#[test]
fn g2o_forms_round_trip() {
    let x = Se3::try_from_translation_quaternion([1.0, 2.0, 3.0], [0.1, 0.2, 0.3, 0.9]).unwrap();
    let v = x.to_translation_quaternion();
    let n = (0.01f64 + 0.04 + 0.09 + 0.81).sqrt();
    let expect = [1.0, 2.0, 3.0, 0.1 / n, 0.2 / n, 0.3 / n, 0.9 / n];
    for (a, b) in v.iter().zip(expect) {
        assert!((a - b).abs() < 1e-15);
    }
    let again = Se3::try_from_translation_quaternion([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]]);
    assert_eq!(again, Some(x));
    let p = Se2::new(4.0, 5.0, -3.0_f64);
    let [px, py, pt] = p.to_xyt();
    assert_eq!((px, py), (4.0, 5.0));
    assert!((pt + 3.0).abs() < 1e-15);
}
