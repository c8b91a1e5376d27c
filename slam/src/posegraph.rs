//! From a [`PoseGraph`] to a [`Problem`] and back: the factors of each record in the chosen
//! error convention, the anchor, and the optimised vertices.

use std::collections::BTreeMap;

use nalgebra::{Vector2, Vector3};
use sextant_core::{AutoDiff, Factor, FactorId, Key, NoiseModel, Problem, RobustMode};
use sextant_factors::{Between, G2oChart, LogChart, RelativePosition};
use sextant_manifolds::{Se2, Se3};

use crate::SlamError;
use crate::graph::{Edge, Measurement, PoseGraph, PoseGraphError, Vertex};

/// In which local coordinates a relative-pose error is measured, and so what a file's
/// information matrices mean.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ErrorConvention {
    /// g2o's own errors (SE(2): Δx, Δy, wrapped Δθ; SE(3): translation and quaternion vector
    /// part with qw ≥ 0): what g2o files' information matrices are written for, and what g2o
    /// and Ceres minimise. The default.
    #[default]
    G2o,
    /// Log(z⁻¹ xᵢ⁻¹ xⱼ) with the raw information, as GTSAM minimises.
    Lie,
}

impl ErrorConvention {
    /// "g2o" or "lie".
    pub fn name(self) -> &'static str {
        match self {
            Self::G2o => "g2o",
            Self::Lie => "lie",
        }
    }
}

/// The key of a pose vertex.
pub fn pose_key(id: u64) -> Key {
    Key::new('x', id)
}

/// The key of a point (landmark) vertex.
pub fn point_key(id: u64) -> Key {
    Key::new('l', id)
}

/// A problem built from a graph, with what is needed to map results back.
pub struct Built {
    /// The least-squares problem.
    pub problem: Problem,
    /// The edge index (in `graph.edges`) of each factor.
    pub edge_of: BTreeMap<FactorId, usize>,
    /// The vertex held fixed because the file fixed none (g2o does the same).
    pub anchored: Option<u64>,
}

/// The noise model of `edge` (its information matrix), with errors naming `path` and the line.
pub fn edge_noise(edge: &Edge, path: &str) -> Result<NoiseModel, PoseGraphError> {
    NoiseModel::from_information(edge.information.clone()).map_err(|reason| {
        PoseGraphError::Information {
            path: path.to_owned(),
            line: edge.line,
            reason,
        }
    })
}

/// Builds the problem of `graph` from the initial values `initial` (all vertices), in the
/// convention `convention`. Fixed vertices are held constant; when there are none, the first
/// pose is.
pub fn build_problem(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
    path: &str,
) -> Result<Built, SlamError> {
    build_problem_with(
        graph,
        initial,
        convention,
        path,
        |problem, _, _, factor, noise| Ok(problem.add_entry(factor, noise, None)?),
    )
}

/// The factor of `edge` in `convention`, before its noise model.
pub fn edge_factor(edge: &Edge, convention: ErrorConvention) -> Box<dyn Factor> {
    let (i, j) = (pose_key(edge.from), pose_key(edge.to));
    match (&edge.measurement, convention) {
        (Measurement::Se2(z), ErrorConvention::G2o) => {
            Box::new(Between::with_chart(i, j, *z, G2oChart))
        }
        (Measurement::Se2(z), ErrorConvention::Lie) => {
            Box::new(Between::<Se2, LogChart>::new(i, j, *z))
        }
        (Measurement::Se3(z), ErrorConvention::G2o) => {
            Box::new(Between::with_chart(i, j, *z, G2oChart))
        }
        (Measurement::Se3(z), ErrorConvention::Lie) => {
            Box::new(Between::<Se3, LogChart>::new(i, j, *z))
        }
        (Measurement::Point2(z), _) => Box::new(AutoDiff::new(
            [i, point_key(edge.to)],
            RelativePosition::<Se2>::new(*z),
        )),
        (Measurement::Point3(z), _) => Box::new(AutoDiff::new(
            [i, point_key(edge.to)],
            RelativePosition::<Se3>::new(*z),
        )),
    }
}

/// [`build_problem`] with the insertion of each edge's factor left to `add`, which receives
/// the problem, the edge's index and the edge, its factor and its noise model, and returns
/// the id of what it added: how robust wrappers are put around chosen edges.
pub fn build_problem_with(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
    path: &str,
    mut add: impl FnMut(
        &mut Problem,
        usize,
        &Edge,
        Box<dyn Factor>,
        NoiseModel,
    ) -> Result<FactorId, SlamError>,
) -> Result<Built, SlamError> {
    let mut problem = Problem::new();
    for (&id, v) in initial {
        match v {
            Vertex::Se2(x) => problem.add_variable(pose_key(id), *x),
            Vertex::Se3(x) => problem.add_variable(pose_key(id), *x),
            Vertex::Point2(p) => problem.add_variable(point_key(id), *p),
            Vertex::Point3(p) => problem.add_variable(point_key(id), *p),
        }
    }
    let mut edge_of = BTreeMap::new();
    for (index, edge) in graph.edges.iter().enumerate() {
        let n = edge_noise(edge, path)?;
        let id = add(&mut problem, index, edge, edge_factor(edge, convention), n).map_err(|e| {
            PoseGraphError::Factor {
                path: path.to_owned(),
                line: edge.line,
                reason: Box::new(e),
            }
        })?;
        edge_of.insert(id, index);
    }
    let mut anchored = None;
    let mut any_fixed = false;
    for &id in &graph.fixed {
        let key = if matches!(
            initial.get(&id),
            Some(Vertex::Point2(_) | Vertex::Point3(_))
        ) {
            point_key(id)
        } else {
            pose_key(id)
        };
        if problem.set_constant(key, true).is_ok() {
            any_fixed = true;
        }
    }
    if !any_fixed {
        let first = initial
            .iter()
            .find(|(_, v)| matches!(v, Vertex::Se2(_) | Vertex::Se3(_)))
            .map(|(id, _)| *id);
        if let Some(id) = first {
            problem.set_constant(pose_key(id), true)?;
            anchored = Some(id);
        }
    }
    Ok(Built {
        problem,
        edge_of,
        anchored,
    })
}

/// The vertices of `problem` after optimisation, in the graph's ids.
pub fn solution(
    problem: &Problem,
    like: &BTreeMap<u64, Vertex>,
) -> Result<BTreeMap<u64, Vertex>, SlamError> {
    let v = problem.values();
    like.iter()
        .map(|(&id, kind)| {
            let out = match kind {
                Vertex::Se2(_) => Vertex::Se2(*v.get::<Se2>(pose_key(id))?),
                Vertex::Se3(_) => Vertex::Se3(*v.get::<Se3>(pose_key(id))?),
                Vertex::Point2(_) => Vertex::Point2(*v.get::<Vector2<f64>>(point_key(id))?),
                Vertex::Point3(_) => Vertex::Point3(*v.get::<Vector3<f64>>(point_key(id))?),
            };
            Ok((id, out))
        })
        .collect()
}

/// Each edge's χ² = eᵀΩe at `vertices` in `convention` and its residual dimension, edge by
/// edge without building a problem (cheap enough to judge a guess or a solution). An edge
/// with an end missing from `vertices` gets (0, 0).
pub fn edge_chi2(
    graph: &PoseGraph,
    vertices: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
) -> Result<Vec<(f64, usize)>, SlamError> {
    let mut r = Vec::new();
    graph
        .edges
        .iter()
        .map(
            |edge| match (vertices.get(&edge.from), vertices.get(&edge.to)) {
                (Some(a), Some(b)) => edge_chi2_at(edge, a, b, convention, &mut r),
                _ => Ok((0.0, 0)),
            },
        )
        .collect()
}

/// The χ² = eᵀΩe of `edge` with its ends at `from` and `to`, in `convention`, and its
/// residual dimension; `r` is scratch space.
pub(crate) fn edge_chi2_at(
    edge: &Edge,
    from: &Vertex,
    to: &Vertex,
    convention: ErrorConvention,
    r: &mut Vec<f64>,
) -> Result<(f64, usize), SlamError> {
    fn variable(v: &Vertex) -> &dyn sextant_core::Variable {
        match v {
            Vertex::Se2(x) => x,
            Vertex::Se3(x) => x,
            Vertex::Point2(x) => x,
            Vertex::Point3(x) => x,
        }
    }
    let factor = edge_factor(edge, convention);
    r.clear();
    r.resize(factor.residual_dim(), 0.0);
    factor.evaluate(&[variable(from), variable(to)], r, None)?;
    // eᵀΩe straight from the information: the robust solves take every edge's χ² several
    // times, and a noise model per call factorised Ω each time (M3500 with 1000 outliers:
    // 119 of the 125 million instructions `edge_chi2` took). An Ω that is not positive
    // semi-definite there is left to the noise model to report.
    let (n, omega) = (r.len(), &edge.information);
    if omega.shape() == (n, n) {
        let chi2: f64 = (0..n)
            .map(|i| r[i] * (0..n).map(|k| omega[(i, k)] * r[k]).sum::<f64>())
            .sum();
        if chi2 >= 0.0 && chi2.is_finite() {
            return Ok((chi2, n));
        }
    }
    edge_noise(edge, "")?.whiten(r);
    Ok((r.iter().map(|v| v * v).sum::<f64>(), n))
}

/// χ² = Σ eᵀΩe of `graph` at `vertices` in `convention` and the number of residual rows,
/// from [`edge_chi2`].
pub fn guess_chi2(
    graph: &PoseGraph,
    vertices: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
) -> Result<(f64, usize), SlamError> {
    Ok(edge_chi2(graph, vertices, convention)?
        .into_iter()
        .fold((0.0, 0), |(c, n), (e, d)| (c + e, n + d)))
}

/// χ² = Σ eᵀΩe of `graph` at `vertices` in `convention` (not halved).
pub fn chi2(
    graph: &PoseGraph,
    vertices: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
) -> Result<f64, SlamError> {
    let built = build_problem(graph, vertices, convention, "")?;
    Ok(built.problem.evaluate(RobustMode::Triggs)?.chi2)
}
