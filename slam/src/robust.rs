//! Robust pose graphs: a method from `sextant-robust` put around chosen edges (loop closures
//! by default), or the robust records a Vertigo file carries, and the per-edge verdicts.
//!
//! Outlier verdicts use one scale per robust edge, the factor by which its whitened residual
//! ended up multiplied: √ρ′(s) for a kernel (the DCS scale s of Agarwal et al. for `dcs`),
//! ψ(s) for a switch, exp(−w̄/2) for an estimated covariance, √w for a GNC weight, 1 or 0 for
//! the winning max-mixture component. An edge is rejected when its scale ends below 0.5.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use nalgebra::DVector;
use sextant_core::{Factor, FactorId, Key, NoiseModel, Problem, RobustKernel, Summary};
use sextant_robust::{
    Cauchy, ClosedFormDce, Component, Dce, Dcs, GemanMcClure, Gnc, GncLoss, GncOptions, Huber,
    MaxMixture, Scaled, SwitchFunction, Switchable, Tukey, chi2_quantile_99, covariance,
    covariance_variable,
};

use crate::SlamError;
use crate::graph::{Edge, PoseGraph, RobustTag, Vertex};
use crate::posegraph::{Built, ErrorConvention, build_problem_with, edge_factor, edge_noise};

/// A robust method, as `sextant optimize --robust` names it.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum RobustMethod {
    /// Least squares (edges tagged robust in the file keep their tags).
    #[default]
    None,
    /// `huber:K`.
    Huber(f64),
    /// `cauchy:K`.
    Cauchy(f64),
    /// `gm:K`, Geman-McClure.
    GemanMcClure(f64),
    /// `tukey:K`.
    Tukey(f64),
    /// `dcs:PHI`, dynamic covariance scaling.
    Dcs(f64),
    /// `sc[:SIGMA]`, switchable constraints with the linear switch function and prior σ.
    Switchable(f64),
    /// `sc-sigmoid`, switchable constraints with the sigmoid switch function.
    SwitchableSigmoid,
    /// `dce`, dynamic covariance estimation (a covariance variable per edge).
    Dce,
    /// `cdce`, its closed form.
    ClosedFormDce,
    /// `maxmix:W[:S]`, max-mixture with a null hypothesis of weight W and information scaled
    /// by S (default 1e-8: a null hypothesis much wider than the loop closures' initial
    /// errors, so that true loop closures far off at the initial guess still win).
    MaxMixture {
        /// The null hypothesis' weight.
        weight: f64,
        /// Its information scale.
        scale: f64,
    },
    /// `gnc-tls[:C]`, graduated non-convexity towards truncated least squares, with the
    /// threshold c̄² = C in χ² units (default: the χ² 0.99 quantile of each edge's dimension).
    GncTls(Option<f64>),
    /// `gnc-gm[:C]`, graduated non-convexity towards Geman-McClure, threshold as for TLS.
    GncGm(Option<f64>),
    /// `auto`: dynamic covariance scaling (Φ = 1), robust to the start, then least squares
    /// on the edges it keeps ([`solve`]). No parameter.
    Auto,
}

/// The syntax `--robust` accepts, for error messages.
pub const ROBUST_SYNTAX: &str = "none|auto|huber:K|cauchy:K|gm:K|tukey:K|dcs:PHI|sc[:SIGMA]|sc-sigmoid|\
                                 dce|cdce|maxmix:W[:S]|gnc-tls[:C]|gnc-gm[:C]";

impl FromStr for RobustMethod {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        let mut parts = text.split(':');
        let name = parts.next().unwrap_or_default();
        let args: Vec<&str> = parts.collect();
        let number = |i: usize, default: Option<f64>| -> Result<f64, String> {
            match args.get(i) {
                Some(a) => match a.parse::<f64>() {
                    Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
                    _ => Err(format!(
                        "robust method `{text}`: parameter `{a}` is not a positive number"
                    )),
                },
                None => default.ok_or_else(|| {
                    format!("robust method `{text}` needs a parameter ({ROBUST_SYNTAX})")
                }),
            }
        };
        let max_args = match name {
            "none" | "auto" | "sc-sigmoid" | "dce" | "cdce" => 0,
            "maxmix" => 2,
            _ => 1,
        };
        if args.len() > max_args {
            return Err(format!(
                "robust method `{text}`: too many parameters ({ROBUST_SYNTAX})"
            ));
        }
        Ok(match name {
            "none" => Self::None,
            "auto" => Self::Auto,
            "huber" => Self::Huber(number(0, None)?),
            "cauchy" => Self::Cauchy(number(0, None)?),
            "gm" => Self::GemanMcClure(number(0, None)?),
            "tukey" => Self::Tukey(number(0, None)?),
            "dcs" => Self::Dcs(number(0, Some(1.0))?),
            "sc" => Self::Switchable(number(0, Some(1.0))?),
            "sc-sigmoid" => Self::SwitchableSigmoid,
            "dce" => Self::Dce,
            "cdce" => Self::ClosedFormDce,
            "maxmix" => {
                let weight = number(0, None)?;
                if weight >= 1.0 {
                    return Err(format!(
                        "robust method `{text}`: the weight must be below 1"
                    ));
                }
                let scale = number(1, Some(1e-8))?;
                if scale > 1.0 {
                    return Err(format!(
                        "robust method `{text}`: the scale must be at most 1"
                    ));
                }
                Self::MaxMixture { weight, scale }
            }
            "gnc-tls" => Self::GncTls(args.first().map(|_| number(0, None)).transpose()?),
            "gnc-gm" => Self::GncGm(args.first().map(|_| number(0, None)).transpose()?),
            _ => return Err(format!("unknown robust method `{text}` ({ROBUST_SYNTAX})")),
        })
    }
}

impl fmt::Display for RobustMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::None => write!(f, "none"),
            Self::Auto => write!(f, "auto"),
            Self::Huber(k) => write!(f, "huber:{k}"),
            Self::Cauchy(k) => write!(f, "cauchy:{k}"),
            Self::GemanMcClure(k) => write!(f, "gm:{k}"),
            Self::Tukey(k) => write!(f, "tukey:{k}"),
            Self::Dcs(phi) => write!(f, "dcs:{phi}"),
            Self::Switchable(sigma) => write!(f, "sc:{sigma}"),
            Self::SwitchableSigmoid => write!(f, "sc-sigmoid"),
            Self::Dce => write!(f, "dce"),
            Self::ClosedFormDce => write!(f, "cdce"),
            Self::MaxMixture { weight, scale } => write!(f, "maxmix:{weight}:{scale}"),
            Self::GncTls(None) => write!(f, "gnc-tls"),
            Self::GncTls(Some(c)) => write!(f, "gnc-tls:{c}"),
            Self::GncGm(None) => write!(f, "gnc-gm"),
            Self::GncGm(Some(c)) => write!(f, "gnc-gm:{c}"),
        }
    }
}

/// Which edges a robust method is put on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Selection {
    /// Pose-to-pose edges whose ids are not consecutive ([`PoseGraph::loop_closures`]).
    #[default]
    LoopClosures,
    /// Every edge.
    All,
}

/// How one robust edge entered the problem.
#[derive(Clone, Debug)]
enum Plan {
    Kernel(Arc<dyn RobustKernel>),
    Switch(Key, SwitchFunction),
    Dce(Key),
    ClosedFormDce,
    MaxMixture(Vec<(f64, f64)>),
    Gnc,
}

/// A pose-graph problem with robust edges.
pub struct RobustProblem {
    /// The problem and its edge map.
    pub built: Built,
    /// The method given (edges tagged in the file use their tags when it is `None`).
    pub method: RobustMethod,
    /// The robust edges: factor id, edge index.
    pub robust: Vec<(FactorId, usize)>,
    plans: Vec<Plan>,
    convention: ErrorConvention,
    gnc_weights: Option<Vec<f64>>,
}

/// The switch key of edge `index` (or of the file's switch `index`).
pub fn switch_key(index: u64) -> Key {
    Key::new('s', index)
}

/// The covariance key of edge `index`.
pub fn covariance_key(index: u64) -> Key {
    Key::new('c', index)
}

/// Builds the problem of `graph` with `method` on the edges `selection` picks. With
/// [`RobustMethod::None`], edges tagged in the file are switchable constraints (on the file's
/// switch variables and priors) or max-mixtures (Vertigo's: equal weights, the null
/// hypothesis' information the edge's times the tag's weight).
pub fn build(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
    path: &str,
    method: RobustMethod,
    selection: Selection,
) -> Result<RobustProblem, SlamError> {
    let selected: BTreeSet<usize> = graph
        .edges
        .iter()
        .enumerate()
        .filter(|(_, e)| match selection {
            Selection::All => true,
            Selection::LoopClosures => e.measurement.is_between_poses() && !graph.is_odometry(e),
        })
        .map(|(i, _)| i)
        .collect();
    let mut switches_added = BTreeSet::new();
    build_planned(
        graph,
        initial,
        convention,
        path,
        method,
        |problem, index, edge, dim| {
            if method == RobustMethod::None {
                match edge.robust {
                    None => Ok(None),
                    Some(tag) => Ok(Some(tagged(
                        graph,
                        problem,
                        edge,
                        tag,
                        &mut switches_added,
                    )?)),
                }
            } else if selected.contains(&index) {
                Ok(Some(planned(problem, method, index as u64, dim)?))
            } else {
                Ok(None)
            }
        },
    )
}

/// Builds the problem of `graph` with the robust plan `plan` gives each edge (edge index,
/// edge, residual dimension), `None` for plain least squares.
fn build_planned(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
    path: &str,
    method: RobustMethod,
    mut plan: impl FnMut(&mut Problem, usize, &Edge, usize) -> Result<Option<Plan>, SlamError>,
) -> Result<RobustProblem, SlamError> {
    let mut robust = Vec::new();
    let mut plans = Vec::new();
    let built = build_problem_with(
        graph,
        initial,
        convention,
        path,
        |problem, index, edge, factor, noise| {
            let planned = plan(problem, index, edge, factor.residual_dim())?;
            let id = match &planned {
                None => problem.add_entry(factor, noise, None)?,
                Some(p) => add(problem, p, factor, noise)?,
            };
            if let Some(p) = planned {
                robust.push((id, index));
                plans.push(p);
            }
            Ok(id)
        },
    )?;
    Ok(RobustProblem {
        built,
        method,
        robust,
        plans,
        convention,
        gnc_weights: None,
    })
}

fn tagged(
    graph: &PoseGraph,
    problem: &mut Problem,
    edge: &Edge,
    tag: RobustTag,
    added: &mut BTreeSet<u64>,
) -> Result<Plan, SlamError> {
    match tag {
        RobustTag::Switchable { switch } => {
            let s = graph
                .switches
                .get(&switch)
                .ok_or_else(|| SlamError::Graph {
                    message: format!("line {}: switch {switch} is not defined", edge.line),
                })?;
            let key = switch_key(switch);
            let function = SwitchFunction::Linear;
            if added.insert(switch) {
                problem.add_variable(key, function.variable(s.value));
                if let Some((mean, information)) = s.prior {
                    let (prior, noise) = function.prior(key, mean, 1.0 / information.sqrt())?;
                    problem.add_factor(prior, noise)?;
                }
            }
            Ok(Plan::Switch(key, function))
        }
        RobustTag::MaxMixture { weight } => Ok(Plan::MaxMixture(vec![(1.0, 1.0), (1.0, weight)])),
    }
}

fn planned(
    problem: &mut Problem,
    method: RobustMethod,
    index: u64,
    dim: usize,
) -> Result<Plan, SlamError> {
    let kernel = |k: Arc<dyn RobustKernel>| Ok(Plan::Kernel(k));
    match method {
        RobustMethod::None => Err(SlamError::Graph {
            message: "no robust method to plan".into(),
        }),
        RobustMethod::Huber(k) => kernel(Arc::new(Huber { k })),
        RobustMethod::Cauchy(k) => kernel(Arc::new(Cauchy { k })),
        RobustMethod::GemanMcClure(k) => kernel(Arc::new(GemanMcClure { k })),
        RobustMethod::Tukey(k) => kernel(Arc::new(Tukey { k })),
        RobustMethod::Dcs(phi) => kernel(Arc::new(Dcs { phi })),
        RobustMethod::Auto => kernel(Arc::new(Dcs { phi: 1.0 })),
        RobustMethod::Switchable(_) | RobustMethod::SwitchableSigmoid => {
            let (function, sigma) = match method {
                RobustMethod::Switchable(sigma) => (SwitchFunction::Linear, sigma),
                _ => (
                    SwitchFunction::Sigmoid,
                    SwitchFunction::Sigmoid.prior_sigma(),
                ),
            };
            let key = switch_key(index);
            problem.add_variable(key, function.variable(function.initial()));
            let (prior, noise) = function.prior(key, function.initial(), sigma)?;
            problem.add_factor(prior, noise)?;
            Ok(Plan::Switch(key, function))
        }
        RobustMethod::Dce => {
            let key = covariance_key(index);
            problem.add_variable(key, covariance_variable(dim));
            Ok(Plan::Dce(key))
        }
        RobustMethod::ClosedFormDce => Ok(Plan::ClosedFormDce),
        RobustMethod::MaxMixture { weight, scale } => {
            Ok(Plan::MaxMixture(vec![(1.0 - weight, 1.0), (weight, scale)]))
        }
        RobustMethod::GncTls(_) | RobustMethod::GncGm(_) => Ok(Plan::Gnc),
    }
}

fn mixture(
    factor: Box<dyn Factor>,
    noise: &NoiseModel,
    components: &[(f64, f64)],
) -> Result<MaxMixture<Box<dyn Factor>>, SlamError> {
    let components = components
        .iter()
        .map(|&(weight, scale)| {
            Ok(Component {
                weight,
                noise: NoiseModel::from_information(noise.information() * scale)?,
            })
        })
        .collect::<Result<Vec<_>, SlamError>>()?;
    Ok(MaxMixture::new(factor, components)?)
}

fn add(
    problem: &mut Problem,
    plan: &Plan,
    factor: Box<dyn Factor>,
    noise: NoiseModel,
) -> Result<FactorId, SlamError> {
    Ok(match plan {
        Plan::Kernel(k) => problem.add_entry(factor, noise, Some(k.clone()))?,
        Plan::Switch(key, function) => problem.add_entry(
            Box::new(Switchable::new(factor, *key, *function)),
            noise,
            None,
        )?,
        Plan::Dce(key) => {
            let f = Dce::new(factor, noise, *key)?;
            let unit = f.unit_noise();
            problem.add_entry(Box::new(f), unit, None)?
        }
        Plan::ClosedFormDce => {
            let f = ClosedFormDce::new(factor, noise)?;
            let unit = f.unit_noise();
            problem.add_entry(Box::new(f), unit, None)?
        }
        Plan::MaxMixture(components) => {
            let f = mixture(factor, &noise, components)?;
            let unit = f.unit_noise();
            problem.add_entry(Box::new(f), unit, None)?
        }
        Plan::Gnc => problem.add_entry(factor, noise, None)?,
    })
}

impl RobustProblem {
    /// Solves with `solve` (any optimiser); GNC calls it once per round. Returns every solve's
    /// summary.
    pub fn optimize(
        &mut self,
        mut solve: impl FnMut(&mut Problem) -> Result<Summary, sextant_core::Error>,
    ) -> Result<Vec<Summary>, SlamError> {
        let (loss, threshold) = match self.method {
            RobustMethod::GncTls(t) => (GncLoss::TruncatedLeastSquares, t),
            RobustMethod::GncGm(t) => (GncLoss::GemanMcClure, t),
            _ => return Ok(vec![solve(&mut self.built.problem)?]),
        };
        let ids: Vec<FactorId> = self.robust.iter().map(|(id, _)| *id).collect();
        let gnc = Gnc::new(GncOptions {
            loss,
            threshold,
            ..Default::default()
        });
        let summary = gnc.optimize(&mut self.built.problem, &ids, &mut solve)?;
        self.gnc_weights = Some(summary.weights.iter().map(|(_, w)| *w).collect());
        Ok(summary.solves)
    }

    /// The scale of each robust edge at the current values (see the [module docs](self)), as
    /// (edge index, scale).
    pub fn scales(&self, graph: &PoseGraph) -> Result<Vec<(usize, f64)>, SlamError> {
        let problem = &self.built.problem;
        let norms: HashMap<FactorId, f64> = problem.squared_norms()?.into_iter().collect();
        let values = problem.values();
        let mut out = Vec::with_capacity(self.robust.len());
        for (k, (&(id, index), plan)) in self.robust.iter().zip(&self.plans).enumerate() {
            let edge = &graph.edges[index];
            let vars = |f: &dyn Factor| {
                f.keys()
                    .iter()
                    .map(|key| values.get_dyn(*key))
                    .collect::<Result<Vec<_>, _>>()
            };
            let scale = match plan {
                Plan::Kernel(kernel) => {
                    let s = norms.get(&id).copied().unwrap_or(0.0);
                    kernel.evaluate(s)[1].max(0.0).sqrt()
                }
                Plan::Switch(key, function) => {
                    function
                        .apply(values.get::<nalgebra::Vector1<f64>>(*key)?.x)
                        .0
                }
                Plan::Dce(key) => covariance::scale(values.get::<DVector<f64>>(*key)?.as_slice()),
                Plan::ClosedFormDce => {
                    let f = ClosedFormDce::new(
                        edge_factor(edge, self.convention),
                        edge_noise(edge, "")?,
                    )?;
                    f.scale(&vars(&f)?)?
                }
                Plan::MaxMixture(components) => {
                    let f = mixture(
                        edge_factor(edge, self.convention),
                        &edge_noise(edge, "")?,
                        components,
                    )?;
                    if f.active(&vars(&f)?)? == 0 { 1.0 } else { 0.0 }
                }
                Plan::Gnc => self
                    .gnc_weights
                    .as_ref()
                    .and_then(|w| w.get(k))
                    .map_or(1.0, |w| w.sqrt()),
            };
            out.push((index, scale));
        }
        Ok(out)
    }

    /// The edges rejected: scale below 0.5, in edge order.
    pub fn rejected(&self, graph: &PoseGraph) -> Result<Vec<usize>, SlamError> {
        Ok(self
            .scales(graph)?
            .into_iter()
            .filter(|(_, s)| *s < 0.5)
            .map(|(i, _)| i)
            .collect())
    }
}

/// Above this share of its robust edges rejected, a solve from the given start is suspected
/// of being stuck at the start, and [`solve`] tries again from a graduated non-convexity
/// solution. Clean graphs reject almost none; a start whose drift puts every true loop
/// closure far off rejects nearly all (City10000 edges-only under SC: 9866 of 10688).
pub const STUCK_SHARE: f64 = 0.5;

/// The robust methods whose outcome depends on the start: every one but least squares and
/// graduated non-convexity, which starts from the least-squares solution by construction.
fn start_sensitive(method: RobustMethod) -> bool {
    !matches!(
        method,
        RobustMethod::None | RobustMethod::GncTls(_) | RobustMethod::GncGm(_)
    )
}

/// The truncated least-squares cost Σ min(χ²ᵢ, χ²₀.₉₉(dᵢ)) over the robust edges plus Σ χ²
/// over the others at the solution of `solved`: the consensus measure [`solve`] compares two
/// solutions by, whatever the method: a method's own cost is a poor judge between two runs
/// of it (on a simulated car route with 500 local-group outliers, DCS with Φ = 3.8 from the
/// least-squares solution ended 1.7 m off with a lower DCS cost than its run from the start,
/// 1.8 cm off).
fn consensus(
    graph: &PoseGraph,
    solved: &RobustProblem,
    like: &BTreeMap<u64, Vertex>,
) -> Result<f64, SlamError> {
    let vertices = crate::posegraph::solution(&solved.built.problem, like)?;
    let robust: BTreeSet<usize> = solved.robust.iter().map(|(_, i)| *i).collect();
    Ok(
        crate::posegraph::edge_chi2(graph, &vertices, solved.convention)?
            .into_iter()
            .enumerate()
            .map(|(i, (chi2, dim))| {
                if robust.contains(&i) {
                    chi2.min(chi2_quantile_99(dim.max(1)))
                } else {
                    chi2
                }
            })
            .sum(),
    )
}

/// A robust pose graph solved by [`solve`].
pub struct Solved {
    /// The robust problem at its solution.
    pub problem: RobustProblem,
    /// Every solve's summary, in the order they ran (the work done).
    pub summaries: Vec<Summary>,
    /// The index in `summaries` of the solve whose result `problem` holds.
    pub winner: usize,
}

/// Builds and solves `graph` with `method`, robust to the start, with `optimize` (any
/// optimiser).
///
/// A front end's start (odometry chained along a spanning tree) can have drifted so far that
/// every true loop closure looks like an outlier: switchable constraints switch them all off,
/// DCS scales them all to nothing, and the solution stays at the odometry (on a simulated
/// 4500-pose car route, edges only, DCS ended 17.8 m off the optimum with 107 of its 112 loop
/// closures rejected). So when the solve from the start rejects more than [`STUCK_SHARE`] of
/// the robust edges, the graph is also solved by graduated non-convexity towards truncated
/// least squares (Yang, Antonante, Tzoumas & Carlone 2020, "Graduated non-convexity for
/// robust spatial perception", RA-L 5(2)), which needs no start because its first round is
/// least squares, and `method` is solved again from that solution, its auxiliary variables
/// (switches, covariances) at their usual initial values. The run with the lower truncated
/// least-squares cost ([`consensus`]) wins. Methods that do not depend on the start (least
/// squares, GNC) are solved once.
///
/// [`RobustMethod::Auto`] is DCS with Φ = 1 solved this way, then refitted: the edges whose
/// χ² at the solution is at most χ²₀.₉₉ of their dimension (4 times that in the first
/// round) are solved by least squares with the others left out, and the split is made
/// again at that solution, until it stops changing (at most [`REFIT_ROUNDS`] times); the
/// refit is kept when its truncated least-squares cost is not above the DCS solution's. DCS
/// finds the inliers; the refit removes the bias DCS leaves on inliers whose χ² exceeds Φ
/// (33 of 112 true loop closures of the car route above, 4.6 cm ATE off the least-squares
/// optimum), so a clean graph ends at its least-squares optimum.
pub fn solve(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
    path: &str,
    method: RobustMethod,
    selection: Selection,
    mut optimize: impl FnMut(&mut Problem) -> Result<Summary, sextant_core::Error>,
) -> Result<Solved, SlamError> {
    let core = match method {
        RobustMethod::Auto => RobustMethod::Dcs(1.0),
        other => other,
    };
    let mut solved = solve_from_start(
        graph,
        initial,
        convention,
        path,
        core,
        selection,
        &mut optimize,
    )?;
    if method == RobustMethod::Auto {
        refit(graph, initial, path, &mut solved, &mut optimize)?;
    }
    Ok(solved)
}

/// At most this many least-squares refits of the inliers for [`RobustMethod::Auto`].
pub const REFIT_ROUNDS: usize = 5;

/// The refit's threshold in its first rounds, in multiples of χ²₀.₉₉: it narrows to the
/// quantile as the solution leaves the bias of DCS, so that inliers DCS had strained are
/// not left out for good (with the quantile from the first round, 18 of 112 true loop
/// closures of a simulated car route stayed out and the result stayed 5.9 cm off the
/// optimum; with 4 times it, all came back and it ended at the optimum).
const REFIT_WIDENING: [f64; 2] = [4.0, 1.0];

/// The refit of [`solve`] for `auto`: least squares on the robust edges whose χ² is at most
/// χ²₀.₉₉ of their dimension (a weight of 1, the others 0), until the split repeats.
fn refit(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    path: &str,
    solved: &mut Solved,
    optimize: &mut impl FnMut(&mut Problem) -> Result<Summary, sextant_core::Error>,
) -> Result<(), SlamError> {
    let robust: BTreeSet<usize> = solved.problem.robust.iter().map(|(_, i)| *i).collect();
    let convention = solved.problem.convention;
    let before = consensus(graph, &solved.problem, initial)?;
    let mut current: Option<(RobustProblem, usize)> = None;
    let mut split: Option<Vec<bool>> = None;
    for round in 0..REFIT_ROUNDS {
        let widen = REFIT_WIDENING.get(round).copied().unwrap_or(1.0);
        let at = current.as_ref().map_or(&solved.problem, |(p, _)| p);
        let vertices = crate::posegraph::solution(&at.built.problem, initial)?;
        let inlier: Vec<bool> = crate::posegraph::edge_chi2(graph, &vertices, convention)?
            .into_iter()
            .map(|(chi2, dim)| chi2 <= widen * chi2_quantile_99(dim.max(1)))
            .collect();
        if widen == 1.0 && split.as_ref() == Some(&inlier) {
            break;
        }
        let mut next = build_planned(
            graph,
            &vertices,
            convention,
            path,
            RobustMethod::Auto,
            |_, index, _, _| {
                Ok(robust.contains(&index).then(|| {
                    Plan::Kernel(Arc::new(Scaled {
                        weight: if inlier[index] { 1.0 } else { 0.0 },
                    }))
                }))
            },
        )?;
        let mut summaries = next.optimize(&mut *optimize)?;
        let last = solved.summaries.len() + summaries.len().saturating_sub(1);
        solved.summaries.append(&mut summaries);
        current = Some((next, last));
        split = Some(inlier);
    }
    // The refit must not lose consensus: it is kept when its truncated least-squares cost is
    // at most that of the DCS solution it started from.
    if let Some((problem, last)) = current
        && consensus(graph, &problem, initial)? <= before
    {
        solved.problem = problem;
        solved.winner = last;
    }
    Ok(())
}

/// [`solve`] without the refit: `method` from the start, and again from a GNC solution when
/// the first run looks stuck.
fn solve_from_start(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
    path: &str,
    method: RobustMethod,
    selection: Selection,
    optimize: &mut impl FnMut(&mut Problem) -> Result<Summary, sextant_core::Error>,
) -> Result<Solved, SlamError> {
    let mut first = build(graph, initial, convention, path, method, selection)?;
    let mut summaries = first.optimize(&mut *optimize)?;
    let rejected = first.rejected(graph)?.len() as f64;
    let stuck = rejected > STUCK_SHARE * first.robust.len() as f64;
    if !(stuck && start_sensitive(method)) {
        let winner = summaries.len().saturating_sub(1);
        return Ok(Solved {
            problem: first,
            summaries,
            winner,
        });
    }
    log::warn!(
        "{rejected} of {} robust edges rejected from the start: solving again from a \
         graduated non-convexity solution",
        first.robust.len()
    );
    let mut gnc = build(
        graph,
        initial,
        convention,
        path,
        RobustMethod::GncTls(None),
        selection,
    )?;
    summaries.extend(gnc.optimize(&mut *optimize)?);
    let start = crate::posegraph::solution(&gnc.built.problem, initial)?;
    let mut second = build(graph, &start, convention, path, method, selection)?;
    let again = second.optimize(&mut *optimize)?;
    let (problem, winner) =
        if consensus(graph, &second, initial)? < consensus(graph, &first, initial)? {
            (second, summaries.len() + again.len() - 1)
        } else {
            (first, 0)
        };
    summaries.extend(again);
    Ok(Solved {
        problem,
        summaries,
        winner,
    })
}

/// Precision and recall of `rejected` against the true `outliers` (edge indices). With
/// nothing rejected precision is 1; with no outliers recall is 1.
pub fn precision_recall(rejected: &[usize], outliers: &[usize]) -> (f64, f64) {
    let truth: BTreeSet<usize> = outliers.iter().copied().collect();
    let hits = rejected.iter().filter(|i| truth.contains(i)).count() as f64;
    let precision = if rejected.is_empty() {
        1.0
    } else {
        hits / rejected.len() as f64
    };
    let recall = if truth.is_empty() {
        1.0
    } else {
        hits / truth.len() as f64
    };
    (precision, recall)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_syntax_round_trips() {
        for text in [
            "none",
            "huber:1.5",
            "cauchy:2",
            "gm:1",
            "tukey:4.685",
            "dcs:1",
            "sc:1",
            "sc-sigmoid",
            "dce",
            "cdce",
            "maxmix:0.01:0.0001",
            "gnc-tls",
            "gnc-gm",
        ] {
            let m: RobustMethod = text.parse().unwrap();
            assert_eq!(m.to_string().parse::<RobustMethod>().unwrap(), m, "{text}");
        }
        assert_eq!(
            "sc".parse::<RobustMethod>().unwrap(),
            RobustMethod::Switchable(1.0)
        );
        assert_eq!(
            "dcs".parse::<RobustMethod>().unwrap(),
            RobustMethod::Dcs(1.0)
        );
        for bad in [
            "huber", "huber:-1", "huber:x", "maxmix:2", "dce:3", "magic", "gm:1:2",
        ] {
            assert!(bad.parse::<RobustMethod>().is_err(), "{bad}");
        }
    }

    #[test]
    fn precision_and_recall() {
        assert_eq!(precision_recall(&[1, 2, 3, 4], &[2, 4, 6, 8]), (0.5, 0.5));
        assert_eq!(precision_recall(&[], &[]), (1.0, 1.0));
        assert_eq!(precision_recall(&[], &[1]), (1.0, 0.0));
    }
}
