//! # sextant-slam
//!
//! Pose-graph SLAM on sextant: read a published graph, build its least-squares problem in the
//! convention its information matrices were written for, initialise, optimise, evaluate
//! against ground truth and draw it.
//!
//! | module | what |
//! | --- | --- |
//! | [`ba`] | bundle adjustment: BAL problems on Snavely cameras, reprojection errors, synthetic problems |
//! | [`graph`] | the data model: vertices, edges, fixed ids, Vertigo's switches and robust tags |
//! | [`io`] | g2o and TORO files, TUM/KITTI trajectories, ground-truth poses |
//! | [`posegraph`] | graph → problem (error conventions, anchoring) and back |
//! | [`robust`] | robust methods on chosen edges, outlier verdicts, precision and recall |
//! | [`init`] | initial guesses: file, spanning tree, chordal relaxation |
//! | [`pipeline`] | one call from a loaded graph and a job to the solved graph and its report |
//! | [`metrics`] | ATE and RPE with Umeyama alignment |
//! | [`plot`] | trajectory pictures |
//! | [`synthetic`] | simulated pose graphs with ground truth |
//! | [`calib`] | sensor models with calibration variables, covariance variables, the four formulations |
//! | [`datasets`] | converters from real robots' logs to calibration data sets |
//! | [`corrupt`] | outlier loop closures as Vertigo's `generateDataset.py` draws them |
//! | [`datasets`] | adapters for published data sets in their own formats (libRSF) |
//!
//! The `sextant` program (`src/cli/`, built with the default `cli` feature) is a thin shell
//! over them.

pub mod ba;
pub mod calib;
pub mod corrupt;
pub mod datasets;
pub mod graph;
pub mod init;
pub mod io;
pub mod metrics;
pub mod pipeline;
pub mod plot;
pub mod posegraph;
pub mod robust;
pub mod synthetic;

/// The README's library examples, compiled and run as doc tests so that they keep compiling
/// (here, in the crate that depends on every other one).
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
pub struct ReadmeDoctests;

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
pub enum SlamError {
    /// A file could not be read or written; the message names the file, line and field.
    #[error(transparent)]
    File(#[from] io::FileError),
    /// The optimiser failed.
    #[error(transparent)]
    Core(#[from] sextant_core::Error),
    /// A noise model could not be built.
    #[error(transparent)]
    Noise(#[from] sextant_core::NoiseError),
    /// A robust method could not be attached or its verdict read ([`robust`]).
    #[error(transparent)]
    Robust(#[from] sextant_robust::RobustError),
    /// Outliers could not be added ([`corrupt::corrupt`]).
    #[error(transparent)]
    Corrupt(#[from] corrupt::CorruptError),
    /// A report could not be serialised.
    #[error("cannot serialise the report: {0}")]
    Json(#[from] serde_json::Error),
    /// The optimiser never ran (nothing was solved).
    #[error("the optimiser did not run")]
    NotSolved,
    /// A calibration data set or simulation is unusable.
    #[error(transparent)]
    Calibration(#[from] calib::CalibrationError),
    /// The graph fails [`graph::PoseGraph::validate`] or an edge cannot become a factor.
    #[error(transparent)]
    PoseGraph(#[from] graph::PoseGraphError),
    /// A picture could not be drawn.
    #[error(transparent)]
    Plot(#[from] plot::PlotError),
    /// Two trajectories could not be compared.
    #[error(transparent)]
    Metrics(#[from] metrics::MetricsError),
    /// An option's value cannot be used.
    #[error("{option} `{value}`: {reason}")]
    InvalidOption {
        /// The option, as the program names it (`--robust`).
        option: &'static str,
        /// The value given.
        value: String,
        /// Why it cannot be used, with what would be accepted.
        reason: String,
    },
}

impl From<graph::GraphError> for SlamError {
    fn from(e: graph::GraphError) -> Self {
        SlamError::PoseGraph(e.into())
    }
}
