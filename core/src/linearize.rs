//! The sparsity structure of a problem and its linearisation: per-factor residuals and
//! Jacobians computed in parallel, then scattered serially (hence deterministically, whatever
//! the number of threads) into the lower-triangular Hessian H = JᵀJ and the gradient g = Jᵀr,
//! whose pattern is built once per structure.

use std::collections::HashMap;

use rayon::prelude::*;

use crate::error::Error;
use crate::factor::Factor;
use crate::key::Key;
use crate::linear::{JacobianSystem, SparseSystem};
use crate::problem::{Entry, Problem};
use crate::robust::{RobustMode, robustify};
use crate::values::{Values, Variable};

/// One (row block, column block) product JᵢᵀJⱼ that a factor adds to H.
#[derive(Clone, Copy, Debug)]
struct Pair {
    row_slot: usize,
    col_slot: usize,
    diagonal: bool,
    /// For off-diagonal blocks: rows of earlier off-diagonal blocks in the column block.
    base: usize,
}

/// One variable of a factor.
#[derive(Clone, Copy, Debug)]
struct Slot {
    /// Storage position in `Values`.
    pos: usize,
    /// Its block, `None` for a constant variable.
    block: Option<usize>,
    /// Its first column in the factor's Jacobian.
    col: usize,
    /// The row offset of this factor inside the columns of its block in J.
    jac_base: usize,
}

/// Where a factor's pieces live. Its slots and pairs are ranges of the structure's flat
/// arrays rather than vectors of their own: on city10000 that halves the structure's memory.
#[derive(Clone, Copy, Debug)]
struct Layout {
    id: usize,
    m: usize,
    /// Columns of its Jacobian.
    n: usize,
    r_off: usize,
    j_off: usize,
    slots: (usize, usize),
    pairs: (usize, usize),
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
                pos,
                block: None,
                col,
                jac_base: 0,
            });
            col += values.at(pos).tangent_dim();
        }
        let m = entry.factor.residual_dim();
        layouts.push(Layout {
            id,
            m,
            n: col,
            r_off,
            j_off,
            slots: (start, slots.len()),
            pairs: (0, 0),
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

/// The compressed-column pattern of H's lower triangle for free blocks of sizes `dims`, and
/// for each off-diagonal block (row block, column block) the rows of the earlier off-diagonal
/// blocks in its column block.
fn lower_pattern(
    layouts: &[Layout],
    slots: &[Slot],
    dims: &[usize],
) -> (SparseSystem, HashMap<(usize, usize), usize>) {
    let mut offsets = vec![0];
    for d in dims {
        offsets.push(offsets[offsets.len() - 1] + d);
    }
    let n = offsets[offsets.len() - 1];
    // Off-diagonal row blocks of each column block (lower triangle: row > column).
    let mut rows_of: Vec<Vec<usize>> = vec![Vec::new(); dims.len()];
    for l in layouts {
        let own = &slots[l.slots.0..l.slots.1];
        for a in own.iter().filter_map(|s| s.block) {
            for b in own.iter().filter_map(|s| s.block) {
                if a > b {
                    rows_of[b].push(a);
                }
            }
        }
    }
    let mut base_of: HashMap<(usize, usize), usize> = HashMap::new();
    for (col, rows) in rows_of.iter_mut().enumerate() {
        rows.sort_unstable();
        rows.dedup();
        let mut cum = 0;
        for &row in rows.iter() {
            base_of.insert((row, col), cum);
            cum += dims[row];
        }
    }
    // Sized exactly: H is the largest buffer of a bundle adjustment problem, and growing it
    // by doubling held up to twice its size at the peak.
    let nnz: usize = rows_of
        .iter()
        .enumerate()
        .map(|(b, rows)| {
            let d = dims[b];
            d * (d + 1) / 2 + d * rows.iter().map(|&r| dims[r]).sum::<usize>()
        })
        .sum();
    let mut col_ptr = Vec::with_capacity(n + 1);
    let mut row_idx = Vec::with_capacity(nnz);
    col_ptr.push(0);
    for (b, rows) in rows_of.iter().enumerate() {
        for k in 0..dims[b] {
            row_idx.extend(offsets[b] + k..offsets[b + 1]);
            for &r in rows {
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
    };
    (h, base_of)
}

/// The (row slot, column slot) pairs of free variables of each factor, lower triangle, with
/// where their block sits in H; records each layout's range of them.
fn block_pairs(
    layouts: &mut [Layout],
    slots: &[Slot],
    base_of: &HashMap<(usize, usize), usize>,
) -> Vec<Pair> {
    let mut pairs = Vec::with_capacity(3 * layouts.len());
    for l in layouts {
        let own = &slots[l.slots.0..l.slots.1];
        let start = pairs.len();
        for (a, sa) in own.iter().enumerate() {
            for (b, sb) in own.iter().enumerate() {
                let (Some(ba), Some(bb)) = (sa.block, sb.block) else {
                    continue;
                };
                if ba < bb {
                    continue;
                }
                let diagonal = ba == bb;
                let base = if diagonal { 0 } else { base_of[&(ba, bb)] };
                pairs.push(Pair {
                    row_slot: a,
                    col_slot: b,
                    diagonal,
                    base,
                });
            }
        }
        l.pairs = (start, pairs.len());
    }
    pairs
}

impl Structure {
    /// Builds the structure of `problem`, with the Jacobian pattern when `with_jacobian`.
    pub fn new(problem: &Problem, with_jacobian: bool) -> Result<Self, Error> {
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
            slot.block = block_of[slot.pos];
        }
        let dims: Vec<usize> = free.iter().map(|&p| values.at(p).tangent_dim()).collect();
        let (h, base_of) = lower_pattern(&layouts, &slots, &dims);
        let pairs = block_pairs(&mut layouts, &slots, &base_of);
        let n = h.n;
        let mut s = Structure {
            keys: free.iter().map(|&p| values.keys()[p]).collect(),
            free,
            layouts,
            slots,
            pairs,
            h,
            gradient: vec![0.0; n],
            r_buf: vec![0.0; residuals],
            j_buf: vec![0.0; jacobian_len],
            jacobian: None,
            unobserved,
            parallel: true,
        };
        if with_jacobian {
            s.build_jacobian_pattern();
        }
        Ok(s)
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

    fn build_jacobian_pattern(&mut self) {
        let offs = &self.h.block_offsets;
        let nb = self.free.len();
        let mut rows_in_block = vec![0usize; nb];
        for l in &self.layouts {
            for slot in &mut self.slots[l.slots.0..l.slots.1] {
                if let Some(b) = slot.block {
                    slot.jac_base = rows_in_block[b];
                    rows_in_block[b] += l.m;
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
            for slot in &self.slots[l.slots.0..l.slots.1] {
                if let Some(b) = slot.block {
                    for &ptr in &col_ptr[offs[b]..offs[b + 1]] {
                        let start = ptr + slot.jac_base;
                        for (i, r) in row_idx[start..start + l.m].iter_mut().enumerate() {
                            *r = l.r_off + i;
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
        let mut r_rest = self.r_buf.as_mut_slice();
        let mut j_rest = self.j_buf.as_mut_slice();
        let mut jobs = Vec::with_capacity(self.layouts.len());
        for l in &self.layouts {
            let (r, rest) = r_rest.split_at_mut(l.m);
            r_rest = rest;
            let size = l.m * l.n;
            let (j, rest) = j_rest.split_at_mut(size);
            j_rest = rest;
            jobs.push((l, r, j));
        }
        let slots = &self.slots;
        let one = |vars: &mut Vec<_>, (l, r, j): (&Layout, &mut [f64], &mut [f64])| {
            let entry = problem.factors[l.id]
                .as_ref()
                .ok_or(Error::MissingFactor(l.id))?;
            vars.clear();
            vars.extend(slots[l.slots.0..l.slots.1].iter().map(|s| values.at(s.pos)));
            evaluate_one(l.id, entry, vars, r, jacobians.then_some(j), mode)
        };
        // One argument buffer per rayon job rather than an allocation per factor; below a few
        // hundred factors, or on one thread, the serial loop saves rayon's start-up.
        let parts: Vec<Result<(f64, f64), Error>> = if self.parallel && jobs.len() >= 256 {
            jobs.into_par_iter().map_init(Vec::new, one).collect()
        } else {
            let mut vars = Vec::new();
            jobs.into_iter().map(|job| one(&mut vars, job)).collect()
        };
        let mut eval = Evaluation::default();
        for p in parts {
            let (rho, s) = p?;
            eval.cost += 0.5 * rho;
            eval.chi2 += s;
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
        self.gradient.fill(0.0);
        // Compiled for the machine's widest vectors, chosen at run time (see `Target`).
        pulp::Arch::new().dispatch(Target {
            offsets: &h.block_offsets,
            col_ptr: &h.col_ptr,
            values: &mut h.values,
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
                let m = l.m;
                for slot in &self.slots[l.slots.0..l.slots.1] {
                    let Some(b) = slot.block else { continue };
                    for k in 0..offs[b + 1] - offs[b] {
                        let src = l.j_off + (slot.col + k) * m;
                        let dst = jac.col_ptr[offs[b] + k] + slot.jac_base;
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
            let r = &self.r_buf[l.r_off..l.r_off + l.m];
            let j = &self.j_buf[l.j_off..l.j_off + l.m * l.n];
            let own = &self.slots[l.slots.0..l.slots.1];
            let pairs = &self.pairs[l.pairs.0..l.pairs.1];
            // Literal residual dimensions (a reprojection's 2, the 3 and 6 of planar and
            // spatial pose graphs) let the compiler unroll the inlined kernel's dot products.
            match l.m {
                2 => self.add(own, pairs, r, j, 2),
                3 => self.add(own, pairs, r, j, 3),
                6 => self.add(own, pairs, r, j, 6),
                m => self.add(own, pairs, r, j, m),
            }
        }
    }
}

impl Target<'_> {
    /// Adds one factor's Jᵀr to the gradient and JᵀJ to H: `own` are its variable slots,
    /// `pairs` its blocks of H, `r` its m residuals and `j` its m × n Jacobian (column-major).
    #[inline(always)]
    fn add(&mut self, own: &[Slot], pairs: &[Pair], r: &[f64], j: &[f64], m: usize) {
        let offs = self.offsets;
        let col = |c: usize| &j[c * m..(c + 1) * m];
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        for slot in own {
            if let Some(b) = slot.block {
                for i in 0..offs[b + 1] - offs[b] {
                    self.gradient[offs[b] + i] += dot(col(slot.col + i), r);
                }
            }
        }
        for p in pairs {
            let (rs, cs) = (own[p.row_slot], own[p.col_slot]);
            let (Some(bi), Some(bj)) = (rs.block, cs.block) else {
                continue;
            };
            let (di, dj, oj) = (offs[bi + 1] - offs[bi], offs[bj + 1] - offs[bj], offs[bj]);
            for k in 0..dj {
                let jc = col(cs.col + k);
                let ptr = self.col_ptr[oj + k];
                // A diagonal block stores rows k.. of its column k; an off-diagonal one all
                // of its rows, after the column's diagonal part and the blocks above it.
                let (first, start) = if p.diagonal {
                    (k, ptr)
                } else {
                    (0, ptr + (dj - k) + p.base)
                };
                let dst = &mut self.values[start..start + di - first];
                for (i, v) in dst.iter_mut().enumerate() {
                    *v += dot(col(rs.col + first + i), jc);
                }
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
