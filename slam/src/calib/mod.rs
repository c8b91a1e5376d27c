//! Self-calibrating SLAM: sensor models whose calibration parameters are optimisation
//! variables, covariances as variables, and the four formulations of van Liere (2021),
//! "Self-calibrating SLAM", eqs. 8-1 to 8-4.
//!
//! A kind of sensor is described once by a [`model::SensorModel`]; the built-in ones and
//! their registry are in [`models`].

pub mod dataset;
pub mod model;
pub mod models;
pub mod report;
pub mod sensors;
pub mod simulate;
pub mod solve;

/// What can go wrong in calibration: a data set the solver cannot use, a simulation that
/// cannot be run.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// A drifting parameter set's segments do not hold the same parameters.
    #[error("calibration segments differ")]
    SegmentsDiffer,
    /// No sensor gives a 2D dead reckoning.
    #[error("a 2D data set needs wheel encoders or an odometer for the initial guess")]
    NoPlanarMotion,
    /// No sensor gives a 3D turn rate.
    #[error("a 3D data set needs a gyroscope for the initial guess")]
    NoTurnRate,
    /// A sensor cannot be used in a data set of this dimension.
    #[error("sensor {sensor}: {reason}")]
    Unsupported {
        /// The sensor's name.
        sensor: String,
        /// Why.
        reason: String,
    },
    /// A row's pose indices do not suit its sensor.
    #[error("{sensor}.csv:{line}: pose index {poses:?} cannot be used by a {kind} row")]
    BadRow {
        /// The sensor's name.
        sensor: String,
        /// The row's 1-based line.
        line: usize,
        /// Its pose indices.
        poses: Vec<usize>,
        /// The sensor's kind.
        kind: String,
    },
    /// A ground-truth quaternion is zero.
    #[error("ground truth: {0:?} is not a pose (zero quaternion)")]
    ZeroQuaternion(Vec<f64>),
    /// A ground-truth row has neither 3 nor 7 values.
    #[error("ground truth: {0} values are no pose")]
    TruthLength(usize),
    /// A calibration block has a size its manifold does not have.
    #[error("a {space:?} calibration variable cannot hold {len} values")]
    BlockSize {
        /// The block's manifold.
        space: model::Space,
        /// How many values it was given.
        len: usize,
    },
    /// A noise distribution could not be built.
    #[error("noise σ {sigma}: {message}")]
    Noise {
        /// The σ asked for.
        sigma: f64,
        /// Why it failed.
        message: String,
    },
    /// A simulation option names a parameter the scenario does not have.
    #[error("`{name}` is not a parameter of {scenario} (they are {names:?})")]
    UnknownParameter {
        /// The name given.
        name: String,
        /// The scenario.
        scenario: &'static str,
        /// The scenario's parameters.
        names: Vec<&'static str>,
    },
    /// The noise scale or the number of laps is out of range.
    #[error("the noise scale must be ≥ 0 and laps ≥ 1")]
    BadSimulation,
    /// The simulator cannot generate this sensor's rows.
    #[error("{kind} rows cannot be simulated")]
    NotSimulated {
        /// The sensor's kind.
        kind: String,
    },
}
