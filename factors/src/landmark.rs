//! Landmark observations from a pose: relative position, range and bearing, in 2D and 3D.
//!
//! Each is a [`Residual`] over (pose, point), differentiated by dual numbers; wrap it in
//! [`AutoDiff`](sextant_core::AutoDiff) with the keys of the pose and the point.

use core::marker::PhantomData;

use nalgebra::{SVector, Vector2, Vector3};
use sextant_core::Residual;
use sextant_manifolds::{LieGroup, Real, Se2, Se3, lit};

/// The landmark's position in the pose's frame, e = x⁻¹ · l − z (g2o's `EDGE_SE2_XY`,
/// `EDGE_SE3_TRACKXYZ`).
#[derive(Clone, Debug)]
pub struct RelativePosition<G: LieGroup<Scalar = f64>> {
    measured: G::Point,
}

impl<G: LieGroup<Scalar = f64>> RelativePosition<G> {
    /// The measurement z of the point in the pose's frame.
    pub fn new(measured: G::Point) -> Self {
        Self { measured }
    }
}

/// The distance from the pose's origin to the landmark, e = ‖l − t‖ − z.
#[derive(Clone, Debug)]
pub struct Range<G> {
    measured: f64,
    _group: PhantomData<G>,
}

impl<G> Range<G> {
    /// The measured range z.
    pub fn new(measured: f64) -> Self {
        Self {
            measured,
            _group: PhantomData,
        }
    }
}

/// The direction to the landmark in the pose's frame: in 2D the angle, e = wrap(atan2(p_y, p_x)
/// − z); in 3D the unit vector, e = p/‖p‖ − z, with p = x⁻¹ · l.
#[derive(Clone, Debug)]
pub struct Bearing<G: LieGroup<Scalar = f64>> {
    measured: G::Point,
}

impl Bearing<Se2> {
    /// The measured bearing angle z (radians, from the pose's x axis).
    pub fn new(angle: f64) -> Self {
        Self {
            measured: Vector2::new(angle.cos(), angle.sin()),
        }
    }
}

impl Bearing<Se3> {
    /// The measured direction (normalised here); `None` for the zero vector.
    pub fn new(direction: Vector3<f64>) -> Option<Self> {
        let n = direction.norm();
        (n > 0.0 && n.is_finite()).then(|| Self {
            measured: direction / n,
        })
    }
}

impl Residual<5, 2> for RelativePosition<Se2> {
    type Vars = (Se2, Vector2<f64>);
    fn residual<T: Real>(&self, (x, l): (Se2<T>, Vector2<T>)) -> SVector<T, 2> {
        x.inverse().act(&l) - self.measured.map(lit::<T>)
    }
}

impl Residual<9, 3> for RelativePosition<Se3> {
    type Vars = (Se3, Vector3<f64>);
    fn residual<T: Real>(&self, (x, l): (Se3<T>, Vector3<T>)) -> SVector<T, 3> {
        x.inverse().act(&l) - self.measured.map(lit::<T>)
    }
}

impl Residual<5, 1> for Range<Se2> {
    type Vars = (Se2, Vector2<f64>);
    fn residual<T: Real>(&self, (x, l): (Se2<T>, Vector2<T>)) -> SVector<T, 1> {
        SVector::from([(l - x.translation()).norm() - lit::<T>(self.measured)])
    }
}

impl Residual<9, 1> for Range<Se3> {
    type Vars = (Se3, Vector3<f64>);
    fn residual<T: Real>(&self, (x, l): (Se3<T>, Vector3<T>)) -> SVector<T, 1> {
        SVector::from([(l - x.translation()).norm() - lit::<T>(self.measured)])
    }
}

impl Residual<5, 1> for Bearing<Se2> {
    type Vars = (Se2, Vector2<f64>);
    /// The angle between the predicted direction and the measured one, via atan2 of their
    /// cross and dot products, which wraps to (−π, π] without a branch.
    fn residual<T: Real>(&self, (x, l): (Se2<T>, Vector2<T>)) -> SVector<T, 1> {
        let p = x.inverse().act(&l);
        let z = self.measured.map(lit::<T>);
        SVector::from([(z.x * p.y - z.y * p.x).atan2(z.x * p.x + z.y * p.y)])
    }
}

impl Residual<9, 3> for Bearing<Se3> {
    type Vars = (Se3, Vector3<f64>);
    fn residual<T: Real>(&self, (x, l): (Se3<T>, Vector3<T>)) -> SVector<T, 3> {
        let p = x.inverse().act(&l);
        p / p.norm() - self.measured.map(lit::<T>)
    }
}
