//! A three-axis accelerometer with a bias ([`Accelerometer`]).

use nalgebra::Vector3;
use sextant_core::{AutoDiff, Factor};
use sextant_manifolds::LieGroup;

use crate::calib::CalibrationError;
use crate::calib::dataset::Row;
use crate::calib::model::{RowContext, SensorModel, Trajectory, needs_3d};
use crate::calib::sensors::{Accelerometer, GRAVITY};

/// `accelerometer`: pose,fx,fy,fz, the specific force [m/s²] in the body frame at pose `pose`
/// (1..poses−1); calibration the bias [m/s²].
#[derive(Clone, Copy, Debug, Default)]
pub struct AccelerometerModel;

impl SensorModel for AccelerometerModel {
    fn name(&self) -> &'static str {
        "accelerometer"
    }
    fn parameters(&self, _: bool) -> &'static [&'static str] {
        &["accel_bias_x", "accel_bias_y", "accel_bias_z"]
    }
    fn prior_sigma(&self, _: &str, _: f64) -> f64 {
        1.0
    }
    fn columns(&self, _: bool) -> &'static [&'static str] {
        &["pose", "fx", "fy", "fz"]
    }
    fn residual_dim(&self, _: bool) -> usize {
        3
    }
    fn unsupported(&self, three_d: bool) -> Option<String> {
        (!three_d).then(|| needs_3d(self))
    }
    fn accepts(&self, poses: &[usize], count: usize) -> bool {
        poses[0] != 0 && poses[0] + 1 < count
    }
    fn factor(&self, row: &Row, ctx: &RowContext<'_>) -> Box<dyn Factor> {
        let (i, v) = (row.poses[0], &row.values);
        Box::new(AutoDiff::new(
            [
                ctx.pose(i - 1),
                ctx.pose(i),
                ctx.pose(i + 1),
                ctx.calibration[0],
            ],
            Accelerometer::new(Vector3::new(v[0], v[1], v[2]), ctx.dt),
        ))
    }
    fn simulate(
        &self,
        truth: &Trajectory<'_>,
        poses: &[usize],
        bias: &[f64],
        noise: &mut dyn FnMut(usize) -> f64,
    ) -> Result<Vec<f64>, CalibrationError> {
        let Trajectory::Spatial { poses: x, dt } = truth else {
            return Err(CalibrationError::NotSimulated { kind: self.label() });
        };
        let (i, dt) = (poses[0], *dt);
        let a = (x[i + 1].translation() - 2.0 * x[i].translation() + x[i - 1].translation())
            / (dt * dt);
        let f =
            x[i].rotation().inverse().act(&(a - GRAVITY)) + Vector3::new(bias[0], bias[1], bias[2]);
        Ok((0..3).map(|c| f[c] + noise(c)).collect())
    }
}
