//! Initial guesses: from the file, by composing measurements along a spanning tree, or by the
//! chordal relaxation of the rotations followed by linear least squares for the translations.

use sextant_core::Optimizer as _;
use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};

use nalgebra::{DMatrix, Matrix3, SVector, Vector2, Vector3};
use sextant_core::{AutoDiff, GaussNewton, Key, NoiseModel, Options, Problem, Residual};
use sextant_manifolds::{LieGroup, Real, Se2, Se3, So2, So3, lit};

use crate::SlamError;
use crate::graph::{Edge, Measurement, PoseGraph, PoseGraphError, Vertex};
use crate::posegraph::{ErrorConvention, guess_chi2};

/// How the optimiser's starting point is chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Initialization {
    /// The file's guess when it already fits the measurements, else the one of the file's
    /// guess and the chordal relaxation with the lower χ² ([`auto`]).
    #[default]
    Auto,
    /// The vertices of the file (a spanning tree when the file has none).
    File,
    /// Compose the measurements along a spanning tree from the anchor, odometry first.
    Odometry,
    /// Chordal relaxation of the rotations (Carlone, Tron, Daniilidis & Dellaert 2015,
    /// "Initialization techniques for 3D SLAM", ICRA), then the translations by linear least
    /// squares with the rotations fixed.
    Chordal,
}

/// A pose of either dimension.
#[derive(Clone, Copy, Debug)]
enum Pose {
    Two(Se2),
    Three(Se3),
}

impl Pose {
    fn compose(&self, z: &Measurement, forward: bool) -> Option<Pose> {
        match (self, z) {
            (Pose::Two(x), Measurement::Se2(z)) => Some(Pose::Two(x.compose(&if forward {
                *z
            } else {
                z.inverse()
            }))),
            (Pose::Three(x), Measurement::Se3(z)) => Some(Pose::Three(x.compose(&if forward {
                *z
            } else {
                z.inverse()
            }))),
            _ => None,
        }
    }
    fn vertex(self) -> Vertex {
        match self {
            Pose::Two(x) => Vertex::Se2(x),
            Pose::Three(x) => Vertex::Se3(x),
        }
    }
}

fn is_pose_edge(z: &Measurement) -> bool {
    matches!(z, Measurement::Se2(_) | Measurement::Se3(_))
}

/// The pose ids of the graph: its pose vertices, or the endpoints of its pose edges.
fn pose_ids(graph: &PoseGraph) -> BTreeSet<u64> {
    let mut ids: BTreeSet<u64> = graph
        .vertices
        .iter()
        .filter(|(_, v)| matches!(v, Vertex::Se2(_) | Vertex::Se3(_)))
        .map(|(id, _)| *id)
        .collect();
    for e in graph.edges.iter().filter(|e| is_pose_edge(&e.measurement)) {
        ids.insert(e.from);
        ids.insert(e.to);
    }
    ids
}

fn identity_like(graph: &PoseGraph) -> Pose {
    if graph.is_3d() {
        Pose::Three(Se3::identity())
    } else {
        Pose::Two(Se2::identity())
    }
}

fn given_pose(graph: &PoseGraph, id: u64) -> Option<Pose> {
    match graph.vertices.get(&id) {
        Some(Vertex::Se2(x)) => Some(Pose::Two(*x)),
        Some(Vertex::Se3(x)) => Some(Pose::Three(*x)),
        _ => None,
    }
}

/// The anchor: the first fixed pose, else the smallest pose id.
pub fn anchor(graph: &PoseGraph) -> Option<u64> {
    let poses = pose_ids(graph);
    graph
        .fixed
        .iter()
        .find(|id| poses.contains(id))
        .or_else(|| poses.iter().next())
        .copied()
}

/// Poses composed along a spanning tree grown from the anchor by a 0-1 breadth-first search
/// in which odometry edges (j = i + 1) cost 0 and loop closures 1, so the odometry chain is
/// followed first. Components the anchor does not reach start at the identity at their
/// smallest id. Points are placed by their first observation.
pub fn spanning_tree(graph: &PoseGraph) -> Result<BTreeMap<u64, Vertex>, SlamError> {
    let ids = pose_ids(graph);
    let mut adjacent: HashMap<u64, Vec<usize>> = HashMap::new();
    for (k, e) in graph.edges.iter().enumerate() {
        if is_pose_edge(&e.measurement) {
            adjacent.entry(e.from).or_default().push(k);
            adjacent.entry(e.to).or_default().push(k);
        }
    }
    let mut poses: BTreeMap<u64, Pose> = BTreeMap::new();
    let roots = anchor(graph).into_iter().chain(ids.iter().copied());
    for root in roots {
        if poses.contains_key(&root) {
            continue;
        }
        let start = given_pose(graph, root).unwrap_or_else(|| identity_like(graph));
        if !poses.is_empty() {
            log::warn!("pose {root} is not connected to the anchor; it starts a new component");
        }
        poses.insert(root, start);
        let mut queue = VecDeque::from([root]);
        let mut done = BTreeSet::new();
        while let Some(cur) = queue.pop_front() {
            if !done.insert(cur) {
                continue;
            }
            let x = poses[&cur];
            for &k in adjacent.get(&cur).map(Vec::as_slice).unwrap_or(&[]) {
                let e = &graph.edges[k];
                let (next, forward) = if e.from == cur {
                    (e.to, true)
                } else {
                    (e.from, false)
                };
                if done.contains(&next) {
                    continue;
                }
                let odometry = e.to == e.from + 1;
                let better = !poses.contains_key(&next) || odometry;
                if better {
                    let Some(y) = x.compose(&e.measurement, forward) else {
                        return Err(PoseGraphError::MixedDimensions { line: e.line }.into());
                    };
                    poses.insert(next, y);
                }
                if odometry {
                    queue.push_front(next);
                } else {
                    queue.push_back(next);
                }
            }
        }
    }
    Ok(with_points(
        graph,
        poses.into_iter().map(|(id, p)| (id, p.vertex())).collect(),
    ))
}

/// Adds every point vertex, at the file's value or at its first observation.
fn with_points(graph: &PoseGraph, mut out: BTreeMap<u64, Vertex>) -> BTreeMap<u64, Vertex> {
    for e in &graph.edges {
        if out.contains_key(&e.to) {
            continue;
        }
        let given = graph.vertices.get(&e.to).copied();
        let placed = match (&e.measurement, out.get(&e.from)) {
            (Measurement::Point2(z), Some(Vertex::Se2(x))) => Some(Vertex::Point2(x.act(z))),
            (Measurement::Point3(z), Some(Vertex::Se3(x))) => Some(Vertex::Point3(x.act(z))),
            _ => None,
        };
        if let Some(v) = given.or(placed) {
            out.insert(e.to, v);
        }
    }
    out
}

/// The file's vertices, completed by a spanning tree when some are missing.
pub fn from_file(graph: &PoseGraph) -> Result<BTreeMap<u64, Vertex>, SlamError> {
    let ids = pose_ids(graph);
    if ids.iter().all(|id| graph.vertices.contains_key(id)) {
        return Ok(with_points(graph, graph.vertices.clone()));
    }
    spanning_tree(graph)
}

/// r_j − Zᵀ r_i for one row r of the 3×3 matrices relaxed from SO(3): R_j = R_i Z holds row
/// by row (e_kᵀ R_j = e_kᵀ R_i Z), so the relaxation of Martinec & Pajdla 2007 (Carlone et
/// al. 2015, "Initialization techniques for 3D SLAM", eq. 12) splits into three problems
/// over R³ with one and the same normal matrix, instead of one over R⁹ whose 9 × 9 blocks
/// cost (9/3)³ = 27 times the flops to factorise.
struct ChordalRotationRow {
    z_transpose: Matrix3<f64>,
}

impl Residual<6, 3> for ChordalRotationRow {
    type Vars = (Vector3<f64>, Vector3<f64>);
    fn residual<T: Real>(&self, (ri, rj): (Vector3<T>, Vector3<T>)) -> SVector<T, 3> {
        rj - self.z_transpose.map(lit::<T>) * ri
    }
}

/// (c_j, s_j) − (c_i, s_i)·(c_z, s_z) as complex numbers: SO(2) relaxed to R².
struct ChordalRotation2 {
    z: Vector2<f64>,
}

impl Residual<4, 2> for ChordalRotation2 {
    type Vars = (Vector2<f64>, Vector2<f64>);
    fn residual<T: Real>(&self, (a, b): (Vector2<T>, Vector2<T>)) -> SVector<T, 2> {
        let (c, s) = (lit::<T>(self.z.x), lit::<T>(self.z.y));
        Vector2::new(b.x - (a.x * c - a.y * s), b.y - (a.x * s + a.y * c))
    }
}

/// t_j − t_i − R_i t_z with the rotation R_i fixed.
struct Translation<const N: usize> {
    rotated: SVector<f64, N>,
}

impl Residual<6, 3> for Translation<3> {
    type Vars = (Vector3<f64>, Vector3<f64>);
    fn residual<T: Real>(&self, (a, b): (Vector3<T>, Vector3<T>)) -> SVector<T, 3> {
        b - a - self.rotated.map(lit::<T>)
    }
}

impl Residual<4, 2> for Translation<2> {
    type Vars = (Vector2<f64>, Vector2<f64>);
    fn residual<T: Real>(&self, (a, b): (Vector2<T>, Vector2<T>)) -> SVector<T, 2> {
        b - a - self.rotated.map(lit::<T>)
    }
}

/// Solves a linear least-squares problem: Gauss-Newton converges in one step, so one
/// iteration (one factorisation) is all it takes; a second would only confirm it.
fn solve_linear(problem: &mut Problem) -> Result<(), SlamError> {
    let options = Options {
        max_iterations: 1,
        ..Options::default()
    };
    GaussNewton::new(options).optimize(problem)?;
    Ok(())
}

/// The nearest rotation to M in the Frobenius norm, U diag(1, 1, det(UVᵀ)) Vᵀ.
fn project_so3(m: &Matrix3<f64>) -> So3 {
    let svd = m.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return So3::identity();
    };
    let d = (u * vt).determinant().signum();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt;
    So3::from(nalgebra::Rotation3::from_matrix_unchecked(r))
}

/// The mean rotational information of an edge, the weight of its chordal residual.
fn rotation_weight(info: &nalgebra::DMatrix<f64>, three_d: bool) -> f64 {
    let (start, n) = if three_d { (3, 3) } else { (2, 1) };
    let w: f64 = (start..start + n).map(|i| info[(i, i)]).sum::<f64>() / n as f64;
    if w.is_finite() && w > 0.0 { w } else { 1.0 }
}

/// Chordal initialisation: rotations first, then translations, then points.
pub fn chordal(graph: &PoseGraph) -> Result<BTreeMap<u64, Vertex>, SlamError> {
    let Some(root) = anchor(graph) else {
        return Ok(BTreeMap::new());
    };
    let setup = Chordal {
        graph,
        ids: pose_ids(graph),
        root,
        root_pose: given_pose(graph, root).unwrap_or_else(|| identity_like(graph)),
        three_d: graph.is_3d(),
    };
    let rotations = setup.rotations()?;
    let tr = setup.translations(&rotations)?;
    let mut out = BTreeMap::new();
    for &id in &setup.ids {
        let v = if setup.three_d {
            Vertex::Se3(Se3::from_parts(
                rotations.three[&id],
                *tr.values().get::<Vector3<f64>>(translation_key(id))?,
            ))
        } else {
            Vertex::Se2(Se2::from_parts(
                rotations.two[&id],
                *tr.values().get::<Vector2<f64>>(translation_key(id))?,
            ))
        };
        out.insert(id, v);
    }
    Ok(with_points(graph, out))
}

/// The relaxed rotation of pose `id` in [`Chordal::rotations`]'s problem (its own problem, so
/// the letter cannot collide with another module's keys).
fn rotation_key(id: u64) -> Key {
    Key::new('r', id)
}

/// The translation of pose `id` in [`Chordal::translations`]'s problem.
fn translation_key(id: u64) -> Key {
    Key::new('t', id)
}

/// What the chordal initialisation's steps share.
struct Chordal<'g> {
    graph: &'g PoseGraph,
    ids: BTreeSet<u64>,
    /// The pose held at its given value.
    root: u64,
    root_pose: Pose,
    three_d: bool,
}

/// The poses' rotations after [`Chordal::rotations`] (one map is used, by dimension).
struct Rotations {
    two: BTreeMap<u64, So2>,
    three: BTreeMap<u64, So3>,
}

impl Chordal<'_> {
    fn pose_edges(&self) -> impl Iterator<Item = &Edge> {
        self.graph
            .edges
            .iter()
            .filter(|e| is_pose_edge(&e.measurement))
    }

    /// Step 1: the rotations as unconstrained matrices (three rows of 3 numbers, or cos and
    /// sin) fitted to the measured relative rotations, then projected onto SO(3) / SO(2).
    fn rotations(&self) -> Result<Rotations, SlamError> {
        let mut rot = Problem::new();
        for &id in &self.ids {
            let key = rotation_key(id);
            match self.root_pose {
                Pose::Three(_) => rot.add_variable(key, Vector3::<f64>::zeros()),
                Pose::Two(x) if id == self.root => {
                    rot.add_variable(key, Vector2::new(x.rotation().cos(), x.rotation().sin()))
                }
                Pose::Two(_) => rot.add_variable(key, Vector2::new(1.0, 0.0)),
            }
        }
        for e in self.pose_edges() {
            let w = rotation_weight(&e.information, self.three_d).sqrt();
            let (i, j) = (rotation_key(e.from), rotation_key(e.to));
            let id = match &e.measurement {
                Measurement::Se3(z) => rot.add_factor(
                    AutoDiff::new(
                        [i, j],
                        ChordalRotationRow {
                            z_transpose: z.rotation().matrix().transpose(),
                        },
                    ),
                    NoiseModel::isotropic(3, 1.0 / w)?,
                ),
                Measurement::Se2(z) => rot.add_factor(
                    AutoDiff::new(
                        [i, j],
                        ChordalRotation2 {
                            z: Vector2::new(z.rotation().cos(), z.rotation().sin()),
                        },
                    ),
                    NoiseModel::isotropic(2, 1.0 / w)?,
                ),
                _ => continue,
            };
            id?;
        }
        rot.set_constant(rotation_key(self.root), true)?;
        let mut out = Rotations {
            two: BTreeMap::new(),
            three: BTreeMap::new(),
        };
        if !self.three_d {
            solve_linear(&mut rot)?;
            for &id in &self.ids {
                let v = rot.values().get::<Vector2<f64>>(rotation_key(id))?;
                let r = So2::try_from_cos_sin(v.x, v.y).unwrap_or_else(So2::identity);
                out.two.insert(id, r);
            }
            return Ok(out);
        }
        // The three row problems share H; each still gets its own analysis and
        // factorisation through the optimiser, each 1/27 of the flops of the former R⁹ solve.
        let root_rows = match self.root_pose {
            Pose::Three(x) => x.rotation().matrix(),
            Pose::Two(_) => Matrix3::identity(),
        };
        let mut rows: BTreeMap<u64, Matrix3<f64>> = BTreeMap::new();
        for k in 0..3 {
            *rot.values_mut()
                .get_mut::<Vector3<f64>>(rotation_key(self.root))? = root_rows.row(k).transpose();
            solve_linear(&mut rot)?;
            for &id in &self.ids {
                let r = rot.values().get::<Vector3<f64>>(rotation_key(id))?;
                rows.entry(id)
                    .or_insert_with(Matrix3::zeros)
                    .set_row(k, &r.transpose());
            }
        }
        for (id, m) in rows {
            out.three.insert(id, project_so3(&m));
        }
        Ok(out)
    }

    /// Step 2: the translations, a linear least-squares problem once the rotations are fixed.
    fn translations(&self, rotations: &Rotations) -> Result<Problem, SlamError> {
        let mut tr = Problem::new();
        for &id in &self.ids {
            let key = translation_key(id);
            match self.root_pose {
                Pose::Three(x) if id == self.root => tr.add_variable(key, *x.translation()),
                Pose::Three(_) => tr.add_variable(key, Vector3::<f64>::zeros()),
                Pose::Two(x) if id == self.root => tr.add_variable(key, *x.translation()),
                Pose::Two(_) => tr.add_variable(key, Vector2::<f64>::zeros()),
            }
        }
        for e in self.pose_edges() {
            let (i, j) = (translation_key(e.from), translation_key(e.to));
            let id = match &e.measurement {
                Measurement::Se3(z) => {
                    let rotated = rotations.three[&e.from].rotate(z.translation());
                    tr.add_factor(
                        AutoDiff::new([i, j], Translation::<3> { rotated }),
                        translation_noise(&e.information, 3)?,
                    )
                }
                Measurement::Se2(z) => {
                    let rotated = rotations.two[&e.from].rotate(z.translation());
                    tr.add_factor(
                        AutoDiff::new([i, j], Translation::<2> { rotated }),
                        translation_noise(&e.information, 2)?,
                    )
                }
                _ => continue,
            };
            id?;
        }
        tr.set_constant(translation_key(self.root), true)?;
        solve_linear(&mut tr)?;
        Ok(tr)
    }
}

/// The noise of a translation residual: the leading n×n block of the edge's information.
fn translation_noise(information: &DMatrix<f64>, n: usize) -> Result<NoiseModel, SlamError> {
    Ok(NoiseModel::from_information(
        information.view((0, 0), (n, n)).into_owned(),
    )?)
}

/// The initial values chosen by `how` (χ² in g2o's convention for [`Initialization::Auto`];
/// [`auto`] takes the convention).
pub fn initial_values(
    graph: &PoseGraph,
    how: Initialization,
) -> Result<BTreeMap<u64, Vertex>, SlamError> {
    match how {
        Initialization::Auto => Ok(auto(graph, ErrorConvention::G2o)?.values),
        Initialization::File => from_file(graph),
        Initialization::Odometry => spanning_tree(graph),
        Initialization::Chordal => chordal(graph),
    }
}

/// A guess already fits its measurements when its χ² per residual row is at most this: the
/// expected value at the optimum is about 1 (less on the standard sets, whose information is
/// overstated), while an odometry-chained guess of a graph with loop closures is 10²–10⁵.
pub const GOOD_GUESS_CHI2_PER_ROW: f64 = 1.0;

/// What [`auto`] chose, and why.
#[derive(Clone, Debug)]
pub struct Chosen {
    /// The initial values.
    pub values: BTreeMap<u64, Vertex>,
    /// The guess taken: [`Initialization::File`] or [`Initialization::Chordal`].
    pub how: Initialization,
    /// χ² of the file's guess (the spanning tree when the file has no vertices).
    pub file_chi2: f64,
    /// χ² of the chordal guess, when it was computed.
    pub chordal_chi2: Option<f64>,
}

/// The initial guess `--init auto` takes: the file's (a spanning tree without vertices) when
/// its χ² per residual row in `convention` is at most [`GOOD_GUESS_CHI2_PER_ROW`], so that a
/// good guess does not pay for the relaxation; otherwise the chordal relaxation too, and the
/// one with the lower χ².
///
/// Why χ² decides: an odometry-chained guess has drifted along the whole trajectory, so its
/// loop closures are far off, and a local method started there can stop in a minimum that
/// the chordal relaxation, which solves the rotations globally (Carlone et al. 2015), avoids.
/// On a simulated Manhattan world with rotational noise (800 poses, σ_θ = 0.1 rad beyond the
/// information's) the file's guess led Levenberg-Marquardt to χ² 1.59e6 and the chordal
/// guess to 2.73e4; on every shared dataset both reach the same optimum, and the chordal
/// start needs fewer iterations (City10000 7 → 4).
pub fn auto(graph: &PoseGraph, convention: ErrorConvention) -> Result<Chosen, SlamError> {
    let file = from_file(graph)?;
    let (file_chi2, rows) = guess_chi2(graph, &file, convention)?;
    if file_chi2 <= GOOD_GUESS_CHI2_PER_ROW * rows as f64 {
        return Ok(Chosen {
            values: file,
            how: Initialization::File,
            file_chi2,
            chordal_chi2: None,
        });
    }
    let relaxed = chordal(graph)?;
    let (chordal_chi2, _) = guess_chi2(graph, &relaxed, convention)?;
    let (values, how) = if chordal_chi2 < file_chi2 {
        (relaxed, Initialization::Chordal)
    } else {
        (file, Initialization::File)
    };
    Ok(Chosen {
        values,
        how,
        file_chi2,
        chordal_chi2: Some(chordal_chi2),
    })
}
