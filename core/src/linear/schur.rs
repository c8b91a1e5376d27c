//! Schur complement solvers: eliminate a set of mutually unconnected variable blocks (points
//! in bundle adjustment, landmarks in SLAM) and solve the reduced system of the rest.
//!
//! Order the unknowns as (y, z), y the blocks that stay and z the eliminated ones, and write
//! the damped system as
//!
//! ```text
//! [ A  W ] [x_y]   [b_y]
//! [ Wᵀ C ] [x_z] = [b_z]
//! ```
//!
//! with C block diagonal because no two eliminated blocks share an entry of H. Then
//! (Triggs, McLauchlan, Hartley & Fitzgibbon 2000, "Bundle adjustment — a modern synthesis",
//! §6.1; Agarwal, Snavely, Seitz & Szeliski 2010, "Bundle adjustment in the large", §3)
//!
//! S x_y = b_y − W C⁻¹ b_z with S = A − W C⁻¹ Wᵀ, and x_z = C⁻¹ (b_z − Wᵀ x_y).
//!
//! Each eliminated block's C_e is factorised C_e = L Lᵀ once per solve and its couplings W_e
//! are replaced by Y_e = W_e L⁻ᵀ, so that W_e C_e⁻¹ W_eᵀ = Y_e Y_eᵀ and both substitutions
//! need only L. The damping is the diagonal the optimiser passes: its entries of the
//! eliminated blocks go into C, the others into A, so the step is exactly that of the full
//! damped system.

use super::cholesky::{check_columns, check_damping, check_rhs};
use super::pcg::{
    CgOutcome, CgWork, backward_substitute, cholesky_in_place, cholesky_solve, conjugate_gradients,
    forward_substitute,
};
use super::{BlockPattern, SparseSystem};
use super::{DenseCholesky, JacobianSystem, LinearSolver, LinearSolverError, SparseCholesky};

/// Which variable blocks (the blocks of [`SparseSystem::block_offsets`]) a Schur solver
/// eliminates.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum SchurOrdering {
    /// Every block whose neighbours in H all have a larger dimension: the points of bundle
    /// adjustment (3) next to cameras (6 or 9), the landmarks of SLAM next to poses. No two
    /// such blocks can be neighbours, so the set is independent by construction. With no such
    /// block nothing is eliminated and the solver factorises H itself.
    #[default]
    Auto,
    /// These block indices, which must be pairwise unconnected in H
    /// ([`LinearSolverError::Invalid`] otherwise, from `analyze`).
    /// [`Problem::block_indices`](crate::Problem::block_indices) gives the index of a key.
    Blocks(Vec<usize>),
}

/// One eliminated block.
#[derive(Clone, Copy, Debug)]
struct Eliminated {
    /// Its first scalar in H.
    start: usize,
    dim: usize,
    /// Start of its C (dim × dim, column-major) in `Elimination::c`.
    c_off: usize,
    /// Its couplings: `couplings[first..last]`, sorted by kept block.
    couplings: (usize, usize),
    /// Its place in the W of all eliminated blocks (its couplings' blocks one after the
    /// other): the numbering of the couplings' `w_off`; no such buffer is kept.
    w_range: (usize, usize),
    /// Its runs of W: `w_runs[first..last]` and `split_runs[first..last]`.
    w_runs: (usize, usize),
    split_runs: (usize, usize),
}

/// A block of W: the entries between a kept block and an eliminated one.
#[derive(Clone, Copy, Debug)]
struct Coupling {
    /// The kept block, numbered among the kept blocks.
    kept: usize,
    /// Start of its W (dim(kept) × dim(eliminated), column-major) in the W of all
    /// eliminated blocks (see [`Eliminated::w_range`]).
    w_off: usize,
}

/// An entry of A: (reduced row, reduced column, index in H's values).
type KeptEntry = (usize, usize, usize);

/// `len` entries of H's values (or of its split values) from `src` on, that go to `c`, or to
/// the W of all eliminated blocks (numbered as [`Eliminated::w_range`]), from `dst` on, of the
/// eliminated block `owner`.
#[derive(Clone, Copy, Debug)]
struct Run {
    src: usize,
    dst: usize,
    len: usize,
    owner: usize,
}

/// Appends the `len` entries from `src` on of H's values (or of its split values), bound for
/// slots `dst..` of eliminated block `owner`'s part of `c` or of W (see [`Run`]), to `runs`: it
/// extends the last run when they follow it in both.
fn push_run(runs: &mut Vec<Run>, (src, dst, len): (usize, usize, usize), owner: usize) {
    if let Some(last) = runs.last_mut()
        && last.owner == owner
        && last.src + last.len == src
        && last.dst + last.len == dst
    {
        last.len += len;
        return;
    }
    runs.push(Run {
        src,
        dst,
        len,
        owner,
    });
}

/// The partition of H into A, W and C for a set of eliminated blocks, built once per pattern,
/// and the numeric buffers it fills on every solve.
#[derive(Clone, Debug, Default)]
struct Elimination {
    n: usize,
    /// Scalar of H → its index in the reduced system, `usize::MAX` for an eliminated one.
    reduced_index: Vec<usize>,
    /// Reduced block offsets (the kept blocks, in H's order).
    kept_offsets: Vec<usize>,
    /// Reduced scalar → its kept block.
    kept_block: Vec<usize>,
    eliminated: Vec<Eliminated>,
    couplings: Vec<Coupling>,
    /// The length of H's values the pattern was analysed for.
    h_len: usize,
    /// Where the entries of C sit in H: runs of entries consecutive in H's values and in `c`
    /// alike.
    c_runs: Vec<Run>,
    /// The same for the W in H's compressed columns, sorted by their place in an eliminated
    /// block's W (so each block's are together). A point's column in H holds its rows of C
    /// and then one run per camera that sees it, so the runs are ten times fewer than the
    /// entries.
    w_runs: Vec<Run>,
    /// The same for the W in H's split blocks ([`SparseSystem::split`]), whose `src` index
    /// the split values: one run per eliminated block, which is then read in place.
    split_runs: Vec<Run>,
    /// The length of H's split values the pattern was analysed for.
    split_len: usize,
    /// Whether the runs fill every entry of `c` and of every W, so nothing needs zeroing.
    runs_cover: bool,
    /// The entries of A, row ≥ column.
    kept_entries: Vec<KeptEntry>,
    /// The eliminated blocks' C, then their Cholesky factors L.
    c: Vec<f64>,
    /// L⁻¹ b_z of the current solve, the eliminated blocks one after the other.
    z: Vec<f64>,
    /// Start of each eliminated block in `z`.
    z_off: Vec<usize>,
}

/// The stored entries of `h`'s lower triangle: (row, column, index in its values).
fn stored_entries(h: &SparseSystem) -> impl Iterator<Item = (usize, usize, usize)> + '_ {
    (0..h.n).flat_map(move |j| (h.col_ptr[j]..h.col_ptr[j + 1]).map(move |p| (h.row_idx[p], j, p)))
}

/// Checks the invariants documented on [`super::SplitBlocks`] against `h`'s blocks.
fn check_split(h: &SparseSystem, blocks: &Blocks) -> Result<(), LinearSolverError> {
    let split = &h.split;
    let invalid = |msg: String| Err(LinearSolverError::Invalid(format!("split blocks: {msg}")));
    if split.is_empty() {
        return if split.partners.is_empty() && split.values.is_empty() {
            Ok(())
        } else {
            invalid("couplings without split blocks".into())
        };
    }
    let nb = blocks.count();
    if split.blocks.windows(2).any(|w| w[0] >= w[1]) || split.blocks.last() >= Some(&nb) {
        return invalid(format!("the blocks must increase and be below {nb}"));
    }
    let couplings = split.partners.len();
    if split.ptr.len() != split.blocks.len() + 1
        || split.ptr.first() != Some(&0)
        || split.ptr.last() != Some(&couplings)
        || split.ptr.windows(2).any(|w| w[0] > w[1])
    {
        return invalid("ptr must rise from 0 to the number of couplings".into());
    }
    if split.starts.len() != couplings + 1
        || split.starts.first() != Some(&0)
        || split.starts.last() != Some(&split.values.len())
    {
        return invalid("starts must run from 0 to the length of values".into());
    }
    for (k, &e) in split.blocks.iter().enumerate() {
        let partners = &split.partners[split.ptr[k]..split.ptr[k + 1]];
        if partners.windows(2).any(|w| w[0] >= w[1]) || partners.iter().any(|&p| p >= nb || p == e)
        {
            return invalid(format!(
                "the partners of block {e} must increase, be below {nb} and differ from it"
            ));
        }
        for c in split.ptr[k]..split.ptr[k + 1] {
            let len = split.starts[c + 1].checked_sub(split.starts[c]);
            if len != Some(blocks.dim(split.partners[c]) * blocks.dim(e)) {
                return invalid(format!(
                    "coupling {c} of block {e} must hold dim(partner) × dim(block) values"
                ));
            }
        }
    }
    Ok(())
}

/// H's variable blocks: their scalar offsets and each scalar's block.
struct Blocks {
    offsets: Vec<usize>,
    block_of: Vec<usize>,
}

impl Blocks {
    /// The blocks of `h` (one per scalar when it has no block offsets).
    fn of(h: &SparseSystem) -> Result<Self, LinearSolverError> {
        let n = h.n;
        let offsets: Vec<usize> = if h.block_offsets.is_empty() {
            (0..=n).collect()
        } else {
            h.block_offsets.clone()
        };
        let valid = offsets.first() == Some(&0)
            && offsets.last() == Some(&n)
            && offsets.windows(2).all(|w| w[0] < w[1]);
        if !valid && n > 0 {
            return Err(LinearSolverError::Invalid(
                "block_offsets must increase strictly from 0 to n".into(),
            ));
        }
        let mut block_of = vec![0; n];
        for (b, w) in offsets.windows(2).enumerate() {
            block_of[w[0]..w[1]].fill(b);
        }
        Ok(Self { offsets, block_of })
    }

    fn count(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    fn dim(&self, b: usize) -> usize {
        self.offsets[b + 1] - self.offsets[b]
    }

    /// Which blocks `ordering` eliminates (see [`eliminated_blocks`]), from the entries of
    /// `h`'s compressed columns and its split blocks.
    fn to_eliminate(
        &self,
        h: &SparseSystem,
        ordering: &SchurOrdering,
    ) -> Result<Vec<bool>, LinearSolverError> {
        let dims: Vec<usize> = (0..self.count()).map(|b| self.dim(b)).collect();
        let stored = stored_entries(h).map(|(i, j, _)| (self.block_of[i], self.block_of[j]));
        let split = h.split.couplings().map(|(e, p, _)| (e, p));
        eliminated_blocks(&dims, stored.chain(split), ordering)
    }
}

/// Which of the blocks of dimensions `dims` `ordering` eliminates, `edges` the pairs of
/// blocks that share an entry of H (pairs of a block with itself are ignored): for
/// [`SchurOrdering::Auto`], every block smaller than all of its neighbours.
fn eliminated_blocks(
    dims: &[usize],
    edges: impl Iterator<Item = (usize, usize)>,
    ordering: &SchurOrdering,
) -> Result<Vec<bool>, LinearSolverError> {
    let nb = dims.len();
    let mut eliminate = vec![false; nb];
    match ordering {
        SchurOrdering::Auto => {
            let mut smallest_neighbour = vec![usize::MAX; nb];
            for (bi, bj) in edges {
                if bi != bj {
                    smallest_neighbour[bi] = smallest_neighbour[bi].min(dims[bj]);
                    smallest_neighbour[bj] = smallest_neighbour[bj].min(dims[bi]);
                }
            }
            for b in 0..nb {
                eliminate[b] = smallest_neighbour[b] > dims[b];
            }
        }
        SchurOrdering::Blocks(blocks) => {
            for &b in blocks {
                if b >= nb {
                    return Err(LinearSolverError::Invalid(format!(
                        "block {b} to eliminate is outside the system's {nb} blocks"
                    )));
                }
                if std::mem::replace(&mut eliminate[b], true) {
                    return Err(LinearSolverError::Invalid(format!(
                        "block {b} is listed twice for elimination"
                    )));
                }
            }
        }
    }
    Ok(eliminate)
}

/// The blocks a Schur solver with `ordering` eliminates in a problem of block structure
/// `pattern`: [`LinearSolver::split_blocks`] of the three, so that the couplings W of the
/// eliminated blocks are stored as dense blocks outside H's compressed columns. An ordering
/// that is invalid for the pattern splits nothing, and `analyze` reports it.
fn split_for(ordering: &SchurOrdering, pattern: &BlockPattern<'_>) -> Vec<usize> {
    let edges = pattern
        .below
        .iter()
        .enumerate()
        .flat_map(|(b, rows)| rows.iter().map(move |&a| (a, b)));
    match eliminated_blocks(pattern.dims, edges, ordering) {
        Ok(eliminate) => (0..eliminate.len()).filter(|&b| eliminate[b]).collect(),
        Err(_) => Vec::new(),
    }
}

/// Where H's entries go: runs into C, runs of W from the compressed columns and from the
/// split blocks, and the entries of A.
struct Destinations {
    c_runs: Vec<Run>,
    w_runs: Vec<Run>,
    split_runs: Vec<Run>,
    kept_entries: Vec<KeptEntry>,
}

/// The kept blocks numbered in the reduced system and the eliminated ones in C.
struct Numbering {
    /// Scalar of H → its reduced index (`usize::MAX` if eliminated).
    reduced_index: Vec<usize>,
    kept_offsets: Vec<usize>,
    /// Block → its number among the kept blocks (`usize::MAX` if eliminated).
    kept_block: Vec<usize>,
    eliminated: Vec<Eliminated>,
    /// Block → its number among the eliminated blocks (`usize::MAX` if kept).
    elim_index: Vec<usize>,
    c_len: usize,
}

impl Numbering {
    /// Numbers the kept scalars in H's order, so the reduced system keeps H's lower triangle
    /// as its lower triangle.
    fn new(blocks: &Blocks, eliminate: &[bool]) -> Self {
        let nb = blocks.count();
        let mut out = Self {
            reduced_index: vec![usize::MAX; blocks.block_of.len()],
            kept_offsets: vec![0],
            kept_block: vec![usize::MAX; nb],
            eliminated: Vec::new(),
            elim_index: vec![usize::MAX; nb],
            c_len: 0,
        };
        let mut next = 0;
        for (b, &gone) in eliminate.iter().enumerate() {
            let (start, dim) = (blocks.offsets[b], blocks.dim(b));
            if gone {
                out.elim_index[b] = out.eliminated.len();
                out.eliminated.push(Eliminated {
                    start,
                    dim,
                    c_off: out.c_len,
                    couplings: (0, 0),
                    w_range: (0, 0),
                    w_runs: (0, 0),
                    split_runs: (0, 0),
                });
                out.c_len += dim * dim;
            } else {
                out.kept_block[b] = out.kept_offsets.len() - 1;
                for (s, r) in out.reduced_index[start..start + dim].iter_mut().enumerate() {
                    *r = next + s;
                }
                next += dim;
                out.kept_offsets.push(next);
            }
        }
        out
    }

    /// The W blocks, each eliminated block's sorted by kept block, and the length of W; an
    /// error if two eliminated blocks are connected.
    fn couplings(
        &mut self,
        h: &SparseSystem,
        blocks: &Blocks,
        eliminate: &[bool],
    ) -> Result<(Vec<Coupling>, usize), LinearSolverError> {
        let mut pairs = Vec::new();
        for (i, j, _) in stored_entries(h) {
            let (bi, bj) = (blocks.block_of[i], blocks.block_of[j]);
            match (eliminate[bi], eliminate[bj]) {
                (true, true) if bi != bj => {
                    return Err(LinearSolverError::Invalid(format!(
                        "blocks {bj} and {bi} are both eliminated but share an entry of H \
                         (row {i}, column {j}); the eliminated blocks must be unconnected"
                    )));
                }
                (true, false) => pairs.push((self.elim_index[bi], self.kept_block[bj])),
                (false, true) => pairs.push((self.elim_index[bj], self.kept_block[bi])),
                _ => continue,
            }
            // A block's entries are consecutive rows of a column: keep one per run, not
            // one per entry of W (the pairs were most of the analysis' memory).
            let n = pairs.len();
            if n >= 2 && pairs[n - 1] == pairs[n - 2] {
                pairs.pop();
            }
        }
        for (e, p, _) in h.split.couplings() {
            match (eliminate[e], eliminate[p]) {
                (true, false) => pairs.push((self.elim_index[e], self.kept_block[p])),
                (false, _) => {
                    return Err(LinearSolverError::Invalid(format!(
                        "block {e} is split (SparseSystem::split) but not eliminated"
                    )));
                }
                (true, true) => {
                    return Err(LinearSolverError::Invalid(format!(
                        "blocks {e} and {p} are both eliminated but share a split block of H; \
                         the eliminated blocks must be unconnected"
                    )));
                }
            }
        }
        pairs.sort_unstable();
        pairs.dedup();
        let mut couplings = Vec::with_capacity(pairs.len());
        let mut w_len = 0;
        let mut k = 0;
        for (e, block) in self.eliminated.iter_mut().enumerate() {
            let first = couplings.len();
            while k < pairs.len() && pairs[k].0 == e {
                let kept = pairs[k].1;
                couplings.push(Coupling { kept, w_off: w_len });
                w_len += (self.kept_offsets[kept + 1] - self.kept_offsets[kept]) * block.dim;
                k += 1;
            }
            block.couplings = (first, couplings.len());
            block.w_range = (couplings.get(first).map_or(w_len, |c| c.w_off), w_len);
        }
        Ok((couplings, w_len))
    }

    /// Where H's entries of C and W go (see [`Elimination::runs`]), and the entries of A.
    fn destinations(
        &self,
        h: &SparseSystem,
        blocks: &Blocks,
        eliminate: &[bool],
        couplings: &[Coupling],
    ) -> Destinations {
        let coupling_of = |e: usize, kept: usize| {
            let (first, last) = self.eliminated[e].couplings;
            let found = couplings[first..last].partition_point(|c| c.kept < kept);
            couplings[first + found]
        };
        let (mut c_runs, mut w_runs) = (Vec::new(), Vec::new());
        let mut kept_entries = Vec::new();
        for (i, j, p) in stored_entries(h) {
            let (bi, bj) = (blocks.block_of[i], blocks.block_of[j]);
            let (li, lj) = (i - blocks.offsets[bi], j - blocks.offsets[bj]);
            match (eliminate[bi], eliminate[bj]) {
                (true, true) => {
                    let e = &self.eliminated[self.elim_index[bi]];
                    push_run(
                        &mut c_runs,
                        (p, e.c_off + lj * e.dim + li, 1),
                        self.elim_index[bi],
                    );
                }
                (false, true) => {
                    let (e, kept) = (self.elim_index[bj], self.kept_block[bi]);
                    let c = coupling_of(e, kept);
                    push_run(&mut w_runs, (p, c.w_off + lj * blocks.dim(bi) + li, 1), e);
                }
                (true, false) => {
                    let (e, kept) = (self.elim_index[bi], self.kept_block[bj]);
                    let c = coupling_of(e, kept);
                    push_run(&mut w_runs, (p, c.w_off + li * blocks.dim(bj) + lj, 1), e);
                }
                (false, false) => {
                    kept_entries.push((self.reduced_index[i], self.reduced_index[j], p));
                }
            }
        }
        w_runs.sort_unstable_by_key(|r| r.dst);
        c_runs.shrink_to_fit();
        w_runs.shrink_to_fit();
        // The split blocks follow their partners in increasing order, as the couplings do,
        // so an eliminated block's couplings merge into one run.
        let mut split_runs = Vec::new();
        for (k, &b) in h.split.blocks.iter().enumerate() {
            let e = self.elim_index[b];
            for c in h.split.ptr[k]..h.split.ptr[k + 1] {
                let (start, end) = (h.split.starts[c], h.split.starts[c + 1]);
                let coupling = coupling_of(e, self.kept_block[h.split.partners[c]]);
                push_run(&mut split_runs, (start, coupling.w_off, end - start), e);
            }
        }
        split_runs.sort_unstable_by_key(|r| r.dst);
        Destinations {
            c_runs,
            w_runs,
            split_runs,
            kept_entries,
        }
    }
}

impl Elimination {
    /// Partitions the pattern of `h` for `ordering`.
    fn new(h: &SparseSystem, ordering: &SchurOrdering) -> Result<Self, LinearSolverError> {
        check_columns(h)?;
        let blocks = Blocks::of(h)?;
        check_split(h, &blocks)?;
        let eliminate = blocks.to_eliminate(h, ordering)?;
        let mut numbering = Numbering::new(&blocks, &eliminate);
        let (couplings, w_len) = numbering.couplings(h, &blocks, &eliminate)?;
        let Destinations {
            c_runs,
            w_runs,
            split_runs,
            kept_entries,
        } = numbering.destinations(h, &blocks, &eliminate, &couplings);
        let range_of = |runs: &[Run], (first, last): (usize, usize)| {
            (
                runs.partition_point(|r| r.dst < first),
                runs.partition_point(|r| r.dst < last),
            )
        };
        for e in &mut numbering.eliminated {
            e.w_runs = range_of(&w_runs, e.w_range);
            e.split_runs = range_of(&split_runs, e.w_range);
        }
        // Every entry of C lies in H's lower triangle or mirrors one there; only the stored
        // ones are copied, so C is filled when its lower triangles are.
        let c_stored: usize = numbering
            .eliminated
            .iter()
            .map(|e| e.dim * (e.dim + 1) / 2)
            .sum();
        let stored = |runs: &[Run]| runs.iter().map(|r| r.len).sum::<usize>();
        let runs_cover =
            stored(&c_runs) == c_stored && stored(&w_runs) + stored(&split_runs) == w_len;
        let Numbering {
            reduced_index,
            kept_offsets,
            eliminated,
            c_len,
            ..
        } = numbering;
        let reduced = kept_offsets.last().copied().unwrap_or(0);
        let mut kept_of_reduced = vec![0; reduced];
        for k in 0..kept_offsets.len() - 1 {
            kept_of_reduced[kept_offsets[k]..kept_offsets[k + 1]].fill(k);
        }
        let mut z_off = Vec::with_capacity(eliminated.len());
        let mut z_len = 0;
        for e in &eliminated {
            z_off.push(z_len);
            z_len += e.dim;
        }
        Ok(Self {
            n: h.n,
            reduced_index,
            kept_offsets,
            kept_block: kept_of_reduced,
            eliminated,
            couplings,
            h_len: h.values.len(),
            c_runs,
            w_runs,
            split_runs,
            split_len: h.split.values.len(),
            runs_cover,
            kept_entries,
            c: vec![0.0; c_len],
            z: vec![0.0; z_len],
            z_off,
        })
    }

    /// The dimension of the reduced system.
    fn reduced_dim(&self) -> usize {
        self.kept_offsets.last().copied().unwrap_or(0)
    }

    /// The column of H of reduced column `r` (for error messages).
    fn original_column(&self, r: usize) -> usize {
        self.reduced_index.iter().position(|&k| k == r).unwrap_or(r)
    }

    /// The rows of kept block `k` in the reduced system.
    fn kept_range(&self, k: usize) -> std::ops::Range<usize> {
        self.kept_offsets[k]..self.kept_offsets[k + 1]
    }

    /// Fills C (damped) from `h`, factorises every C_e = L Lᵀ and computes L⁻¹ b_z.
    fn factorize(
        &mut self,
        h: &SparseSystem,
        damping: &[f64],
        rhs: &[f64],
    ) -> Result<(), LinearSolverError> {
        if h.n != self.n || h.values.len() != self.h_len || h.split.values.len() != self.split_len {
            return Err(LinearSolverError::Invalid(
                "the system's pattern differs from the analysed one; call analyze again".into(),
            ));
        }
        check_damping(h.n, damping)?;
        // Zeroed first when a pattern leaves parts of a block out: the buffer holds the
        // previous solve's factors.
        if !self.runs_cover {
            self.c.fill(0.0);
        }
        for r in &self.c_runs {
            self.c[r.dst..r.dst + r.len].copy_from_slice(&h.values[r.src..r.src + r.len]);
        }
        for (e, block) in self.eliminated.iter().enumerate() {
            let s = block.dim;
            let l = &mut self.c[block.c_off..block.c_off + s * s];
            if !damping.is_empty() {
                for k in 0..s {
                    l[k * s + k] += damping[block.start + k];
                }
            }
            cholesky_in_place(l, s).map_err(|k| LinearSolverError::NotPositiveDefinite {
                column: block.start + k,
            })?;
            let z = &mut self.z[self.z_off[e]..self.z_off[e] + s];
            z.copy_from_slice(&rhs[block.start..block.start + s]);
            forward_substitute(l, s, z);
        }
        Ok(())
    }

    /// Eliminated block `e`'s W blocks, its couplings' one after the other, gathered from H
    /// by its runs into `out`.
    fn gather_w(&self, h: &SparseSystem, e: usize, out: &mut [f64]) {
        let block = &self.eliminated[e];
        let base = block.w_range.0;
        if !self.runs_cover {
            out.fill(0.0);
        }
        for r in &self.w_runs[block.w_runs.0..block.w_runs.1] {
            copy_run(
                &mut out[r.dst - base..r.dst - base + r.len],
                &h.values[r.src..r.src + r.len],
            );
        }
        for r in &self.split_runs[block.split_runs.0..block.split_runs.1] {
            out[r.dst - base..r.dst - base + r.len]
                .copy_from_slice(&h.split.values[r.src..r.src + r.len]);
        }
    }

    /// Eliminated block `e`'s W blocks as [`gather_w`](Self::gather_w) lays them out: read
    /// in place when they are one split run (bundle adjustment through the optimiser), else
    /// gathered into `scratch`.
    fn block_w<'a>(&self, h: &'a SparseSystem, e: usize, scratch: &'a mut Vec<f64>) -> &'a [f64] {
        let block = &self.eliminated[e];
        let (first, last) = block.w_range;
        if let [r] = &self.split_runs[block.split_runs.0..block.split_runs.1]
            && block.w_runs.0 == block.w_runs.1
            && r.len == last - first
        {
            return &h.split.values[r.src..r.src + r.len];
        }
        scratch.clear();
        scratch.resize(last - first, 0.0);
        self.gather_w(h, e, scratch);
        scratch
    }

    /// Eliminated block `e`'s Y blocks Y = W L⁻ᵀ, its couplings' one after the other, into
    /// `out`: W gathered from H, then the triangular solves.
    fn make_y(&self, h: &SparseSystem, e: usize, out: &mut [f64]) {
        self.gather_w(h, e, out);
        let block = &self.eliminated[e];
        let base = block.w_range.0;
        let s = block.dim;
        let l = &self.c[block.c_off..block.c_off + s * s];
        for c in &self.couplings[block.couplings.0..block.couplings.1] {
            let dk = self.kept_offsets[c.kept + 1] - self.kept_offsets[c.kept];
            let w = &mut out[c.w_off - base..c.w_off - base + dk * s];
            // Literal sizes as in `ReducedSystem::assemble`.
            match (dk, s) {
                (9, 3) => solve_right(w, l, (9, 3)),
                (6, 3) => solve_right(w, l, (6, 3)),
                (3, 2) => solve_right(w, l, (3, 2)),
                dims => solve_right(w, l, dims),
            }
        }
    }

    /// Eliminated block `e`'s Y blocks (as [`make_y`](Self::make_y) lays them out), made
    /// from `h` into `scratch`.
    fn block_y<'a>(&self, h: &SparseSystem, e: usize, scratch: &'a mut Vec<f64>) -> &'a [f64] {
        let (first, last) = self.eliminated[e].w_range;
        scratch.clear();
        scratch.resize(last - first, 0.0);
        self.make_y(h, e, scratch);
        scratch
    }

    /// The eliminated blocks with their factors and couplings.
    fn blocks(&self) -> impl Iterator<Item = (usize, &[f64], &[Coupling])> + '_ {
        self.eliminated.iter().enumerate().map(|(e, b)| {
            (
                e,
                &self.c[b.c_off..b.c_off + b.dim * b.dim],
                &self.couplings[b.couplings.0..b.couplings.1],
            )
        })
    }

    /// The Y block of coupling `c` of eliminated block `e` (of dimension `s`) within that
    /// block's `ys` from [`block_y`](Self::block_y), with its rows.
    fn y<'a>(&self, ys: &'a [f64], e: usize, c: &Coupling, s: usize) -> (&'a [f64], usize) {
        let dk = self.kept_offsets[c.kept + 1] - self.kept_offsets[c.kept];
        let at = c.w_off - self.eliminated[e].w_range.0;
        (&ys[at..at + dk * s], dk)
    }

    /// The reduced right-hand side b_y − W C⁻¹ b_z = b_y − Σ_e Y_e (L⁻¹ b_z,e).
    fn reduced_rhs(&self, h: &SparseSystem, rhs: &[f64], out: &mut [f64], scratch: &mut Vec<f64>) {
        self.kept_rhs(rhs, out);
        for e in 0..self.eliminated.len() {
            let ys = self.block_y(h, e, scratch);
            self.subtract_block_rhs(e, ys, out);
        }
    }

    /// out ← b_y, the kept entries of `rhs`.
    fn kept_rhs(&self, rhs: &[f64], out: &mut [f64]) {
        for (i, &r) in self.reduced_index.iter().enumerate() {
            if r != usize::MAX {
                out[r] = rhs[i];
            }
        }
    }

    /// The reduced right-hand side's term of eliminated block `e`, out −= Y_e (L⁻¹ b_z,e),
    /// with its Y blocks `ys`.
    #[inline(always)]
    fn subtract_block_rhs(&self, e: usize, ys: &[f64], out: &mut [f64]) {
        let block = &self.eliminated[e];
        let s = block.dim;
        let z = &self.z[self.z_off[e]..self.z_off[e] + s];
        for c in &self.couplings[block.couplings.0..block.couplings.1] {
            let (y, dk) = self.y(ys, e, c, s);
            let out = &mut out[self.kept_range(c.kept)];
            for (t, zt) in z.iter().enumerate() {
                for (o, yv) in out.iter_mut().zip(&y[t * dk..(t + 1) * dk]) {
                    *o -= yv * zt;
                }
            }
        }
    }

    /// x_z = L⁻ᵀ (L⁻¹ b_z − Σ Yᵀ x_y), and x_y copied into H's numbering.
    fn back_substitute(
        &self,
        h: &SparseSystem,
        reduced: &[f64],
        x: &mut [f64],
        scratch: &mut Vec<f64>,
    ) {
        for (i, &r) in self.reduced_index.iter().enumerate() {
            if r != usize::MAX {
                x[i] = reduced[r];
            }
        }
        for (e, l, couplings) in self.blocks() {
            let block = &self.eliminated[e];
            let s = block.dim;
            let out = &mut x[block.start..block.start + s];
            // Wᵀ x_y is read from H's W and L⁻¹ applied once, instead of a triangular solve
            // per coupling to make Y.
            let ws = self.block_w(h, e, scratch);
            out.fill(0.0);
            for c in couplings {
                let (w, dk) = self.y(ws, e, c, s);
                let xk = &reduced[self.kept_range(c.kept)];
                for (t, o) in out.iter_mut().enumerate() {
                    *o += dot(&w[t * dk..(t + 1) * dk], xk);
                }
            }
            forward_substitute(l, s, out);
            for (o, z) in out
                .iter_mut()
                .zip(&self.z[self.z_off[e]..self.z_off[e] + s])
            {
                *o = z - *o;
            }
            backward_substitute(l, s, out);
        }
    }

    /// y ← y − Σ_e W_e C_e⁻¹ W_eᵀ x: the Schur term applied to the reduced vector x, with
    /// W read from H and C_e⁻¹ applied to a vector of the block's size by its factor
    /// (`t` and `scratch` are scratch): no copy of W or Y is kept between products.
    fn subtract_schur_product(
        &self,
        h: &SparseSystem,
        x: &[f64],
        y: &mut [f64],
        (t, scratch): (&mut Vec<f64>, &mut Vec<f64>),
    ) {
        for (e, l, couplings) in self.blocks() {
            let s = self.eliminated[e].dim;
            t.clear();
            t.resize(s, 0.0);
            let ws = self.block_w(h, e, scratch);
            for c in couplings {
                let (wb, dk) = self.y(ws, e, c, s);
                let xb = &x[self.kept_range(c.kept)];
                for (j, tj) in t.iter_mut().enumerate() {
                    *tj += dot(&wb[j * dk..(j + 1) * dk], xb);
                }
            }
            // Literal sizes (bundle adjustment's points, planar landmarks) unroll the
            // inlined substitutions: a call per block and product was a sixth of a solve.
            match s {
                3 => cholesky_solve(l, 3, t),
                2 => cholesky_solve(l, 2, t),
                s => cholesky_solve(l, s, t),
            }
            for c in couplings {
                let (ya, dk) = self.y(ws, e, c, s);
                let out = &mut y[self.kept_range(c.kept)];
                for (j, tj) in t.iter().enumerate() {
                    for (o, v) in out.iter_mut().zip(&ya[j * dk..(j + 1) * dk]) {
                        *o -= v * tj;
                    }
                }
            }
        }
    }
}

/// `dst` ← `src` for a run of W, a few entries long (a camera's 9 rows in bundle adjustment).
/// `copy_from_slice`, and even a copy of a fixed-size array, became a call to `memmove` per
/// run, 7 % of a Ladybug solve; the addition of 0.0 keeps it an inline vector loop (it
/// changes nothing but the sign of a zero).
#[inline(always)]
fn copy_run(dst: &mut [f64], src: &[f64]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = s + 0.0;
    }
}

/// W ← W L⁻ᵀ for W of dims.0 × dims.1 (column-major) and the s × s factor L of
/// [`cholesky_in_place`]: column j of Y = W L⁻ᵀ is (w_j − Σ_{t<j} L[j, t] y_t) / L[j, j],
/// forward substitution a whole column at a time.
#[inline(always)]
fn solve_right(w: &mut [f64], l: &[f64], (dk, s): (usize, usize)) {
    for j in 0..s {
        let (done, rest) = w.split_at_mut(j * dk);
        let col = &mut rest[..dk];
        for t in 0..j {
            let f = l[t * s + j];
            for (v, y) in col.iter_mut().zip(&done[t * dk..(t + 1) * dk]) {
                *v -= f * y;
            }
        }
        // One division per column instead of one per entry.
        let inv = 1.0 / l[j * s + j];
        col.iter_mut().for_each(|v| *v *= inv);
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The explicit reduced system S in the lower-CSC form of [`SparseSystem`], with where every
/// piece of A and of every Y Yᵀ product lands in it.
#[derive(Debug, Default)]
struct ReducedSystem {
    s: SparseSystem,
    /// Per kept block column b: the row blocks present below the diagonal, sorted, with
    /// their offsets within the column (after the diagonal block).
    rows: Vec<Vec<(usize, usize)>>,
    /// `kept_entries[k]`'s position in `s.values`.
    kept_pos: Vec<usize>,
    /// For every eliminated block and every pair of its couplings (a, b), b ≤ a, in the
    /// order [`assemble`](Self::assemble) visits them: the index of block (a, b)'s entry
    /// (row 0, column 0) in `s.values`, or for a diagonal block that of (0, 0) too; the next
    /// columns follow from the column lengths (see [`subtract_outer`]).
    pair_start: Vec<usize>,
}

impl ReducedSystem {
    /// The pattern of S: every pair of kept blocks when `full` (the dense reduced camera
    /// matrix), else the pairs that share an entry of A or an eliminated block.
    ///
    /// When `full`, S is stored dense: `s.values` is the column-major n × n matrix (its
    /// lower triangle filled), no row index is kept, and `s.col_ptr[j] = j (n + 1)`,
    /// `s.diag[j] = j (n + 1)`, so that entry (i, j), i ≥ j, sits at `col_ptr[j] + i − j`
    /// exactly as in the compressed columns of a full lower triangle, and the assembly is the
    /// same.
    fn new(elim: &Elimination, full: bool) -> Self {
        let nk = elim.kept_offsets.len() - 1;
        let dim = |k: usize| elim.kept_offsets[k + 1] - elim.kept_offsets[k];
        let mut below: Vec<Vec<usize>> = vec![Vec::new(); nk];
        if full {
            for (b, rows) in below.iter_mut().enumerate() {
                rows.extend(b + 1..nk);
            }
        } else {
            for &(i, j, _) in &elim.kept_entries {
                let (a, b) = (elim.kept_block[i], elim.kept_block[j]);
                if a != b {
                    below[b].push(a);
                }
            }
            for (_, _, couplings) in elim.blocks() {
                for (x, ca) in couplings.iter().enumerate() {
                    for cb in &couplings[..x] {
                        below[cb.kept].push(ca.kept);
                    }
                }
            }
            for rows in &mut below {
                rows.sort_unstable();
                rows.dedup();
            }
        }
        let n = elim.reduced_dim();
        let rows = below
            .iter()
            .map(|list| {
                let mut within = 0;
                list.iter()
                    .map(|&a| {
                        let base = within;
                        within += dim(a);
                        (a, base)
                    })
                    .collect()
            })
            .collect();
        let s = if full {
            SparseSystem {
                n,
                col_ptr: (0..=n).map(|j| j * (n + 1)).collect(),
                diag: (0..n).map(|j| j * (n + 1)).collect(),
                values: vec![0.0; n * n],
                block_offsets: elim.kept_offsets.clone(),
                ..Default::default()
            }
        } else {
            Self::sparse_pattern(elim, &below)
        };
        let mut reduced = Self {
            s,
            rows,
            kept_pos: Vec::new(),
            pair_start: Vec::new(),
        };
        reduced.kept_pos = elim
            .kept_entries
            .iter()
            .map(|&(i, j, _)| {
                let (a, b) = (elim.kept_block[i], elim.kept_block[j]);
                let start = reduced.column_start(elim, a, b, j - elim.kept_offsets[b]);
                start + (i - elim.kept_offsets[a])
            })
            .collect();
        let pairs: usize = elim
            .blocks()
            .map(|(_, _, c)| c.len() * (c.len() + 1) / 2)
            .sum();
        let mut pair_start = Vec::with_capacity(pairs);
        for (_, _, couplings) in elim.blocks() {
            for (x, ca) in couplings.iter().enumerate() {
                for cb in &couplings[..=x] {
                    pair_start.push(reduced.column_start(elim, ca.kept, cb.kept, 0));
                }
            }
        }
        reduced.pair_start = pair_start;
        reduced
    }

    /// S in compressed columns for the off-diagonal blocks `below` of each kept block.
    fn sparse_pattern(elim: &Elimination, below: &[Vec<usize>]) -> SparseSystem {
        let dim = |k: usize| elim.kept_offsets[k + 1] - elim.kept_offsets[k];
        // Sized exactly, as H is.
        let nnz: usize = below
            .iter()
            .enumerate()
            .map(|(b, list)| {
                let d = dim(b);
                d * (d + 1) / 2 + d * list.iter().map(|&a| dim(a)).sum::<usize>()
            })
            .sum();
        let n = elim.reduced_dim();
        let mut s = SparseSystem {
            n,
            col_ptr: Vec::with_capacity(n + 1),
            row_idx: Vec::with_capacity(nnz),
            diag: Vec::with_capacity(n),
            block_offsets: elim.kept_offsets.clone(),
            ..Default::default()
        };
        s.col_ptr.push(0);
        for (b, list) in below.iter().enumerate() {
            for c in elim.kept_range(b) {
                s.diag.push(s.row_idx.len());
                s.row_idx.extend(c..elim.kept_offsets[b + 1]);
                for &a in list {
                    s.row_idx.extend(elim.kept_range(a));
                }
                s.col_ptr.push(s.row_idx.len());
            }
        }
        s.values = vec![0.0; s.row_idx.len()];
        s
    }

    /// The index in `s.values` of row 0 of block `a` in local column `c` of block `b`
    /// (a ≥ b; for a = b only rows ≥ c exist).
    fn column_start(&self, elim: &Elimination, a: usize, b: usize, c: usize) -> usize {
        let ptr = self.s.col_ptr[elim.kept_offsets[b] + c];
        if a == b {
            return ptr - c;
        }
        let db = elim.kept_offsets[b + 1] - elim.kept_offsets[b];
        let list = &self.rows[b];
        let at = list.partition_point(|&(r, _)| r < a);
        ptr + (db - c) + list[at].1
    }

    /// S = A + D_y − Σ_e Y_e Y_eᵀ into `s.values`, and the reduced right-hand side
    /// b_y − Σ_e Y_e (L⁻¹ b_z,e) into `rhs_y` (`rhs` is H's), in one pass over the Y blocks
    /// (`scratch` holds one block's).
    fn assemble(
        &mut self,
        (elim, h, damping): (&Elimination, &SparseSystem, &[f64]),
        (rhs, rhs_y): (&[f64], &mut [f64]),
        scratch: &mut Vec<f64>,
    ) {
        elim.kept_rhs(rhs, rhs_y);
        let values = &mut self.s.values;
        values.fill(0.0);
        for (&(_, _, p), &q) in elim.kept_entries.iter().zip(&self.kept_pos) {
            values[q] += h.values[p];
        }
        if !damping.is_empty() {
            for (i, &r) in elim.reduced_index.iter().enumerate() {
                if r != usize::MAX {
                    values[self.s.diag[r]] += damping[i];
                }
            }
        }
        // The kernel is inlined into a function compiled for the machine's widest vectors
        // (AVX2 where present; x86-64's baseline is SSE2), chosen at run time.
        pulp::Arch::new().dispatch(Products {
            reduced: self,
            elim,
            h,
            rhs_y,
            scratch,
        });
    }

    /// S −= Σ_e Y_e Y_eᵀ, the pairs in the order of `pair_start`.
    #[inline(always)]
    fn subtract_products(
        &mut self,
        (elim, h): (&Elimination, &SparseSystem),
        rhs_y: &mut [f64],
        scratch: &mut Vec<f64>,
    ) {
        let mut pair = 0;
        for (e, _, couplings) in elim.blocks() {
            let s = elim.eliminated[e].dim;
            let ys = elim.block_y(h, e, scratch);
            for (x, ca) in couplings.iter().enumerate() {
                let (ya, da) = elim.y(ys, e, ca, s);
                for cb in &couplings[..=x] {
                    let (yb, db) = elim.y(ys, e, cb, s);
                    let start = self.pair_start[pair];
                    pair += 1;
                    let range = elim.kept_range(cb.kept);
                    let col_ptr = &self.s.col_ptr[range.start..=range.end];
                    let diagonal = ca.kept == cb.kept;
                    let values = &mut self.s.values;
                    // Literal sizes for the blocks of bundle adjustment (9- and 6-dimensional
                    // cameras, 3-dimensional points) and of planar landmark SLAM let the
                    // compiler unroll and vectorise the inlined kernel: 35 % of a Ladybug
                    // solve went to this loop with the sizes known only at run time.
                    match (da, db, s) {
                        (9, 9, 3) => {
                            subtract_outer(values, start, col_ptr, ya, yb, (9, 9, 3), diagonal)
                        }
                        (6, 6, 3) => {
                            subtract_outer(values, start, col_ptr, ya, yb, (6, 6, 3), diagonal)
                        }
                        (3, 3, 2) => {
                            subtract_outer(values, start, col_ptr, ya, yb, (3, 3, 2), diagonal)
                        }
                        dims => subtract_outer(values, start, col_ptr, ya, yb, dims, diagonal),
                    }
                }
            }
            elim.subtract_block_rhs(e, ys, rhs_y);
        }
    }
}

/// [`ReducedSystem::subtract_products`] as an operation for [`pulp::Arch::dispatch`], which
/// inlines it into code compiled for the chosen instruction set (a closure's body stays
/// outside, compiled for the baseline).
struct Products<'a> {
    reduced: &'a mut ReducedSystem,
    elim: &'a Elimination,
    h: &'a SparseSystem,
    rhs_y: &'a mut [f64],
    scratch: &'a mut Vec<f64>,
}

impl pulp::WithSimd for Products<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        self.reduced
            .subtract_products((self.elim, self.h), self.rhs_y, self.scratch);
    }
}

/// `values` −= Y_a Y_bᵀ on the block of S whose column 0 starts at `start`, with Y_a of
/// dims.0 × dims.2 and Y_b of dims.1 × dims.2 (column-major) and `col_ptr` S's column
/// pointers of the block's columns (dims.1 + 1 of them); only the lower triangle of a
/// `diagonal` block. Column c of the block is Σ_t Y_a[:, t] Y_b[c, t]. Every column of a block
/// column holds the same rows except that the diagonal block loses one per column, so column
/// c + 1 starts the length of column c minus one after column c, for diagonal and
/// off-diagonal blocks alike.
#[inline(always)]
fn subtract_outer(
    values: &mut [f64],
    mut start: usize,
    col_ptr: &[usize],
    ya: &[f64],
    yb: &[f64],
    (da, db, s): (usize, usize, usize),
    diagonal: bool,
) {
    for c in 0..db {
        let first = if diagonal { c } else { 0 };
        for (r, d) in values[start + first..start + da].iter_mut().enumerate() {
            let mut acc = 0.0;
            for t in 0..s {
                acc += ya[t * da + first + r] * yb[t * db + c];
            }
            *d -= acc;
        }
        start += col_ptr[c + 1] - col_ptr[c] - 1;
    }
}

/// How [`ExplicitSchur`] factorises the reduced system S it assembles.
trait ReducedSolver {
    /// Whether S is stored dense (see [`ReducedSystem::new`]) rather than in compressed
    /// columns.
    const DENSE: bool;
    /// Prepares for S's pattern.
    fn analyze_reduced(&mut self, s: &SparseSystem) -> Result<(), LinearSolverError>;
    /// Solves S x = rhs; S (damped already) may be factorised in place.
    fn solve_reduced(
        &mut self,
        s: &mut SparseSystem,
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError>;
}

/// S is the dense n × n matrix, factorised where it is assembled: no second n × n copy.
impl ReducedSolver for DenseCholesky {
    const DENSE: bool = true;
    fn analyze_reduced(&mut self, s: &SparseSystem) -> Result<(), LinearSolverError> {
        self.prepare(s.n)
    }
    fn solve_reduced(
        &mut self,
        s: &mut SparseSystem,
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        let factored = self.factorize_swapped(&mut s.values);
        let solved = factored.and_then(|()| {
            x.copy_from_slice(rhs);
            self.solve_factored(x, 1)
        });
        self.release(&mut s.values);
        solved
    }
}

impl ReducedSolver for SparseCholesky {
    const DENSE: bool = false;
    fn analyze_reduced(&mut self, s: &SparseSystem) -> Result<(), LinearSolverError> {
        self.analyze(s, None)
    }
    fn solve_reduced(
        &mut self,
        s: &mut SparseSystem,
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        self.solve(s, None, &[], rhs, x)
    }
}

/// The part [`DenseSchur`] and [`SparseSchur`] share: eliminate, assemble S explicitly, solve
/// it with `inner` (analysed once per pattern), back-substitute.
struct ExplicitSchur<S> {
    ordering: SchurOrdering,
    inner: S,
    elim: Elimination,
    reduced: ReducedSystem,
    rhs: Vec<f64>,
    x: Vec<f64>,
    /// One eliminated block's Y blocks at a time.
    scratch: Vec<f64>,
}

impl<S: ReducedSolver> ExplicitSchur<S> {
    fn new(ordering: SchurOrdering, inner: S) -> Self {
        Self {
            ordering,
            inner,
            elim: Elimination::default(),
            reduced: ReducedSystem::default(),
            rhs: Vec::new(),
            x: Vec::new(),
            scratch: Vec::new(),
        }
    }

    fn analyze(&mut self, h: &SparseSystem) -> Result<(), LinearSolverError> {
        self.elim = Elimination::new(h, &self.ordering)?;
        self.reduced = ReducedSystem::new(&self.elim, S::DENSE);
        let nk = self.elim.reduced_dim();
        if nk > 0 {
            self.inner.analyze_reduced(&self.reduced.s)?;
        }
        self.rhs = vec![0.0; nk];
        self.x = vec![0.0; nk];
        Ok(())
    }

    fn solve(
        &mut self,
        h: &SparseSystem,
        damping: &[f64],
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        check_rhs(h.n, rhs, x)?;
        self.elim.factorize(h, damping, rhs)?;
        if !self.x.is_empty() {
            self.reduced.assemble(
                (&self.elim, h, damping),
                (rhs, &mut self.rhs),
                &mut self.scratch,
            );
            // The reduced system carries its damping already, and its pivots are numbered
            // among the kept unknowns: map a failing one back to H's numbering.
            self.inner
                .solve_reduced(&mut self.reduced.s, &self.rhs, &mut self.x)
                .map_err(|e| match e {
                    LinearSolverError::NotPositiveDefinite { column } => {
                        LinearSolverError::NotPositiveDefinite {
                            column: self.elim.original_column(column),
                        }
                    }
                    LinearSolverError::Singular { column } => LinearSolverError::Singular {
                        column: self.elim.original_column(column),
                    },
                    other => other,
                })?;
        }
        self.elim.back_substitute(h, &self.x, x, &mut self.scratch);
        Ok(())
    }
}

/// Defines a Schur solver on [`ExplicitSchur`] with its inner solver.
macro_rules! explicit_schur_solver {
    ($(#[$doc:meta])* $name:ident, $inner:ty, $label:literal) => {
        $(#[$doc])*
        pub struct $name {
            schur: ExplicitSchur<$inner>,
        }

        impl Default for $name {
            /// [`SchurOrdering::Auto`].
            fn default() -> Self {
                Self::new(SchurOrdering::Auto)
            }
        }

        impl std::fmt::Debug for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.debug_struct(stringify!($name))
                    .field("ordering", &self.schur.ordering)
                    .field("eliminated_blocks", &self.schur.elim.eliminated.len())
                    .field("reduced_dim", &self.schur.elim.reduced_dim())
                    .finish_non_exhaustive()
            }
        }

        impl $name {
            /// A solver that eliminates the blocks `ordering` names.
            pub fn new(ordering: SchurOrdering) -> Self {
                Self {
                    schur: ExplicitSchur::new(ordering, <$inner>::default()),
                }
            }

            /// The number of blocks the last analysis eliminated.
            pub fn eliminated_blocks(&self) -> usize {
                self.schur.elim.eliminated.len()
            }

            /// The dimension of the reduced system of the last analysis.
            pub fn reduced_dim(&self) -> usize {
                self.schur.elim.reduced_dim()
            }
        }

        impl LinearSolver for $name {
            fn name(&self) -> &'static str {
                $label
            }

            fn split_blocks(&self, pattern: &BlockPattern<'_>) -> Vec<usize> {
                split_for(&self.schur.ordering, pattern)
            }

            fn analyze(
                &mut self,
                h: &SparseSystem,
                _j: Option<&JacobianSystem>,
            ) -> Result<(), LinearSolverError> {
                self.schur.analyze(h)
            }

            fn solve(
                &mut self,
                h: &SparseSystem,
                _j: Option<&JacobianSystem>,
                damping: &[f64],
                rhs: &[f64],
                x: &mut [f64],
            ) -> Result<(), LinearSolverError> {
                self.schur.solve(h, damping, rhs, x)
            }
        }
    };
}

explicit_schur_solver! {
    /// The Schur complement with the reduced system S stored dense and factorised by dense
    /// Cholesky ([`DenseCholesky`]): Ceres' DENSE_SCHUR, for up to a few hundred cameras,
    /// where S is nearly full anyway. Memory n_y², time n_y³/3 per solve for the reduced
    /// dimension n_y, plus the elimination, linear in the observations.
    DenseSchur,
    DenseCholesky,
    "dense-schur"
}

explicit_schur_solver! {
    /// The Schur complement with the reduced system S stored sparse (the pairs of kept blocks
    /// that share an eliminated block or an entry of H) and factorised by
    /// [`SparseCholesky`]: its AMD ordering and symbolic analysis are computed once per
    /// pattern in `analyze` and every solve refactorises numerically. Ceres' SPARSE_SCHUR, for
    /// many cameras that each see a small part of the scene.
    SparseSchur,
    SparseCholesky,
    "sparse-schur"
}

/// The default cap on conjugate-gradient iterations (Ceres' `max_linear_solver_iterations`).
const DEFAULT_MAX_ITERATIONS: usize = 500;
/// The default relative residual of the reduced system: Ceres' forcing parameter `eta`
/// (0.1) for its truncated-Newton solves. On problem-49-7776 a tolerance of 1e-6 reached
/// a final cost 1e-7 lower in the same 32 LM iterations but took 3–5× the time.
const DEFAULT_TOLERANCE: f64 = 1e-1;

/// Conjugate gradients on the reduced system S x_y = b_y − W C⁻¹ b_z without forming S:
/// each product is S v = (A + D_y) v − Σ_e Y_e (Y_eᵀ v), linear in the observations
/// (Agarwal, Snavely, Seitz & Szeliski 2010, §4, "implicit-schur"), then the eliminated blocks
/// by back-substitution. Ceres' ITERATIVE_SCHUR.
///
/// The preconditioner is Schur-Jacobi (ibid. §5): the block diagonal of S,
/// A_kk + D_k − Σ_e Y_ek Y_ekᵀ for each kept block k, factorised by Cholesky (a block whose
/// factorisation fails falls back to its scalar diagonal).
///
/// It stops at ‖b − S x‖ ≤ `tolerance` · ‖b‖ (default 0.1, Ceres' `eta`) or after `max_iterations`
/// (default 500). As in Ceres, an iterate that has not reached the tolerance is still
/// returned as the step (an inexact Newton step: every conjugate-gradient iterate lowers the
/// quadratic model), so the optimiser's own acceptance test decides; only a breakdown in the
/// first iteration (S not positive definite) is an error,
/// [`LinearSolverError::NotConverged`].
pub struct IterativeSchur {
    ordering: SchurOrdering,
    max_iterations: usize,
    tolerance: f64,
    elim: Elimination,
    /// Per kept block: the Schur-Jacobi block (then its factor), column-major.
    precond: Vec<f64>,
    precond_off: Vec<usize>,
    precond_ok: Vec<bool>,
    inv_diag: Vec<f64>,
    rhs: Vec<f64>,
    x: Vec<f64>,
    work: CgWork,
    last_iterations: usize,
}

impl std::fmt::Debug for IterativeSchur {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IterativeSchur")
            .field("ordering", &self.ordering)
            .field("max_iterations", &self.max_iterations)
            .field("tolerance", &self.tolerance)
            .field("eliminated_blocks", &self.elim.eliminated.len())
            .field("reduced_dim", &self.elim.reduced_dim())
            .finish_non_exhaustive()
    }
}

impl Default for IterativeSchur {
    /// [`SchurOrdering::Auto`].
    fn default() -> Self {
        Self::new(SchurOrdering::Auto)
    }
}

impl IterativeSchur {
    /// A solver that eliminates the blocks `ordering` names, with the default tolerance and
    /// iteration cap.
    pub fn new(ordering: SchurOrdering) -> Self {
        Self {
            ordering,
            max_iterations: DEFAULT_MAX_ITERATIONS,
            tolerance: DEFAULT_TOLERANCE,
            elim: Elimination::default(),
            precond: Vec::new(),
            precond_off: Vec::new(),
            precond_ok: Vec::new(),
            inv_diag: Vec::new(),
            rhs: Vec::new(),
            x: Vec::new(),
            work: CgWork::default(),
            last_iterations: 0,
        }
    }

    /// Sets the maximum number of conjugate-gradient iterations (default 500).
    #[must_use]
    pub fn with_max_iterations(mut self, max_iterations: usize) -> Self {
        self.max_iterations = max_iterations;
        self
    }

    /// Sets the relative residual of the reduced system at which to stop (default 0.1).
    #[must_use]
    pub fn with_tolerance(mut self, tolerance: f64) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// The number of conjugate-gradient iterations of the last solve.
    pub fn last_iterations(&self) -> usize {
        self.last_iterations
    }

    /// The number of blocks the last analysis eliminated.
    pub fn eliminated_blocks(&self) -> usize {
        self.elim.eliminated.len()
    }

    /// The Schur-Jacobi blocks of S, factorised.
    fn build_preconditioner(&mut self, h: &SparseSystem, damping: &[f64]) {
        let elim = &self.elim;
        let nk = elim.kept_offsets.len() - 1;
        self.precond.fill(0.0);
        let kept_block = &elim.kept_block;
        let local = |k: usize, i: usize, j: usize| {
            let (o, d) = (
                elim.kept_offsets[k],
                elim.kept_offsets[k + 1] - elim.kept_offsets[k],
            );
            self.precond_off[k] + (j - o) * d + (i - o)
        };
        for &(i, j, p) in &elim.kept_entries {
            if kept_block[i] == kept_block[j] {
                self.precond[local(kept_block[i], i, j)] += h.values[p];
            }
        }
        if !damping.is_empty() {
            for (i, &r) in elim.reduced_index.iter().enumerate() {
                if r != usize::MAX {
                    self.precond[local(kept_block[r], r, r)] += damping[i];
                }
            }
        }
        let mut scratch = Vec::new();
        for (e, _, couplings) in elim.blocks() {
            let s = elim.eliminated[e].dim;
            let ys = elim.block_y(h, e, &mut scratch);
            for c in couplings {
                let (y, dk) = elim.y(ys, e, c, s);
                let off = self.precond_off[c.kept];
                for col in 0..dk {
                    for row in col..dk {
                        let v: f64 = (0..s).map(|t| y[t * dk + row] * y[t * dk + col]).sum();
                        self.precond[off + col * dk + row] -= v;
                    }
                }
            }
        }
        for k in 0..nk {
            let d = elim.kept_offsets[k + 1] - elim.kept_offsets[k];
            let block = &mut self.precond[self.precond_off[k]..self.precond_off[k] + d * d];
            for (l, inv) in self.inv_diag[elim.kept_range(k)].iter_mut().enumerate() {
                let v = block[l * d + l];
                // Any positive scaling keeps M positive definite; 1 where the diagonal
                // itself is unusable.
                *inv = if v > 0.0 && v.is_finite() {
                    1.0 / v
                } else {
                    1.0
                };
            }
            self.precond_ok[k] = cholesky_in_place(block, d).is_ok();
        }
    }

    /// z = M⁻¹ r with the Schur-Jacobi blocks.
    fn precondition(&self, r: &[f64], z: &mut [f64]) {
        for k in 0..self.elim.kept_offsets.len() - 1 {
            let range = self.elim.kept_range(k);
            let d = range.len();
            let (r, z) = (&r[range.clone()], &mut z[range.clone()]);
            if self.precond_ok[k] {
                z.copy_from_slice(r);
                let l = &self.precond[self.precond_off[k]..self.precond_off[k] + d * d];
                cholesky_solve(l, d, z);
            } else {
                for ((zi, ri), w) in z.iter_mut().zip(r).zip(&self.inv_diag[range.clone()]) {
                    *zi = ri * w;
                }
            }
        }
    }

    /// y = S x = (A + D_y) x − Σ_e Y_e Y_eᵀ x.
    fn apply(
        elim: &Elimination,
        h: &SparseSystem,
        damping: &[f64],
        x: &[f64],
        y: &mut [f64],
        t: &mut Vec<f64>,
    ) {
        y.fill(0.0);
        for &(i, j, p) in &elim.kept_entries {
            let v = h.values[p];
            y[i] += v * x[j];
            if i != j {
                y[j] += v * x[i];
            }
        }
        if !damping.is_empty() {
            for (i, &r) in elim.reduced_index.iter().enumerate() {
                if r != usize::MAX {
                    y[r] += damping[i] * x[r];
                }
            }
        }
        elim.subtract_schur_product(h, x, y, (t, &mut Vec::new()));
    }
}

impl LinearSolver for IterativeSchur {
    fn name(&self) -> &'static str {
        "iterative-schur"
    }

    fn split_blocks(&self, pattern: &BlockPattern<'_>) -> Vec<usize> {
        split_for(&self.ordering, pattern)
    }

    fn analyze(
        &mut self,
        h: &SparseSystem,
        _j: Option<&JacobianSystem>,
    ) -> Result<(), LinearSolverError> {
        self.elim = Elimination::new(h, &self.ordering)?;
        let nk = self.elim.reduced_dim();
        let blocks = self.elim.kept_offsets.len() - 1;
        self.precond_off.clear();
        let mut len = 0;
        for k in 0..blocks {
            self.precond_off.push(len);
            len += self.elim.kept_range(k).len().pow(2);
        }
        self.precond = vec![0.0; len];
        self.precond_ok = vec![false; blocks];
        self.inv_diag = vec![0.0; nk];
        self.rhs = vec![0.0; nk];
        self.x = vec![0.0; nk];
        self.work = CgWork::new(nk);
        Ok(())
    }

    fn solve(
        &mut self,
        h: &SparseSystem,
        _j: Option<&JacobianSystem>,
        damping: &[f64],
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        check_rhs(h.n, rhs, x)?;
        self.elim.factorize(h, damping, rhs)?;
        self.last_iterations = 0;
        if !self.x.is_empty() {
            self.build_preconditioner(h, damping);
            let mut rhs_y = std::mem::take(&mut self.rhs);
            let mut x_y = std::mem::take(&mut self.x);
            let mut work = std::mem::take(&mut self.work);
            self.elim.reduced_rhs(h, rhs, &mut rhs_y, &mut Vec::new());
            let mut t = Vec::new();
            let outcome = conjugate_gradients(
                |v, y| Self::apply(&self.elim, h, damping, v, y, &mut t),
                |r, z| self.precondition(r, z),
                &rhs_y,
                &mut x_y,
                self.tolerance,
                self.max_iterations,
                &mut work,
            );
            self.rhs = rhs_y;
            self.work = work;
            self.last_iterations = match outcome {
                CgOutcome::Converged(iterations) => iterations,
                CgOutcome::Stopped {
                    iterations,
                    residual,
                    breakdown,
                } => {
                    if breakdown && iterations <= 1 {
                        self.x = x_y;
                        return Err(LinearSolverError::NotConverged {
                            iterations,
                            residual,
                        });
                    }
                    iterations
                }
            };
            self.x = x_y;
        }
        self.elim.back_substitute(h, &self.x, x, &mut Vec::new());
        Ok(())
    }
}
