//! Range and bearing to known landmarks ([`LandmarkRangeBearing`]).

use nalgebra::Vector2;
use sextant_core::{AutoDiff, Factor};

use crate::calib::CalibrationError;
use crate::calib::dataset::Row;
use crate::calib::model::{RowContext, SensorModel, Trajectory, only_2d};
use crate::calib::sensors::LandmarkRangeBearing;

/// `landmark-range-bearing`: pose,lx,ly,range,bearing, a known landmark's position \[m\]
/// (world frame), its measured range \[m\] and bearing \[rad\] from pose `pose` (2D); no
/// calibration.
#[derive(Clone, Copy, Debug, Default)]
pub struct LandmarkModel;

impl SensorModel for LandmarkModel {
    fn name(&self) -> &'static str {
        "landmark-range-bearing"
    }
    fn parameters(&self, _: bool) -> &'static [&'static str] {
        &[]
    }
    fn prior_sigma(&self, _: &str, _: f64) -> f64 {
        1.0
    }
    fn columns(&self, _: bool) -> &'static [&'static str] {
        &["pose", "lx", "ly", "range", "bearing"]
    }
    fn residual_dim(&self, _: bool) -> usize {
        2
    }
    fn unsupported(&self, three_d: bool) -> Option<String> {
        three_d.then(|| only_2d(self))
    }
    fn accepts(&self, _: &[usize], _: usize) -> bool {
        true
    }
    fn factor(&self, row: &Row, ctx: &RowContext<'_>) -> Box<dyn Factor> {
        let v = &row.values;
        Box::new(AutoDiff::new(
            [ctx.pose(row.poses[0])],
            LandmarkRangeBearing::new(Vector2::new(v[0], v[1]), v[2], v[3]),
        ))
    }
    /// Not simulated: a row names its landmark, which the simulator has no map of.
    fn simulate(
        &self,
        _: &Trajectory<'_>,
        _: &[usize],
        _: &[f64],
        _: &mut dyn FnMut(usize) -> f64,
    ) -> Result<Vec<f64>, CalibrationError> {
        Err(CalibrationError::NotSimulated { kind: self.label() })
    }
}
