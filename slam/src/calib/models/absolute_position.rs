//! Absolute positions of an antenna at a lever arm ([`AbsolutePosition`]).

use nalgebra::{Vector2, Vector3};
use sextant_core::{AutoDiff, Factor};
use sextant_manifolds::{LieGroup, Se2, Se3};

use crate::calib::CalibrationError;
use crate::calib::dataset::Row;
use crate::calib::model::{Role, RowContext, SensorModel, Trajectory};
use crate::calib::sensors::AbsolutePosition;

/// `absolute-position`: pose,x,y (2D) or pose,x,y,z (3D), an antenna's position \[m\] at pose
/// `pose`; calibration the lever arm \[m\] in the body frame.
#[derive(Clone, Copy, Debug, Default)]
pub struct AbsolutePositionModel;

impl SensorModel for AbsolutePositionModel {
    fn name(&self) -> &'static str {
        "absolute-position"
    }
    fn parameters(&self, three_d: bool) -> &'static [&'static str] {
        if three_d {
            &["lever_x", "lever_y", "lever_z"]
        } else {
            &["lever_x", "lever_y"]
        }
    }
    fn prior_sigma(&self, _: &str, _: f64) -> f64 {
        1.0
    }
    fn columns(&self, three_d: bool) -> &'static [&'static str] {
        if three_d {
            &["pose", "x", "y", "z"]
        } else {
            &["pose", "x", "y"]
        }
    }
    fn residual_dim(&self, three_d: bool) -> usize {
        if three_d { 3 } else { 2 }
    }
    fn accepts(&self, _: &[usize], _: usize) -> bool {
        true
    }
    fn factor(&self, row: &Row, ctx: &RowContext<'_>) -> Box<dyn Factor> {
        let (x, v) = (ctx.pose(row.poses[0]), &row.values);
        if ctx.three_d {
            Box::new(AutoDiff::new(
                [x, ctx.calibration[0]],
                AbsolutePosition::<Se3>::new(Vector3::new(v[0], v[1], v[2])),
            ))
        } else {
            Box::new(AutoDiff::new(
                [x, ctx.calibration[0]],
                AbsolutePosition::<Se2>::new(Vector2::new(v[0], v[1])),
            ))
        }
    }
    fn role(&self) -> Option<Role> {
        Some(Role::Position)
    }
    fn dead_reckoning(&self, v: &[f64], _: &[f64], _: f64) -> Option<Vector3<f64>> {
        (v.len() == 3).then(|| Vector3::new(v[0], v[1], v[2]))
    }
    fn anchors(&self) -> bool {
        true
    }
    fn simulate(
        &self,
        truth: &Trajectory<'_>,
        poses: &[usize],
        lever: &[f64],
        noise: &mut dyn FnMut(usize) -> f64,
    ) -> Result<Vec<f64>, CalibrationError> {
        let i = poses[0];
        Ok(match truth {
            Trajectory::Planar { poses: x, .. } => {
                let arm = Vector2::new(lever[0], lever[1]);
                let p = x[i].translation() + x[i].rotation().act(&arm);
                vec![p.x + noise(0), p.y + noise(1)]
            }
            Trajectory::Spatial { poses: x, .. } => {
                let arm = Vector3::new(lever[0], lever[1], lever[2]);
                let p = x[i].translation() + x[i].rotation().act(&arm);
                (0..3).map(|c| p[c] + noise(c)).collect()
            }
        })
    }
}
