//! A three-axis gyroscope with a bias and a scale error ([`Gyroscope`]).

use nalgebra::Vector3;
use sextant_core::{AutoDiff, Factor};
use sextant_manifolds::{LieGroup, So3};

use crate::calib::CalibrationError;
use crate::calib::dataset::Row;
use crate::calib::model::{Block, Role, RowContext, SensorModel, Space, Trajectory, needs_3d};
use crate::calib::sensors::Gyroscope;

/// `gyroscope`: step,wx,wy,wz, the mean turn rate [rad/s] from pose `step` to `step`+1;
/// calibration the bias [rad/s] and the scale error s (the factor 1 + s, nominally 0), two
/// variables so that the scale can be held alone.
#[derive(Clone, Copy, Debug, Default)]
pub struct GyroscopeModel;

impl SensorModel for GyroscopeModel {
    fn name(&self) -> &'static str {
        "gyroscope"
    }
    fn parameters(&self, _: bool) -> &'static [&'static str] {
        &["gyro_bias_x", "gyro_bias_y", "gyro_bias_z", "gyro_scale"]
    }
    fn blocks(&self, _: bool) -> Vec<Block> {
        let vector = |len| Block {
            len,
            space: Space::Vector,
        };
        vec![vector(3), vector(1)]
    }
    fn prior_sigma(&self, _: &str, _: f64) -> f64 {
        0.1
    }
    fn columns(&self, _: bool) -> &'static [&'static str] {
        &["step", "wx", "wy", "wz"]
    }
    fn residual_dim(&self, _: bool) -> usize {
        3
    }
    fn unsupported(&self, three_d: bool) -> Option<String> {
        (!three_d).then(|| needs_3d(self))
    }
    fn accepts(&self, poses: &[usize], count: usize) -> bool {
        poses[0] + 1 < count
    }
    fn factor(&self, row: &Row, ctx: &RowContext<'_>) -> Box<dyn Factor> {
        let (i, v, c) = (row.poses[0], &row.values, ctx.calibration);
        Box::new(AutoDiff::new(
            [ctx.pose(i), ctx.pose(i + 1), c[0], c[1]],
            Gyroscope::new(Vector3::new(v[0], v[1], v[2]), ctx.dt),
        ))
    }
    fn role(&self) -> Option<Role> {
        Some(Role::TurnRate)
    }
    fn dead_reckoning(&self, v: &[f64], c: &[f64], _: f64) -> Option<Vector3<f64>> {
        let bias = Vector3::new(c[0], c[1], c[2]);
        Some((Vector3::new(v[0], v[1], v[2]) - bias) * (1.0 + c[3]))
    }
    fn simulate(
        &self,
        truth: &Trajectory<'_>,
        poses: &[usize],
        c: &[f64],
        noise: &mut dyn FnMut(usize) -> f64,
    ) -> Result<Vec<f64>, CalibrationError> {
        let Trajectory::Spatial { poses: x, dt } = truth else {
            return Err(CalibrationError::NotSimulated { kind: self.label() });
        };
        let i = poses[0];
        let rel = x[i].rotation().inverse().compose(x[i + 1].rotation());
        let omega = So3::log(&rel) / *dt;
        let m = omega / (1.0 + c[3]) + Vector3::new(c[0], c[1], c[2]);
        Ok((0..3).map(|k| m[k] + noise(k)).collect())
    }
}
