//! Differential-drive wheel encoders ([`WheelOdometry`]).

use nalgebra::SVector;
use sextant_core::{AutoDiff, Factor};

use crate::calib::CalibrationError;
use crate::calib::dataset::Row;
use crate::calib::model::{Role, RowContext, SensorModel, Trajectory};
use crate::calib::sensors::{WheelOdometry, wheel_twist};

/// `wheel-encoders`: step,dphi_left,dphi_right, the wheel angle increments \[rad\] from pose
/// `step` to `step`+1; calibration (r_left, r_right, baseline) \[m\].
#[derive(Clone, Copy, Debug, Default)]
pub struct WheelEncoderModel;

impl SensorModel for WheelEncoderModel {
    fn name(&self) -> &'static str {
        "wheel-encoders"
    }
    fn parameters(&self, _: bool) -> &'static [&'static str] {
        &["r_left", "r_right", "baseline"]
    }
    fn nominal(&self, _: bool) -> Vec<f64> {
        vec![0.1, 0.1, 0.5]
    }
    fn prior_sigma(&self, _: &str, initial: f64) -> f64 {
        0.5 * initial.abs().max(0.01)
    }
    fn columns(&self, _: bool) -> &'static [&'static str] {
        &["step", "dphi_left", "dphi_right"]
    }
    fn residual_dim(&self, _: bool) -> usize {
        3
    }
    fn accepts(&self, poses: &[usize], count: usize) -> bool {
        poses[0] + 1 < count
    }
    fn factor(&self, row: &Row, ctx: &RowContext<'_>) -> Box<dyn Factor> {
        let (i, v) = (row.poses[0], &row.values);
        Box::new(AutoDiff::new(
            [ctx.pose(i), ctx.pose(i + 1), ctx.calibration[0]],
            WheelOdometry::new(v[0], v[1]),
        ))
    }
    fn role(&self) -> Option<Role> {
        Some(Role::PlanarMotion)
    }
    fn dead_reckoning(
        &self,
        v: &[f64],
        calibration: &[f64],
        _: f64,
    ) -> Option<nalgebra::Vector3<f64>> {
        let k = SVector::<f64, 3>::from_column_slice(calibration);
        Some(wheel_twist(&k, v[0], v[1]))
    }
    fn simulate(
        &self,
        truth: &Trajectory<'_>,
        poses: &[usize],
        k: &[f64],
        noise: &mut dyn FnMut(usize) -> f64,
    ) -> Result<Vec<f64>, CalibrationError> {
        let Trajectory::Planar { twists, .. } = truth else {
            return Err(CalibrationError::NotSimulated { kind: self.label() });
        };
        let tau = twists[poses[0]];
        let (rl, rr, b) = (k[0], k[1], k[2]);
        // The wheels' true angle increments for this arc, then encoder noise.
        let dl = (tau.x - tau.z * b / 2.0) / rl + noise(0);
        let dr = (tau.x + tau.z * b / 2.0) / rr + noise(1);
        Ok(vec![dl, dr])
    }
}
