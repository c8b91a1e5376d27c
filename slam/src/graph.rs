//! The pose graph as files describe it: vertices (poses and landmarks with their initial
//! estimates), edges (relative measurements with information matrices) and the fixed set.
//!
//! This is plain data, independent of any solver: [`crate::io`] reads and writes it, and the
//! optimiser builds its variables and factors from it.
//!
//! # Information matrices
//!
//! [`Edge::information`] is the inverse covariance of the measurement, in g2o's coordinate
//! order:
//!
//! | measurement | size | order |
//! | --- | --- | --- |
//! | [`Measurement::Se2`] | 3 × 3 | x, y, θ |
//! | [`Measurement::Se3`] | 6 × 6 | x, y, z, then the rotation coordinates |
//! | [`Measurement::Point2`] | 2 × 2 | x, y |
//! | [`Measurement::Point3`] | 3 × 3 | x, y, z |
//!
//! The SE(3) rotation coordinates are g2o's: the vector part (qx, qy, qz) of the error
//! quaternion, which is about half the rotation vector φ. An information per rad² of φ is
//! therefore a quarter of g2o's (and the translation–rotation block half of it); the numbers
//! are kept exactly as the file gives them, and the factor that consumes them
//! (`sextant_factors::G2oChart`) works in the same coordinates.
//!
//! Every information matrix in a graph read from a file is exactly symmetric and positive
//! definite ([`is_positive_definite`]); [`PoseGraph::validate`] checks this for graphs built in
//! code.
//!
//! # Robust edges in the file
//!
//! Files made for Vertigo (Sünderhauf & Protzel's switchable constraints, and Olson &
//! Agarwal's max-mixtures as Vertigo implements them) say in the file itself which edges may
//! be outliers: an edge may carry a [`RobustTag`], and a switchable-constraint graph has
//! switch variables ([`PoseGraph::switches`], g2o `VERTEX_SWITCH` with `EDGE_SWITCH_PRIOR`).
//! Switch ids share the id space with the vertices but are not vertices: they are not in
//! [`PoseGraph::vertices`], and code that ignores the tags sees a switchable edge as an
//! ordinary edge.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;

use nalgebra::{DMatrix, SymmetricEigen, Vector2, Vector3};
use sextant_manifolds::{Se2, Se3};

/// The estimate stored with a vertex.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Vertex {
    /// A planar pose (g2o `VERTEX_SE2`, TORO `VERTEX2`).
    Se2(Se2),
    /// A pose in space (g2o `VERTEX_SE3:QUAT`, TORO `VERTEX3`).
    Se3(Se3),
    /// A planar landmark (g2o `VERTEX_XY`).
    Point2(Vector2<f64>),
    /// A landmark in space (g2o `VERTEX_TRACKXYZ`).
    Point3(Vector3<f64>),
}

impl Vertex {
    /// The dimension of the vertex's tangent space: 3, 6, 2 or 3.
    pub fn dim(&self) -> usize {
        self.element().dim()
    }

    fn element(&self) -> Element<'_> {
        match self {
            Vertex::Se2(p) => Element::Se2(p),
            Vertex::Se3(p) => Element::Se3(p),
            Vertex::Point2(p) => Element::Point2(p),
            Vertex::Point3(p) => Element::Point3(p),
        }
    }

    /// Whether this is a pose (SE(2) or SE(3)) rather than a landmark.
    pub fn is_pose(&self) -> bool {
        matches!(self, Vertex::Se2(_) | Vertex::Se3(_))
    }

    /// Whether this belongs to a 3D graph.
    pub fn is_3d(&self) -> bool {
        self.element().is_3d()
    }

    /// The g2o record tag that stores this kind of vertex, e.g. `VERTEX_SE2`.
    pub fn g2o_tag(&self) -> &'static str {
        match self {
            Vertex::Se2(_) => "VERTEX_SE2",
            Vertex::Se3(_) => "VERTEX_SE3:QUAT",
            Vertex::Point2(_) => "VERTEX_XY",
            Vertex::Point3(_) => "VERTEX_TRACKXYZ",
        }
    }

    /// Whether every number of the estimate is finite.
    pub fn is_finite(&self) -> bool {
        self.element().is_finite()
    }
}

/// What an edge measures, in the frame of its `from` vertex.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Measurement {
    /// The pose `to` in the frame of pose `from`, x_from⁻¹ ∘ x_to (g2o `EDGE_SE2`).
    Se2(Se2),
    /// The pose `to` in the frame of pose `from`, x_from⁻¹ ∘ x_to (g2o `EDGE_SE3:QUAT`).
    Se3(Se3),
    /// The planar landmark `to` in the frame of pose `from`, x_from⁻¹ · p_to
    /// (g2o `EDGE_SE2_XY`).
    Point2(Vector2<f64>),
    /// The landmark `to` in the frame of pose `from`, x_from⁻¹ · p_to (g2o
    /// `EDGE_SE3_TRACKXYZ`; a sensor offset in the file is folded in when reading).
    Point3(Vector3<f64>),
}

impl Measurement {
    /// The dimension of the residual, which is the size of the information matrix: 3, 6, 2, 3.
    pub fn dim(&self) -> usize {
        self.element().dim()
    }

    fn element(&self) -> Element<'_> {
        match self {
            Measurement::Se2(p) => Element::Se2(p),
            Measurement::Se3(p) => Element::Se3(p),
            Measurement::Point2(p) => Element::Point2(p),
            Measurement::Point3(p) => Element::Point3(p),
        }
    }

    /// Whether the edge joins two poses (rather than a pose and a landmark).
    pub fn is_between_poses(&self) -> bool {
        matches!(self, Measurement::Se2(_) | Measurement::Se3(_))
    }

    /// Whether this belongs to a 3D graph.
    pub fn is_3d(&self) -> bool {
        self.element().is_3d()
    }

    /// The g2o record tag that stores this kind of edge, e.g. `EDGE_SE2`.
    pub fn g2o_tag(&self) -> &'static str {
        match self {
            Measurement::Se2(_) => "EDGE_SE2",
            Measurement::Se3(_) => "EDGE_SE3:QUAT",
            Measurement::Point2(_) => "EDGE_SE2_XY",
            Measurement::Point3(_) => "EDGE_SE3_TRACKXYZ",
        }
    }

    /// Whether every number of the measurement is finite.
    pub fn is_finite(&self) -> bool {
        self.element().is_finite()
    }

    /// Whether a vertex can be this measurement's `from` end (always a pose of the same
    /// dimension).
    pub fn accepts_from(&self, v: &Vertex) -> bool {
        match self {
            Measurement::Se2(_) | Measurement::Point2(_) => matches!(v, Vertex::Se2(_)),
            Measurement::Se3(_) | Measurement::Point3(_) => matches!(v, Vertex::Se3(_)),
        }
    }

    /// Whether a vertex can be this measurement's `to` end.
    pub fn accepts_to(&self, v: &Vertex) -> bool {
        matches!(
            (self, v),
            (Measurement::Se2(_), Vertex::Se2(_))
                | (Measurement::Se3(_), Vertex::Se3(_))
                | (Measurement::Point2(_), Vertex::Point2(_))
                | (Measurement::Point3(_), Vertex::Point3(_))
        )
    }

    /// The g2o vertex tag expected at the `to` end.
    pub fn to_tag(&self) -> &'static str {
        match self {
            Measurement::Se2(_) => "VERTEX_SE2",
            Measurement::Se3(_) => "VERTEX_SE3:QUAT",
            Measurement::Point2(_) => "VERTEX_XY",
            Measurement::Point3(_) => "VERTEX_TRACKXYZ",
        }
    }

    /// The g2o vertex tag expected at the `from` end.
    pub fn from_tag(&self) -> &'static str {
        if self.is_3d() {
            "VERTEX_SE3:QUAT"
        } else {
            "VERTEX_SE2"
        }
    }
}

/// The value of a vertex or a measurement: both hold one of the same four kinds, so what
/// depends only on the kind is written once here.
enum Element<'a> {
    Se2(&'a Se2),
    Se3(&'a Se3),
    Point2(&'a Vector2<f64>),
    Point3(&'a Vector3<f64>),
}

impl Element<'_> {
    fn dim(&self) -> usize {
        match self {
            Element::Se2(_) => 3,
            Element::Se3(_) => 6,
            Element::Point2(_) => 2,
            Element::Point3(_) => 3,
        }
    }

    fn is_3d(&self) -> bool {
        matches!(self, Element::Se3(_) | Element::Point3(_))
    }

    fn is_finite(&self) -> bool {
        match self {
            Element::Se2(p) => {
                let r = p.rotation();
                p.translation().iter().all(|v| v.is_finite())
                    && r.cos().is_finite()
                    && r.sin().is_finite()
            }
            Element::Se3(p) => p.to_translation_quaternion().iter().all(|v| v.is_finite()),
            Element::Point2(p) => p.iter().all(|v| v.is_finite()),
            Element::Point3(p) => p.iter().all(|v| v.is_finite()),
        }
    }
}

/// How an edge is made robust in the file itself (Vertigo's records).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RobustTag {
    /// Governed by the switch variable with this id (EDGE_SE2_SWITCHABLE, EDGE_SE3_SWITCHABLE).
    Switchable {
        /// The id of the switch in [`PoseGraph::switches`].
        switch: u64,
    },
    /// A max-mixture edge with this null-hypothesis weight (EDGE_SE2_MAXMIX).
    ///
    /// In Vertigo the null hypothesis has the edge's information times `weight`; it is in
    /// (0, 1].
    MaxMixture {
        /// The weight of the null hypothesis, in (0, 1].
        weight: f64,
    },
}

/// A switch variable of a switchable-constraint graph.
///
/// Equality compares the value and the prior bit for bit and ignores [`Switch::line`], as
/// [`Edge`]'s does, so that a graph read back from the file it was written to compares equal.
#[derive(Clone, Copy, Debug)]
pub struct Switch {
    /// Its value in the file (VERTEX_SWITCH).
    pub value: f64,
    /// Its prior (mean, information) from EDGE_SWITCH_PRIOR, if any.
    pub prior: Option<(f64, f64)>,
    /// 1-based line of the VERTEX_SWITCH record (0 when built in code).
    pub line: usize,
}

impl PartialEq for Switch {
    fn eq(&self, other: &Self) -> bool {
        self.value == other.value && self.prior == other.prior
    }
}

/// A measurement between two vertices.
///
/// Equality compares `from`, `to`, the measurement, the information bit for bit and the robust
/// tag, and ignores [`Edge::line`], which records where the edge came from rather than what it
/// is (so a graph read back from a file that was written in another record order compares
/// equal).
#[derive(Clone, Debug)]
pub struct Edge {
    /// The vertex whose frame the measurement is expressed in.
    pub from: u64,
    /// The measured vertex.
    pub to: u64,
    /// The measured relative pose or landmark position.
    pub measurement: Measurement,
    /// The information matrix (inverse covariance), `measurement.dim()` square, in g2o's
    /// coordinate order (see the [module docs](self)).
    pub information: DMatrix<f64>,
    /// How the file makes the edge robust, if it does (Vertigo's switchable and max-mixture
    /// records); `None` for an ordinary edge.
    pub robust: Option<RobustTag>,
    /// The 1-based line of the file the edge was read from; 0 for an edge built in code.
    pub line: usize,
}

impl Edge {
    /// An ordinary edge built in code (`robust` `None`, `line` 0).
    pub fn new(from: u64, to: u64, measurement: Measurement, information: DMatrix<f64>) -> Self {
        Self {
            from,
            to,
            measurement,
            information,
            robust: None,
            line: 0,
        }
    }
}

impl PartialEq for Edge {
    fn eq(&self, other: &Self) -> bool {
        self.from == other.from
            && self.to == other.to
            && self.measurement == other.measurement
            && self.information == other.information
            && self.robust == other.robust
    }
}

/// A pose graph: vertices by id, edges in file order, and the ids held fixed.
///
/// A graph may have no vertices at all (files with edges only, such as iSAM's ground-truth
/// edge lists); the poses are then named only by the edges, and the initial estimate has to
/// be built elsewhere (e.g. by chaining odometry). Otherwise every edge joins existing
/// vertices of the right kinds. Graphs are either 2D or 3D, never both.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseGraph {
    /// The vertices by id (ids are the file's, kept as they are, not renumbered).
    pub vertices: BTreeMap<u64, Vertex>,
    /// The edges in file order.
    pub edges: Vec<Edge>,
    /// The ids of the vertices held fixed (g2o `FIX`).
    pub fixed: BTreeSet<u64>,
    /// The switch variables by id (g2o `VERTEX_SWITCH`, with their `EDGE_SWITCH_PRIOR`); their
    /// ids are distinct from every vertex id. Empty unless the graph has switchable edges.
    pub switches: BTreeMap<u64, Switch>,
}

impl PoseGraph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether the graph is 3D: it has an SE(3) or 3D-point vertex or edge.
    pub fn is_3d(&self) -> bool {
        self.vertices.values().any(Vertex::is_3d)
            || self.edges.iter().any(|e| e.measurement.is_3d())
    }

    /// Whether the graph has vertices (an initial estimate); `false` for edges-only files.
    pub fn has_vertices(&self) -> bool {
        !self.vertices.is_empty()
    }

    /// The ids of the poses in increasing order: the pose vertices, or, in a graph without
    /// vertices, every id at a pose end of an edge.
    pub fn pose_ids(&self) -> Vec<u64> {
        if self.has_vertices() {
            self.vertices
                .iter()
                .filter(|(_, v)| v.is_pose())
                .map(|(&id, _)| id)
                .collect()
        } else {
            let mut ids = BTreeSet::new();
            for e in &self.edges {
                ids.insert(e.from);
                if e.measurement.is_between_poses() {
                    ids.insert(e.to);
                }
            }
            ids.into_iter().collect()
        }
    }

    /// The ids of the landmarks in increasing order: the point vertices, or, in a graph without
    /// vertices, the `to` ends of landmark edges.
    pub fn landmark_ids(&self) -> Vec<u64> {
        if self.has_vertices() {
            self.vertices
                .iter()
                .filter(|(_, v)| !v.is_pose())
                .map(|(&id, _)| id)
                .collect()
        } else {
            let ids: BTreeSet<u64> = self
                .edges
                .iter()
                .filter(|e| !e.measurement.is_between_poses())
                .map(|e| e.to)
                .collect();
            ids.into_iter().collect()
        }
    }

    /// Whether `edge` is odometry: a pose-to-pose edge with `to == from + 1`. This is the
    /// convention of every standard dataset (pose ids in the order they were recorded).
    pub fn is_odometry(&self, edge: &Edge) -> bool {
        edge.measurement.is_between_poses() && edge.from.checked_add(1) == Some(edge.to)
    }

    /// The odometry edges ([`PoseGraph::is_odometry`]) in file order.
    pub fn odometry(&self) -> impl Iterator<Item = &Edge> + '_ {
        self.edges.iter().filter(|e| self.is_odometry(e))
    }

    /// The loop closures in file order: pose-to-pose edges that are not odometry (landmark
    /// edges are neither).
    pub fn loop_closures(&self) -> impl Iterator<Item = &Edge> + '_ {
        self.edges
            .iter()
            .filter(|e| e.measurement.is_between_poses() && !self.is_odometry(e))
    }

    /// Checks the invariants that the readers guarantee, for graphs built or changed in code:
    /// finite estimates and measurements; information matrices of the right size, exactly
    /// symmetric and positive definite; edges between existing vertices of the right kinds
    /// (when there are vertices); fixed ids that exist; no mix of 2D and 3D; and for robust
    /// edges: switchable edges governed by an existing switch (several edges may share one),
    /// max-mixture weights in (0, 1], switch ids that are not vertex ids (or, without vertices,
    /// not edge ends), finite switch values, and priors with a finite mean and a finite,
    /// positive information.
    pub fn validate(&self) -> Result<(), GraphError> {
        for (&id, v) in &self.vertices {
            if !v.is_finite() {
                return Err(GraphError::vertex(id, "its estimate is not finite"));
            }
        }
        let mut dimension: Option<(bool, String)> = None;
        let mut check_dim = |is_3d: bool, what: String| -> Result<(), String> {
            match &dimension {
                None => {
                    dimension = Some((is_3d, what));
                    Ok(())
                }
                Some((d, first)) if *d != is_3d => Err(format!(
                    "mixes 2D and 3D: {what} is {} but {first} is {}",
                    if is_3d { "3D" } else { "2D" },
                    if *d { "3D" } else { "2D" }
                )),
                Some(_) => Ok(()),
            }
        };
        for (&id, v) in &self.vertices {
            check_dim(v.is_3d(), format!("vertex {id}")).map_err(|m| GraphError::vertex(id, m))?;
        }
        for (index, e) in self.edges.iter().enumerate() {
            let fail = |message: String| GraphError::edge(index, e, message);
            check_dim(e.measurement.is_3d(), format!("edge {} → {}", e.from, e.to))
                .map_err(fail)?;
            if !e.measurement.is_finite() {
                return Err(fail("the measurement is not finite".into()));
            }
            let n = e.measurement.dim();
            let info = &e.information;
            if info.nrows() != n || info.ncols() != n {
                return Err(fail(format!(
                    "the information matrix is {}×{}, a {} needs {n}×{n}",
                    info.nrows(),
                    info.ncols(),
                    e.measurement.g2o_tag()
                )));
            }
            if !info.iter().all(|v| v.is_finite()) {
                return Err(fail("the information matrix is not finite".into()));
            }
            if !is_symmetric(info) {
                return Err(fail(
                    "the information matrix is not exactly symmetric".into(),
                ));
            }
            if !is_positive_definite(info) {
                return Err(fail(format!(
                    "the information matrix is not positive definite ({})",
                    describe_spectrum(info)
                )));
            }
            if let Some(message) = self.endpoint_problem(e) {
                return Err(fail(message));
            }
            match e.robust {
                Some(RobustTag::Switchable { switch }) if !self.switches.contains_key(&switch) => {
                    return Err(fail(format!(
                        "it is governed by switch {switch}, which is not in the graph"
                    )));
                }
                // Written as a negated comparison so that NaN fails too.
                Some(RobustTag::MaxMixture { weight }) if !(weight > 0.0 && weight <= 1.0) => {
                    return Err(fail(format!(
                        "its max-mixture weight {weight} is not in (0, 1]"
                    )));
                }
                _ => {}
            }
        }
        for &id in &self.fixed {
            if !self.names(id) {
                return Err(GraphError::vertex(id, "it is fixed but not in the graph"));
            }
        }
        self.validate_switches()
    }

    fn validate_switches(&self) -> Result<(), GraphError> {
        if self.switches.is_empty() {
            return Ok(());
        }
        // One pass over the edges rather than one per switch: graphs with a switch per loop
        // closure have as many switches as edges, roughly.
        let edge_ends: BTreeSet<u64> = if self.has_vertices() {
            BTreeSet::new()
        } else {
            self.edges.iter().flat_map(|e| [e.from, e.to]).collect()
        };
        for (&id, s) in &self.switches {
            if let Some(v) = self.vertices.get(&id) {
                return Err(GraphError::switch(
                    id,
                    format!("its id is also the id of a {}", v.g2o_tag()),
                ));
            }
            if edge_ends.contains(&id) {
                return Err(GraphError::switch(id, "its id is also an edge's end"));
            }
            if !s.value.is_finite() {
                return Err(GraphError::switch(id, "its value is not finite"));
            }
            if let Some((mean, information)) = s.prior {
                if !mean.is_finite() {
                    return Err(GraphError::switch(
                        id,
                        "the mean of its prior is not finite",
                    ));
                }
                if !(information > 0.0 && information.is_finite()) {
                    return Err(GraphError::switch(
                        id,
                        format!(
                            "the information of its prior is {information}, not a finite \
                             positive number"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Why `e`'s ends do not fit the vertices, if they do not (only when there are vertices).
    pub(crate) fn endpoint_problem(&self, e: &Edge) -> Option<String> {
        if !self.has_vertices() {
            return None;
        }
        let m = &e.measurement;
        for (id, end, want) in [(e.from, "from", m.from_tag()), (e.to, "to", m.to_tag())] {
            match self.vertices.get(&id) {
                None => return Some(format!("its `{end}` vertex {id} does not exist")),
                Some(v) => {
                    let ok = if end == "from" {
                        m.accepts_from(v)
                    } else {
                        m.accepts_to(v)
                    };
                    if !ok {
                        return Some(format!(
                            "{} needs a {want} at its `{end}` end, but vertex {id} is a {}",
                            m.g2o_tag(),
                            v.g2o_tag()
                        ));
                    }
                }
            }
        }
        None
    }

    /// Whether `id` names a vertex (or, in a graph without vertices, an edge's end).
    pub(crate) fn names(&self, id: u64) -> bool {
        if self.has_vertices() {
            self.vertices.contains_key(&id)
        } else {
            self.edges.iter().any(|e| e.from == id || e.to == id)
        }
    }
}

/// Why [`PoseGraph::validate`] rejected a graph.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{place}: {message}")]
pub struct GraphError {
    /// The vertex (or switch) concerned, if the problem is about one vertex (or switch).
    pub vertex: Option<u64>,
    /// The index in [`PoseGraph::edges`] of the edge concerned, if any.
    pub edge: Option<usize>,
    /// What is wrong.
    pub message: String,
    place: Place,
}

#[derive(Clone, Debug, PartialEq, Eq)]
struct Place(String);

impl fmt::Display for Place {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl GraphError {
    fn vertex(id: u64, message: impl Into<String>) -> Self {
        Self {
            vertex: Some(id),
            edge: None,
            message: message.into(),
            place: Place(format!("vertex {id}")),
        }
    }

    fn switch(id: u64, message: impl Into<String>) -> Self {
        Self {
            vertex: Some(id),
            edge: None,
            message: message.into(),
            place: Place(format!("switch {id}")),
        }
    }

    fn edge(index: usize, e: &Edge, message: String) -> Self {
        let line = if e.line > 0 {
            format!(", line {}", e.line)
        } else {
            String::new()
        };
        Self {
            vertex: None,
            edge: Some(index),
            message,
            place: Place(format!("edge #{index} ({} → {}{line})", e.from, e.to)),
        }
    }
}

/// Why a graph cannot be used: it fails [`PoseGraph::validate`], or an edge cannot become a
/// factor. File and line are named where known. The message includes the underlying error's,
/// so (as with [`FileError`](crate::io::FileError)) it is not repeated as a `source`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PoseGraphError {
    /// The graph fails [`PoseGraph::validate`].
    #[error(transparent)]
    Invalid(#[from] GraphError),
    /// An edge joins a 2D and a 3D pose (found while initialising).
    #[error("line {line}: an edge joins a 2D and a 3D pose")]
    MixedDimensions {
        /// The edge's line in its file (0 if it was built in code).
        line: usize,
    },
    /// An edge's information matrix gives no noise model.
    #[error("{path}:{line}: information matrix: {reason}")]
    Information {
        /// The graph's file, as given to the builder (may be empty).
        path: String,
        /// The edge's line.
        line: usize,
        /// Why the noise model failed.
        reason: sextant_core::NoiseError,
    },
    /// An edge's factor could not be added to the problem (a robust wrapper failed, say).
    #[error("{path}:{line}: {reason}")]
    Factor {
        /// The graph's file, as given to the builder (may be empty).
        path: String,
        /// The edge's line.
        line: usize,
        /// What failed.
        reason: Box<crate::SlamError>,
    },
}

/// The relative eigenvalue floor of [`repair_information`]: eigenvalues below
/// `INFORMATION_FLOOR · λmax` are raised to it. 1e-9 keeps the condition number of a repaired
/// matrix at most 1e9, which a Cholesky factorisation in f64 handles with about seven correct
/// digits to spare, while leaving every direction that was meaningfully informative alone.
pub const INFORMATION_FLOOR: f64 = 1e-9;

/// Whether `m` is exactly symmetric (bit for bit, so a written upper triangle reads back as the
/// same matrix).
pub fn is_symmetric(m: &DMatrix<f64>) -> bool {
    let n = m.nrows();
    m.ncols() == n && (0..n).all(|i| (0..i).all(|j| m[(i, j)] == m[(j, i)]))
}

/// Whether `m` is square, finite, exactly symmetric and positive definite (its Cholesky
/// factorisation succeeds, computed on `m` scaled by its largest entry so that no product
/// overflows).
pub fn is_positive_definite(m: &DMatrix<f64>) -> bool {
    if !is_symmetric(m) || !m.iter().all(|v| v.is_finite()) {
        return false;
    }
    let scale = m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if m.nrows() == 0 || scale <= 0.0 {
        return false;
    }
    let a = m / scale;
    let n = a.nrows();
    let mut l = DMatrix::<f64>::zeros(n, n);
    for j in 0..n {
        let d = a[(j, j)] - (0..j).map(|k| l[(j, k)] * l[(j, k)]).sum::<f64>();
        // Written as a negated comparison so that NaN fails too.
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let ljj = d.sqrt();
        l[(j, j)] = ljj;
        for i in j + 1..n {
            let s = a[(i, j)] - (0..j).map(|k| l[(i, k)] * l[(j, k)]).sum::<f64>();
            l[(i, j)] = s / ljj;
        }
    }
    true
}

/// Eigenvalues of a symmetric, finite matrix, computed on a scaled copy so the iteration cannot
/// overflow; `None` if it did not converge (it always does for finite input, but a bound on
/// the iterations keeps that from being a hang if it ever did not).
fn eigen(m: &DMatrix<f64>) -> Option<(SymmetricEigen<f64, nalgebra::Dyn>, f64)> {
    let scale = m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if scale <= 0.0 || !scale.is_finite() {
        return None;
    }
    SymmetricEigen::try_new(m / scale, f64::EPSILON, 10_000).map(|e| (e, scale))
}

/// A short description of the eigenvalues of a symmetric matrix, for error messages.
pub(crate) fn describe_spectrum(m: &DMatrix<f64>) -> String {
    if !m.iter().all(|v| v.is_finite()) {
        return "it has entries that are not finite".into();
    }
    if m.iter().all(|&v| v == 0.0) {
        return "it is zero".into();
    }
    let sym = symmetrised(m);
    match eigen(&sym) {
        Some((e, scale)) => {
            let lo = e.eigenvalues.min() * scale;
            let hi = e.eigenvalues.max() * scale;
            format!("its eigenvalues range from {lo:.3e} to {hi:.3e}")
        }
        None => "its eigenvalues could not be computed".into(),
    }
}

/// (m + mᵀ)/2, computed as m/2 + mᵀ/2 so that it cannot overflow and is exactly symmetric
/// (floating-point addition commutes).
fn symmetrised(m: &DMatrix<f64>) -> DMatrix<f64> {
    let n = m.nrows();
    DMatrix::from_fn(n, n, |i, j| m[(i, j)] * 0.5 + m[(j, i)] * 0.5)
}

/// Makes `m` a usable information matrix: symmetrises it, then raises every eigenvalue below
/// the floor F = [`INFORMATION_FLOOR`] · λmax to F, and returns whether anything changed.
///
/// A matrix that is already exactly symmetric, positive definite and with every eigenvalue at
/// least F/2 is left untouched (bit for bit); the slack absorbs the rounding of the
/// eigen-decomposition, so repairing a repaired matrix changes nothing. When no
/// eigenvalue is positive the floor is taken relative to the largest |λ| instead, and a zero
/// matrix becomes `INFORMATION_FLOOR · I`: almost no information, which is what it said.
/// Matrices that are not square, or have non-finite entries, cannot be repaired: they are left
/// as they are and `false` is returned (use [`is_positive_definite`] to tell the cases apart).
///
/// The readers call this (with `ReadOptions::fix_information`) only on matrices that fail
/// [`is_positive_definite`].
pub fn repair_information(m: &mut DMatrix<f64>) -> bool {
    let n = m.nrows();
    if m.ncols() != n || n == 0 || !m.iter().all(|v| v.is_finite()) {
        return false;
    }
    let mut changed = false;
    if !is_symmetric(m) {
        *m = symmetrised(m);
        changed = true;
    }
    let Some((e, scale)) = eigen(m) else {
        // Only a zero matrix gets here (the eigen-solver converges on finite input).
        *m = DMatrix::identity(n, n) * INFORMATION_FLOOR;
        return true;
    };
    let lmax = e.eigenvalues.max();
    let reference = if lmax > 0.0 {
        lmax
    } else {
        e.eigenvalues.abs().max()
    };
    let floor = INFORMATION_FLOOR * reference;
    if e.eigenvalues.iter().all(|&l| l >= 0.5 * floor) && is_positive_definite(m) {
        return changed;
    }
    // Rebuild V Λ' Vᵀ; rounding can leave the smallest eigenvalue a hair below the floor, so
    // raise the floor until the Cholesky test agrees (once is enough in practice).
    let mut factor = 1.0;
    for _ in 0..8 {
        let lambda = e.eigenvalues.map(|l| l.max(floor * factor));
        let rebuilt =
            &e.eigenvectors * DMatrix::from_diagonal(&lambda) * e.eigenvectors.transpose();
        let candidate = symmetrised(&(rebuilt * scale));
        if is_positive_definite(&candidate) {
            *m = candidate;
            return true;
        }
        factor *= 10.0;
    }
    // Unreachable for finite input; a diagonal matrix is still better than a failure.
    let d = m.diagonal().map(|v| v.max(floor * scale));
    *m = DMatrix::from_diagonal(&d);
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repair_floors_negative_eigenvalues() {
        let mut m = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!is_positive_definite(&m));
        assert!(repair_information(&mut m));
        assert!(is_positive_definite(&m));
        assert!(
            !repair_information(&mut m),
            "a repaired matrix needs no more repair"
        );
    }

    #[test]
    fn repair_leaves_good_matrices_alone() {
        let mut m = DMatrix::from_row_slice(2, 2, &[4.0, 1.0, 1.0, 3.0]);
        let before = m.clone();
        assert!(!repair_information(&mut m));
        assert_eq!(m, before);
    }

    #[test]
    fn repair_zero_and_asymmetric() {
        let mut z = DMatrix::zeros(3, 3);
        assert!(repair_information(&mut z));
        assert!(is_positive_definite(&z));
        let mut a = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 0.0, 2.0]);
        assert!(repair_information(&mut a));
        assert!(is_symmetric(&a) && is_positive_definite(&a));
    }

    #[test]
    fn huge_entries_do_not_overflow() {
        let m = DMatrix::from_row_slice(2, 2, &[1e308, 1e307, 1e307, 1e308]);
        assert!(is_positive_definite(&m));
        let mut bad = DMatrix::from_row_slice(2, 2, &[1e308, -1.7e308, -1.7e308, 1e308]);
        assert!(!is_positive_definite(&bad));
        assert!(repair_information(&mut bad));
        assert!(is_positive_definite(&bad));
    }
}
