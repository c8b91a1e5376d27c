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

use sextant_core::{FactorId, Key, Problem, Summary};
use sextant_robust::{
    Attached, Gnc, Mixand, RobustError, Robustify, Scaled, SwitchFunction, add_switch, attach,
    chi2_quantile, chi2_quantile_99,
};

pub use sextant_robust::{ROBUST_SYNTAX, RobustMethod};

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
/// χ² at the solution is at most the χ² quantile of their dimension at the upper tail
/// 0.01/n, for n robust edges (4 times that in the first round), are solved by least
/// squares with the others left out, and the split is made again at that solution, until
/// it stops changing (at most [`REFIT_ROUNDS`] times); the refit is kept when its truncated
/// least-squares cost is not above the DCS solution's. DCS finds the inliers; the refit
/// removes the bias DCS leaves on inliers whose χ² exceeds Φ (33 of 112 true loop closures
/// of the car route above, 4.6 cm ATE off the least-squares optimum), so a clean graph ends
/// at its least-squares optimum. The tail is divided by n so that a clean graph whose
/// information is right keeps every loop closure with probability 0.99, however many it
/// has.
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

/// The refit of [`solve`] for `auto`: least squares on the robust edges whose χ² is within
/// the refit's quantile of their dimension (a weight of 1, the others 0), until the split
/// repeats.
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
    let tail = REFIT_TAIL / robust.len().max(1) as f64;
    for round in 0..REFIT_ROUNDS {
        let widen = REFIT_WIDENING.get(round).copied().unwrap_or(1.0);
        let at = current.as_ref().map_or(&solved.problem, |(p, _)| p);
        let vertices = crate::posegraph::solution(&at.built.problem, initial)?;
        let inlier: Vec<bool> = crate::posegraph::edge_chi2(graph, &vertices, convention)?
            .into_iter()
            .map(|(chi2, dim)| chi2 <= widen * chi2_quantile(dim.max(1), tail))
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
            |_, index, _| {
                Ok(robust.contains(&index).then(|| {
                    Robustify::Kernel(Arc::new(Scaled {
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
    let rejected = first.rejected()?.len() as f64;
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
    fn precision_and_recall() {
        assert_eq!(precision_recall(&[1, 2, 3, 4], &[2, 4, 6, 8]), (0.5, 0.5));
        assert_eq!(precision_recall(&[], &[]), (1.0, 1.0));
        assert_eq!(precision_recall(&[], &[1]), (1.0, 0.0));
    }
}
