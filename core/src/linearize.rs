//! The sparsity structure of a problem and its linearisation: per-factor residuals and
//! Jacobians computed in parallel, then scattered serially (hence deterministically, whatever
//! the number of threads) into the lower-triangular Hessian H = JᵀJ and the gradient g = Jᵀr,
//! whose pattern is built once per structure.

use rayon::prelude::*;

use crate::error::Error;
use crate::factor::Factor;
use crate::key::Key;
use crate::linear::{
    BlockPattern, JacobianSystem, LinearSolver, LinearSolverError, SparseSystem, SplitBlocks,
};
use crate::problem::{Entry, Problem};
use crate::robust::{RobustMode, robustify};
use crate::values::{Values, Variable};

/// Where a block of H that a factor adds to is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Place {
    /// A diagonal block: rows k.. of its column k.
    Diagonal,
    /// An off-diagonal block of the compressed columns, below the rows `base` of the earlier
    /// off-diagonal blocks of its column block.
    Columns,
    /// A block of [`SparseSystem::split`], H[partner, split] (the row slot is the partner's,
    /// the column slot the split block's), whose values start at `base`.
    Split,
    /// Left out of H's pattern: every factor that couples the two blocks is weak there
    /// ([`Structure::prune`]). The factor's product is a dense block of `Structure::weak` at
    /// `base`, which the step's refinement and the model's products add back.
    Dropped,
}

/// The per-factor records below hold 32-bit indices: there are a few of them per
/// observation, so in bundle adjustment they were a fifth of the memory at 64 bits.
type Index = u32;

/// `v` as an [`Index`], or an error for a problem too large for one.
fn narrow(v: usize) -> Result<Index, Error> {
    Index::try_from(v).map_err(|_| {
        Error::InvalidOption(format!(
            "the problem is too large: an index of its structure ({v}) exceeds {}",
            Index::MAX
        ))
    })
}

/// The range `first..last` of a flat array, stored as two [`Index`]es.
#[derive(Clone, Copy, Debug, Default)]
struct Span(Index, Index);

impl Span {
    fn new(first: usize, last: usize) -> Result<Self, Error> {
        Ok(Self(narrow(first)?, narrow(last)?))
    }
    fn range(self) -> std::ops::Range<usize> {
        self.0 as usize..self.1 as usize
    }
}

/// One (row block, column block) product JᵢᵀJⱼ that a factor adds to H.
#[derive(Clone, Copy, Debug)]
struct Pair {
    row_slot: Index,
    col_slot: Index,
    base: Index,
    place: Place,
}

/// One variable of a factor.
#[derive(Clone, Copy, Debug)]
struct Slot {
    /// Storage position in `Values`.
    pos: Index,
    /// Its block, [`Slot::CONSTANT`] for a constant variable.
    block: Index,
    /// Its first column in the factor's Jacobian.
    col: Index,
    /// The row offset of this factor inside the columns of its block in J.
    jac_base: Index,
}

impl Slot {
    /// The block of a constant variable.
    const CONSTANT: Index = Index::MAX;

    fn pos(&self) -> usize {
        self.pos as usize
    }
    /// Its block, `None` for a constant variable.
    fn block(&self) -> Option<usize> {
        (self.block != Self::CONSTANT).then_some(self.block as usize)
    }
    fn col(&self) -> usize {
        self.col as usize
    }
    fn jac_base(&self) -> usize {
        self.jac_base as usize
    }
}

/// Where a factor's pieces live. Its slots and pairs are ranges of the structure's flat
/// arrays rather than vectors of their own: on city10000 that halves the structure's memory.
#[derive(Clone, Copy, Debug)]
struct Layout {
    id: Index,
    r_off: Index,
    j_off: Index,
    m: Index,
    /// Columns of its Jacobian.
    n: Index,
    slots: Span,
    pairs: Span,
}

impl Layout {
    fn id(&self) -> usize {
        self.id as usize
    }
    fn r_off(&self) -> usize {
        self.r_off as usize
    }
    fn j_off(&self) -> usize {
        self.j_off as usize
    }
    fn m(&self) -> usize {
        self.m as usize
    }
    fn n(&self) -> usize {
        self.n as usize
    }
}

/// The cost of a problem at some values.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Evaluation {
    /// ½ Σ ρ(sᵢ).
    pub cost: f64,
    /// Σ sᵢ, the unrobustified χ² of the whitened residuals.
    pub chi2: f64,
}

/// The free variables, the factor layouts and the buffers of one sparsity structure.
pub(crate) struct Structure {
    /// Storage positions (in `Values`) of the free variables, by block.
    pub free: Vec<usize>,
    /// Keys of the free variables, by block.
    pub keys: Vec<Key>,
    layouts: Vec<Layout>,
    slots: Vec<Slot>,
    pairs: Vec<Pair>,
    /// Per slot, whether [`Structure::prune`] found its factor weak on that variable (empty:
    /// none is). A weak pair whose block another factor keeps stays in H.
    weak_slots: Vec<bool>,
    /// The dense blocks J_rᵀJ_c of the [`Place::Dropped`] pairs, each column-major at its
    /// `base`: with them H is H's pattern plus these.
    weak: Vec<f64>,
    /// The left-out blocks: (row block, column block, start in `weak`), listed when the
    /// pattern is built so that the refinement's products do not walk every factor.
    weak_list: Vec<(usize, usize, usize)>,
    /// Per free block, whether its off-diagonal blocks live in [`SparseSystem::split`].
    split_blocks: Vec<bool>,
    pub h: SparseSystem,
    pub gradient: Vec<f64>,
    r_buf: Vec<f64>,
    j_buf: Vec<f64>,
    pub jacobian: Option<JacobianSystem>,
    /// Free variables that no factor touches: they are left where they are.
    pub unobserved: Vec<Key>,
    /// Whether to evaluate factors on the rayon pool (else in a serial loop; same result).
    pub parallel: bool,
}

/// The factors' layouts and variable slots (blocks not yet assigned), which variables some
/// factor touches, and the residual and Jacobian buffer lengths.
struct FactorLayouts {
    layouts: Vec<Layout>,
    slots: Vec<Slot>,
    observed: Vec<bool>,
    residuals: usize,
    jacobian_len: usize,
}

fn factor_layouts(problem: &Problem) -> Result<FactorLayouts, Error> {
    let values = &problem.values;
    let mut observed = vec![false; values.len()];
    let active = problem.factors.iter().flatten().count();
    let mut layouts = Vec::with_capacity(active);
    let mut slots = Vec::with_capacity(2 * active);
    let (mut r_off, mut j_off) = (0, 0);
    for (id, entry) in problem.factors.iter().enumerate() {
        let Some(entry) = entry else { continue };
        let start = slots.len();
        let mut col = 0;
        for &key in entry.factor.keys() {
            let pos = values.position(key).ok_or(Error::MissingKey(key))?;
            observed[pos] = true;
            slots.push(Slot {
                pos: narrow(pos)?,
                block: Slot::CONSTANT,
                col: narrow(col)?,
                jac_base: 0,
            });
            col += values.at(pos).tangent_dim();
        }
        let m = entry.factor.residual_dim();
        layouts.push(Layout {
            id: narrow(id)?,
            m: narrow(m)?,
            n: narrow(col)?,
            r_off: narrow(r_off)?,
            j_off: narrow(j_off)?,
            slots: Span::new(start, slots.len())?,
            pairs: Span::default(),
        });
        r_off += m;
        j_off += m * col;
    }
    Ok(FactorLayouts {
        layouts,
        slots,
        observed,
        residuals: r_off,
        jacobian_len: j_off,
    })
}

/// For every free block b, the blocks a > b that some factor couples with it through a pair
/// that is not `dropped` (H's stored off-diagonal blocks, lower triangle), increasing.
fn blocks_below(
    layouts: &[Layout],
    slots: &[Slot],
    pairs: &[Pair],
    dropped: &[bool],
    blocks: usize,
) -> Vec<Vec<usize>> {
    let mut below: Vec<Vec<usize>> = vec![Vec::new(); blocks];
    for l in layouts {
        let own = &slots[l.slots.range()];
        for x in l.pairs.range() {
            if dropped.get(x).copied().unwrap_or(false) {
                continue;
            }
            let p = &pairs[x];
            let (Some(a), Some(b)) = (
                own[p.row_slot as usize].block(),
                own[p.col_slot as usize].block(),
            ) else {
                continue;
            };
            if a != b {
                below[a.min(b)].push(a.max(b));
            }
        }
    }
    for rows in &mut below {
        rows.sort_unstable();
        rows.dedup();
    }
    below
}

/// The compressed-column pattern of H's lower triangle for free blocks of sizes `dims` with
/// the off-diagonal blocks `below` ([`blocks_below`]), except those between a split block and
/// another that is not, which go to [`SparseSystem::split`]. For each off-diagonal block
/// (row block, column block): where it goes, the rows of the earlier off-diagonal blocks in
/// its column block or its start in the split values.
fn lower_pattern(
    below: &[Vec<usize>],
    dims: &[usize],
    split: &[bool],
) -> (SparseSystem, Vec<Vec<usize>>) {
    let mut offsets = vec![0];
    for d in dims {
        offsets.push(offsets[offsets.len() - 1] + d);
    }
    let n = offsets[offsets.len() - 1];
    let apart = |a: usize, b: usize| split[a] != split[b];
    // bases[b][x]: the place of block (below[b][x], b), as `Pair::base` has it.
    let mut bases: Vec<Vec<usize>> = below.iter().map(|rows| vec![0; rows.len()]).collect();
    // The couplings of each split block, by its partner (increasing), for `SplitBlocks`.
    let mut partners_of: Vec<Vec<usize>> = vec![Vec::new(); dims.len()];
    for (col, rows) in below.iter().enumerate() {
        let mut cum = 0;
        for (x, &row) in rows.iter().enumerate() {
            if apart(row, col) {
                let (e, p) = if split[col] { (col, row) } else { (row, col) };
                partners_of[e].push(p);
            } else {
                bases[col][x] = cum;
                cum += dims[row];
            }
        }
    }
    let mut h_split = SplitBlocks::default();
    if split.contains(&true) {
        h_split.ptr.push(0);
        h_split.starts.push(0);
    }
    let mut end = 0;
    for (e, partners) in partners_of.iter_mut().enumerate() {
        if !split[e] {
            continue;
        }
        partners.sort_unstable();
        h_split.blocks.push(e);
        for &p in partners.iter() {
            let (row, col) = if p > e { (p, e) } else { (e, p) };
            bases[col][below[col].partition_point(|&r| r < row)] = end;
            end += dims[p] * dims[e];
            h_split.partners.push(p);
            h_split.starts.push(end);
        }
        h_split.ptr.push(h_split.partners.len());
    }
    h_split.values = vec![0.0; end];
    // Sized exactly: H is the largest buffer of a bundle adjustment problem, and growing it
    // by doubling held up to twice its size at the peak.
    let nnz: usize = below
        .iter()
        .enumerate()
        .map(|(b, rows)| {
            let d = dims[b];
            let stored: usize = rows
                .iter()
                .filter(|&&r| !apart(r, b))
                .map(|&r| dims[r])
                .sum();
            d * (d + 1) / 2 + d * stored
        })
        .sum();
    let mut col_ptr = Vec::with_capacity(n + 1);
    let mut row_idx = Vec::with_capacity(nnz);
    col_ptr.push(0);
    for (b, rows) in below.iter().enumerate() {
        for k in 0..dims[b] {
            row_idx.extend(offsets[b] + k..offsets[b + 1]);
            for &r in rows.iter().filter(|&&r| !apart(r, b)) {
                row_idx.extend(offsets[r]..offsets[r + 1]);
            }
            col_ptr.push(row_idx.len());
        }
    }
    let diag = col_ptr[..n].to_vec();
    debug_assert_eq!(row_idx.len(), nnz);
    let h = SparseSystem {
        n,
        col_ptr,
        row_idx,
        values: vec![0.0; nnz],
        diag,
        block_offsets: offsets,
        split: h_split,
    };
    (h, bases)
}

/// The (row slot, column slot) pairs of free variables of each factor, lower triangle (by
/// block), not yet placed in H; records each layout's range of them.
fn factor_pairs(layouts: &mut [Layout], slots: &[Slot]) -> Result<Vec<Pair>, Error> {
    let mut pairs = Vec::with_capacity(layouts.len());
    for l in layouts {
        let own = &slots[l.slots.range()];
        let start = pairs.len();
        for (a, sa) in own.iter().enumerate() {
            for (b, sb) in own.iter().enumerate() {
                let (Some(ba), Some(bb)) = (sa.block(), sb.block()) else {
                    continue;
                };
                // A variable's own diagonal block is implied (see `Target::add`).
                if ba < bb || a == b {
                    continue;
                }
                pairs.push(Pair {
                    row_slot: narrow(a)?,
                    col_slot: narrow(b)?,
                    base: 0,
                    place: Place::Diagonal,
                });
            }
        }
        l.pairs = Span::new(start, pairs.len())?;
    }
    Ok(pairs)
}

/// Where each pair's block sits in H ([`lower_pattern`]'s `below` and `bases`): a pair whose
/// block `below` does not hold is [`Place::Dropped`], with its own dense block in the weak
/// values. Returns the length of those.
fn place_pairs(
    layouts: &[Layout],
    slots: &[Slot],
    pairs: &mut [Pair],
    (below, bases): (&[Vec<usize>], &[Vec<usize>]),
    split: &[bool],
    dims: &[usize],
) -> Result<usize, Error> {
    let mut weak = 0;
    for l in layouts {
        let own = &slots[l.slots.range()];
        for p in &mut pairs[l.pairs.range()] {
            let (a, b) = (p.row_slot, p.col_slot);
            let (Some(ba), Some(bb)) = (own[a as usize].block(), own[b as usize].block()) else {
                continue;
            };
            if ba == bb {
                p.place = Place::Diagonal;
                continue;
            }
            let (lo, hi) = (ba.min(bb), ba.max(bb));
            let x = below[lo].partition_point(|&r| r < hi);
            if below[lo].get(x) != Some(&hi) {
                p.place = Place::Dropped;
                p.base = narrow(weak)?;
                weak += dims[ba] * dims[bb];
                continue;
            }
            p.base = bases[lo][x] as Index;
            if split[ba] != split[bb] {
                // H[partner, split], whichever of the two has the larger index.
                p.place = Place::Split;
                if split[ba] {
                    (p.row_slot, p.col_slot) = (b, a);
                }
            } else {
                p.place = Place::Columns;
            }
        }
    }
    Ok(weak)
}

impl Structure {
    /// Builds the structure of `problem`, with the Jacobian pattern when `with_jacobian`.
    pub fn new(problem: &Problem, with_jacobian: bool) -> Result<Self, Error> {
        Self::for_solver(problem, with_jacobian, None)
    }

    /// [`new`](Self::new), with the off-diagonal blocks of the blocks that `solver` splits
    /// ([`LinearSolver::split_blocks`]) stored in [`SparseSystem::split`].
    ///
    /// # Errors
    /// As [`new`](Self::new), and [`Error::LinearSolver`] when the solver names a block that
    /// is not among the free ones.
    pub fn for_solver(
        problem: &Problem,
        with_jacobian: bool,
        solver: Option<&dyn LinearSolver>,
    ) -> Result<Self, Error> {
        let values = &problem.values;
        let factors = factor_layouts(problem)?;
        let FactorLayouts {
            mut layouts,
            mut slots,
            observed,
            residuals,
            jacobian_len,
        } = factors;
        let mut block_of: Vec<Option<usize>> = vec![None; values.len()];
        let mut free = Vec::new();
        let mut unobserved = Vec::new();
        for (pos, key) in values.keys().iter().enumerate() {
            if problem.constant.contains(key) {
                continue;
            }
            if observed[pos] {
                block_of[pos] = Some(free.len());
                free.push(pos);
            } else {
                unobserved.push(*key);
            }
        }
        for slot in &mut slots {
            slot.block = match block_of[slot.pos()] {
                Some(b) => narrow(b)?,
                None => Slot::CONSTANT,
            };
        }
        let dims: Vec<usize> = free.iter().map(|&p| values.at(p).tangent_dim()).collect();
        let mut pairs = factor_pairs(&mut layouts, &slots)?;
        let below = blocks_below(&layouts, &slots, &pairs, &[], dims.len());
        let mut split = vec![false; dims.len()];
        if let Some(solver) = solver {
            let pattern = BlockPattern {
                dims: &dims,
                below: &below,
            };
            for b in solver.split_blocks(&pattern) {
                let Some(flag) = split.get_mut(b) else {
                    return Err(Error::LinearSolver(LinearSolverError::Invalid(format!(
                        "{} splits block {b}, but the problem has {} free blocks",
                        solver.name(),
                        dims.len()
                    ))));
                };
                *flag = true;
            }
        }
        let (h, bases) = lower_pattern(&below, &dims, &split);
        place_pairs(
            &layouts,
            &slots,
            &mut pairs,
            (&below, &bases),
            &split,
            &dims,
        )?;
        let n = h.n;
        let mut s = Structure {
            keys: free.iter().map(|&p| values.keys()[p]).collect(),
            free,
            layouts,
            slots,
            pairs,
            weak_slots: Vec::new(),
            weak: Vec::new(),
            weak_list: Vec::new(),
            split_blocks: split,
            h,
            gradient: vec![0.0; n],
            r_buf: vec![0.0; residuals],
            j_buf: vec![0.0; jacobian_len],
            jacobian: None,
            unobserved,
            parallel: true,
        };
        if with_jacobian {
            s.build_jacobian_pattern()?;
        }
        Ok(s)
    }

    /// Leaves the weak couplings of the last linearisation out of H's pattern, and puts
    /// back those that are no longer weak; returns whether the pattern changed. Then H and g
    /// are already scattered again, and the linear solver must analyse the new pattern.
    ///
    /// A factor is weak on one of its variables a when its share of a's information is
    /// small: ‖J_a‖²_F < ε tr(H_aa), with J_a the factor's whitened and robustified Jacobian
    /// block of a. Every coupling of the factor with a weak variable is then left out, so
    /// its JᵀJ keeps the block diagonal of a partition of its variables: positive
    /// semidefinite, with no larger a null space, so H without those blocks is positive
    /// definite whenever H is. By Cauchy-Schwarz, ‖J_aᵀJ_b‖_F ≤ ‖J_a‖_F ‖J_b‖_F, so each left-out
    /// block is below √ε of the geometric mean of the two traces. A weak variable becomes
    /// strong again above 10ε, so that a share near ε does not analyse H anew every iteration.
    /// The left-out blocks are kept beside H (`weak`) for the step's refinement and the
    /// quadratic model, so the step solves the full system. A change of fewer than 5 % of the
    /// weak variables is left to the refinement unless `eager` (the optimiser's last
    /// refinement was slow).
    ///
    /// This is where a robust solve's fill goes: a rejected loop closure (a switch near 0, a
    /// DCS scale or M-estimator weight near 0) couples poses far apart, and its block of H,
    /// though nearly zero, makes the factorisation as dense as if it were trusted. Structures
    /// with a Jacobian (QR) or split blocks (Schur) are left as they are.
    ///
    /// # Errors
    /// [`Error::InvalidOption`] when the new structure's indices overflow (as for
    /// [`new`](Self::new)).
    pub fn prune(&mut self, weak: f64, eager: bool) -> Result<bool, Error> {
        if weak <= 0.0 || self.jacobian.is_some() || self.split_blocks.contains(&true) {
            // Everything back in H, if anything was left out.
            if !self.weak_slots.contains(&true) {
                return Ok(false);
            }
            self.weak_slots.fill(false);
            return self.rebuild().map(|()| true);
        }
        let offs = &self.h.block_offsets;
        let nb = self.free.len();
        let trace: Vec<f64> = (0..nb)
            .map(|b| {
                (offs[b]..offs[b + 1])
                    .map(|c| self.h.values[self.h.diag[c]])
                    .sum()
            })
            .collect();
        if self.weak_slots.is_empty() {
            self.weak_slots = vec![false; self.slots.len()];
        }
        let before = self.weak_slots.iter().filter(|&&w| w).count();
        let mut flags = self.weak_slots.clone();
        let mut changed = 0;
        for l in &self.layouts {
            let m = l.m();
            let j = &self.j_buf[l.j_off()..l.j_off() + m * l.n()];
            for (slot, flag) in self.slots[l.slots.range()]
                .iter()
                .zip(&mut flags[l.slots.range()])
            {
                let Some(b) = slot.block() else { continue };
                let cols = slot.col() * m..(slot.col() + offs[b + 1] - offs[b]) * m;
                let share = j[cols].iter().map(|v| v * v).sum::<f64>();
                // A block without information (trace 0) keeps its flag.
                let now = if *flag {
                    share.is_nan() || share <= 10.0 * weak * trace[b]
                } else {
                    share < weak * trace[b]
                };
                changed += usize::from(now != *flag);
                *flag = now;
            }
        }
        // A new analysis for a change of at least 5 % of the weak variables (for any change
        // when `eager`): below that, the refinement absorbs the difference.
        if changed == 0 || (!eager && changed * 20 < before) {
            return Ok(false);
        }
        // When a third of the factors that couple variables are weak somewhere, as at a
        // drifted start where most loop closures disagree, they are no small correction
        // together and the refinement would not converge: H stays as it is until fewer are.
        // Below one in two hundred, they cannot save enough fill to pay for the analysis.
        let (mut weak_count, mut couplings) = (0, 0);
        for l in self.layouts.iter().filter(|l| !l.pairs.range().is_empty()) {
            couplings += 1;
            weak_count += usize::from(flags[l.slots.range()].contains(&true));
        }
        log::trace!("prune: changed {changed} before {before} weak {weak_count} of {couplings}");
        if 3 * weak_count > couplings || (before == 0 && 200 * weak_count < couplings) {
            return Ok(false);
        }
        self.weak_slots = flags;
        self.rebuild().map(|()| true)
    }

    /// Per pair, whether one of its slots is weak in `flags`.
    fn weak_pairs(&self, flags: &[bool]) -> Vec<bool> {
        self.layouts
            .iter()
            .flat_map(|l| {
                let first = l.slots.0 as usize;
                self.pairs[l.pairs.range()].iter().map(move |p| {
                    flags[first + p.row_slot as usize] || flags[first + p.col_slot as usize]
                })
            })
            .collect()
    }

    /// Builds H's pattern anew without the pairs of the weak slots, and scatters H and g.
    fn rebuild(&mut self) -> Result<(), Error> {
        let offs = &self.h.block_offsets;
        let nb = self.free.len();
        let dropped = self.weak_pairs(&self.weak_slots);
        let dims: Vec<usize> = (0..nb).map(|b| offs[b + 1] - offs[b]).collect();
        let below = blocks_below(&self.layouts, &self.slots, &self.pairs, &dropped, nb);
        let (h, bases) = lower_pattern(&below, &dims, &self.split_blocks);
        let weak_len = place_pairs(
            &self.layouts,
            &self.slots,
            &mut self.pairs,
            (&below, &bases),
            &self.split_blocks,
            &dims,
        )?;
        self.h = h;
        self.weak = vec![0.0; weak_len];
        self.weak_list = self
            .layouts
            .iter()
            .flat_map(|l| {
                let own = &self.slots[l.slots.range()];
                self.pairs[l.pairs.range()]
                    .iter()
                    .filter(|p| p.place == Place::Dropped)
                    .filter_map(move |p| {
                        let r = own[p.row_slot as usize].block()?;
                        let c = own[p.col_slot as usize].block()?;
                        Some((r, c, p.base as usize))
                    })
            })
            .collect();
        self.scatter();
        Ok(())
    }

    /// Whether some block of H is left out of its pattern ([`prune`](Self::prune)).
    pub fn has_weak(&self) -> bool {
        !self.weak.is_empty()
    }

    /// The left-out blocks' products: each (row block, column block, the dense block
    /// J_rᵀJ_c, column-major).
    fn weak_blocks(&self) -> impl Iterator<Item = (usize, usize, &[f64])> {
        let offs = &self.h.block_offsets;
        self.weak_list.iter().map(move |&(r, c, base)| {
            let len = (offs[r + 1] - offs[r]) * (offs[c + 1] - offs[c]);
            (r, c, &self.weak[base..base + len])
        })
    }

    /// y ← H x, with H's left-out blocks ([`prune`](Self::prune)) included.
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        self.h.mul_vec(x, y);
        let offs = &self.h.block_offsets;
        for (r, c, b) in self.weak_blocks() {
            let (rows, cols) = (offs[r]..offs[r + 1], offs[c]..offs[c + 1]);
            for (k, column) in cols.zip(b.chunks_exact(offs[r + 1] - offs[r])) {
                let mut back = 0.0;
                for ((yi, xi), v) in y[rows.clone()].iter_mut().zip(&x[rows.clone()]).zip(column) {
                    *yi += v * x[k];
                    back += v * xi;
                }
                y[k] += back;
            }
        }
    }

    /// xᵀ H x, with H's left-out blocks ([`prune`](Self::prune)) included.
    pub fn quadratic_form(&self, x: &[f64]) -> f64 {
        let offs = &self.h.block_offsets;
        let mut off = 0.0;
        for (r, c, b) in self.weak_blocks() {
            let rows = offs[r]..offs[r + 1];
            for (k, column) in (offs[c]..offs[c + 1]).zip(b.chunks_exact(rows.len())) {
                let dot: f64 = column
                    .iter()
                    .zip(&x[rows.clone()])
                    .map(|(v, xi)| v * xi)
                    .sum();
                off += dot * x[k];
            }
        }
        self.h.quadratic_form(x) + 2.0 * off
    }

    /// How many blocks of factors [`prune`](Self::prune) has left out of H's pattern.
    pub fn weak_blocks_len(&self) -> usize {
        self.pairs
            .iter()
            .filter(|p| p.place == Place::Dropped)
            .count()
    }

    /// The number of residual rows.
    pub fn num_residuals(&self) -> usize {
        self.r_buf.len()
    }

    /// The key of the variable owning scalar column `col`.
    pub fn key_of_column(&self, col: usize) -> Option<Key> {
        let offs = &self.h.block_offsets;
        let b = offs.partition_point(|&o| o <= col).checked_sub(1)?;
        self.keys.get(b).copied()
    }

    fn build_jacobian_pattern(&mut self) -> Result<(), Error> {
        let offs = &self.h.block_offsets;
        let nb = self.free.len();
        let mut rows_in_block = vec![0usize; nb];
        for l in &self.layouts {
            for slot in &mut self.slots[l.slots.range()] {
                if let Some(b) = slot.block() {
                    slot.jac_base = narrow(rows_in_block[b])?;
                    rows_in_block[b] += l.m();
                }
            }
        }
        let n = self.h.n;
        let mut col_ptr = vec![0; n + 1];
        for b in 0..nb {
            for c in offs[b]..offs[b + 1] {
                col_ptr[c + 1] = col_ptr[c] + rows_in_block[b];
            }
        }
        let mut row_idx = vec![0; col_ptr[n]];
        for l in &self.layouts {
            for slot in &self.slots[l.slots.range()] {
                if let Some(b) = slot.block() {
                    for &ptr in &col_ptr[offs[b]..offs[b + 1]] {
                        let start = ptr + slot.jac_base();
                        for (i, r) in row_idx[start..start + l.m()].iter_mut().enumerate() {
                            *r = l.r_off() + i;
                        }
                    }
                }
            }
        }
        let nnz = row_idx.len();
        self.jacobian = Some(JacobianSystem {
            m: self.r_buf.len(),
            n,
            col_ptr,
            row_idx,
            values: vec![0.0; nnz],
            residual: vec![0.0; self.r_buf.len()],
        });
        Ok(())
    }

    /// Evaluates every factor at `values` (with Jacobians when `jacobians`), in parallel on the
    /// current rayon pool, into the per-factor buffers; returns the cost.
    fn compute(
        &mut self,
        problem: &Problem,
        values: &Values,
        mode: RobustMode,
        jacobians: bool,
    ) -> Result<Evaluation, Error> {
        let slots = &self.slots;
        let one = |vars: &mut Vec<_>, (l, r, j): (&Layout, &mut [f64], &mut [f64])| {
            let entry = problem.factors[l.id()]
                .as_ref()
                .ok_or(Error::MissingFactor(l.id()))?;
            vars.clear();
            vars.extend(slots[l.slots.range()].iter().map(|s| values.at(s.pos())));
            evaluate_one(l.id(), entry, vars, r, jacobians.then_some(j), mode)
        };
        let jobs = self.layouts.iter().scan(
            (self.r_buf.as_mut_slice(), self.j_buf.as_mut_slice()),
            |(r_rest, j_rest), l| {
                let (r, rest) = std::mem::take(r_rest).split_at_mut(l.m());
                *r_rest = rest;
                let (j, rest) = std::mem::take(j_rest).split_at_mut(l.m() * l.n());
                *j_rest = rest;
                Some((l, r, j))
            },
        );
        let mut eval = Evaluation::default();
        // One argument buffer per rayon job rather than an allocation per factor; below a few
        // hundred factors, or on one thread, the serial loop saves rayon's start-up and the
        // list of jobs and results (a fifth of a bundle adjustment's memory otherwise).
        if self.parallel && self.layouts.len() >= 256 {
            let jobs: Vec<_> = jobs.collect();
            let parts: Vec<Result<(f64, f64), Error>> =
                jobs.into_par_iter().map_init(Vec::new, one).collect();
            // Summed in factor order, so the cost is the same whatever the threads.
            for p in parts {
                let (rho, s) = p?;
                eval.cost += 0.5 * rho;
                eval.chi2 += s;
            }
        } else {
            let mut vars = Vec::new();
            for job in jobs {
                let (rho, s) = one(&mut vars, job)?;
                eval.cost += 0.5 * rho;
                eval.chi2 += s;
            }
        }
        Ok(eval)
    }

    /// The cost at `values` (no Jacobians).
    pub fn evaluate(
        &mut self,
        problem: &Problem,
        values: &Values,
        mode: RobustMode,
    ) -> Result<Evaluation, Error> {
        self.compute(problem, values, mode, false)
    }

    /// Linearises at the problem's values: fills H, g and (if present) the Jacobian system.
    pub fn linearize(&mut self, problem: &Problem, mode: RobustMode) -> Result<Evaluation, Error> {
        let eval = self.compute(problem, &problem.values, mode, true)?;
        self.scatter();
        Ok(eval)
    }

    /// The cost at `values` with the factors' residuals and Jacobians kept in the per-factor
    /// buffers, but H, g and the Jacobian system left as they are: a trial step that is
    /// likely to be accepted then costs one evaluation ([`Structure::scatter`] makes it the
    /// linearisation), and a rejected one leaves the old system intact for a retry.
    pub fn evaluate_with_jacobians(
        &mut self,
        problem: &Problem,
        values: &Values,
        mode: RobustMode,
    ) -> Result<Evaluation, Error> {
        self.compute(problem, values, mode, true)
    }

    /// H ← Σ JᵢᵀJᵢ, g ← Σ Jᵢᵀrᵢ in factor order, from the last evaluation with Jacobians.
    pub fn scatter(&mut self) {
        let h = &mut self.h;
        h.values.fill(0.0);
        h.split.values.fill(0.0);
        self.weak.fill(0.0);
        self.gradient.fill(0.0);
        // Compiled for the machine's widest vectors, chosen at run time (see `Target`).
        pulp::Arch::new().dispatch(Target {
            offsets: &h.block_offsets,
            col_ptr: &h.col_ptr,
            values: &mut h.values,
            split: &mut h.split.values,
            weak: &mut self.weak,
            gradient: &mut self.gradient,
            layouts: &self.layouts,
            slots: &self.slots,
            pairs: &self.pairs,
            r_buf: &self.r_buf,
            j_buf: &self.j_buf,
        });
        if let Some(jac) = &mut self.jacobian {
            let offs = &self.h.block_offsets;
            jac.residual.copy_from_slice(&self.r_buf);
            for l in &self.layouts {
                let m = l.m();
                for slot in &self.slots[l.slots.range()] {
                    let Some(b) = slot.block() else { continue };
                    for k in 0..offs[b + 1] - offs[b] {
                        let src = l.j_off() + (slot.col() + k) * m;
                        let dst = jac.col_ptr[offs[b] + k] + slot.jac_base();
                        jac.values[dst..dst + m].copy_from_slice(&self.j_buf[src..src + m]);
                    }
                }
            }
        }
    }

    /// out ← values ⊕ δ on the free variables, without allocating. `out` must be a copy of
    /// `values` (same keys, types and constant variables).
    pub fn retract_into(&self, values: &Values, delta: &[f64], out: &mut Values) {
        let offs = &self.h.block_offsets;
        for (b, &pos) in self.free.iter().enumerate() {
            let done = out
                .at_mut(pos)
                .retract_from(values.at(pos), &delta[offs[b]..offs[b + 1]]);
            debug_assert!(done, "out is a copy of values");
        }
    }
}

/// [`Structure::scatter`]'s work: the factors' layouts and linearisations, and where their
/// terms go, H's lower triangle and the gradient. As an operation for
/// [`pulp::Arch::dispatch`] it is inlined into code compiled for the instruction set chosen
/// at run time (AVX2 where present; x86-64's baseline is SSE2).
struct Target<'a> {
    offsets: &'a [usize],
    col_ptr: &'a [usize],
    values: &'a mut [f64],
    split: &'a mut [f64],
    weak: &'a mut [f64],
    gradient: &'a mut [f64],
    layouts: &'a [Layout],
    slots: &'a [Slot],
    pairs: &'a [Pair],
    r_buf: &'a [f64],
    j_buf: &'a [f64],
}

impl pulp::WithSimd for Target<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(mut self, _: S) {
        for l in self.layouts {
            let r = &self.r_buf[l.r_off()..l.r_off() + l.m()];
            let j = &self.j_buf[l.j_off()..l.j_off() + l.m() * l.n()];
            let own = &self.slots[l.slots.range()];
            let pairs = &self.pairs[l.pairs.range()];
            // Literal residual and Jacobian sizes (the between factors and priors of planar
            // and spatial pose graphs, a reprojection onto a 9-parameter camera and a point)
            // let the compiler unroll and vectorise the products; other literal residual
            // dimensions at least unroll the dot products.
            match (l.m(), l.n()) {
                (3, 6) => self.add_dense::<3, 6>(own, pairs, r, j),
                (3, 3) => self.add_dense::<3, 3>(own, pairs, r, j),
                (6, 12) => self.add_dense::<6, 12>(own, pairs, r, j),
                (6, 6) => self.add_dense::<6, 6>(own, pairs, r, j),
                (2, 12) => self.add_dense::<2, 12>(own, pairs, r, j),
                (2, _) => self.add(own, pairs, r, j, 2),
                (3, _) => self.add(own, pairs, r, j, 3),
                (6, _) => self.add(own, pairs, r, j, 6),
                (m, _) => self.add(own, pairs, r, j, m),
            }
        }
    }
}

impl Target<'_> {
    /// Adds one factor's Jᵀr to the gradient and JᵀJ to H: `own` are its variable slots,
    /// `pairs` its blocks of H, `r` its m residuals and `j` its m × n Jacobian (column-major).
    #[inline(always)]
    fn add(&mut self, own: &[Slot], pairs: &[Pair], r: &[f64], j: &[f64], m: usize) {
        let col = |c: usize| &j[c * m..(c + 1) * m];
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        self.place(
            own,
            pairs,
            |c| dot(col(c), r),
            |row, c| dot(col(row), col(c)),
        );
    }

    /// [`Target::add`] for a literal m × n Jacobian: Jᵀr and JᵀJ in full on the stack first
    /// (a few dozen products that vectorise), then placed.
    #[inline(always)]
    fn add_dense<const M: usize, const N: usize>(
        &mut self,
        own: &[Slot],
        pairs: &[Pair],
        r: &[f64],
        j: &[f64],
    ) {
        let (Some(r), Some(j)) = (r.get(..M), j.get(..M * N)) else {
            return self.add(own, pairs, r, j, M);
        };
        let mut g = [0.0; N];
        let mut jtj = [[0.0; N]; N];
        for c in 0..N {
            let jc = &j[c * M..(c + 1) * M];
            g[c] = jc.iter().zip(r).map(|(x, y)| x * y).sum();
            for (a, v) in jtj[c].iter_mut().enumerate() {
                *v = j[a * M..(a + 1) * M]
                    .iter()
                    .zip(jc)
                    .map(|(x, y)| x * y)
                    .sum();
            }
        }
        self.place(own, pairs, |c| g[c], |row, c| jtj[c][row]);
    }

    /// Adds a factor's terms to the gradient and H: `grad(c)` is entry c of its Jᵀr and
    /// `jtj(row, c)` entry (row, c) of its JᵀJ, in its Jacobian's columns; `own` are its
    /// variable slots, `pairs` its blocks of H.
    #[inline(always)]
    fn place(
        &mut self,
        own: &[Slot],
        pairs: &[Pair],
        grad: impl Fn(usize) -> f64,
        jtj: impl Fn(usize, usize) -> f64 + Copy,
    ) {
        let offs = self.offsets;
        for slot in own {
            if let Some(b) = slot.block() {
                for i in 0..offs[b + 1] - offs[b] {
                    self.gradient[offs[b] + i] += grad(slot.col() + i);
                }
            }
        }
        // Each variable's own diagonal block is implied (no `Pair` stored for it).
        for &slot in own {
            self.block(jtj, (slot, slot), Place::Diagonal, 0);
        }
        for p in pairs {
            let slots = (own[p.row_slot as usize], own[p.col_slot as usize]);
            self.block(jtj, slots, p.place, p.base as usize);
        }
    }

    /// Adds J_rᵀ J_c to the block of H of the slots (r, c), stored at `place` and `base` (see
    /// [`Pair`]); `jtj(row, c)` is entry (row, c) of the factor's JᵀJ.
    #[inline(always)]
    fn block(
        &mut self,
        jtj: impl Fn(usize, usize) -> f64,
        (rs, cs): (Slot, Slot),
        place: Place,
        base: usize,
    ) {
        let offs = self.offsets;
        let (Some(bi), Some(bj)) = (rs.block(), cs.block()) else {
            return;
        };
        let (di, dj, oj) = (offs[bi + 1] - offs[bi], offs[bj + 1] - offs[bj], offs[bj]);
        // A literal size for the blocks of 2D poses unrolls the loops below (for the 6 × 6
        // blocks of 3D poses the unrolled code was slower: Parking Garage's solve +3.6 %).
        if (di, dj) == (3, 3) {
            self.add_block::<3>(jtj, (rs, cs), (di, dj, oj), place, base);
        } else {
            self.add_block::<0>(jtj, (rs, cs), (di, dj, oj), place, base);
        }
    }

    /// [`Target::block`]'s additions, for blocks `di` × `dj` with column offset `oj` in H;
    /// `D > 0` is both sizes as a literal.
    #[inline(always)]
    fn add_block<const D: usize>(
        &mut self,
        jtj: impl Fn(usize, usize) -> f64,
        (rs, cs): (Slot, Slot),
        (di, dj, oj): (usize, usize, usize),
        place: Place,
        base: usize,
    ) {
        let (di, dj) = if D > 0 { (D, D) } else { (di, dj) };
        for k in 0..dj {
            let c = cs.col() + k;
            // A diagonal block stores rows k.. of its column k; an off-diagonal one all of its
            // rows, after the column's diagonal part and the blocks above it; a split one is a
            // dense block of its own.
            let (first, dst) = match place {
                Place::Diagonal => {
                    let start = self.col_ptr[oj + k];
                    (k, &mut self.values[start..start + di - k])
                }
                Place::Columns => {
                    let start = self.col_ptr[oj + k] + (dj - k) + base;
                    (0, &mut self.values[start..start + di])
                }
                Place::Split => {
                    let start = base + k * di;
                    (0, &mut self.split[start..start + di])
                }
                Place::Dropped => {
                    let start = base + k * di;
                    (0, &mut self.weak[start..start + di])
                }
            };
            for (i, v) in dst.iter_mut().enumerate() {
                *v += jtj(rs.col() + first + i, c);
            }
        }
    }
}

/// Evaluates, whitens and robustifies one factor; returns (ρ(s), s).
fn evaluate_one(
    id: usize,
    entry: &Entry,
    vars: &[&dyn Variable],
    r: &mut [f64],
    j: Option<&mut [f64]>,
    mode: RobustMode,
) -> Result<(f64, f64), Error> {
    let factor: &dyn Factor = entry.factor.as_ref();
    let non_finite = |what| Error::NonFinite {
        factor: id,
        name: factor.name(),
        keys: factor.keys().to_vec(),
        what,
    };
    let has_j = j.is_some();
    let mut j = j;
    factor.evaluate(vars, r, j.as_deref_mut())?;
    if !r.iter().all(|v| v.is_finite()) {
        return Err(non_finite("residual"));
    }
    if has_j
        && !j
            .as_deref()
            .is_some_and(|j| j.iter().all(|v| v.is_finite()))
    {
        return Err(non_finite("Jacobian"));
    }
    entry.noise.whiten(r);
    if let Some(j) = j.as_deref_mut() {
        entry.noise.whiten_jacobian(j);
    }
    let s: f64 = r.iter().map(|v| v * v).sum();
    let rho = match &entry.kernel {
        Some(kernel) => robustify(kernel.as_ref(), mode, r, j),
        None => s,
    };
    Ok((rho, s))
}
