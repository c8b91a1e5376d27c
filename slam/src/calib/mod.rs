//! Self-calibrating SLAM: sensor models whose calibration parameters are optimisation
//! variables, covariances as variables, and the four formulations of van Liere (2021),
//! "Self-calibrating SLAM", eqs. 8-1 to 8-4.

pub mod dataset;
pub mod real;
pub mod sensors;
pub mod simulate;
pub mod solve;
