//! Robust pose graphs: a method from `sextant-robust` put around chosen edges (loop closures
//! by default), or the robust records a Vertigo file carries, and the per-edge verdicts.
//!
//! Outlier verdicts use one scale per robust edge, the factor by which its whitened residual
//! ended up multiplied ([`Attached::scale`]): √ρ′(s) for a kernel (the DCS scale s of Agarwal
//! et al. for `dcs`), ψ(s) for a switch, exp(−w̄/2) for an estimated covariance, √w for a GNC
//! weight, 1 or 0 for the winning max-mixture component. An edge is rejected when its scale
//! ends below 0.5.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use sextant_core::{FactorId, Key, Marginals, Problem, RobustMode, Summary};
use sextant_robust::{
    Attached, Gnc, Mixand, RobustError, Robustify, Scaled, SwitchFunction, add_switch, attach,
    chi2_quantile, chi2_quantile_99,
};

pub use sextant_robust::{ROBUST_SYNTAX, RobustMethod};

mod drift;
mod tree;

use tree::TreeBound;

use crate::SlamError;
use crate::graph::{Edge, PoseGraph, RobustTag, Vertex};
use crate::posegraph::{Built, ErrorConvention, build_problem_with};

/// Which edges a robust method is put on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Selection {
    /// Pose-to-pose edges whose ids are not consecutive ([`PoseGraph::loop_closures`]).
    #[default]
    LoopClosures,
    /// Every edge.
    All,
}

/// What [`solve`] does besides the method: which edges it goes on, and whether it ends with
/// the refit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Strategy {
    /// Which edges the robust method goes on.
    pub selection: Selection,
    /// Whether switchable constraints, DCS and `auto` end with the least-squares refit of the
    /// edges they keep and the readmission of compatible ones ([`solve`]). True by default;
    /// false returns the method's own estimate, as its paper defines it.
    pub refit: bool,
}

impl Default for Strategy {
    fn default() -> Self {
        Self {
            selection: Selection::default(),
            refit: true,
        }
    }
}

/// A pose-graph problem with robust edges.
pub struct RobustProblem {
    /// The problem and its edge map.
    pub built: Built,
    /// The method given (edges tagged in the file use their tags when it is `None`).
    pub method: RobustMethod,
    /// The robust edges: factor id, edge index.
    pub robust: Vec<(FactorId, usize)>,
    /// The handle of each robust edge, in the order of `robust`.
    attached: Vec<Attached>,
    convention: ErrorConvention,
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
    let robustify = method.robustify();
    let mut switches = BTreeMap::new();
    build_planned(
        graph,
        initial,
        convention,
        path,
        method,
        |problem, index, edge| match &robustify {
            None => edge
                .robust
                .map(|tag| tagged(graph, problem, tag, &mut switches))
                .transpose(),
            Some(r) if selected.contains(&index) => Ok(Some(r.clone())),
            Some(_) => Ok(None),
        },
    )
}

/// Builds the problem of `graph` with the robust method `plan` gives each edge (edge index,
/// edge), `None` for plain least squares.
fn build_planned(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
    path: &str,
    method: RobustMethod,
    mut plan: impl FnMut(&mut Problem, usize, &Edge) -> Result<Option<Robustify>, SlamError>,
) -> Result<RobustProblem, SlamError> {
    let mut robust = Vec::new();
    let mut attached = Vec::new();
    let built = build_problem_with(
        graph,
        initial,
        convention,
        path,
        |problem, index, edge, factor, noise| match plan(problem, index, edge)? {
            None => Ok(problem.add_entry(factor, noise, None)?),
            Some(r) => {
                let a = attach(problem, &r, factor, noise)?;
                robust.push((a.id(), index));
                attached.push(a);
                Ok(robust[robust.len() - 1].0)
            }
        },
    )?;
    Ok(RobustProblem {
        built,
        method,
        robust,
        attached,
        convention,
    })
}

/// The method of an edge the file tags robust; a file's switch variable (with its value and
/// prior) is added the first time an edge names it, on an allocated key.
fn tagged(
    graph: &PoseGraph,
    problem: &mut Problem,
    tag: RobustTag,
    added: &mut BTreeMap<u64, Key>,
) -> Result<Robustify, SlamError> {
    match tag {
        RobustTag::Switchable { switch } => {
            let function = SwitchFunction::Linear;
            let key = match added.get(&switch) {
                Some(key) => *key,
                None => {
                    let s = graph
                        .switches
                        .get(&switch)
                        .ok_or(RobustError::UndefinedSwitch(switch))?;
                    let prior = s
                        .prior
                        .map(|(mean, information)| (mean, 1.0 / information.sqrt()));
                    let key = add_switch(problem, function, s.value, prior)?.key;
                    added.insert(switch, key);
                    key
                }
            };
            Ok(Robustify::on_switch(key, function))
        }
        RobustTag::MaxMixture { weight } => Ok(Robustify::MaxMixture(vec![
            Mixand {
                weight: 1.0,
                information_scale: 1.0,
            },
            Mixand {
                weight: 1.0,
                information_scale: weight,
            },
        ])),
    }
}

impl RobustProblem {
    /// Solves with `solve` (any optimiser); GNC calls it once per round. Returns every solve's
    /// summary.
    pub fn optimize(
        &mut self,
        mut solve: impl FnMut(&mut Problem) -> Result<Summary, sextant_core::Error>,
    ) -> Result<Vec<Summary>, SlamError> {
        let Some(options) = self.method.gnc_options() else {
            return Ok(vec![solve(&mut self.built.problem)?]);
        };
        let mut gnc = Gnc::attached((), &self.attached, options)?;
        let report = gnc.optimize_with(&mut self.built.problem, &mut solve)?;
        Ok(report.solves.clone())
    }

    /// The handle of each robust edge, in the order of [`robust`](Self::robust).
    pub fn attached(&self) -> &[Attached] {
        &self.attached
    }

    /// The scale of each robust edge at the current values (see the [module docs](self)), as
    /// (edge index, scale).
    pub fn scales(&self) -> Result<Vec<(usize, f64)>, SlamError> {
        let problem = &self.built.problem;
        self.robust
            .iter()
            .zip(&self.attached)
            .map(|(&(_, index), a)| Ok((index, a.scale(problem)?)))
            .collect()
    }

    /// The edges rejected: scale below 0.5, in edge order.
    pub fn rejected(&self) -> Result<Vec<usize>, SlamError> {
        Ok(self
            .scales()?
            .into_iter()
            .filter(|(_, s)| *s < sextant_robust::REJECTED_BELOW)
            .map(|(i, _)| i)
            .collect())
    }
}

/// Above this share of its robust edges rejected, a solve from the given start is suspected
/// of being stuck at the start, and [`solve`] tries again from a graduated non-convexity
/// solution. Clean graphs reject almost none; a start whose drift puts every true loop
/// closure far off rejects nearly all (City10000 edges-only under SC: 9866 of 10688).
pub const STUCK_SHARE: f64 = 0.5;

/// Above this share of its robust edges rejected (and up to [`STUCK_SHARE`]), DCS (and
/// `auto`) from the given start is compared with DCS from the solution of switchable
/// constraints, when at least three of the rejected closures agree with each other as the
/// true closures of a drifted stretch do (pairwise consistent cycles, see [`solve`]):
/// from an edges-only start a drifted stretch can keep its true loop closures out while the
/// rest of the graph converges, DCS's scales being set by the start's χ² at once, whereas
/// the switches start at 1, so that the first iterations of switchable constraints are
/// nearly least squares and move the stretch towards its closures. On edges-only M3500 with
/// 500 random outliers (bench seeds 7 and 9) DCS rejected 23 and 25 % of its robust edges
/// (20 % are outliers) and ended 3.7 and 14 m off; from the solution of switchable
/// constraints it reached the optimum (1.5 mm). DCS with Φ = 100 as the first stage did too,
/// but took 83 iterations (4 s); capped at 10 or 20 it left the second run 10–13 m off. The
/// share alone is no sign of a drift (every run with 500 outliers on M3500 passes it).
pub const WIDE_SHARE: f64 = 0.1;

/// The iterations of switchable constraints that give DCS its second start ([`WIDE_SHARE`]):
/// enough to move a drifted stretch, not to converge. On the two M3500 runs there 5, 10 and
/// 15 iterations all led DCS to the optimum; converged, switchable constraints took 32–42
/// (about 1 s, and on Sphere2500 with 500 outliers several).
const SWITCHED_START_ITERATIONS: usize = 10;

/// The robust methods whose outcome depends on the start: every one but least squares and
/// graduated non-convexity, which starts from the least-squares solution by construction.
fn start_sensitive(method: RobustMethod) -> bool {
    !matches!(
        method,
        RobustMethod::None | RobustMethod::GncTls(_) | RobustMethod::GncGm(_)
    )
}

/// The truncated least-squares cost Σ min(χ²ᵢ, s χ²₀.₉₉(dᵢ)) over the robust edges plus Σ χ²
/// over the others at the solution of `solved`, s the scale the information is judged by
/// (the variance factor, [`variance_factor`]; 1 when it is taken as stated): the consensus measure
/// [`solve`] compares two solutions by, whatever the method: a method's own cost is a poor judge between two runs
/// of it (on a simulated car route with 500 local-group outliers, DCS with Φ = 3.8 from the
/// least-squares solution ended 1.7 m off with a lower DCS cost than its run from the start,
/// 1.8 cm off).
fn consensus(
    graph: &PoseGraph,
    solved: &RobustProblem,
    like: &BTreeMap<u64, Vertex>,
    scale: f64,
) -> Result<f64, SlamError> {
    let vertices = crate::posegraph::solution(&solved.built.problem, like)?;
    let robust: BTreeSet<usize> = solved.robust.iter().map(|(_, i)| *i).collect();
    Ok(
        crate::posegraph::edge_chi2(graph, &vertices, solved.convention)?
            .into_iter()
            .enumerate()
            .map(|(i, (chi2, dim))| {
                if robust.contains(&i) {
                    chi2.min(scale * chi2_quantile_99(dim.max(1)))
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
/// optimiser), which is given the problem and at most how many iterations to take (`None`:
/// its own limit; a first stage that only has to move the graph takes a few).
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
/// (switches, covariances) at their usual initial values. When it rejects more than
/// [`WIDE_SHARE`] but not more than [`STUCK_SHARE`], part of the graph may have converged and
/// a drifted stretch not. That is told from a solution that rejected only outliers by the
/// rejected loop closures themselves: two closures whose ends are within 25 poses of each
/// other on both sides are consistent when the cycle through them and the solution's
/// relative poses of their nearby ends closes within 2 + s times the χ² 0.99 quantile, s
/// the odometry steps between their ends (pairwise consistency, Mangelson et al. 2018,
/// ICRA), and the true closures of a stretch that drifted as a whole are, while outliers
/// drawn independently are not. When at least three
/// form one consistent set, DCS and `auto` take the cheaper second start of switchable
/// constraints' solution. The run with the lower truncated least-squares cost
/// (`consensus`) wins.
/// Methods that do not depend on the start (least squares, GNC) are solved once.
///
/// Switchable constraints, DCS and [`RobustMethod::Auto`] (DCS with Φ = 1) go on
/// ([`Strategy::refit`]; `auto` always does):
///
/// 1. **The information's scale.** The robust edges the method keeps give the scale the
///    information is judged by (`variance_factor`: 100 times the median of χ²ᵢ over its
///    median under the stated information, at most 1). Below 1, the graph states far less
///    information than its noise has, the methods' parameters are too wide for it (a Parking
///    Garage outlier 3 m off has a χ² of about 9 against its loop closures' 10⁻⁴), and the
///    method is solved again from the start with every edge's information divided by the
///    scale; the lower truncated least-squares cost at that scale wins.
/// 2. **The refit.** The robust edges whose χ² at the solution is at most the scale times the
///    χ² quantile of their dimension at the upper tail 0.01/n, for n robust edges (4 times
///    that in the first round), are solved by least squares with the others left out, and
///    the split is made again at that solution, the scale estimated anew from it, until the
///    split stops changing (at most [`REFIT_ROUNDS`] times). The method finds the inliers;
///    the refit removes the bias it leaves on them: DCS on inliers whose χ² exceeds Φ (33 of
///    112 true loop closures of the car route above, 4.6 cm ATE off the least-squares
///    optimum), switchable constraints on every inlier, whose switch settles at
///    1/(1 + σ²χ²) (σ = 1: 108 of the 134 true loop closures of a clean 4500-pose car route
///    ended rejected, 3.1 m off). The tail is divided by n so that a clean graph whose
///    information is right keeps every loop closure with probability 0.99, however many it
///    has.
/// 3. **Readmission.** The edges left out are tested for compatibility with the others
///    (`readmitted`); those that pass are put back and the refit runs again.
///
/// Each refit is kept when its truncated least-squares cost is not above the solution's it
/// started from. Measured with the program's defaults, ATE within 0.1 m of the clean
/// optimum with precision and recall ≥ 0.99:
/// - simulated car routes (`sextant generate car-route --poses 4500`, seeds 1–3, edges only,
///   0, 100 and 500 random and local-group outliers: 15 files): SC 0 and DCS 0 of 15 before,
///   SC 4 and DCS 13 with the refit alone, SC, DCS and `auto` 15 of 15 with the readmission;
/// - edges-only Parking Garage with 100 and 500 random and local-group outliers (`sextant
///   corrupt`, seeds 1–2: 8 files): SC, DCS and `auto` each 1 of 8 with the refit and the
///   readmission (metres off, a few outliers kept), 8 of 8 with the information's scale.
pub fn solve(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
    path: &str,
    method: RobustMethod,
    strategy: Strategy,
    mut optimize: impl FnMut(&mut Problem, Option<usize>) -> Result<Summary, sextant_core::Error>,
) -> Result<Solved, SlamError> {
    let core = match method {
        RobustMethod::Auto => RobustMethod::Dcs(1.0),
        other => other,
    };
    let mut from_start = |g: &PoseGraph| {
        solve_from_start(
            g,
            initial,
            convention,
            path,
            core,
            strategy.selection,
            &mut optimize,
        )
    };
    let mut solved = from_start(graph)?;
    if !(method == RobustMethod::Auto || (strategy.refit && refits(method))) {
        return Ok(solved);
    }
    let mut scale = method_scale(graph, &solved.problem, initial)?;
    let test = test_scale(scale);
    log::debug!("variance factor at the method's solution: {scale:.3e}");
    if test < RESOLVE_BELOW {
        log::info!(
            "the loop closures the method keeps fit {scale:.1e} times better than their \
             information says: solving again with the information scaled by {:.1e}",
            1.0 / test
        );
        let mut rescaled = graph.clone();
        for e in &mut rescaled.edges {
            e.information /= test;
        }
        let again = from_start(&rescaled)?;
        let offset = solved.summaries.len();
        solved.summaries.extend(again.summaries);
        if consensus(graph, &again.problem, initial, test)?
            < consensus(graph, &solved.problem, initial, test)?
        {
            solved.problem = again.problem;
            solved.winner = offset + again.winner;
            scale = method_scale(graph, &solved.problem, initial)?;
        }
    }
    let t = std::time::Instant::now();
    refit(graph, initial, path, &mut solved, scale, &mut optimize)?;
    log::debug!("refit: {:.3} s", t.elapsed().as_secs_f64());
    Ok(solved)
}

/// Below this `test_scale` of the method's solution (`method_scale`) [`solve`] solves the
/// method again with the information divided by it: a whole second robust solve, which pays
/// only when the method's parameters are off by orders of magnitude (Parking Garage:
/// 1.5e-3), not for the few tenths of the other published graphs (Intel 0.69, City10000
/// 0.88).
pub const RESOLVE_BELOW: f64 = 0.1;

/// The variance factor ([`variance_factor`]) at the solution of a robust method, from the
/// robust edges it keeps (scale at least 0.5).
fn method_scale(
    graph: &PoseGraph,
    solved: &RobustProblem,
    like: &BTreeMap<u64, Vertex>,
) -> Result<f64, SlamError> {
    let vertices = crate::posegraph::solution(&solved.built.problem, like)?;
    let chi2 = crate::posegraph::edge_chi2(graph, &vertices, solved.convention)?;
    let mut kept = vec![true; chi2.len()];
    for (index, s) in solved.scales()? {
        kept[index] = s >= sextant_robust::REJECTED_BELOW;
    }
    let robust = solved.robust.iter().map(|(_, i)| *i).collect();
    Ok(variance_factor(&chi2, &kept, &robust))
}

/// Whether [`solve`] refits the inliers of `method`'s solution by least squares (when
/// [`Strategy::refit`] asks: methods that classify edges and bias the ones they keep).
fn refits(method: RobustMethod) -> bool {
    matches!(
        method,
        RobustMethod::Auto
            | RobustMethod::Dcs(_)
            | RobustMethod::Switchable(_)
            | RobustMethod::SwitchableSigmoid
    )
}

/// At most this many least-squares refits of the inliers for [`RobustMethod::Auto`].
pub const REFIT_ROUNDS: usize = 5;

/// The refit's threshold in its first rounds, in multiples of its quantile: it narrows to the
/// quantile as the solution leaves the bias of DCS, so that inliers DCS had strained are
/// not left out for good (with the quantile from the first round, 18 of 112 true loop
/// closures of a simulated car route stayed out and the result stayed 5.9 cm off the
/// optimum; with 4 times it, all came back and it ended at the optimum).
const REFIT_WIDENING: [f64; 2] = [4.0, 1.0];

/// The chance that any one inlier of a refit is left out, if the noise is as the scaled
/// information says: each robust edge is tested at `REFIT_TAIL / n` for n robust edges
/// (Bonferroni). With a fixed 0.99 quantile, 1 % of the true loop closures of a graph whose
/// information is right were cut: 2 of 176 on a simulated 125-pose 3D grid, which then ended
/// 1 cm and 29 χ² off its least-squares optimum.
const REFIT_TAIL: f64 = 0.01;

/// The refit of [`solve`]: least squares on the robust edges whose χ² is within the refit's
/// quantile of their dimension (a weight of 1, the others 0), until the split repeats; then
/// the edges left out are tested for compatibility with the rest ([`readmitted`]), those
/// that pass are put back, and the refit runs again from there. Each stage is kept when its
/// truncated least-squares cost is not above the one before.
fn refit(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    path: &str,
    solved: &mut Solved,
    mut scale: f64,
    optimize: &mut impl FnMut(&mut Problem, Option<usize>) -> Result<Summary, sextant_core::Error>,
) -> Result<(), SlamError> {
    let tail = REFIT_TAIL / solved.problem.robust.len().max(1) as f64;
    let mut forced = BTreeSet::new();
    for _ in 0..2 {
        let Some(next) = refit_rounds(graph, initial, path, solved, &forced, scale, optimize)?
        else {
            return Ok(());
        };
        // The refit must not lose consensus: it is kept when its truncated least-squares
        // cost is at most that of the solution it started from, both judged at its split's
        // scale.
        scale = next.scale;
        if consensus(graph, &next.problem, initial, test_scale(scale))?
            > consensus(graph, &solved.problem, initial, test_scale(scale))?
        {
            return Ok(());
        }
        solved.problem = next.problem;
        solved.winner = next.last;
        let t = std::time::Instant::now();
        forced = readmitted(graph, &solved.problem, tail)?;
        log::debug!("readmission tests: {:.3} s", t.elapsed().as_secs_f64());
        if forced.is_empty() {
            break;
        }
        log::info!(
            "{} rejected robust edges are compatible with the rest: refitting with them",
            forced.len()
        );
    }
    Ok(())
}

/// A least-squares refit of the inliers ([`refit_rounds`]).
struct Refitted {
    /// The problem at its solution.
    problem: RobustProblem,
    /// The index of its solve in [`Solved::summaries`].
    last: usize,
    /// The variance factor at its solution ([`variance_factor`]).
    scale: f64,
}

/// The variance factor σ₀² by which the noise differs from the stated information, estimated
/// robustly at a solution: the median over the robust edges it keeps (`kept`) of χ²ᵢ/m(dᵢ),
/// m(d) the median of the χ² distribution with d degrees of freedom (Förstner & Wrobel 2016,
/// "Photogrammetric Computer Vision", §4.2.3, with the median for the mean so that the
/// outliers a solution still keeps do not inflate it), clamped to [[`MIN_VARIANCE_FACTOR`],
/// 1]. The loop closures' χ² is taken rather than the odometry's, which the fit absorbs (on
/// a simulated car route the odometry edges' median χ² is 0.003–0.011 of m(3)).
///
/// When the information is right it is a fraction of 1, lowered by the fit (the simulated car
/// routes of 4500 poses, seeds 1–3: 0.43, 0.34, 0.48). Published graphs often state far less
/// information than their noise has: at the least-squares optimum M3500 0.010, City10000
/// 0.0089, Intel 0.0069, Sphere2500 0.024, and Parking Garage, 22 000 times too little,
/// 1.5e-5. It is never above 1: an information that looks overstated may be one that
/// outliers still strain.
///
/// The refit's split and the truncated least-squares cost ([`consensus`]) take it with a
/// margin ([`test_scale`]): truncated at s₀ times the quantile, the cost preferred the
/// biased solution of switchable constraints on M3500 to the refit, 1 cm off.
fn variance_factor(chi2: &[(f64, usize)], kept: &[bool], robust: &BTreeSet<usize>) -> f64 {
    let mut ratios: Vec<f64> = robust
        .iter()
        .filter(|&&i| kept.get(i).copied().unwrap_or(false))
        .filter_map(|&i| chi2.get(i))
        .map(|&(c, d)| c / chi2_quantile(d.max(1), 0.5))
        .collect();
    if ratios.is_empty() {
        return 1.0;
    }
    let mid = ratios.len() / 2;
    let (_, median, _) = ratios.select_nth_unstable_by(mid, f64::total_cmp);
    median.clamp(MIN_VARIANCE_FACTOR, 1.0)
}

/// The smallest variance factor `variance_factor` returns, so that a graph whose
/// measurements are exact does not make every test reject.
pub const MIN_VARIANCE_FACTOR: f64 = 1e-6;

/// The scale of the refit's χ² split for the variance factor `s0` ([`variance_factor`]):
/// [`VARIANCE_MARGIN`] s₀, at most 1. With the information right, and on the published 2D
/// graphs and Sphere2500, it is 1 or nearly (Intel 0.69, with its largest loop-closure χ²
/// 0.62 against a split at 15.5), and the split is the χ² quantile. On Parking Garage
/// (1.5e-3) it separates what the stated information cannot: its true loop closures have χ²
/// up to 0.017 at the optimum, while the outliers `sextant corrupt` draws start from 15,
/// below the unscaled quantile (42 for 6 dimensions at 0.01/4615), so outliers passed and
/// bent the solution metres off; scaled, the split is at 0.063.
fn test_scale(s0: f64) -> f64 {
    (VARIANCE_MARGIN * s0).min(1.0)
}

/// How far `test_scale` keeps the refit's split above the variance factor's estimate:
/// real residuals have heavier tails than the Gaussian χ² (Parking Garage's loop closures at
/// the optimum: 99th percentile over median 28, against 3.1 for χ² with 6 degrees of
/// freedom), and the leverage of few loop closures lowers their χ² (the car routes above).
/// With the split at s₀ times the quantile, 121 of Parking Garage's 4615 true loop closures
/// were cut (2.9 cm off the optimum); with 100 s₀ none of the shared graphs' or the car
/// routes' are.
pub const VARIANCE_MARGIN: f64 = 100.0;

/// The least-squares rounds of [`refit`] from `solved`'s solution: the robust edges whose χ²
/// is within the refit's quantile times the split's scale ([`test_scale`] of `scale` in the
/// first round,
/// then that of the last round's solution), and those of `forced` in the first round,
/// weighted 1, the others 0. `None` when there is no robust edge.
fn refit_rounds(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    path: &str,
    solved: &mut Solved,
    forced: &BTreeSet<usize>,
    mut scale: f64,
    optimize: &mut impl FnMut(&mut Problem, Option<usize>) -> Result<Summary, sextant_core::Error>,
) -> Result<Option<Refitted>, SlamError> {
    let robust: BTreeSet<usize> = solved.problem.robust.iter().map(|(_, i)| *i).collect();
    if robust.is_empty() {
        return Ok(None);
    }
    let convention = solved.problem.convention;
    let mut current: Option<(RobustProblem, usize)> = None;
    let mut split: Option<Vec<bool>> = None;
    let tail = REFIT_TAIL / robust.len() as f64;
    for round in 0..REFIT_ROUNDS {
        let widen = REFIT_WIDENING.get(round).copied().unwrap_or(1.0);
        let at = current.as_ref().map_or(&solved.problem, |(p, _)| p);
        let vertices = crate::posegraph::solution(&at.built.problem, initial)?;
        let chi2 = crate::posegraph::edge_chi2(graph, &vertices, convention)?;
        if let Some(kept) = &split {
            scale = variance_factor(&chi2, kept, &robust);
        }
        let inlier: Vec<bool> = chi2
            .iter()
            .enumerate()
            .map(|(index, &(c, dim))| {
                !robust.contains(&index)
                    || (round == 0 && forced.contains(&index))
                    || c <= widen * test_scale(scale) * chi2_quantile(dim.max(1), tail)
            })
            .collect();
        if widen == 1.0 && split.as_ref() == Some(&inlier) {
            break;
        }
        let mut next = build_planned(
            graph,
            &vertices,
            convention,
            path,
            // a plain solve: the weights are the method now
            RobustMethod::None,
            |_, index, _| {
                Ok(robust.contains(&index).then(|| {
                    Robustify::Kernel(Arc::new(Scaled {
                        weight: if inlier[index] { 1.0 } else { 0.0 },
                    }))
                }))
            },
        )?;
        let mut summaries = next.optimize(|p| optimize(p, None))?;
        let last = solved.summaries.len() + summaries.len().saturating_sub(1);
        solved.summaries.append(&mut summaries);
        current = Some((next, last));
        split = Some(inlier);
    }
    Ok(current.map(|(problem, last)| Refitted {
        problem,
        last,
        scale,
    }))
}

/// The robust edges that a refit leaves out (weight 0) but that are compatible with the
/// edges it keeps: their individual compatibility D² ([`Marginals::compatibility`]: the
/// squared Mahalanobis norm of the residual against the covariance the kept edges predict
/// for it) is within the χ² quantile of their dimension at the refit's `tail`, times the
/// refit's a-posteriori variance factor ([`posterior_variance_factor`]: D² scales with the
/// information).
///
/// A loop closure that alone corrects a long drift is far off at a solution without it (on a
/// simulated 4500-pose car route with 100 random outliers, the closure 1101 → 2500 had a χ²
/// of about 10⁵), so a χ² test on the residual leaves it out for good; but the drift is
/// what the odometry's covariance allows, so the closure is compatible with it, while an
/// outlier is not.
fn readmitted(
    graph: &PoseGraph,
    refit: &RobustProblem,
    tail: f64,
) -> Result<BTreeSet<usize>, SlamError> {
    let problem = &refit.built.problem;
    let weights: BTreeMap<FactorId, f64> = problem.kernel_weights()?.into_iter().collect();
    let scale = posterior_variance_factor(problem, &weights)?;
    let out: Vec<(FactorId, usize)> = refit
        .robust
        .iter()
        .copied()
        .filter(|(id, _)| weights.get(id).is_some_and(|w| *w == 0.0))
        .collect();
    if out.is_empty() {
        return Ok(BTreeSet::new());
    }
    let threshold = |id: FactorId| {
        let dim = problem.noise(id).map_or(1, |n| n.dim());
        scale * chi2_quantile(dim.max(1), tail)
    };
    // The spanning tree's bound rules most outliers out cheaply (City10000
    // edges-only with 1000 random outliers: the 1000 solves took 11.7 s).
    let tree = TreeBound::new(graph, problem, &refit.built.edge_of, &weights)?;
    let mut candidates = Vec::new();
    for (id, index) in out {
        let e = &graph.edges[index];
        let low = match e.measurement.is_between_poses() {
            true => tree.bound(problem, id, (e.from, e.to))?,
            false => None,
        };
        if !low.is_some_and(|low| low > threshold(id)) {
            candidates.push((id, index));
        }
    }
    let mut admitted = BTreeSet::new();
    if candidates.is_empty() {
        return Ok(admitted);
    }
    let mut marginals = Marginals::with_robust_mode(problem, RobustMode::Triggs)?;
    let ids: Vec<FactorId> = candidates.iter().map(|(id, _)| *id).collect();
    let d2 = marginals.compatibilities(problem, &ids)?;
    for ((id, index), d2) in candidates.into_iter().zip(d2) {
        log::trace!("edge {index}: D² {d2:.4e}, test {:.4e}", threshold(id));
        if d2 <= threshold(id) {
            admitted.insert(index);
        }
    }
    log::debug!(
        "readmission: {} exact tests, {} admitted",
        ids.len(),
        admitted.len()
    );
    Ok(admitted)
}

/// The a-posteriori variance of unit weight σ̂₀² = χ²/(m − n) of a least-squares solution
/// (Förstner & Wrobel 2016, "Photogrammetric Computer Vision", §4.2.3): χ² and m the whitened
/// squared norms and residual rows of the factors of `problem` whose kernel weight
/// (`weights`) is above 0, n the tangent dimensions of its free variables; clamped to
/// [[`MIN_VARIANCE_FACTOR`], 1], and 1 when m ≤ n.
///
/// The readmission test takes it rather than the median of [`variance_factor`], because it
/// counts the redundancy the fit takes: the median of a simulated car route's few loop
/// closures was 0.34 with the information right (σ̂₀² 1.06), and a true closure that alone
/// closes a long loop, with D² = 8.8 against a test of 7.9 at 0.34, stayed out. On M3500 (σ̂₀²
/// 0.024) the information as stated let a group of consistent outliers back in, which bent
/// the solution 5.5 m (`corrupt --mode group`, 500 outliers, seed 1).
fn posterior_variance_factor(
    problem: &Problem,
    weights: &BTreeMap<FactorId, f64>,
) -> Result<f64, SlamError> {
    let (mut sum, mut rows) = (0.0, 0usize);
    for (id, norm) in problem.squared_norms()? {
        let w = weights.get(&id).copied().unwrap_or(1.0);
        if w > 0.0 {
            sum += w * norm;
            rows += problem.factor(id).map_or(0, |f| f.residual_dim());
        }
    }
    let free: usize = problem
        .values()
        .iter()
        .filter(|(key, _)| !problem.is_constant(*key))
        .map(|(_, v)| v.tangent_dim())
        .sum();
    if rows <= free {
        return Ok(1.0);
    }
    Ok((sum / (rows - free) as f64).clamp(MIN_VARIANCE_FACTOR, 1.0))
}

/// Whether the loop closures `solved` rejects include at least [`DRIFTED_SET`] that agree
/// with each other ([`drift::largest_consistent_set`]), as the true closures of a stretch
/// that drifted away do and outliers drawn independently do not.
fn drifted(
    graph: &PoseGraph,
    solved: &RobustProblem,
    initial: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
) -> Result<bool, SlamError> {
    let vertices = crate::posegraph::solution(&solved.built.problem, initial)?;
    let scale = test_scale(method_scale(graph, solved, initial)?);
    let rejected = solved.rejected()?;
    let largest = drift::largest_consistent_set(graph, &vertices, &rejected, convention, scale)?;
    log::info!(
        "drift test: the largest consistent set of the {} rejected closures has {largest}",
        rejected.len()
    );
    Ok(largest >= DRIFTED_SET)
}

/// How many rejected loop closures must agree ([`drifted`]) for DCS to be solved again from
/// switchable constraints' solution. On edges-only M3500 with 500 random outliers, bench seeds
/// 7 and 9 (where the second start is needed), the largest set had 24 members each; with
/// 1000 random outliers from the file's vertices (`corrupt --seed 1`), where DCS rejects
/// exactly the outliers, 2 (independent outliers agree by chance, in pairs at most).
/// Groups of outliers sharing one measurement agree with each other and pay the second
/// start, as every run above [`WIDE_SHARE`] did before the test.
const DRIFTED_SET: usize = 3;

/// [`solve`] without the refit: `method` from the start, and again from a switchable
/// constraints' or a GNC solution when the first run rejects more than [`WIDE_SHARE`] or
/// [`STUCK_SHARE`] of its robust edges.
fn solve_from_start(
    graph: &PoseGraph,
    initial: &BTreeMap<u64, Vertex>,
    convention: ErrorConvention,
    path: &str,
    method: RobustMethod,
    selection: Selection,
    optimize: &mut impl FnMut(&mut Problem, Option<usize>) -> Result<Summary, sextant_core::Error>,
) -> Result<Solved, SlamError> {
    let mut first = build(graph, initial, convention, path, method, selection)?;
    let mut summaries = first.optimize(|p| optimize(p, None))?;
    let rejected = first.rejected()?.len() as f64;
    let robust = first.robust.len() as f64;
    let helper = if !start_sensitive(method) {
        None
    } else if rejected > STUCK_SHARE * robust {
        Some((RobustMethod::GncTls(None), "graduated non-convexity", None))
    } else if rejected > WIDE_SHARE * robust
        && matches!(method, RobustMethod::Dcs(_))
        && drifted(graph, &first, initial, convention)?
    {
        let cap = Some(SWITCHED_START_ITERATIONS);
        Some((RobustMethod::Switchable(1.0), "switchable constraints", cap))
    } else {
        None
    };
    let Some((helper, name, cap)) = helper else {
        let winner = summaries.len().saturating_sub(1);
        return Ok(Solved {
            problem: first,
            summaries,
            winner,
        });
    };
    log::info!(
        "{rejected} of {robust} robust edges rejected from the start: solving again from the \
         solution of {name}"
    );
    let mut helped = build(graph, initial, convention, path, helper, selection)?;
    summaries.extend(helped.optimize(|p| optimize(p, cap))?);
    let start = crate::posegraph::solution(&helped.built.problem, initial)?;
    let mut second = build(graph, &start, convention, path, method, selection)?;
    let again = second.optimize(|p| optimize(p, None))?;
    let (c2, c1) = (
        consensus(graph, &second, initial, 1.0)?,
        consensus(graph, &first, initial, 1.0)?,
    );
    log::debug!("truncated least-squares cost: {c2:.6e} from the second start, {c1:.6e} first");
    let (problem, winner) = if c2 < c1 {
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
    use sextant_core::{LevenbergMarquardt, Optimizer, Options};

    use super::*;
    use crate::corrupt::{CorruptOptions, OutlierMode, corrupt};
    use crate::synthetic::{ManhattanOptions, manhattan};

    /// Random outliers, many enough that DCS rejects more than [`WIDE_SHARE`] of its robust
    /// edges at the right solution, do not pass for a drifted stretch: the second start is
    /// not paid for them.
    #[test]
    fn random_outliers_are_not_taken_for_a_drift() {
        let (mut graph, truth) = manhattan(&ManhattanOptions {
            poses: 600,
            ..ManhattanOptions::default()
        });
        // Stated as the published graphs state it, ten times below the noise's information,
        // so that DCS keeps every true loop closure.
        for e in &mut graph.edges {
            e.information /= 10.0;
        }
        for (id, x) in truth.iter().enumerate() {
            graph.vertices.insert(id as u64, Vertex::Se2(*x));
        }
        let spoiled = corrupt(
            &graph,
            &CorruptOptions {
                outliers: 150,
                mode: OutlierMode::Random,
                seed: 3,
                ..CorruptOptions::default()
            },
        )
        .unwrap();
        let start = spoiled.graph.vertices.clone();
        let convention = ErrorConvention::G2o;
        let method = RobustMethod::Dcs(1.0);
        let mut dcs = build(
            &spoiled.graph,
            &start,
            convention,
            "",
            method,
            Selection::LoopClosures,
        )
        .unwrap();
        dcs.optimize(|p| LevenbergMarquardt::new(Options::default()).optimize(p))
            .unwrap();
        let rejected = dcs.rejected().unwrap();
        assert_eq!(rejected, spoiled.outliers, "DCS finds the outliers");
        assert!(rejected.len() as f64 > WIDE_SHARE * dcs.robust.len() as f64);
        assert!(!drifted(&spoiled.graph, &dcs, &start, convention).unwrap());
    }

    #[test]
    fn precision_and_recall() {
        assert_eq!(precision_recall(&[1, 2, 3, 4], &[2, 4, 6, 8]), (0.5, 0.5));
        assert_eq!(precision_recall(&[], &[]), (1.0, 1.0));
        assert_eq!(precision_recall(&[], &[1]), (1.0, 0.0));
    }
}
