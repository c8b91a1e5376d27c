//! The built-in sensor models, one file each, and the registry of them.
//!
//! A new sensor is a new file here implementing [`SensorModel`], its `mod` line, and one
//! entry in [`BUILT_IN`].

mod absolute_position;
mod accelerometer;
mod gyroscope;
mod landmark;
mod odometer;
mod scan_odometry;
mod wheel_encoders;

pub use absolute_position::AbsolutePositionModel;
pub use accelerometer::AccelerometerModel;
pub use gyroscope::GyroscopeModel;
pub use landmark::LandmarkModel;
pub use odometer::OdometerModel;
pub use scan_odometry::ScanOdometryModel;
pub use wheel_encoders::WheelEncoderModel;

use super::dataset::SensorKind;
use super::model::SensorModel;

/// The registry: every sensor kind a header may name. Its order is the order in which the
/// solver looks for a sensor to dead-reckon with (wheel encoders before an odometer).
pub const BUILT_IN: &[SensorKind] = &[
    SensorKind::new(&WheelEncoderModel),
    SensorKind::new(&ScanOdometryModel),
    SensorKind::new(&AbsolutePositionModel),
    SensorKind::new(&GyroscopeModel),
    SensorKind::new(&AccelerometerModel),
    SensorKind::new(&OdometerModel),
    SensorKind::new(&LandmarkModel),
];

/// The registered sensor kind named `name` (as in a header).
pub fn find(name: &str) -> Option<SensorKind> {
    BUILT_IN.iter().copied().find(|k| k.name() == name)
}

/// The registered model that has the parameter `parameter`, in 2D or 3D.
pub fn owner_of(parameter: &str) -> Option<&'static dyn SensorModel> {
    BUILT_IN.iter().map(|k| k.model()).find(|m| {
        m.parameters(false).contains(&parameter) || m.parameters(true).contains(&parameter)
    })
}
