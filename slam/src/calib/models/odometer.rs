//! A velocity odometer with a velocity scale and a turn-rate bias ([`Odometer`]).

use nalgebra::{Vector2, Vector3};
use sextant_core::{AutoDiff, Factor};
use sextant_manifolds::Se2;

use crate::calib::CalibrationError;
use crate::calib::dataset::Row;
use crate::calib::model::{Role, RowContext, SensorModel, Trajectory, only_2d};
use crate::calib::sensors::Odometer;

/// `odometer`: step,v,omega, the body forward velocity [m/s] and turn rate [rad/s] averaged
/// over the step from pose `step` to `step`+1 (2D); calibration (velocity_scale,
/// yaw_rate_bias).
#[derive(Clone, Copy, Debug, Default)]
pub struct OdometerModel;

impl SensorModel for OdometerModel {
    fn name(&self) -> &'static str {
        "odometer"
    }
    fn parameters(&self, _: bool) -> &'static [&'static str] {
        &["velocity_scale", "yaw_rate_bias"]
    }
    fn nominal(&self, _: bool) -> Vec<f64> {
        vec![1.0, 0.0]
    }
    fn prior_sigma(&self, parameter: &str, initial: f64) -> f64 {
        // The scale like the wheel radii (half its guess), the bias like a gyroscope's.
        if parameter == "velocity_scale" {
            0.5 * initial.abs().max(0.01)
        } else {
            0.1
        }
    }
    fn columns(&self, _: bool) -> &'static [&'static str] {
        &["step", "v", "omega"]
    }
    fn residual_dim(&self, _: bool) -> usize {
        3
    }
    fn unsupported(&self, three_d: bool) -> Option<String> {
        three_d.then(|| only_2d(self))
    }
    fn accepts(&self, poses: &[usize], count: usize) -> bool {
        poses[0] + 1 < count
    }
    fn factor(&self, row: &Row, ctx: &RowContext<'_>) -> Box<dyn Factor> {
        let (i, v) = (row.poses[0], &row.values);
        Box::new(AutoDiff::new(
            [ctx.pose(i), ctx.pose(i + 1), ctx.calibration[0]],
            Odometer::<Se2>::new(Vector2::new(v[0], 0.0), v[1], ctx.dt),
        ))
    }
    fn role(&self) -> Option<Role> {
        Some(Role::PlanarMotion)
    }
    fn dead_reckoning(&self, v: &[f64], c: &[f64], dt: f64) -> Option<Vector3<f64>> {
        // The twist Odometer<Se2> integrates: (s v Δτ, 0, (ω − b) Δτ).
        Some(Vector3::new(c[0] * v[0] * dt, 0.0, (v[1] - c[1]) * dt))
    }
    fn simulate(
        &self,
        truth: &Trajectory<'_>,
        poses: &[usize],
        c: &[f64],
        noise: &mut dyn FnMut(usize) -> f64,
    ) -> Result<Vec<f64>, CalibrationError> {
        let Trajectory::Planar { twists, dt, .. } = truth else {
            return Err(CalibrationError::NotSimulated { kind: self.label() });
        };
        // The inverse of the twist above: v = τ_x / (s Δτ), ω = τ_θ / Δτ + b.
        let tau = twists[poses[0]];
        Ok(vec![
            tau.x / (c[0] * dt) + noise(0),
            tau.z / dt + c[1] + noise(1),
        ])
    }
}
