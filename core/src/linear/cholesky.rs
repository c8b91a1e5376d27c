//! Sparse Cholesky LLᵀ with a symbolic analysis done once per pattern, and the machinery it
//! shares with [`SparseLdlt`](super::SparseLdlt) (pattern checks, ordering, symbolic factor,
//! preallocated numeric buffers). Systems of small blocks go to the factorisation by blocks
//! of [`block`](super::block).

use std::fmt;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::ldlt::factor::{LdltError, LdltRegularization};
use faer::linalg::cholesky::llt::factor::{LltError, LltRegularization};
use faer::perm::PermRef;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LdltRef, LltRef, SymbolicCholesky, SymbolicCholeskyRaw,
    SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{FaerError, SparseColMatRef, SymbolicSparseColMat, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

use super::block::{self, BlockFactor, Panels, block_pattern};
use super::{JacobianSystem, LinearSolver, LinearSolverError, SparseSystem};

/// The fill-reducing ordering of a sparse symmetric factorisation.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum Ordering {
    /// Approximate minimum degree (faer's AMD), computed in `analyze` from the pattern of
    /// H's variable blocks when they have more than one column (each block's columns then
    /// stay together), else from the scalar pattern.
    #[default]
    Amd,
    /// No reordering: factorise the matrix as numbered.
    Identity,
    /// A user permutation `perm` with `perm[new] = old`: the column eliminated in position
    /// `new` is the original column `perm[new]`. It must be a permutation of `0..n`, checked
    /// in `analyze` ([`LinearSolverError::Invalid`] otherwise). Useful, e.g., to eliminate
    /// landmarks before poses.
    Custom(Vec<usize>),
}

/// The checks that H's and J's compressed columns share: `col_ptr` has n + 1 entries, starts
/// at 0 and never decreases, and `row_idx` and `values` hold `col_ptr[n]` entries, so that
/// every column's `col_ptr[j]..col_ptr[j + 1]` can be sliced. `what` ("" or "Jacobian ")
/// starts the messages.
pub(super) fn check_compressed_columns(
    what: &str,
    n: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
    values: &[f64],
) -> Result<(), LinearSolverError> {
    let invalid = |msg: String| Err(LinearSolverError::Invalid(msg));
    if col_ptr.len() != n + 1 {
        return invalid(format!(
            "{what}col_ptr has length {}, expected n + 1 = {}",
            col_ptr.len(),
            n + 1
        ));
    }
    if col_ptr[0] != 0 {
        return invalid(format!("{what}col_ptr[0] is not 0"));
    }
    let nnz = col_ptr[n];
    if row_idx.len() != nnz || values.len() != nnz {
        return invalid(format!(
            "{what}col_ptr[n] = {nnz}, but row_idx has {} and values {} entries",
            row_idx.len(),
            values.len()
        ));
    }
    for j in 0..n {
        if col_ptr[j] > col_ptr[j + 1] || col_ptr[j + 1] > nnz {
            return invalid(format!("{what}col_ptr is not non-decreasing at column {j}"));
        }
    }
    Ok(())
}

/// Checks the invariants documented on [`SparseSystem`], so that faer (which panics on a
/// malformed pattern) only ever sees valid input.
pub(super) fn check_system(h: &SparseSystem) -> Result<(), LinearSolverError> {
    if !h.split.is_empty() {
        return Err(LinearSolverError::Invalid(
            "the system keeps split blocks outside its compressed columns \
             (SparseSystem::split), which only the Schur solvers read"
                .into(),
        ));
    }
    check_columns(h)
}

/// [`check_system`] without the check that no block is split: the compressed columns only.
pub(super) fn check_columns(h: &SparseSystem) -> Result<(), LinearSolverError> {
    let n = h.n;
    let invalid = |msg: String| Err(LinearSolverError::Invalid(msg));
    check_compressed_columns("", n, &h.col_ptr, &h.row_idx, &h.values)?;
    if h.diag.len() != n {
        return invalid(format!(
            "diag has length {}, expected n = {n}",
            h.diag.len()
        ));
    }
    for j in 0..n {
        let (start, end) = (h.col_ptr[j], h.col_ptr[j + 1]);
        let rows = &h.row_idx[start..end];
        if rows.windows(2).any(|w| w[0] >= w[1]) {
            return invalid(format!(
                "row indices of column {j} are not strictly increasing"
            ));
        }
        if rows.first().is_some_and(|&i| i < j) || rows.last().is_some_and(|&i| i >= n) {
            return invalid(format!(
                "column {j} has a row outside the lower triangle 0..{n}"
            ));
        }
        let d = h.diag[j];
        if !(start..end).contains(&d) || h.row_idx[d] != j {
            return invalid(format!(
                "diag[{j}] = {d} does not point at the diagonal entry of column {j}"
            ));
        }
    }
    Ok(())
}

/// Checks a damping vector: empty (no damping) or n finite values.
pub(super) fn check_damping(n: usize, damping: &[f64]) -> Result<(), LinearSolverError> {
    if !damping.is_empty() && damping.len() != n {
        return Err(LinearSolverError::Invalid(format!(
            "damping has length {}, expected 0 or n = {n}",
            damping.len()
        )));
    }
    if let Some(j) = damping.iter().position(|d| !d.is_finite()) {
        return Err(LinearSolverError::Invalid(format!(
            "damping[{j}] = {} is not finite",
            damping[j]
        )));
    }
    Ok(())
}

/// Checks the lengths of the `rhs` and `x` slices given to [`LinearSolver::solve`].
pub(super) fn check_rhs(n: usize, rhs: &[f64], x: &[f64]) -> Result<(), LinearSolverError> {
    if rhs.len() != n || x.len() != n {
        return Err(LinearSolverError::Invalid(format!(
            "rhs has length {} and x {}, expected n = {n}",
            rhs.len(),
            x.len()
        )));
    }
    Ok(())
}

/// Maps a faer allocation or index-overflow failure.
pub(super) fn faer_error(e: FaerError) -> LinearSolverError {
    LinearSolverError::Invalid(format!("faer failed: {e:?}"))
}

/// Allocates a scratch buffer, reporting an allocation failure instead of aborting.
pub(super) fn scratch(req: StackReq) -> Result<MemBuffer, LinearSolverError> {
    MemBuffer::try_new(req)
        .map_err(|_| LinearSolverError::Invalid("out of memory for the solver scratch".into()))
}

/// Returns the inverse of `perm` (`inv[perm[k]] = k`) after checking it is a permutation of
/// `0..n`.
fn inverse_permutation(perm: &[usize], n: usize) -> Result<Vec<usize>, LinearSolverError> {
    if perm.len() != n {
        return Err(LinearSolverError::Invalid(format!(
            "custom ordering has length {}, expected n = {n}",
            perm.len()
        )));
    }
    let mut inv = vec![usize::MAX; n];
    for (new, &old) in perm.iter().enumerate() {
        if old >= n {
            return Err(LinearSolverError::Invalid(format!(
                "custom ordering entry {new} is {old}, outside 0..{n}"
            )));
        }
        if inv[old] != usize::MAX {
            return Err(LinearSolverError::Invalid(format!(
                "custom ordering lists column {old} twice"
            )));
        }
        inv[old] = new;
    }
    Ok(inv)
}

/// The block permutation `perm` of [`block_order`] expanded to H's scalar columns.
///
/// Ordering the block graph instead of the scalar one follows CHOLMOD's and Ceres' practice
/// for block-structured systems (Ceres orders the block pattern before its sparse Cholesky,
/// `ceres/internal/reorder_program.cc`): the graph is smaller by the block size, so AMD is
/// faster, and a block's columns stay consecutive, so they form supernodes of at least the
/// block's width.
fn block_amd(h: &SparseSystem, perm: &[usize]) -> Vec<usize> {
    let offsets = &h.block_offsets;
    perm.iter()
        .flat_map(|&b| offsets[b]..offsets[b + 1])
        .collect()
}

/// AMD on the graph of H's variable blocks ([`block_pattern`]): `perm[new] = old block`.
fn block_amd_order(col_ptr: &[usize], row_idx: &[usize]) -> Result<Vec<usize>, LinearSolverError> {
    let blocks = col_ptr.len() - 1;
    let nnz = row_idx.len();
    let pattern = SymbolicSparseColMatRef::new_checked(blocks, blocks, col_ptr, None, row_idx);
    let (mut perm, mut inv) = (vec![0usize; blocks], vec![0usize; blocks]);
    let mut mem = scratch(faer::sparse::linalg::amd::order_scratch::<usize>(
        blocks, nnz,
    ))?;
    faer::sparse::linalg::amd::order(
        &mut perm,
        &mut inv,
        pattern,
        Default::default(),
        MemStack::new(&mut mem),
    )
    .map_err(faer_error)?;
    Ok(perm)
}

/// AMD on the graph of H's variable blocks: `perm[new] = old block`, or `None` when there is
/// no block graph ([`block_pattern`]).
fn block_order(h: &SparseSystem) -> Result<Option<Vec<usize>>, LinearSolverError> {
    block_pattern(h)
        .map(|(col_ptr, row_idx)| block_amd_order(&col_ptr, &row_idx))
        .transpose()
}

/// The largest variable block that [`SymbolicFactor`] factorises by blocks
/// ([`BlockFactor`]) rather than with faer's kernels: the 3 × 3 blocks of 2D pose graphs and
/// the 6 × 6 blocks of 3D ones, each with literal block products.
const BLOCK_FACTOR_MAX_DIM: usize = 6;

/// The densest factor, in flops per value of L (Σ height² × width over its panels, over
/// their values: about the mean panel height in scalar rows), that [`BlockFactor`]
/// computes: past it the fill makes tall panels, where faer's supernodal kernels win.
/// Measured on 2026-12-24, solve seconds by blocks against faer's, one thread: 3-wide blocks
/// at 80.5 (City10000) 0.065 against 0.072 s, at 87.4 (a 2500-pose 2D grid) 0.015 against
/// 0.016 s, at 179.6 (a 10000-pose 2D grid) 0.120 against 0.081 s; 6-wide at 53.8 (Parking
/// Garage) 0.030 against 0.037 s, at 161 (a 500-pose 3D grid) 0.0090 against 0.0084 s, at
/// 257.7 (Sphere2500) 0.105 against 0.071 s; the chordal start's 3-wide system of
/// Sphere2500, at 128.8, was slower by blocks too.
const BLOCK_FACTOR_MAX_DENSITY: f64 = 100.0;

/// Whether LLᵀ of `h` may go through [`BlockFactor`]: its blocks (ordered by AMD) are at
/// most [`BLOCK_FACTOR_MAX_DIM`] wide.
fn use_block_factor(kind: Kind, h: &SparseSystem) -> bool {
    kind == Kind::Llt
        && h.block_offsets
            .windows(2)
            .all(|w| w[1] - w[0] <= BLOCK_FACTOR_MAX_DIM)
}

/// Which numeric factorisation a [`SymbolicFactor`] computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    /// LLᵀ; a non-positive pivot is an error.
    Llt,
    /// LDLᵀ without pivoting; only a zero (or non-finite) pivot is an error.
    Ldlt,
}

/// The pattern-dependent part of a sparse symmetric factorisation (ordering, symbolic factor,
/// buffers for L and faer's scratch), shared by LLᵀ and LDLᵀ.
pub(super) struct SymbolicFactor {
    kind: Kind,
    par: Par,
    /// The analysed pattern, kept to check that later systems still match it.
    pattern: Option<SymbolicSparseColMat<usize>>,
    diag: Vec<usize>,
    symbolic: Option<SymbolicCholesky<usize>>,
    /// H's values plus damping on the diagonal.
    damped: Vec<f64>,
    l_values: Vec<f64>,
    mem: MemBuffer,
    /// The number of right-hand-side columns `mem` is sized for.
    mem_rhs_cols: usize,
    factored: bool,
    /// The factor by blocks, used instead of faer's when [`use_block_factor`] holds.
    block: Option<BlockFactor>,
}

impl fmt::Debug for SymbolicFactor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SymbolicFactor")
            .field("kind", &self.kind)
            .field("par", &self.par)
            .field("n", &self.diag.len())
            .field("factor_values", &self.l_values.len())
            .field("factored", &self.factored)
            .field("by_blocks", &self.block.is_some())
            .finish_non_exhaustive()
    }
}

impl SymbolicFactor {
    pub(super) fn new(kind: Kind) -> Self {
        Self {
            kind,
            par: Par::Seq,
            pattern: None,
            diag: Vec::new(),
            symbolic: None,
            damped: Vec::new(),
            l_values: Vec::new(),
            mem: MemBuffer::new(StackReq::EMPTY),
            mem_rhs_cols: 0,
            factored: false,
            block: None,
        }
    }

    pub(super) fn set_parallelism(&mut self, par: Par) {
        self.par = par;
        // The scratch size depends on `par`, so the buffers must be rebuilt by `analyze`.
        self.pattern = None;
        self.symbolic = None;
        self.factored = false;
    }

    pub(super) fn parallelism(&self) -> Par {
        self.par
    }

    fn scratch_req(&self, symbolic: &SymbolicCholesky<usize>, rhs_cols: usize) -> StackReq {
        let factor = match self.kind {
            Kind::Llt => {
                symbolic.factorize_numeric_llt_scratch::<f64>(self.par, Default::default())
            }
            Kind::Ldlt => {
                symbolic.factorize_numeric_ldlt_scratch::<f64>(self.par, Default::default())
            }
        };
        StackReq::any_of(&[
            factor,
            symbolic.solve_in_place_scratch::<f64>(rhs_cols, self.par),
        ])
    }

    /// Orders and symbolically factorises the lower-triangle pattern of `h`, and allocates
    /// every buffer the numeric phase needs for one right-hand side.
    pub(super) fn analyze(
        &mut self,
        h: &SparseSystem,
        ordering: &Ordering,
    ) -> Result<(), LinearSolverError> {
        self.pattern = None;
        self.symbolic = None;
        self.factored = false;
        self.block = None;
        check_system(h)?;
        let blocks = match ordering {
            Ordering::Amd => block_order(h)?,
            _ => None,
        };
        if let Some(perm) = &blocks
            && use_block_factor(self.kind, h)
        {
            let panels = Panels::new(h, perm)?;
            if panels.density() <= BLOCK_FACTOR_MAX_DENSITY {
                self.block = Some(BlockFactor::analyze(h, panels)?);
                self.diag = h.diag.clone();
                return Ok(());
            }
        }
        let n = h.n;
        let pattern =
            SymbolicSparseColMat::new_checked(n, n, h.col_ptr.clone(), None, h.row_idx.clone());
        // faer 0.24's symbolic phase with `SymmetricOrdering::Identity` reads a lower
        // triangle as if it were the upper one (wrong elimination tree, then an index panic
        // in the numeric phase), so the identity goes through the permuted path instead.
        let computed: Option<Vec<usize>>;
        let perm = match ordering {
            Ordering::Amd => {
                computed = blocks.map(|perm| block_amd(h, &perm));
                computed.as_ref()
            }
            Ordering::Identity => {
                computed = Some((0..n).collect());
                computed.as_ref()
            }
            Ordering::Custom(perm) => Some(perm),
        };
        let inv;
        let ord = match perm {
            None => SymmetricOrdering::Amd,
            Some(perm) => {
                inv = inverse_permutation(perm, n)?;
                SymmetricOrdering::Custom(PermRef::new_checked(perm, &inv, n))
            }
        };
        // faer's automatic choice (flops / nnz(L) above a threshold) keeps the simplicial
        // factorisation for 3D pose graphs, whose 6×6 variable blocks make supernodes of at
        // least that size: there the supernodal one measured 1.7x faster (parking-garage,
        // 0.135 s against 0.229 s). With 3×3 blocks (M3500) or on tiny systems, where the
        // supernodal kernels' one-off set-up dominates, the automatic choice was as fast or
        // faster, so it is kept there.
        let blocks = h.block_offsets.len().saturating_sub(1).max(1);
        let threshold = if n >= 4 * blocks && n >= 200 {
            SupernodalThreshold::FORCE_SUPERNODAL
        } else {
            SupernodalThreshold::AUTO
        };
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: threshold,
            ..Default::default()
        };
        let symbolic = factorize_symbolic_cholesky(pattern.as_ref(), Side::Lower, ord, params)
            .map_err(faer_error)?;
        self.mem = scratch(self.scratch_req(&symbolic, 1))?;
        self.mem_rhs_cols = 1;
        self.l_values = vec![0.0; symbolic.len_val()];
        self.damped = vec![0.0; h.values.len()];
        self.diag = h.diag.clone();
        self.pattern = Some(pattern);
        self.symbolic = Some(symbolic);
        Ok(())
    }

    /// Numerically factorises H + diag(damping) into the buffers allocated by `analyze`.
    pub(super) fn factorize(
        &mut self,
        h: &SparseSystem,
        damping: &[f64],
    ) -> Result<(), LinearSolverError> {
        self.factored = false;
        if let Some(block) = &mut self.block {
            if !block.matches(h) || h.diag != self.diag {
                return Err(LinearSolverError::Invalid(
                    "the system's pattern differs from the analysed one; call analyze again".into(),
                ));
            }
            check_damping(h.n, damping)?;
            block.factorize(h, damping)?;
            self.factored = true;
            return Ok(());
        }
        let (Some(pattern), Some(symbolic)) = (&self.pattern, &self.symbolic) else {
            return Err(LinearSolverError::Invalid(
                "solve called before analyze".into(),
            ));
        };
        // A changed pattern would silently corrupt the factor (faer trusts it matches the
        // analysis), and the comparison is cheap next to the factorisation.
        if h.n != pattern.ncols()
            || h.col_ptr != pattern.col_ptr()
            || h.row_idx != pattern.row_idx()
            || h.diag != self.diag
            || h.values.len() != self.damped.len()
        {
            return Err(LinearSolverError::Invalid(
                "the system's pattern differs from the analysed one; call analyze again".into(),
            ));
        }
        check_damping(h.n, damping)?;
        self.damped.copy_from_slice(&h.values);
        for (&p, &d) in self.diag.iter().zip(damping) {
            self.damped[p] += d;
        }
        let a = SparseColMatRef::new(pattern.as_ref(), &self.damped);
        let stack = MemStack::new(&mut self.mem);
        let original = |index: usize| {
            // faer 0.24 reports the failing pivot one-based from its simplicial kernel and
            // zero-based from its supernodal (dense) one, both in the permuted numbering.
            let permuted = match symbolic.raw() {
                SymbolicCholeskyRaw::Simplicial(_) => index.saturating_sub(1),
                SymbolicCholeskyRaw::Supernodal(_) => index,
            };
            let permuted = permuted.min(pattern.ncols().saturating_sub(1));
            match symbolic.perm() {
                Some(perm) => perm.arrays().0[permuted],
                None => permuted,
            }
        };
        // faer's dynamic regularisation stays off (the defaults): LM handles indefiniteness
        // by raising its damping, which it can only do when the failure is reported.
        match self.kind {
            Kind::Llt => symbolic
                .factorize_numeric_llt::<f64>(
                    &mut self.l_values,
                    a,
                    Side::Lower,
                    LltRegularization::default(),
                    self.par,
                    stack,
                    Default::default(),
                )
                .map(|_| ())
                .map_err(|LltError::NonPositivePivot { index }| {
                    LinearSolverError::NotPositiveDefinite {
                        column: original(index),
                    }
                })?,
            Kind::Ldlt => symbolic
                .factorize_numeric_ldlt::<f64>(
                    &mut self.l_values,
                    a,
                    Side::Lower,
                    LdltRegularization::default(),
                    self.par,
                    stack,
                    Default::default(),
                )
                .map(|_| ())
                .map_err(
                    |LdltError::ZeroPivot { index }| LinearSolverError::Singular {
                        column: original(index),
                    },
                )?,
        }
        self.factored = true;
        Ok(())
    }

    /// Overwrites the column-major n × `ncols` matrix `rhs` with the solution for the last
    /// successful factorisation.
    pub(super) fn solve_factored(
        &mut self,
        rhs: &mut [f64],
        ncols: usize,
    ) -> Result<(), LinearSolverError> {
        if let Some(block) = self.block.as_ref().filter(|_| self.factored) {
            return block.solve(rhs, ncols);
        }
        let Some(symbolic) = self.symbolic.as_ref().filter(|_| self.factored) else {
            return Err(LinearSolverError::Invalid(
                "no successful factorisation to solve with".into(),
            ));
        };
        let n = symbolic.nrows();
        if Some(rhs.len()) != n.checked_mul(ncols) {
            return Err(LinearSolverError::Invalid(format!(
                "rhs has length {}, expected n × ncols = {n} × {ncols}",
                rhs.len()
            )));
        }
        if ncols > self.mem_rhs_cols {
            self.mem = scratch(self.scratch_req(symbolic, ncols))?;
            self.mem_rhs_cols = ncols;
        }
        let rhs = MatMut::from_column_major_slice_mut(rhs, n, ncols);
        let stack = MemStack::new(&mut self.mem);
        match self.kind {
            Kind::Llt => LltRef::new(symbolic, &self.l_values).solve_in_place_with_conj(
                Conj::No,
                rhs,
                self.par,
                stack,
            ),
            Kind::Ldlt => LdltRef::new(symbolic, &self.l_values).solve_in_place_with_conj(
                Conj::No,
                rhs,
                self.par,
                stack,
            ),
        }
        Ok(())
    }

    /// The number of values of the factor of `h`'s pattern with AMD on its variable blocks,
    /// counted by blocks from the elimination tree without analysing it (no values, no
    /// scalar ordering); `None` when the blocks are single columns or do not tile H.
    pub(super) fn estimated_len(h: &SparseSystem) -> Option<usize> {
        let (col_ptr, row_idx) = block_pattern(h)?;
        let perm = block_amd_order(&col_ptr, &row_idx).ok()?;
        let dims: Vec<usize> = h.block_offsets.windows(2).map(|w| w[1] - w[0]).collect();
        Some(block::factor_len(&col_ptr, &row_idx, &perm, &dims))
    }

    /// The number of values of the analysed factor L.
    pub(super) fn len(&self) -> Option<usize> {
        match &self.block {
            Some(block) => Some(block.len()),
            None => self.symbolic.as_ref().map(|s| s.len_val()),
        }
    }

    /// Whether the last analysis chose the factorisation by blocks.
    #[cfg(test)]
    pub(super) fn uses_blocks(&self) -> bool {
        self.block.is_some()
    }

    /// Whether faer chose its supernodal variant in the last analysis.
    #[cfg(test)]
    pub(super) fn is_supernodal(&self) -> Option<bool> {
        self.symbolic
            .as_ref()
            .map(|s| matches!(s.raw(), SymbolicCholeskyRaw::Supernodal(_)))
    }

    /// factorize + solve_factored for one right-hand side, into `x`.
    pub(super) fn solve(
        &mut self,
        h: &SparseSystem,
        damping: &[f64],
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        check_rhs(h.n, rhs, x)?;
        self.factorize(h, damping)?;
        x.copy_from_slice(rhs);
        self.solve_factored(x, 1)
    }
}

/// Defines a sparse direct solver on [`SymbolicFactor`]: the type, its constructors and the
/// [`LinearSolver`] implementation, shared by [`SparseCholesky`] and
/// [`SparseLdlt`](super::SparseLdlt), which differ only in the numeric factorisation.
macro_rules! sparse_direct_solver {
    ($(#[$doc:meta])* $name:ident, $kind:expr, $label:literal) => {
        $(#[$doc])*
        #[derive(Debug)]
        pub struct $name {
            ordering: Ordering,
            factor: SymbolicFactor,
        }

        impl Default for $name {
            /// AMD ordering, sequential.
            fn default() -> Self {
                Self::new(Ordering::Amd)
            }
        }

        impl $name {
            /// A solver that uses `ordering` and runs sequentially ([`Par::Seq`]).
            pub fn new(ordering: Ordering) -> Self {
                Self {
                    ordering,
                    factor: SymbolicFactor::new($kind),
                }
            }

            /// Sets faer's parallelism for the numeric factorisation and solves, e.g.
            /// `Par::rayon(0)` for all threads of the current rayon pool. The default is
            /// [`Par::Seq`]. Takes effect at the next [`analyze`](LinearSolver::analyze).
            #[must_use]
            pub fn with_parallelism(mut self, par: Par) -> Self {
                self.factor.set_parallelism(par);
                self
            }

            /// The parallelism in use.
            pub fn parallelism(&self) -> Par {
                self.factor.parallelism()
            }

            /// The ordering in use.
            pub fn ordering(&self) -> &Ordering {
                &self.ordering
            }

            /// Factorises H + diag(`damping`) (`damping` empty for none) on the analysed
            /// pattern and keeps the factor for [`solve_factored`](Self::solve_factored),
            /// e.g. to compute marginal covariances from several right-hand sides.
            ///
            /// # Errors
            /// The failing pivot as described on the type, with the column in the original
            /// numbering; [`LinearSolverError::Invalid`] if
            /// [`analyze`](LinearSolver::analyze) was not called or `h`'s pattern differs from
            /// the analysed one.
            pub fn factorize(
                &mut self,
                h: &SparseSystem,
                damping: &[f64],
            ) -> Result<(), LinearSolverError> {
                self.factor.factorize(h, damping)
            }

            /// Solves with the last successful [`factorize`](Self::factorize) in place: `rhs`
            /// is the column-major n × `ncols` right-hand side on entry and the solution on
            /// return. Scratch for more columns than before is allocated on first use.
            ///
            /// # Errors
            /// [`LinearSolverError::Invalid`] if there is no successful factorisation or
            /// `rhs.len() != n * ncols`.
            pub fn solve_factored(
                &mut self,
                rhs: &mut [f64],
                ncols: usize,
            ) -> Result<(), LinearSolverError> {
                self.factor.solve_factored(rhs, ncols)
            }
        }

        impl LinearSolver for $name {
            fn name(&self) -> &'static str {
                $label
            }

            fn analyze(
                &mut self,
                h: &SparseSystem,
                _j: Option<&JacobianSystem>,
            ) -> Result<(), LinearSolverError> {
                self.factor.analyze(h, &self.ordering)
            }

            fn solve(
                &mut self,
                h: &SparseSystem,
                _j: Option<&JacobianSystem>,
                damping: &[f64],
                rhs: &[f64],
                x: &mut [f64],
            ) -> Result<(), LinearSolverError> {
                self.factor.solve(h, damping, rhs, x)
            }

            fn factor_len(&self) -> Option<usize> {
                self.factor.len()
            }

            fn factor_len_of(&self, h: &SparseSystem) -> Option<usize> {
                match self.ordering {
                    Ordering::Amd => SymbolicFactor::estimated_len(h),
                    _ => None,
                }
            }

            fn solves_again(&self) -> bool {
                true
            }

            fn solve_again(&mut self, rhs: &mut [f64]) -> Result<(), LinearSolverError> {
                self.factor.solve_factored(rhs, 1)
            }
        }
    };
}
pub(super) use sparse_direct_solver;

sparse_direct_solver! {
    /// Sparse Cholesky factorisation (H + diag(d)) = P L Lᵀ Pᵀ of the normal equations, with
    /// faer.
    ///
    /// [`analyze`](LinearSolver::analyze) computes the fill-reducing ordering and the symbolic
    /// factor once per pattern (by blocks when every variable block is at most 3 wide and the
    /// fill is moderate, as in planar pose graphs; faer's supernodal kernels for systems of
    /// 6×6 or larger blocks; else faer's automatic choice) and allocates the factor values and
    /// scratch; every
    /// [`solve`](LinearSolver::solve) then only refactorises numerically into those buffers.
    /// faer's dynamic regularisation is off, so a matrix that is not positive definite is
    /// reported as [`LinearSolverError::NotPositiveDefinite`], with the column in the original
    /// numbering.
    SparseCholesky,
    Kind::Llt,
    "sparse-cholesky"
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Lower triangle of a dense symmetric matrix (every lower entry stored).
    fn dense_lower(a: &[Vec<f64>]) -> SparseSystem {
        let n = a.len();
        let mut h = SparseSystem {
            n,
            col_ptr: vec![0],
            block_offsets: vec![0, n],
            ..Default::default()
        };
        for (j, _) in a.iter().enumerate() {
            for (i, row) in a.iter().enumerate().skip(j) {
                if i == j {
                    h.diag.push(h.values.len());
                }
                h.row_idx.push(i);
                h.values.push(row[j]);
            }
            h.col_ptr.push(h.values.len());
        }
        h
    }

    fn diagonally_dominant_dense(n: usize) -> Vec<Vec<f64>> {
        (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| {
                        if i == j {
                            2.0 * n as f64
                        } else {
                            (((i * 7 + j * 7) % 11) as f64 - 5.0) / 5.0
                        }
                    })
                    .collect()
            })
            .collect()
    }

    /// A fully dense pattern makes faer go supernodal, where the failing pivot is reported
    /// relative to a supernode and then offset; check the mapping there too.
    #[test]
    fn supernodal_not_positive_definite_maps_column() {
        let n = 160;
        for k in [0, 17, 101, 159] {
            let mut a = diagonally_dominant_dense(n);
            a[k][k] = -1e3;
            let h = dense_lower(&a);
            let mut s = SparseCholesky::new(Ordering::Amd);
            s.analyze(&h, None).unwrap();
            assert_eq!(s.factor.is_supernodal(), Some(true));
            assert_eq!(
                s.factorize(&h, &[]),
                Err(LinearSolverError::NotPositiveDefinite { column: k })
            );
        }
    }

    #[test]
    fn supernodal_zero_pivot_maps_column() {
        let n = 160;
        let k = 42;
        let mut a = diagonally_dominant_dense(n);
        for (i, row) in a.iter_mut().enumerate() {
            row[k] = 0.0;
            if i == k {
                row.fill(0.0);
            }
        }
        let h = dense_lower(&a);
        let mut s = SymbolicFactor::new(Kind::Ldlt);
        s.analyze(&h, &Ordering::Amd).unwrap();
        assert_eq!(s.is_supernodal(), Some(true));
        assert_eq!(
            s.factorize(&h, &[]),
            Err(LinearSolverError::Singular { column: k })
        );
    }

    #[test]
    fn tridiagonal_is_simplicial_and_solves() {
        let n: usize = 30;
        let a: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| match i.abs_diff(j) {
                        0 => 4.0,
                        1 => -1.0,
                        _ => 0.0,
                    })
                    .collect()
            })
            .collect();
        let mut h = dense_lower(&a);
        // Drop the structural zeros so the pattern is the tridiagonal one.
        // Scalar blocks: a system without block structure keeps faer's automatic choice.
        let mut sparse = SparseSystem {
            n,
            col_ptr: vec![0],
            block_offsets: (0..=n).collect(),
            ..Default::default()
        };
        for j in 0..n {
            for p in h.col_ptr[j]..h.col_ptr[j + 1] {
                if h.values[p] != 0.0 {
                    if h.row_idx[p] == j {
                        sparse.diag.push(sparse.values.len());
                    }
                    sparse.row_idx.push(h.row_idx[p]);
                    sparse.values.push(h.values[p]);
                }
            }
            sparse.col_ptr.push(sparse.values.len());
        }
        h = sparse;
        let mut s = SparseCholesky::default();
        s.analyze(&h, None).unwrap();
        assert_eq!(s.factor.is_supernodal(), Some(false));
        let b: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let mut x = vec![0.0; n];
        s.solve(&h, None, &[], &b, &mut x).unwrap();
        let mut ax = vec![0.0; n];
        h.mul_vec(&x, &mut ax);
        let err: f64 = ax.iter().zip(&b).map(|(u, v)| (u - v).abs()).sum();
        assert!(err < 1e-10, "residual {err}");
    }

    #[test]
    fn check_system_rejects_malformed() {
        let a = diagonally_dominant_dense(3);
        let good = dense_lower(&a);
        assert!(check_system(&good).is_ok());
        let mut upper = good.clone();
        upper.row_idx[1] = 0; // duplicate row 0 in column 0
        assert!(check_system(&upper).is_err());
        let mut bad_diag = good.clone();
        bad_diag.diag[1] = 0;
        assert!(check_system(&bad_diag).is_err());
        let mut short = good;
        short.values.pop();
        assert!(check_system(&short).is_err());
    }

    #[test]
    fn cholesky_takes_the_block_factor_for_small_sparse_blocks_only() {
        use crate::linear::block::tests::system;
        use nalgebra::DVector;
        // Pose-sized blocks with little fill go by blocks; wider blocks, or a factor denser
        // than BLOCK_FACTOR_MAX_DENSITY (80 blocks, nearly dense), go to faer.
        for (dims, extra, blocks) in [
            (vec![3; 30], 10, true),
            (vec![6; 10], 10, true),
            (vec![7; 10], 10, false),
            (vec![3; 80], 1600, false),
        ] {
            let (a, h) = system(&dims, extra, 6);
            let mut s = SparseCholesky::default();
            s.analyze(&h, None).unwrap();
            assert_eq!(s.factor.uses_blocks(), blocks, "{dims:?}");
            let b: Vec<f64> = (0..h.n).map(|i| i as f64).collect();
            let mut x = vec![0.0; h.n];
            s.solve(&h, None, &[], &b, &mut x).unwrap();
            let expected = a.cholesky().unwrap().solve(&DVector::from_vec(b));
            let err = (DVector::from_vec(x) - &expected).amax();
            assert!(err < 1e-10 * expected.amax(), "{dims:?}: error {err}");
            // A pattern other than the analysed one is refused, not misread.
            let (_, other) = system(&dims, extra + 2, 7);
            assert!(s.factorize(&other, &[]).is_err());
        }
    }
}
