//! Outlier loop closures for robustness experiments: the generator of Sünderhauf & Protzel's
//! Vertigo (`datasets/generateDataset.py`, used in "Switchable Constraints for Robust Pose
//! Graph SLAM", IROS 2012, and most robust-SLAM papers since), drawing from the same
//! distributions.
//!
//! ```no_run
//! use std::path::Path;
//! use sextant_slam::corrupt::{CorruptOptions, OutlierMode, corrupt, outliers_path, write_outliers};
//! use sextant_slam::io::{Format, ReadOptions, read_graph, write_graph};
//!
//! let graph = read_graph(Path::new("M3500.g2o"), &ReadOptions::default())?.graph;
//! let opts = CorruptOptions {
//!     outliers: 100,
//!     mode: OutlierMode::Group,
//!     switchable: true,
//!     ..CorruptOptions::default()
//! };
//! let spoiled = corrupt(&graph, &opts)?;
//! let out = Path::new("M3500-group100.g2o");
//! write_graph(&spoiled.graph, out, Format::G2o)?;
//! write_outliers(&outliers_path(out), &spoiled.outliers)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # What is drawn
//!
//! Poses are taken in increasing id order, and "pose k" below is the k-th of them. Each
//! outlier joins pose i to pose j > i + 1 (never odometry-like):
//!
//! | mode | endpoints |
//! | --- | --- |
//! | [`OutlierMode::Random`] | i and j uniform over the poses |
//! | [`OutlierMode::Local`] | i uniform, j within [`LOCAL_WINDOW`] (20) poses after it |
//! | [`OutlierMode::Group`] | groups of G edges (i + k, j + k), k = 0..G−1, (i, j) as in random |
//! | [`OutlierMode::LocalGroup`] | the same with (i, j) as in local |
//!
//! A draw is rejected, and drawn again, when its ends are less than two poses apart, when an
//! end (of any edge of its group) is beyond the last pose, or when an edge of it joins two
//! poses that an edge already joins (in either direction; the outliers added so far count),
//! so every accepted placement is equally likely. The measurement is
//! x, y ~ N(0, [`TRANSLATION_SIGMA`]²) (0.3 m) and θ ~ N(0, [`ROTATION_SIGMA`]²) (10°) in 2D;
//! in 3D x, y, z ~ N(0, 0.3²) and the rotation Exp(φ) with φ's three components each
//! ~ N(0, (10°)²). All edges of a group share one measurement. The information is
//! V·I or a copy of the first loop closure's ([`OutlierInformation`]).
//!
//! # Where this differs from `generateDataset.py`, and why
//!
//! - `outliers` counts edges, not draws: the script adds `n` groups of G edges each, so the
//!   number of outliers depends on G; here a group counts G and the last one is cut short, so
//!   N outliers are N outliers in every mode.
//! - The script turns j = i + 1 into j = i + 2 (so that distance is drawn twice as often)
//!   and may repeat an existing edge; here both are rejected and drawn again.
//! - In 3D the script draws roll, pitch and yaw ~ N(0, (10°)²) but writes its quaternion as
//!   (w, x, y, z) into g2o's (qx, qy, qz, qw) slots, so its 3D outliers are rotations by
//!   about 180°. This generator draws what was meant, a rotation of about 10° per axis, as
//!   the rotation vector φ (the tangent-space convention of the rest of sextant, and
//!   isotropic, unlike Euler angles); the quaternion is written in g2o's order.
//! - The script's group endpoints stay below `poses − 1 − G`; here a group only has to fit.
//!
//! The random numbers come from [`rand::rngs::StdRng`] seeded with [`CorruptOptions::seed`]:
//! the same seed, input and options give the same graph (and file) with the same build of
//! sextant; `rand` does not promise the same stream across its major versions.
//!
//! # Switchable output
//!
//! With [`CorruptOptions::switchable`] every loop closure (every pose-to-pose edge that is not
//! odometry, the original ones and the outliers) that is not robust already becomes a
//! [`RobustTag::Switchable`] edge with a switch of its own, value 1 and prior (1, 1), as the
//! script writes them; the switch ids count up from one above the largest id in the graph, in
//! edge order. Max-mixture edges are left as they are.

use std::collections::{HashMap, HashSet};
use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use nalgebra::{DMatrix, Vector3};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use sextant_manifolds::{LieGroup, Se2, Se3, So3};

use crate::SlamError;
use crate::graph::{Edge, Measurement, PoseGraph, RobustTag, Switch};
use crate::io::{FileError, FileErrorKind, as_text, lines, write_atomically};

/// How far apart, in poses, the ends of a local outlier may be (generateDataset.py's 20).
pub const LOCAL_WINDOW: usize = 20;

/// The standard deviation of each translation coordinate of an outlier, in metres.
pub const TRANSLATION_SIGMA: f64 = 0.3;

/// The standard deviation of an outlier's rotation (θ in 2D, each component of the rotation
/// vector in 3D): 10°, in radians.
pub const ROTATION_SIGMA: f64 = std::f64::consts::PI / 18.0;

/// The fewest poses a graph must have to take outliers: with three there is one pair that is
/// not odometry-like, and it usually is a loop closure already.
pub const MIN_POSES: usize = 4;

/// The default size of a group of outliers ([`OutlierMode::Group`], [`OutlierMode::LocalGroup`]).
pub const DEFAULT_GROUP_SIZE: usize = 10;

/// The first line of an outlier list ([`write_outliers`]).
pub const OUTLIERS_HEADER: &str = "# sextant corrupt: the 0-based indices of the outlier edges, \
     in the edge order of the graph file (EDGE_SWITCH_PRIOR records not counted), one per line";

/// How many draws in a row may be rejected before the sampler lists the free placements and
/// picks one of them uniformly instead: the same distribution as rejection sampling, at a cost
/// that only pays off once nearly every placement is taken.
const REJECTIONS: usize = 10_000;

/// Where outliers are placed (see the [module docs](self)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum OutlierMode {
    /// Single edges, both ends uniform over the poses.
    #[default]
    Random,
    /// Single edges whose ends are at most [`LOCAL_WINDOW`] poses apart.
    Local,
    /// Groups of consecutive edges (i + k, j + k) sharing one measurement, (i, j) as in
    /// [`OutlierMode::Random`].
    Group,
    /// Groups as in [`OutlierMode::Group`] with (i, j) as in [`OutlierMode::Local`].
    LocalGroup,
}

impl OutlierMode {
    /// The mode's name on the command line: `random`, `local`, `group`, `local-group`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Random => "random",
            Self::Local => "local",
            Self::Group => "group",
            Self::LocalGroup => "local-group",
        }
    }

    /// Whether the ends are at most [`LOCAL_WINDOW`] poses apart.
    pub fn is_local(self) -> bool {
        matches!(self, Self::Local | Self::LocalGroup)
    }

    /// Whether the outliers come in groups.
    pub fn is_grouped(self) -> bool {
        matches!(self, Self::Group | Self::LocalGroup)
    }
}

impl fmt::Display for OutlierMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The information matrix of the outliers.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum OutlierInformation {
    /// V·I (`diag:V`); V must be finite and positive.
    Diagonal(f64),
    /// The information of the graph's first loop closure, or of its first pose-to-pose edge
    /// when it has no loop closure (`copy`): outliers as confident as the real ones, which is
    /// what makes them hard to tell apart.
    #[default]
    Copy,
}

impl FromStr for OutlierInformation {
    type Err = CorruptError;

    /// `copy` or `diag:V` (e.g. `diag:42.7`), V finite and positive.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |reason| CorruptError::BadInformation {
            text: s.to_owned(),
            reason,
        };
        if s == "copy" {
            return Ok(Self::Copy);
        }
        let Some(v) = s.strip_prefix("diag:") else {
            return Err(bad("it is neither `copy` nor `diag:V`"));
        };
        let v: f64 = v.trim().parse().map_err(|_| bad("V is not a number"))?;
        // Written as a negated comparison so that NaN fails too.
        if !(v > 0.0 && v.is_finite()) {
            return Err(bad("V must be a finite positive number"));
        }
        Ok(Self::Diagonal(v))
    }
}

impl fmt::Display for OutlierInformation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Diagonal(v) => write!(f, "diag:{v}"),
            Self::Copy => f.write_str("copy"),
        }
    }
}

/// What [`corrupt`] adds.
#[derive(Clone, Debug, PartialEq)]
pub struct CorruptOptions {
    /// How many outlier edges (not groups) to add.
    pub outliers: usize,
    /// Where they go.
    pub mode: OutlierMode,
    /// The size of a group (only for the grouped modes; the last group is cut to fit
    /// `outliers`); at least 1.
    pub group_size: usize,
    /// Their information matrix.
    pub information: OutlierInformation,
    /// The seed of the random numbers.
    pub seed: u64,
    /// Make every loop closure switchable (Vertigo's switchable constraints).
    pub switchable: bool,
}

impl Default for CorruptOptions {
    /// 100 random outliers (generateDataset.py's default count), groups of 10, the first loop
    /// closure's information, seed 0, not switchable.
    fn default() -> Self {
        Self {
            outliers: 100,
            mode: OutlierMode::Random,
            group_size: DEFAULT_GROUP_SIZE,
            information: OutlierInformation::Copy,
            seed: 0,
            switchable: false,
        }
    }
}

/// A graph with outliers.
#[derive(Clone, Debug, PartialEq)]
pub struct Corrupted {
    /// The input graph with the outliers appended to its edges (and, if asked for, switches).
    pub graph: PoseGraph,
    /// The indices in `graph.edges` of the outliers, in increasing order.
    pub outliers: Vec<usize>,
}

/// Why [`corrupt`] could not add the outliers asked for.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CorruptError {
    /// Too few poses to place an edge that is not odometry-like.
    #[error("the graph has {poses} poses; adding outliers needs at least {MIN_POSES}")]
    TooFewPoses {
        /// How many poses the graph has.
        poses: usize,
    },
    /// More outliers than pairs of poses left to join.
    #[error(
        "cannot add {requested} outlier edges in {mode} mode: the graph has room for at most \
         {possible} (pairs of poses at least 2 apart{} that no edge joins yet)",
        if mode.is_local() { ", and at most 20" } else { "" }
    )]
    TooManyOutliers {
        /// How many were asked for.
        requested: usize,
        /// How many pairs are free.
        possible: usize,
        /// The mode.
        mode: OutlierMode,
    },
    /// The outliers placed so far leave no room for the next group.
    #[error(
        "only {added} of the {requested} outlier edges fit: no place is left for {group} more \
         consecutive edges"
    )]
    NoRoom {
        /// How many were asked for.
        requested: usize,
        /// How many were placed.
        added: usize,
        /// The size of the group that did not fit.
        group: usize,
    },
    /// A group size of 0.
    #[error("the group size must be at least 1")]
    ZeroGroupSize,
    /// An information that is not `copy` or `diag:V` with V finite and positive.
    #[error(
        "`{text}` is not an outlier information: {reason} (write `copy`, or `diag:V` with V > 0, \
         e.g. `diag:42.7`)"
    )]
    BadInformation {
        /// What was given.
        text: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// `copy` in a graph without an edge between poses.
    #[error("the information cannot be copied: the graph has no edge between poses")]
    NothingToCopy,
    /// The switch ids would pass the largest id.
    #[error("no switch ids are left above the graph's largest id (18446744073709551615)")]
    IdOverflow,
    /// The outliers' measurement noise cannot be drawn.
    #[error("the outliers' noise N(0, {sigma}²): {reason}")]
    Noise {
        /// Its standard deviation.
        sigma: f64,
        /// Why the distribution was refused.
        reason: rand_distr::NormalError,
    },
}

/// The graph with `opts.outliers` outlier edges appended (see the [module docs](self)).
///
/// Errors: a graph that fails [`PoseGraph::validate`]
/// ([`PoseGraphError::Invalid`](crate::graph::PoseGraphError::Invalid) in
/// [`SlamError::PoseGraph`]), and the [`CorruptError`]s.
pub fn corrupt(graph: &PoseGraph, opts: &CorruptOptions) -> Result<Corrupted, SlamError> {
    graph.validate()?;
    let poses = graph.pose_ids();
    let n = poses.len();
    if n < MIN_POSES {
        return Err(CorruptError::TooFewPoses { poses: n }.into());
    }
    let group = if opts.mode.is_grouped() {
        opts.group_size
    } else {
        1
    };
    if group == 0 {
        return Err(CorruptError::ZeroGroupSize.into());
    }
    let information = outlier_information(graph, opts.information)?;
    let index: HashMap<u64, usize> = poses.iter().enumerate().map(|(k, &id)| (id, k)).collect();
    let mut taken: HashSet<(usize, usize)> = graph
        .edges
        .iter()
        .filter(|e| e.measurement.is_between_poses())
        .filter_map(|e| {
            let (a, b) = (*index.get(&e.from)?, *index.get(&e.to)?);
            Some((a.min(b), a.max(b)))
        })
        .collect();
    let mut sampler = Sampler {
        n,
        window: opts.mode.is_local().then_some(LOCAL_WINDOW),
        exhaustive: false,
    };
    let possible = sampler.free_pairs(&taken);
    if opts.outliers > possible {
        return Err(CorruptError::TooManyOutliers {
            requested: opts.outliers,
            possible,
            mode: opts.mode,
        }
        .into());
    }
    let noise = Noise::new()?;
    let three_d = graph.is_3d();
    let mut rng = StdRng::seed_from_u64(opts.seed);
    let mut out = graph.clone();
    let first = out.edges.len();
    let mut added = 0;
    while added < opts.outliers {
        let g = group.min(opts.outliers - added);
        let Some((i, j)) = sampler.place(&mut rng, g, &taken) else {
            return Err(CorruptError::NoRoom {
                requested: opts.outliers,
                added,
                group: g,
            }
            .into());
        };
        let z = noise.measurement(&mut rng, three_d);
        for k in 0..g {
            taken.insert((i + k, j + k));
            out.edges.push(Edge::new(
                poses[i + k],
                poses[j + k],
                z,
                information.clone(),
            ));
        }
        added += g;
    }
    let outliers = (first..out.edges.len()).collect();
    if opts.switchable {
        make_switchable(&mut out)?;
    }
    Ok(Corrupted {
        graph: out,
        outliers,
    })
}

fn outlier_information(
    graph: &PoseGraph,
    how: OutlierInformation,
) -> Result<DMatrix<f64>, CorruptError> {
    match how {
        OutlierInformation::Diagonal(v) => {
            if !(v > 0.0 && v.is_finite()) {
                return Err(CorruptError::BadInformation {
                    text: format!("diag:{v}"),
                    reason: "V must be a finite positive number",
                });
            }
            let n = if graph.is_3d() { 6 } else { 3 };
            Ok(DMatrix::identity(n, n) * v)
        }
        OutlierInformation::Copy => graph
            .loop_closures()
            .next()
            .or_else(|| {
                graph
                    .edges
                    .iter()
                    .find(|e| e.measurement.is_between_poses())
            })
            .map(|e| e.information.clone())
            .ok_or(CorruptError::NothingToCopy),
    }
}

/// Draws placements (i, j), i < j, indices into the sorted pose ids, for groups of edges
/// (i + k, j + k).
struct Sampler {
    n: usize,
    window: Option<usize>,
    /// Set once rejection sampling has failed [`REJECTIONS`] times in a row: from then on the
    /// free placements are listed.
    exhaustive: bool,
}

impl Sampler {
    /// The largest j that may go with i, before the group and the taken pairs are considered.
    fn last_partner(&self, i: usize) -> usize {
        match self.window {
            Some(w) => (i + w).min(self.n - 1),
            None => self.n - 1,
        }
    }

    fn fits(&self, i: usize, j: usize, group: usize, taken: &HashSet<(usize, usize)>) -> bool {
        j >= i + 2
            && j + group <= self.n
            && self.window.is_none_or(|w| j - i <= w)
            && (0..group).all(|k| !taken.contains(&(i + k, j + k)))
    }

    /// How many single edges could still be placed: an upper bound for groups.
    fn free_pairs(&self, taken: &HashSet<(usize, usize)>) -> usize {
        let all: usize = (0..self.n)
            .map(|i| (self.last_partner(i) + 1).saturating_sub(i + 2))
            .sum();
        let used = taken
            .iter()
            .filter(|&&(i, j)| j >= i + 2 && self.window.is_none_or(|w| j - i <= w))
            .count();
        all - used
    }

    fn place(
        &mut self,
        rng: &mut StdRng,
        group: usize,
        taken: &HashSet<(usize, usize)>,
    ) -> Option<(usize, usize)> {
        if !self.exhaustive {
            for _ in 0..REJECTIONS {
                let a = rng.random_range(0..self.n);
                let b = match self.window {
                    Some(w) => rng.random_range(a..=a + w),
                    None => rng.random_range(0..self.n),
                };
                let (i, j) = (a.min(b), a.max(b));
                if self.fits(i, j, group, taken) {
                    return Some((i, j));
                }
            }
            self.exhaustive = true;
        }
        // Rejection sampling accepts every free placement with the same probability, so a
        // uniform pick among them continues the same distribution.
        let free: Vec<(usize, usize)> = (0..self.n)
            .flat_map(|i| (i + 2..=self.last_partner(i)).map(move |j| (i, j)))
            .filter(|&(i, j)| self.fits(i, j, group, taken))
            .collect();
        if free.is_empty() {
            None
        } else {
            Some(free[rng.random_range(0..free.len())])
        }
    }
}

/// The measurement noise of the outliers.
struct Noise {
    translation: Normal<f64>,
    rotation: Normal<f64>,
}

impl Noise {
    fn new() -> Result<Self, CorruptError> {
        let normal = |sigma: f64| {
            Normal::new(0.0, sigma).map_err(|reason| CorruptError::Noise { sigma, reason })
        };
        Ok(Self {
            translation: normal(TRANSLATION_SIGMA)?,
            rotation: normal(ROTATION_SIGMA)?,
        })
    }

    fn measurement(&self, rng: &mut StdRng, three_d: bool) -> Measurement {
        if three_d {
            let t = Vector3::from_fn(|_, _| self.translation.sample(rng));
            let phi = Vector3::from_fn(|_, _| self.rotation.sample(rng));
            Measurement::Se3(Se3::from_parts(So3::exp(&phi), t))
        } else {
            let x = self.translation.sample(rng);
            let y = self.translation.sample(rng);
            let theta = self.rotation.sample(rng);
            Measurement::Se2(Se2::new(x, y, theta))
        }
    }
}

/// Gives every loop closure without a robust tag a switch of its own (value 1, prior (1, 1)),
/// ids from one above the largest id in the graph, in edge order.
fn make_switchable(graph: &mut PoseGraph) -> Result<(), CorruptError> {
    let largest = graph
        .vertices
        .keys()
        .chain(graph.switches.keys())
        .copied()
        .chain(graph.edges.iter().flat_map(|e| [e.from, e.to]))
        .max();
    let mut next = match largest {
        Some(id) => id.checked_add(1),
        None => Some(0),
    };
    let loops: Vec<usize> = (0..graph.edges.len())
        .filter(|&k| {
            let e = &graph.edges[k];
            e.robust.is_none() && e.measurement.is_between_poses() && !graph.is_odometry(e)
        })
        .collect();
    for k in loops {
        let id = next.ok_or(CorruptError::IdOverflow)?;
        next = id.checked_add(1);
        graph.edges[k].robust = Some(RobustTag::Switchable { switch: id });
        graph.switches.insert(
            id,
            Switch {
                value: 1.0,
                prior: Some((1.0, 1.0)),
                line: 0,
            },
        );
    }
    Ok(())
}

/// Where the outlier list of the graph file `output` goes: `output` with `.outliers` appended
/// (`spoiled.g2o` → `spoiled.g2o.outliers`).
pub fn outliers_path(output: &Path) -> PathBuf {
    let mut name = output.as_os_str().to_owned();
    name.push(".outliers");
    PathBuf::from(name)
}

/// Writes an outlier list atomically (as [`write_atomically`] does): [`OUTLIERS_HEADER`], then
/// one 0-based edge index per line.
pub fn write_outliers(path: &Path, outliers: &[usize]) -> Result<(), FileError> {
    write_atomically(path, |w: &mut dyn Write| {
        writeln!(w, "{OUTLIERS_HEADER}")?;
        for i in outliers {
            writeln!(w, "{i}")?;
        }
        Ok(())
    })
}

/// Reads an outlier list: one 0-based edge index per line; `#` starts a comment, blank lines
/// are skipped. An index that is not a non-negative integer, a second field on a line, or an
/// index listed twice is an error naming the file and line.
pub fn read_outliers(path: &Path) -> Result<Vec<usize>, FileError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| FileError::io(path, "cannot read", e))?;
    let text = as_text(&bytes, &name)?;
    let mut out = Vec::new();
    let mut seen: HashMap<usize, usize> = HashMap::new();
    for (line, _, content) in lines(text) {
        let mut fields = content.split_whitespace();
        let Some(field) = fields.next() else { continue };
        let error = |kind| FileError::new(&name, line, Some("index".into()), kind);
        let index: usize = field.parse().map_err(|_| {
            error(FileErrorKind::BadIndex {
                text: field.to_owned(),
            })
        })?;
        if let Some(extra) = fields.next() {
            return Err(error(FileErrorKind::Inconsistent(format!(
                "one index per line, and `{extra}` follows {index}"
            ))));
        }
        if let Some(first) = seen.insert(index, line) {
            return Err(error(FileErrorKind::Inconsistent(format!(
                "edge {index} is listed twice (first on line {first})"
            ))));
        }
        out.push(index);
    }
    Ok(out)
}
