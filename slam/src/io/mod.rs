//! Reading and writing pose graphs (g2o, TORO; reading iSAM) and trajectories (TUM, KITTI,
//! x y θ).
//!
//! ```no_run
//! use std::path::Path;
//! use sextant_slam::io::{Format, ReadOptions, read_graph, write_graph};
//!
//! let loaded = read_graph(Path::new("M3500.g2o"), &ReadOptions::default())?;
//! for w in &loaded.warnings {
//!     eprintln!("warning: {w}");
//! }
//! write_graph(&loaded.graph, Path::new("copy.g2o"), Format::G2o)?;
//! # Ok::<(), sextant_slam::io::FileError>(())
//! ```
//!
//! # Records
//!
//! Fields are separated by any whitespace; `#` starts a comment to the end of the line; blank
//! lines, CRLF line ends and a UTF-8 byte-order mark are accepted. Unknown tags are skipped with
//! a warning. "info(n)" is the upper triangle of the n×n information matrix, row by row
//! (n(n+1)/2 numbers); "sqrt(n)" is iSAM's n×n upper-triangular square-root information R
//! in the same order, the information being RᵀR. In messages the k-th number of either
//! (0-based, in file order) is the field `information[k]`.
//!
//! | format | tag | fields |
//! | --- | --- | --- |
//! | g2o | `VERTEX_SE2` | id x y θ |
//! | g2o | `EDGE_SE2` | from to x y θ info(3) in (x, y, θ) |
//! | g2o | `VERTEX_SE3:QUAT` | id x y z qx qy qz qw |
//! | g2o | `EDGE_SE3:QUAT` | from to x y z qx qy qz qw info(6) in (x, y, z, qx, qy, qz) |
//! | g2o | `VERTEX_XY` | id x y |
//! | g2o | `EDGE_SE2_XY` | from to x y info(2): the landmark `to` in the frame of pose `from` |
//! | g2o | `VERTEX_TRACKXYZ` | id x y z |
//! | g2o | `EDGE_SE3_TRACKXYZ` | from to offset x y z info(3): the landmark in the frame of the sensor `offset` of pose `from` |
//! | g2o | `PARAMS_SE3OFFSET` | id x y z qx qy qz qw: the sensor pose in the robot frame |
//! | g2o | `VERTEX_SWITCH` | id value: a switch variable (Vertigo) |
//! | g2o | `EDGE_SWITCH_PRIOR` | switch prior information: the switch's prior, mean and information |
//! | g2o | `EDGE_SE2_SWITCHABLE` | from to switch x y θ info(3): an `EDGE_SE2` governed by a switch |
//! | g2o | `EDGE_SE3_SWITCHABLE` (or `EDGE_SE3:QUAT_SWITCHABLE`) | from to switch x y z qx qy qz qw info(6): an `EDGE_SE3:QUAT` governed by a switch |
//! | g2o | `EDGE_SE2_MAXMIX` | from to weight x y θ info(3): a max-mixture `EDGE_SE2`, null-hypothesis weight in (0, 1] |
//! | both | `FIX` | id [id ...] |
//! | TORO, iSAM | `VERTEX2` (or `VERTEX`) | id x y θ |
//! | TORO | `EDGE2` (or `EDGE`) | from to x y θ Ixx Ixy Iyy Iθθ Ixθ Iyθ |
//! | TORO, iSAM | `VERTEX3` | id x y z roll pitch yaw |
//! | TORO | `EDGE3` | from to x y z roll pitch yaw info(6) in (x, y, z, roll, pitch, yaw) |
//! | iSAM | `EDGE2` (or `ODOMETRY`) | from to x y θ sqrt(3) in (x, y, θ) |
//! | iSAM | `EDGE3` | from to x y z roll pitch yaw sqrt(6) in (x, y, z, roll, pitch, yaw) |
//! | iSAM | `LANDMARK` | from to x y sqrt(2): the landmark `to` in the frame of pose `from` |
//! | libRSF | `odom2`, `range2`, `loop`, `point2`, `angle` | typed records, read by [`read_librsf`](crate::datasets::librsf::read_librsf); layouts in [`datasets::librsf`](crate::datasets::librsf) |
//!
//! The layouts of `EDGE_SE2_XY` and `EDGE_SE3_TRACKXYZ` are those of g2o's
//! `EdgeSE2PointXY::read` and `EdgeSE3PointXYZ::read` (the latter reads its parameter id
//! before the measurement). g2o measures `EDGE_SE3_TRACKXYZ` in the sensor frame
//! (pose ∘ offset); the reader folds a non-identity offset into the measurement and rotates the
//! information to match ([`Measurement::Point3`](crate::graph::Measurement::Point3) is in the
//! pose frame), with a warning; the writer writes one identity `PARAMS_SE3OFFSET 0` and offset
//! 0 on every such edge.
//!
//! The robust records are those of Vertigo (Sünderhauf's g2o and GTSAM plugins and its
//! `generateDataset.py`); they become [`Switch`](crate::graph::Switch)es and
//! [`RobustTag`](crate::graph::RobustTag)s. Switch ids share the vertices' id space but are
//! not vertices. Records may come in any order, a prior before its switch included; every
//! switchable edge must name a `VERTEX_SWITCH` (edges may share one), a switch has at most
//! one prior, and a switch cannot be fixed. The writer puts the switches after the vertices,
//! then the priors, and writes `EDGE_SE3_SWITCHABLE` (Vertigo's name). TORO has none of them:
//! a graph with switches or robust edges cannot be written as TORO.
//!
//! TORO's `EDGE2` lists its information in its own order; it is converted to g2o's (x, y, θ)
//! matrix. TORO's Euler angles mean R = Rz(yaw) · Ry(pitch) · Rx(roll) (roll applied first;
//! TORO's `transformation3.hxx`), and its 3D information, per (x, y, z, roll, pitch, yaw), is
//! converted to g2o's quaternion-vector coordinates by D I D with D = diag(1, 1, 1, 2, 2, 2)
//! (the vector part of a small rotation's quaternion is half its angles). `FIX` is an extension
//! to TORO that TORO itself ignores. TORO's `EQUIV` is not supported (skipped with a warning).
//!
//! iSAM's records are those of iSAM 1.x's `Loader::parse_line`; its Euler angles and its 3D
//! information coordinates are TORO's (the square root is per the record's x, y, z, roll,
//! pitch, yaw) and are converted the same way. iSAM's files have no vertices (a solver starts
//! by chaining the odometry), but `VERTEX2` and `VERTEX3` are read, as GTSAM's files put them
//! beside iSAM-layout edges. iSAM numbers landmarks apart from poses, so the reader renumbers
//! them after the largest pose id N: landmark l becomes vertex N + 1 + l, with one warning
//! saying so; in a file with vertices each landmark gets a `VERTEX_XY` at its first
//! observation. iSAM's `EDGE3` without a matrix (8 fields), `POINT3` and its stereo records
//! are not supported, and there is no iSAM writer ([`write_graph`] refuses the format): write
//! such a graph as g2o. [`Format::detect`] tells iSAM from TORO, whose tags it shares.
//!
//! # What the reader checks
//!
//! Every problem is an error that names the file, the line and the field, never a panic: a
//! truncated line (naming the first missing field), a field that is not a number or not a
//! finite one, an id that is not a non-negative integer, an information matrix that is not
//! positive definite (unless [`ReadOptions::fix_information`]: then it is repaired with
//! [`repair_information`](crate::graph::repair_information), warned about and counted), a zero
//! quaternion, a vertex id defined twice, an edge to a vertex the file does not define (files
//! with edges only, and no vertices at all, are allowed), an edge whose ends are the wrong
//! kind of vertex, 2D mixed with 3D, a `FIX` of an unknown id, an empty file, and binary data
//! (NUL bytes or invalid UTF-8). Quaternions are normalised; when |‖q‖ − 1| exceeds
//! [`QUATERNION_WARN_TOLERANCE`] (1e-5) with a warning. Extra fields at the end of a record
//! are ignored with a warning.
//!
//! # What the writers guarantee
//!
//! Files are written to a temporary file in the same directory and renamed over the target
//! only when complete, so a failed write never leaves a half-written or destroyed file. Ids
//! are kept, numbers are printed with Rust's shortest round-trip representation, `FIX` lines
//! are written, and reading a written g2o file (or 2D TORO file) gives back a graph equal to
//! the written one bit for bit. Two caveats: SE(2) rotations are stored as (cos θ, sin θ), and
//! the writer searches for a θ that reproduces them exactly, near atan2's angle and that ± 2π,
//! ± 4π; one exists for every rotation read from a file with |θ| < 5π, but maybe not for one
//! computed in code (then atan2's angle is written, off by about an ulp, and the next round
//! trip is exact); and 3D TORO converts quaternions to Euler angles and back, which is exact
//! only to about 1e-15.

pub mod bal;
mod detect;
mod error;
mod read;
mod records;
mod trajectory;
mod write;

use std::io::Write;
use std::path::Path;

pub use error::{FileError, FileErrorKind, Warning};
pub use read::QUATERNION_WARN_TOLERANCE;
pub(crate) use read::{as_text, decoded_text, finite_number, lines};
pub use trajectory::{
    read_poses_xyt, read_trajectory, se2_to_se3, trajectory, write_kitti, write_tum,
};

use crate::graph::PoseGraph;

/// The libRSF reader, now a dataset adapter: [`crate::datasets::librsf`]. This path is kept
/// for programs written against it.
pub use crate::datasets::librsf;

/// A pose-graph file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Format {
    /// g2o's text format (`VERTEX_SE2`, `EDGE_SE3:QUAT`, ...).
    G2o,
    /// TORO's text format (`VERTEX2`, `EDGE2`, `VERTEX3`, `EDGE3`).
    Toro,
    /// iSAM's text format (`ODOMETRY`/`EDGE2`, `EDGE3`, `LANDMARK`), whose numbers after a
    /// measurement are the square root of its information. Read only.
    Isam,
}

impl Format {
    /// The format of a file: by its extension (`.g2o`, `.graph`, any case), else by its
    /// records; g2o when neither tells.
    ///
    /// A file that starts with a TORO or iSAM tag is iSAM if it has `ODOMETRY` or `LANDMARK`
    /// records, TORO if it has `EDGE` or `EQUIV` ones; otherwise its first `EDGE2` or `EDGE3`
    /// decides, as in GTSAM's `load2D`: iSAM when that edge's matrix is positive definite only
    /// under iSAM's layout, or under both and the file has no vertices (iSAM files have none);
    /// TORO otherwise. [`read_graph`] reports a choice of iSAM made from the numbers in a
    /// warning.
    pub fn detect(path: &Path, text: &str) -> Format {
        detect::detect(path, text).0
    }

    /// "g2o", "TORO" or "iSAM".
    pub fn name(self) -> &'static str {
        match self {
            Format::G2o => "g2o",
            Format::Toro => "TORO",
            Format::Isam => "iSAM",
        }
    }
}

/// How to read a file.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Repair information matrices that are not positive definite (with
    /// [`repair_information`](crate::graph::repair_information), a warning each, and a count
    /// in [`Loaded::repaired_information`]) instead of rejecting the file.
    pub fix_information: bool,
}

/// A graph read from a file, with what the reader noticed.
#[derive(Clone, Debug)]
pub struct Loaded {
    /// The graph.
    pub graph: PoseGraph,
    /// Things accepted but worth a look, in line order: a format choice worth knowing first
    /// ([`read_graph`]'s iSAM detection, line 0), summaries of many (line 0) last.
    pub warnings: Vec<Warning>,
    /// How many information matrices were repaired (only with
    /// [`ReadOptions::fix_information`]).
    pub repaired_information: usize,
}

/// Reads a g2o, TORO or iSAM file ([`Format::detect`] decides which; a choice of iSAM made from
/// the numbers is the first warning).
pub fn read_graph(path: &Path, opts: &ReadOptions) -> Result<Loaded, FileError> {
    read_graph_with_progress(path, opts, &mut |_, _| {})
}

/// [`read_graph`], calling `progress(bytes_done, bytes_total)` every 64 KiB of text parsed and
/// once at the end with `bytes_done == bytes_total`.
pub fn read_graph_with_progress(
    path: &Path,
    opts: &ReadOptions,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<Loaded, FileError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| FileError::io(path, "cannot read", e))?;
    let text = read::as_text(&bytes, &name)?;
    let (format, why) = detect::detect(path, text);
    let mut loaded = read::parse(text, &name, format, opts, progress)?;
    if let Some(message) = why {
        let choice = Warning {
            file: name,
            line: 0,
            message,
        };
        loaded.warnings.insert(0, choice);
    }
    Ok(loaded)
}

/// Reads a graph in `format` from `text`; `name` stands for the file in messages.
pub fn parse_graph(
    text: &str,
    name: &str,
    format: Format,
    opts: &ReadOptions,
) -> Result<Loaded, FileError> {
    read::parse(text, name, format, opts, &mut |_, _| {})
}

/// [`parse_graph`] on raw bytes, which must be UTF-8 text without NUL bytes (an error naming
/// the line and byte offset otherwise).
pub fn parse_graph_bytes(
    bytes: &[u8],
    name: &str,
    format: Format,
    opts: &ReadOptions,
) -> Result<Loaded, FileError> {
    let text = read::as_text(bytes, name)?;
    parse_graph(text, name, format, opts)
}

/// Writes `graph` to `path` in `format`, atomically: through a temporary file in the same
/// directory renamed over `path` once complete, so on any error `path` is left as it was
/// (absent, or the old file). The graph must pass [`PoseGraph::validate`], TORO files cannot
/// hold landmarks, and [`Format::Isam`] is refused (iSAM text is read only).
pub fn write_graph(graph: &PoseGraph, path: &Path, format: Format) -> Result<(), FileError> {
    let name = path.display().to_string();
    write::atomically(path, |w| write::write_to(graph, w, &name, format))
}

/// Writes `graph` in `format` to any writer (not atomic); `name` stands for the destination in
/// messages.
pub fn write_graph_to(
    graph: &PoseGraph,
    out: &mut dyn Write,
    name: &str,
    format: Format,
) -> Result<(), FileError> {
    write::write_to(graph, out, name, format)
}

/// Writes `path` atomically with `fill`, as [`write_graph`] does: the data goes to a temporary
/// file in the same directory that replaces `path` only if `fill` succeeds and the data reaches
/// the disk; otherwise the temporary file is removed and `path` is untouched.
pub fn write_atomically(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), FileError> {
    write::atomically(path, |w| {
        fill(w).map_err(|e| FileError::io(path, "cannot write", e))
    })
}
