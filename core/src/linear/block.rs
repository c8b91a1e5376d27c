//! A left-looking sparse Cholesky factorisation over H's variable blocks, for systems whose
//! blocks are small (the 3 × 3 poses of planar pose graphs).
//!
//! A scalar simplicial factorisation (faer's, CSparse's `cs_chol`) walks one index per entry
//! of L; with 3 × 3 blocks every block of L costs nine of those walks, and the supernodal
//! kernels, built for wide supernodes, spend their set-up on each three-column one. Here L is
//! stored as one dense panel per block column (its diagonal block, then the blocks below it,
//! stacked), so the indices are per block and the arithmetic runs on dense blocks. The
//! algorithm is the left-looking column Cholesky of George & Liu (*Computer Solution of Large
//! Sparse Positive Definite Systems*, 1981) with the row lists of Ng & Peyton ("Block sparse
//! Cholesky algorithms on advanced uniprocessor computers", SIAM J. Sci. Comput. 14, 1993),
//! applied to blocks: column j of L gathers the updates of the earlier columns k with
//! L[j, k] ≠ 0, which a linked list per row hands to it in order. The symbolic structure of
//! each panel is the union of H's block column and its elimination-tree children's panels
//! (Liu, "The role of elimination trees in sparse factorization", SIAM J. Matrix Anal. Appl.
//! 11, 1990).

use super::{LinearSolverError, SparseSystem};

/// No entry.
const NONE: usize = usize::MAX;

/// The symbolic and numeric block factor P H Pᵀ = L Lᵀ, P permuting whole blocks.
#[derive(Clone, Debug, Default)]
pub(super) struct BlockFactor {
    /// The scalar dimension.
    n: usize,
    /// The blocks in elimination order: their dimensions and first original columns.
    dims: Vec<usize>,
    starts: Vec<usize>,
    /// The blocks' offsets in elimination order (length blocks + 1): the solves' vector.
    permuted: Vec<usize>,
    /// The block rows below the diagonal of each panel, increasing (in elimination order):
    /// panel j's are `rows[row_ptr[j]..row_ptr[j + 1]]`, each `offsets[k]` rows below the
    /// panel's top.
    row_ptr: Vec<usize>,
    rows: Vec<usize>,
    offsets: Vec<usize>,
    /// Panel j is column-major, `heights[j]` × `dims[j]`, from `values[val_ptr[j]]`.
    heights: Vec<usize>,
    val_ptr: Vec<usize>,
    values: Vec<f64>,
    /// The dimension every block has, if they all have the same.
    uniform: Option<usize>,
    /// Where each stored entry of H goes in `values`.
    h_map: Vec<usize>,
    /// Where each diagonal entry of H goes (`h_map` of `h.diag`), for the damping.
    diag_map: Vec<usize>,
    /// The analysed pattern of H, to check later systems against.
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    factored: bool,
}

/// The symbolic structure of the block factor of P H Pᵀ, P permuting whole blocks.
pub(super) struct Panels {
    /// The elimination position of each scalar column's block.
    block_of: Vec<usize>,
    /// The blocks in elimination order: their dimensions and first original columns.
    dims: Vec<usize>,
    starts: Vec<usize>,
    /// The block rows below the diagonal of each panel, increasing: panel j's are
    /// `rows[row_ptr[j]..row_ptr[j + 1]]`.
    row_ptr: Vec<usize>,
    rows: Vec<usize>,
}

impl Panels {
    /// The panels of H's pattern for the block permutation `perm` (`perm[new] = old block`),
    /// the blocks tiling H.
    pub(super) fn new(h: &SparseSystem, perm: &[usize]) -> Result<Self, LinearSolverError> {
        let (block_of, dims) = permuted_blocks(h, perm)?;
        let nb = dims.len();
        let offs = &h.block_offsets;
        let starts = perm.iter().map(|&b| offs[b]).collect();

        // H's block pattern below the diagonal, by column of the permuted matrix, in
        // compressed columns: the distinct blocks of each block column (marked with the
        // column's block: a block's columns are consecutive), counted, then placed. Flat
        // arrays and linked child lists rather than vectors per block: a pose graph
        // analyses thousands of blocks per solve.
        let mut pairs: Vec<(usize, usize)> = Vec::new();
        let mut seen = vec![NONE; nb];
        for j in 0..h.n {
            let bj = block_of[j];
            for &i in &h.row_idx[h.col_ptr[j]..h.col_ptr[j + 1]] {
                let bi = block_of[i];
                if bi != bj && seen[bi] != bj {
                    seen[bi] = bj;
                    pairs.push((bi.min(bj), bi.max(bj)));
                }
            }
        }
        let mut below_ptr = vec![0usize; nb + 1];
        for &(lo, _) in &pairs {
            below_ptr[lo + 1] += 1;
        }
        for j in 0..nb {
            below_ptr[j + 1] += below_ptr[j];
        }
        let mut fill = below_ptr.clone();
        let mut below = vec![0usize; pairs.len()];
        for &(lo, hi) in &pairs {
            below[fill[lo]] = hi;
            fill[lo] += 1;
        }
        // Each panel's rows: H's, and its children's below itself (Liu 1990).
        let (mut first_child, mut next_sibling) = (vec![NONE; nb], vec![NONE; nb]);
        let mut mark = vec![NONE; nb];
        let (mut row_ptr, mut rows) = (Vec::with_capacity(nb + 1), Vec::new());
        row_ptr.push(0);
        for j in 0..nb {
            let start = rows.len();
            mark[j] = j;
            for &i in &below[below_ptr[j]..below_ptr[j + 1]] {
                if mark[i] != j {
                    mark[i] = j;
                    rows.push(i);
                }
            }
            let mut c = first_child[j];
            while c != NONE {
                for t in row_ptr[c]..row_ptr[c + 1] {
                    let i = rows[t];
                    if mark[i] != j {
                        mark[i] = j;
                        rows.push(i);
                    }
                }
                c = next_sibling[c];
            }
            rows[start..].sort_unstable();
            if let Some(&parent) = rows.get(start) {
                next_sibling[j] = first_child[parent];
                first_child[parent] = j;
            }
            row_ptr.push(rows.len());
        }
        Ok(Self {
            block_of,
            dims,
            starts,
            row_ptr,
            rows,
        })
    }

    /// Each panel's width and height (its width and the rows of the blocks below it).
    fn shapes(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..self.dims.len()).map(|j| {
            let below = self.rows[self.row_ptr[j]..self.row_ptr[j + 1]]
                .iter()
                .fold(0usize, |sum, &i| sum.saturating_add(self.dims[i]));
            (self.dims[j], self.dims[j].saturating_add(below))
        })
    }

    /// The number of values of L, each panel's height times its width (the upper parts of
    /// the diagonal blocks included; saturating), as [`BlockFactor::len`] would have.
    fn len(&self) -> usize {
        self.shapes().fold(0usize, |sum, (d, h)| {
            sum.saturating_add(d.saturating_mul(h))
        })
    }

    /// The factorisation's work per value of L: Σ height² × width over the panels, over
    /// their values (a panel's height is about the number of its updates).
    pub(super) fn density(&self) -> f64 {
        let flops: f64 = self
            .shapes()
            .map(|(d, h)| (h as f64) * (h as f64) * d as f64)
            .sum();
        flops / self.len().max(1) as f64
    }
}

/// For the block permutation `perm` (`perm[new] = old block`) of H's tiling blocks: the
/// elimination position of each scalar column's block, and the blocks' dimensions in
/// elimination order.
fn permuted_blocks(
    h: &SparseSystem,
    perm: &[usize],
) -> Result<(Vec<usize>, Vec<usize>), LinearSolverError> {
    let offs = &h.block_offsets;
    let nb = perm.len();
    if offs.len() != nb + 1 {
        return Err(LinearSolverError::Invalid(format!(
            "the block permutation has {nb} entries for {} blocks",
            offs.len().saturating_sub(1)
        )));
    }
    let mut inv = vec![NONE; nb];
    for (new, &old) in perm.iter().enumerate() {
        if old >= nb || inv[old] != NONE {
            return Err(LinearSolverError::Invalid(format!(
                "the block permutation is not one of 0..{nb}"
            )));
        }
        inv[old] = new;
    }
    let mut block_of = vec![0usize; h.n];
    for (b, w) in offs.windows(2).enumerate() {
        block_of[w[0]..w[1]].fill(inv[b]);
    }
    let dims = perm.iter().map(|&b| offs[b + 1] - offs[b]).collect();
    Ok((block_of, dims))
}

/// Whether H's variable blocks tile it, each at least one column.
fn blocks_tile(h: &SparseSystem) -> bool {
    let offsets = &h.block_offsets;
    offsets.first() == Some(&0)
        && offsets.last() == Some(&h.n)
        && offsets.windows(2).all(|w| w[0] < w[1])
}

/// The lower pattern of the graph of H's variable blocks (compressed columns, the diagonal
/// included), or `None` when every block is a single column (or the blocks do not tile H,
/// which callers building H by hand may leave so).
pub(super) fn block_pattern(h: &SparseSystem) -> Option<(Vec<usize>, Vec<usize>)> {
    let offsets = &h.block_offsets;
    let blocks = offsets.len().saturating_sub(1);
    if !blocks_tile(h) || blocks == h.n {
        return None;
    }
    let mut block_of = vec![0usize; h.n];
    for (b, w) in offsets.windows(2).enumerate() {
        block_of[w[0]..w[1]].fill(b);
    }
    // The blocks that any column of block column b reaches.
    let (mut col_ptr, mut row_idx) = (Vec::with_capacity(blocks + 1), Vec::new());
    col_ptr.push(0usize);
    let mut seen = vec![usize::MAX; blocks];
    for (b, w) in offsets.windows(2).enumerate() {
        let start = row_idx.len();
        for j in w[0]..w[1] {
            for &i in &h.row_idx[h.col_ptr[j]..h.col_ptr[j + 1]] {
                let bi = block_of[i];
                if seen[bi] != b {
                    seen[bi] = b;
                    row_idx.push(bi);
                }
            }
        }
        row_idx[start..].sort_unstable();
        col_ptr.push(row_idx.len());
    }
    Some((col_ptr, row_idx))
}

/// The number of values of the block factor for the block permutation `perm` (`perm[new]
/// = old block`) of the block graph whose lower pattern (compressed columns, old numbering)
/// is `col_ptr`, `row_idx`, the blocks `dims` wide: [`Panels::len`], counted without the
/// panels' row lists. The blocks of row j of L are the row subtree of j in the elimination
/// tree, which the walks up the tree from the blocks of H's row j reach (Liu 1990, §3), so
/// each block of L costs one step and no list is built or sorted.
pub(super) fn factor_len(
    col_ptr: &[usize],
    row_idx: &[usize],
    perm: &[usize],
    dims: &[usize],
) -> usize {
    let nb = perm.len();
    let mut inv = vec![0usize; nb];
    for (new, &old) in perm.iter().enumerate() {
        inv[old] = new;
    }
    let inv = &inv;
    // The pattern's blocks above the diagonal of P H Pᵀ, by column (a counting sort).
    let above = || {
        (0..nb).flat_map(move |b| {
            row_idx[col_ptr[b]..col_ptr[b + 1]]
                .iter()
                .map(move |&i| (inv[i], inv[b]))
                .filter(|(i, j)| i != j)
                .map(|(i, j)| (i.min(j), i.max(j)))
        })
    };
    let mut ptr = vec![0usize; nb + 1];
    for (_, col) in above() {
        ptr[col + 1] += 1;
    }
    for b in 0..nb {
        ptr[b + 1] += ptr[b];
    }
    let mut next = ptr.clone();
    let mut rows = vec![0usize; ptr[nb]];
    for (row, col) in above() {
        rows[next[col]] = row;
        next[col] += 1;
    }
    let (mut parent, mut visited) = (vec![NONE; nb], vec![NONE; nb]);
    let mut len = 0usize;
    for j in 0..nb {
        let dj = dims[perm[j]];
        visited[j] = j;
        len = len.saturating_add(dj * dj);
        for &start in &rows[ptr[j]..ptr[j + 1]] {
            let mut i = start;
            while visited[i] != j {
                visited[i] = j;
                len = len.saturating_add(dims[perm[i]] * dj);
                if parent[i] == NONE {
                    parent[i] = j;
                }
                i = parent[i];
            }
        }
    }
    len
}

impl BlockFactor {
    /// The factor of H's pattern with the symbolic structure `panels` ([`Panels::new`]).
    pub(super) fn analyze(h: &SparseSystem, panels: Panels) -> Result<Self, LinearSolverError> {
        let Panels {
            block_of,
            dims,
            starts,
            row_ptr,
            rows,
        } = panels;
        let nb = dims.len();
        let permuted: Vec<usize> = std::iter::once(0)
            .chain(dims.iter().scan(0, |end, &d| {
                *end += d;
                Some(*end)
            }))
            .collect();
        let mut offsets = Vec::with_capacity(rows.len());
        let (mut heights, mut val_ptr) = (Vec::with_capacity(nb), Vec::with_capacity(nb + 1));
        val_ptr.push(0usize);
        for j in 0..nb {
            let mut height = dims[j];
            for &i in &rows[row_ptr[j]..row_ptr[j + 1]] {
                offsets.push(height);
                height += dims[i];
            }
            heights.push(height);
            let len = height
                .checked_mul(dims[j])
                .and_then(|len| len.checked_add(val_ptr[j]))
                .ok_or_else(|| {
                    LinearSolverError::Invalid("the block factor is too large".into())
                })?;
            val_ptr.push(len);
        }
        let values = vec![0.0; val_ptr[nb]];

        let uniform = dims
            .first()
            .copied()
            .filter(|&d| dims.iter().all(|&e| e == d));
        let mut factor = Self {
            n: h.n,
            uniform,
            dims,
            starts,
            permuted,
            row_ptr,
            rows,
            offsets,
            heights,
            val_ptr,
            values,
            h_map: Vec::with_capacity(h.row_idx.len()),
            diag_map: Vec::with_capacity(h.n),
            col_ptr: h.col_ptr.clone(),
            row_idx: h.row_idx.clone(),
            factored: false,
        };
        // Entry (i, j) of H's lower triangle is entry (i, j) or, when the permutation puts
        // i's block first, (j, i) of P H Pᵀ's lower triangle.
        // A column's rows of one block are consecutive, and so are their places (a column of
        // a panel, or a row across one): the place is searched once per block.
        for j in 0..h.n {
            let (mut run, mut at, mut step) = (NONE, 0, 0);
            for &i in &h.row_idx[h.col_ptr[j]..h.col_ptr[j + 1]] {
                let (bi, bj) = (block_of[i], block_of[j]);
                if bi == run {
                    at += step;
                } else {
                    run = bi;
                    (at, step) = if bi >= bj {
                        let a = i - factor.starts[bi];
                        (factor.entry(bi, bj, a, j - factor.starts[bj]), 1)
                    } else {
                        let c = i - factor.starts[bi];
                        let a = j - factor.starts[bj];
                        (factor.entry(bj, bi, a, c), factor.heights[bi])
                    };
                }
                factor.h_map.push(at);
            }
        }
        for &d in &h.diag {
            factor.diag_map.push(factor.h_map[d]);
        }
        Ok(factor)
    }

    /// The position in `values` of entry (a, c) of block (row block `br`, column block `bc`),
    /// br ≥ bc, which the analysis guarantees is in the pattern.
    fn entry(&self, br: usize, bc: usize, a: usize, c: usize) -> usize {
        let offset = if br == bc {
            0
        } else {
            let rows = &self.rows[self.row_ptr[bc]..self.row_ptr[bc + 1]];
            let k = rows.partition_point(|&r| r < br);
            self.offsets[self.row_ptr[bc] + k]
        };
        self.val_ptr[bc] + c * self.heights[bc] + offset + a
    }

    /// The number of values of L (the panels' upper parts of the diagonal blocks included).
    pub(super) fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether `h` has the analysed pattern.
    pub(super) fn matches(&self, h: &SparseSystem) -> bool {
        h.n == self.n
            && h.col_ptr == self.col_ptr
            && h.row_idx == self.row_idx
            && h.values.len() == self.h_map.len()
    }

    /// Factorises H + diag(damping) (`damping` empty or of length n, checked by the caller).
    pub(super) fn factorize(
        &mut self,
        h: &SparseSystem,
        damping: &[f64],
    ) -> Result<(), LinearSolverError> {
        self.factored = false;
        self.values.fill(0.0);
        for (&at, &v) in self.h_map.iter().zip(&h.values) {
            self.values[at] += v;
        }
        for (&at, &d) in self.diag_map.iter().zip(damping) {
            self.values[at] += d;
        }
        // Literal block sizes unroll the block products (2D poses are 3 × 3, 3D ones 6 × 6).
        match self.uniform {
            Some(3) => self.eliminate::<3>()?,
            Some(6) => self.eliminate::<6>()?,
            Some(2) => self.eliminate::<2>()?,
            _ => self.eliminate::<0>()?,
        }
        self.factored = true;
        Ok(())
    }

    /// The left-looking elimination of the assembled panels.
    fn eliminate<const D: usize>(&mut self) -> Result<(), LinearSolverError> {
        let nb = self.dims.len();
        // head[i]: the first earlier panel whose next block row to apply is i; next[k]: the
        // following one; pos[k]: that block row's index in `rows`.
        let (mut head, mut next, mut pos) = (vec![NONE; nb], vec![NONE; nb], vec![0usize; nb]);
        // rel[i]: block row i's offset in the panel being computed.
        let mut rel = vec![NONE; nb];
        for j in 0..nb {
            let (dj, hj, base) = (dim::<D>(&self.dims, j), self.heights[j], self.val_ptr[j]);
            rel[j] = 0;
            for t in self.row_ptr[j]..self.row_ptr[j + 1] {
                rel[self.rows[t]] = self.offsets[t];
            }
            let mut k = head[j];
            while k != NONE {
                let following = next[k];
                self.update::<D>(j, k, pos[k], &rel);
                pos[k] += 1;
                if pos[k] < self.row_ptr[k + 1] {
                    let i = self.rows[pos[k]];
                    next[k] = head[i];
                    head[i] = k;
                }
                k = following;
            }
            let panel = &mut self.values[base..base + hj * dj];
            dense_cholesky::<D>(panel, hj, dj).map_err(|c| {
                LinearSolverError::NotPositiveDefinite {
                    column: self.starts[j] + c,
                }
            })?;
            if self.row_ptr[j] < self.row_ptr[j + 1] {
                pos[j] = self.row_ptr[j];
                let i = self.rows[pos[j]];
                next[j] = head[i];
                head[i] = j;
            }
        }
        Ok(())
    }

    /// Panel j −= L[j.., k] L[j, k]ᵀ, where block row j is row `at` of panel k: every block
    /// row of k from j on is a block row of j (or j itself), at `rel` in panel j. The
    /// diagonal block is updated in full, though only its lower triangle is read.
    #[inline(always)]
    fn update<const D: usize>(&mut self, j: usize, k: usize, at: usize, rel: &[usize]) {
        let (dj, dk) = (dim::<D>(&self.dims, j), dim::<D>(&self.dims, k));
        let (hj, hk) = (self.heights[j], self.heights[k]);
        let (bj, bk) = (self.val_ptr[j], self.val_ptr[k]);
        let top = self.offsets[at];
        // Panel k lies before panel j.
        let (front, back) = self.values.split_at_mut(bj);
        let lk = &front[bk..bk + hk * dk];
        let lj = &mut back[..hj * dj];
        if D > 0 {
            // Uniform blocks: L[j, k] is read once, and each block of k is copied to a local
            // array, so that the block product runs on registers without a bounds check per
            // entry. The arithmetic is the loop's below, in the same order.
            let f = block::<D>(lk, hk, top);
            for t in at..self.row_ptr[k + 1] {
                let (off, dest) = (self.offsets[t], rel[self.rows[t]]);
                let b = block::<D>(lk, hk, off);
                for c in 0..D {
                    let column = &mut lj[c * hj + dest..c * hj + dest + D];
                    for (bs, fs) in b.iter().zip(&f) {
                        for (v, l) in column.iter_mut().zip(bs) {
                            *v -= l * fs[c];
                        }
                    }
                }
            }
            return;
        }
        for t in at..self.row_ptr[k + 1] {
            let (i, off) = (self.rows[t], self.offsets[t]);
            let (di, dest) = (dim::<D>(&self.dims, i), rel[i]);
            for c in 0..dj {
                let column = &mut lj[c * hj + dest..c * hj + dest + di];
                for s in 0..dk {
                    let (f, lik) = (lk[s * hk + top + c], &lk[s * hk + off..s * hk + off + di]);
                    for (v, l) in column.iter_mut().zip(lik) {
                        *v -= l * f;
                    }
                }
            }
        }
    }

    /// Overwrites the column-major n × `ncols` matrix `rhs` with the solution for the last
    /// successful factorisation.
    pub(super) fn solve(&self, rhs: &mut [f64], ncols: usize) -> Result<(), LinearSolverError> {
        if !self.factored {
            return Err(LinearSolverError::Invalid(
                "no successful factorisation to solve with".into(),
            ));
        }
        if Some(rhs.len()) != self.n.checked_mul(ncols) {
            return Err(LinearSolverError::Invalid(format!(
                "rhs has length {}, expected n × ncols = {} × {ncols}",
                rhs.len(),
                self.n
            )));
        }
        match self.uniform {
            Some(3) => self.solve_with::<3>(rhs),
            Some(6) => self.solve_with::<6>(rhs),
            Some(2) => self.solve_with::<2>(rhs),
            _ => self.solve_with::<0>(rhs),
        }
        Ok(())
    }

    /// [`BlockFactor::solve`] for block size `D` (0: the blocks' own).
    fn solve_with<const D: usize>(&self, rhs: &mut [f64]) {
        let (mut y, at) = (vec![0.0; self.n], self.permuted.as_slice());
        for col in rhs.chunks_exact_mut(self.n.max(1)) {
            for (j, &s) in self.starts.iter().enumerate() {
                y[at[j]..at[j + 1]].copy_from_slice(&col[s..s + self.dims[j]]);
            }
            self.forward::<D>(&mut y, at);
            self.backward::<D>(&mut y, at);
            for (j, &s) in self.starts.iter().enumerate() {
                col[s..s + self.dims[j]].copy_from_slice(&y[at[j]..at[j + 1]]);
            }
        }
    }

    /// y ← L⁻¹ y.
    fn forward<const D: usize>(&self, y: &mut [f64], at: &[usize]) {
        for j in 0..self.dims.len() {
            let (dj, hj) = (dim::<D>(&self.dims, j), self.heights[j]);
            let l = &self.values[self.val_ptr[j]..self.val_ptr[j] + hj * dj];
            let (done, rest) = y.split_at_mut(at[j + 1]);
            let yj = &mut done[at[j]..];
            for c in 0..dj {
                yj[c] /= l[c * hj + c];
                let v = yj[c];
                for a in c + 1..dj {
                    yj[a] -= l[c * hj + a] * v;
                }
            }
            for t in self.row_ptr[j]..self.row_ptr[j + 1] {
                let (i, off) = (self.rows[t], self.offsets[t]);
                let base = at[i] - at[j + 1];
                if D > 0 {
                    // As below, on a local copy of the block (see `update`).
                    let b = block::<D>(l, hj, off);
                    for (a, r) in rest[base..base + D].iter_mut().enumerate() {
                        let mut sum = 0.0;
                        for (bc, y) in b.iter().zip(&yj[..D]) {
                            sum += bc[a] * y;
                        }
                        *r -= sum;
                    }
                    continue;
                }
                for a in 0..dim::<D>(&self.dims, i) {
                    let mut sum = 0.0;
                    for c in 0..dj {
                        sum += l[c * hj + off + a] * yj[c];
                    }
                    rest[base + a] -= sum;
                }
            }
        }
    }

    /// y ← L⁻ᵀ y.
    fn backward<const D: usize>(&self, y: &mut [f64], at: &[usize]) {
        for j in (0..self.dims.len()).rev() {
            let (dj, hj) = (dim::<D>(&self.dims, j), self.heights[j]);
            let l = &self.values[self.val_ptr[j]..self.val_ptr[j] + hj * dj];
            let (done, rest) = y.split_at_mut(at[j + 1]);
            let yj = &mut done[at[j]..];
            for t in self.row_ptr[j]..self.row_ptr[j + 1] {
                let (i, off) = (self.rows[t], self.offsets[t]);
                let base = at[i] - at[j + 1];
                if D > 0 {
                    let b = block::<D>(l, hj, off);
                    let r = &rest[base..base + D];
                    for (bc, y) in b.iter().zip(yj.iter_mut()) {
                        let mut sum = 0.0;
                        for (l, r) in bc.iter().zip(r) {
                            sum += l * r;
                        }
                        *y -= sum;
                    }
                    continue;
                }
                for (c, y) in yj.iter_mut().enumerate().take(dj) {
                    let mut sum = 0.0;
                    for a in 0..dim::<D>(&self.dims, i) {
                        sum += l[c * hj + off + a] * rest[base + a];
                    }
                    *y -= sum;
                }
            }
            for c in (0..dj).rev() {
                let mut v = yj[c];
                for a in c + 1..dj {
                    v -= l[c * hj + a] * yj[a];
                }
                yj[c] = v / l[c * hj + c];
            }
        }
    }
}

/// The D × D block of the column-major `panel` (`height` rows) at row `row`, by columns.
#[inline(always)]
fn block<const D: usize>(panel: &[f64], height: usize, row: usize) -> [[f64; D]; D] {
    let mut b = [[0.0; D]; D];
    for (c, column) in b.iter_mut().enumerate() {
        column.copy_from_slice(&panel[c * height + row..c * height + row + D]);
    }
    b
}

/// The dimension of block b: `D`, when every block has it, or its own (`D` = 0).
#[inline(always)]
fn dim<const D: usize>(dims: &[usize], b: usize) -> usize {
    if D > 0 { D } else { dims[b] }
}

/// Factorises the panel's top d × d block in place (lower triangle, L Lᵀ) and overwrites
/// the rows below it with X solving X Lᵀ = them; `panel` is column-major with `height` rows.
/// A pivot that is not positive (or not finite) is an error naming its column.
#[inline(always)]
fn dense_cholesky<const D: usize>(panel: &mut [f64], height: usize, d: usize) -> Result<(), usize> {
    let d = if D > 0 { D } else { d };
    for c in 0..d {
        let (left, right) = panel.split_at_mut(c * height);
        let column = &mut right[..height];
        for s in 0..c {
            let ls = &left[s * height..(s + 1) * height];
            let factor = ls[c];
            for (v, l) in column[c..].iter_mut().zip(&ls[c..]) {
                *v -= l * factor;
            }
        }
        let pivot = column[c];
        if !(pivot > 0.0 && pivot.is_finite()) {
            return Err(c);
        }
        let root = pivot.sqrt();
        column[c] = root;
        for v in &mut column[c + 1..] {
            *v /= root;
        }
    }
    Ok(())
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    /// A random symmetric positive definite system over blocks of `dims`: a chain of
    /// couplings and `extra` random ones, each a random JᵀJ, plus a diagonal shift; returned
    /// dense, and as a [`SparseSystem`] whose pattern holds the coupled blocks in full.
    pub(in crate::linear) fn system(
        dims: &[usize],
        extra: usize,
        seed: u64,
    ) -> (DMatrix<f64>, SparseSystem) {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut offsets = vec![0usize];
        for &d in dims {
            offsets.push(offsets[offsets.len() - 1] + d);
        }
        let (nb, n) = (dims.len(), offsets[dims.len()]);
        let mut pairs: Vec<(usize, usize)> = (1..nb).map(|b| (b - 1, b)).collect();
        for _ in 0..extra {
            let (a, b) = (rng.random_range(0..nb), rng.random_range(0..nb));
            if a != b {
                pairs.push((a.min(b), a.max(b)));
            }
        }
        let mut coupled = vec![vec![false; nb]; nb];
        let mut a = DMatrix::<f64>::identity(n, n) * 0.5;
        for &(p, q) in &pairs {
            coupled[p][q] = true;
            coupled[q][p] = true;
            let cols: Vec<usize> = (offsets[p]..offsets[p + 1])
                .chain(offsets[q]..offsets[q + 1])
                .collect();
            let j = DMatrix::<f64>::from_fn(4, cols.len(), |_, _| rng.random_range(-1.0..1.0));
            let jtj = j.transpose() * j;
            for (x, &r) in cols.iter().enumerate() {
                for (y, &c) in cols.iter().enumerate() {
                    a[(r, c)] += jtj[(x, y)];
                }
            }
        }
        let block_of = |i: usize| offsets.partition_point(|&o| o <= i) - 1;
        let mut h = SparseSystem {
            n,
            col_ptr: vec![0],
            block_offsets: offsets.clone(),
            ..Default::default()
        };
        for j in 0..n {
            for i in j..n {
                let (bi, bj) = (block_of(i), block_of(j));
                if bi == bj || coupled[bi][bj] {
                    if i == j {
                        h.diag.push(h.values.len());
                    }
                    h.row_idx.push(i);
                    h.values.push(a[(i, j)]);
                }
            }
            h.col_ptr.push(h.values.len());
        }
        (a, h)
    }

    /// A permutation of 0..n, shuffled by `seed`.
    fn shuffled(n: usize, seed: u64) -> Vec<usize> {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut perm: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            perm.swap(i, rng.random_range(0..=i));
        }
        perm
    }

    #[test]
    fn solves_as_a_dense_cholesky() {
        let uniform = vec![3; 40];
        let mixed: Vec<usize> = (0..40).map(|b| [3, 2, 1, 3][b % 4]).collect();
        let poses_3d = vec![6; 20];
        for (dims, seed) in [
            (&uniform, 1),
            (&mixed, 2),
            (&vec![2; 25], 3),
            (&poses_3d, 6),
        ] {
            let (a, h) = system(dims, 30, seed);
            let n = h.n;
            let damping: Vec<f64> = (0..n).map(|i| 0.1 * (i % 3) as f64).collect();
            let perm = shuffled(dims.len(), seed);
            let mut f = BlockFactor::analyze(&h, Panels::new(&h, &perm).unwrap()).unwrap();
            let (col_ptr, row_idx) = block_pattern(&h).unwrap();
            assert_eq!(factor_len(&col_ptr, &row_idx, &perm, dims), f.len());
            f.factorize(&h, &damping).unwrap();
            let mut rhs: Vec<f64> = (0..2 * n).map(|i| (i as f64 * 0.37).sin()).collect();
            let b = DMatrix::from_column_slice(n, 2, &rhs);
            f.solve(&mut rhs, 2).unwrap();
            let damped = &a + DMatrix::from_diagonal(&DVector::from_vec(damping));
            let expected = damped.cholesky().unwrap().solve(&b);
            let err = (DMatrix::from_column_slice(n, 2, &rhs) - &expected).amax();
            assert!(err < 1e-10 * expected.amax(), "dims {dims:?}: error {err}");
        }
    }

    #[test]
    fn a_failing_pivot_names_its_original_column() {
        let dims = vec![3; 12];
        let (_, mut h) = system(&dims, 8, 4);
        // Column 22 (block 7, its second column) gets a negative diagonal far beyond what
        // its couplings could make up; every other pivot stays positive.
        h.values[h.diag[22]] = -1e6;
        let mut f =
            BlockFactor::analyze(&h, Panels::new(&h, &shuffled(dims.len(), 5)).unwrap()).unwrap();
        assert!(matches!(
            f.factorize(&h, &[]),
            Err(LinearSolverError::NotPositiveDefinite { column: 22 })
        ));
        assert!(f.solve(&mut vec![0.0; h.n], 1).is_err());
    }
}
