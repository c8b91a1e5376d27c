//! Scan odometry of a sensor mounted off-centre ([`ScanOdometry`]).

use sextant_core::{AutoDiff, Factor};
use sextant_manifolds::{LieGroup, Se2};

use crate::calib::CalibrationError;
use crate::calib::dataset::Row;
use crate::calib::model::{Block, RowContext, SensorModel, Space, Trajectory};
use crate::calib::sensors::ScanOdometry;

/// `scan-odometry`: from,to,dx,dy,dtheta, the sensor frame's motion from pose `from` to `to`
/// (odometry or loop closure); calibration the extrinsic (x \[m\], y \[m\], θ \[rad\]) on SE(2).
#[derive(Clone, Copy, Debug, Default)]
pub struct ScanOdometryModel;

impl SensorModel for ScanOdometryModel {
    fn name(&self) -> &'static str {
        "scan-odometry"
    }
    fn parameters(&self, _: bool) -> &'static [&'static str] {
        &["extrinsic_x", "extrinsic_y", "extrinsic_theta"]
    }
    fn nominal(&self, _: bool) -> Vec<f64> {
        vec![0.3, 0.0, 0.0]
    }
    fn blocks(&self, _: bool) -> Vec<Block> {
        vec![Block {
            len: 3,
            space: Space::Se2,
        }]
    }
    fn prior_sigma(&self, _: &str, _: f64) -> f64 {
        0.5
    }
    fn columns(&self, _: bool) -> &'static [&'static str] {
        &["from", "to", "dx", "dy", "dtheta"]
    }
    fn index_columns(&self) -> usize {
        2
    }
    fn residual_dim(&self, _: bool) -> usize {
        3
    }
    fn unsupported(&self, three_d: bool) -> Option<String> {
        three_d.then(|| "scan odometry is 2D only in this format".to_owned())
    }
    fn accepts(&self, poses: &[usize], _: usize) -> bool {
        poses[0] != poses[1]
    }
    fn factor(&self, row: &Row, ctx: &RowContext<'_>) -> Box<dyn Factor> {
        let v = &row.values;
        Box::new(AutoDiff::new(
            [
                ctx.pose(row.poses[0]),
                ctx.pose(row.poses[1]),
                ctx.calibration[0],
            ],
            ScanOdometry::<Se2>::new(Se2::new(v[0], v[1], v[2])),
        ))
    }
    fn simulate(
        &self,
        truth: &Trajectory<'_>,
        poses: &[usize],
        e: &[f64],
        noise: &mut dyn FnMut(usize) -> f64,
    ) -> Result<Vec<f64>, CalibrationError> {
        let Trajectory::Planar { poses: x, .. } = truth else {
            return Err(CalibrationError::NotSimulated { kind: self.label() });
        };
        let (i, j) = (poses[0], poses[1]);
        let l = Se2::new(e[0], e[1], e[2]);
        let z = l
            .inverse()
            .compose(&x[i].inverse())
            .compose(&x[j])
            .compose(&l);
        let n = z.compose(&Se2::new(noise(0), noise(1), noise(2)));
        Ok(n.to_xyt().to_vec())
    }
}
