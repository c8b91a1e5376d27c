//! The Schur complement solvers against plain sparse Cholesky on bundle-adjustment-shaped
//! systems: the same step to 1e-9, with damping, in any block order, with the eliminated set
//! named or detected; and their errors.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use nalgebra::DMatrix;
use sextant_core::linear::{
    DenseSchur, IterativeSchur, LinearSolver, LinearSolverError, SchurOrdering, SparseCholesky,
    SparseSchur, SparseSystem, SplitBlocks,
};

/// xorshift64*: deterministic and dependency-free.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// H = JᵀJ of a bundle-adjustment Jacobian: 2-row observations of a point (3) by a camera
/// (9), every point seen by 2 to 4 of the cameras, plus a weak prior on each camera so that H
/// is positive definite without damping. `camera_first` puts the camera blocks first in the
/// numbering, else the blocks are interleaved (points between cameras).
struct Bundle {
    h: DMatrix<f64>,
    /// Block dimensions in order.
    dims: Vec<usize>,
    /// Which blocks are points.
    points: Vec<usize>,
}

fn bundle(cameras: usize, points: usize, interleave: bool, seed: u64) -> Bundle {
    let mut rng = Rng(seed | 1);
    // Block order: cameras then points, or a point after every camera.
    let mut kinds = Vec::new(); // (is_point, index)
    if interleave {
        for k in 0..cameras.max(points) {
            if k < cameras {
                kinds.push((false, k));
            }
            if k < points {
                kinds.push((true, k));
            }
        }
    } else {
        kinds.extend((0..cameras).map(|k| (false, k)));
        kinds.extend((0..points).map(|k| (true, k)));
    }
    let dims: Vec<usize> = kinds.iter().map(|&(p, _)| if p { 3 } else { 9 }).collect();
    let mut offsets = vec![0];
    for d in &dims {
        offsets.push(offsets.last().unwrap() + d);
    }
    let n = *offsets.last().unwrap();
    let block = |point: bool, k: usize| kinds.iter().position(|&b| b == (point, k)).unwrap();
    let mut h = DMatrix::zeros(n, n);
    let mut add = |cols: &[(usize, usize)], rng: &mut Rng| {
        // One residual row at a time: J row with random entries on the given blocks.
        let mut row = vec![0.0; n];
        for &(b, _) in cols {
            for v in &mut row[offsets[b]..offsets[b + 1]] {
                *v = rng.uniform();
            }
        }
        for i in 0..n {
            for j in 0..n {
                h[(i, j)] += row[i] * row[j];
            }
        }
    };
    for p in 0..points {
        let seen = 2 + p % 3;
        for s in 0..seen {
            let c = (p * 7 + s * 3) % cameras;
            for _ in 0..2 {
                add(&[(block(false, c), 0), (block(true, p), 0)], &mut rng);
            }
        }
    }
    for c in 0..cameras {
        let b = block(false, c);
        for i in offsets[b]..offsets[b + 1] {
            h[(i, i)] += 0.1;
        }
    }
    let points = (0..points).map(|p| block(true, p)).collect();
    Bundle { h, dims, points }
}

/// The lower triangle of `h` on its block pattern (blocks with any nonzero entry are stored
/// whole, the diagonal blocks always).
fn system(h: &DMatrix<f64>, dims: &[usize]) -> SparseSystem {
    let n = h.nrows();
    let mut offsets = vec![0];
    for d in dims {
        offsets.push(offsets.last().unwrap() + d);
    }
    let block_of = |i: usize| offsets.partition_point(|&o| o <= i) - 1;
    let nb = dims.len();
    let mut coupled = vec![vec![false; nb]; nb];
    for i in 0..n {
        for j in 0..n {
            if h[(i, j)] != 0.0 {
                coupled[block_of(i)][block_of(j)] = true;
            }
        }
    }
    let mut s = SparseSystem {
        n,
        col_ptr: vec![0],
        block_offsets: offsets.clone(),
        ..Default::default()
    };
    for j in 0..n {
        for i in j..n {
            if i == j || coupled[block_of(i)][block_of(j)] {
                if i == j {
                    s.diag.push(s.row_idx.len());
                }
                s.row_idx.push(i);
                s.values.push(h[(i, j)]);
            }
        }
        s.col_ptr.push(s.row_idx.len());
    }
    s
}

/// `h` with the off-diagonal blocks between each of `blocks` and the others moved out of the
/// compressed columns into [`SparseSystem::split`], as the optimiser stores them for a Schur
/// solver.
fn split(h: &SparseSystem, blocks: &[usize]) -> SparseSystem {
    let offs = &h.block_offsets;
    let block_of = |i: usize| offs.partition_point(|&o| o <= i) - 1;
    let is_split = |b: usize| blocks.contains(&b);
    let dim = |b: usize| offs[b + 1] - offs[b];
    // (split block, partner) → H[partner, split] column-major.
    let mut dense = std::collections::BTreeMap::<(usize, usize), Vec<f64>>::new();
    let mut out = SparseSystem {
        n: h.n,
        col_ptr: vec![0],
        block_offsets: offs.clone(),
        ..Default::default()
    };
    for j in 0..h.n {
        for p in h.col_ptr[j]..h.col_ptr[j + 1] {
            let (i, v) = (h.row_idx[p], h.values[p]);
            let (bi, bj) = (block_of(i), block_of(j));
            if bi != bj && is_split(bi) != is_split(bj) {
                // Entry (i, j) of H is entry (partner row, split column) of H[p, e] or its
                // transpose.
                let (e, partner, r, c) = if is_split(bj) {
                    (bj, bi, i - offs[bi], j - offs[bj])
                } else {
                    (bi, bj, j - offs[bj], i - offs[bi])
                };
                let block = dense
                    .entry((e, partner))
                    .or_insert_with(|| vec![0.0; dim(partner) * dim(e)]);
                block[c * dim(partner) + r] = v;
            } else {
                if i == j {
                    out.diag.push(out.row_idx.len());
                }
                out.row_idx.push(i);
                out.values.push(v);
            }
        }
        out.col_ptr.push(out.row_idx.len());
    }
    let mut sb = SplitBlocks {
        ptr: vec![0],
        starts: vec![0],
        ..Default::default()
    };
    let mut sorted = blocks.to_vec();
    sorted.sort_unstable();
    for e in sorted {
        sb.blocks.push(e);
        for ((_, partner), values) in dense.range((e, 0)..(e + 1, 0)) {
            sb.partners.push(*partner);
            sb.values.extend(values);
            sb.starts.push(sb.values.len());
        }
        sb.ptr.push(sb.partners.len());
    }
    out.split = sb;
    out
}

fn solve(
    solver: &mut dyn LinearSolver,
    h: &SparseSystem,
    damping: &[f64],
    rhs: &[f64],
) -> Vec<f64> {
    let mut x = vec![0.0; h.n];
    solver.analyze(h, None).unwrap();
    solver.solve(h, None, damping, rhs, &mut x).unwrap();
    x
}

fn max_rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

fn schur_solvers(ordering: SchurOrdering) -> Vec<Box<dyn LinearSolver>> {
    vec![
        Box::new(DenseSchur::new(ordering.clone())),
        Box::new(SparseSchur::new(ordering.clone())),
        Box::new(IterativeSchur::new(ordering).with_tolerance(1e-14)),
    ]
}

/// Each Schur solver gives the step of sparse Cholesky on the whole system to 1e-9, with and
/// without damping, for cameras first and for interleaved blocks, eliminating the detected
/// set and the named one.
#[test]
fn schur_steps_match_sparse_cholesky() {
    for interleave in [false, true] {
        let b = bundle(6, 40, interleave, 7 + interleave as u64);
        let h = system(&b.h, &b.dims);
        let mut rng = Rng(99);
        let rhs: Vec<f64> = (0..h.n).map(|_| rng.uniform()).collect();
        let damping: Vec<f64> = h.diag.iter().map(|&p| 1e-3 * h.values[p]).collect();
        for damp in [&[][..], &damping[..]] {
            let reference = solve(&mut SparseCholesky::default(), &h, damp, &rhs);
            for ordering in [SchurOrdering::Auto, SchurOrdering::Blocks(b.points.clone())] {
                for mut solver in schur_solvers(ordering.clone()) {
                    let x = solve(solver.as_mut(), &h, damp, &rhs);
                    let diff = max_rel_diff(&x, &reference);
                    assert!(
                        diff < 1e-9,
                        "{} ({ordering:?}, interleave {interleave}, damped {}): {diff:e}",
                        solver.name(),
                        !damp.is_empty()
                    );
                }
            }
        }
    }
}

/// With the points' couplings stored as split blocks (as the optimiser stores them for a
/// Schur solver) the steps are the same, the products with H are unchanged, and the solvers
/// that factorise H itself refuse the system.
#[test]
fn split_blocks_give_the_same_step_and_products() {
    for interleave in [false, true] {
        let b = bundle(6, 40, interleave, 21 + interleave as u64);
        let whole = system(&b.h, &b.dims);
        let h = split(&whole, &b.points);
        assert!(!h.split.is_empty() && h.values.len() < whole.values.len());
        let mut rng = Rng(5);
        let v: Vec<f64> = (0..h.n).map(|_| rng.uniform()).collect();
        let (mut a, mut c) = (vec![0.0; h.n], vec![0.0; h.n]);
        whole.mul_vec(&v, &mut a);
        h.mul_vec(&v, &mut c);
        assert!(max_rel_diff(&c, &a) < 1e-12, "mul_vec");
        let (qa, qc) = (whole.quadratic_form(&v), h.quadratic_form(&v));
        assert!((qa - qc).abs() <= 1e-12 * qa.abs(), "{qa} against {qc}");
        let damping: Vec<f64> = h.diag.iter().map(|&p| 1e-3 * h.values[p]).collect();
        let reference = solve(&mut SparseCholesky::default(), &whole, &damping, &v);
        for ordering in [SchurOrdering::Auto, SchurOrdering::Blocks(b.points.clone())] {
            for mut solver in schur_solvers(ordering.clone()) {
                let x = solve(solver.as_mut(), &h, &damping, &v);
                let diff = max_rel_diff(&x, &reference);
                assert!(diff < 1e-9, "{} ({ordering:?}): {diff:e}", solver.name());
            }
        }
        assert!(matches!(
            SparseCholesky::default().analyze(&h, None),
            Err(LinearSolverError::Invalid(m)) if m.contains("split")
        ));
        // Split blocks must be eliminated ones: here the cameras are eliminated instead.
        let cameras: Vec<usize> = (0..b.dims.len())
            .filter(|k| !b.points.contains(k))
            .collect();
        let mut s = DenseSchur::new(SchurOrdering::Blocks(cameras));
        assert!(matches!(
            s.analyze(&h, None),
            Err(LinearSolverError::Invalid(m)) if m.contains("not eliminated")
        ));
    }
}

/// The automatic rule eliminates exactly the points; naming the cameras instead (also an
/// independent set here, as no two cameras share an entry) gives the same step too.
#[test]
fn automatic_rule_and_other_eliminations() {
    let b = bundle(5, 30, false, 3);
    let h = system(&b.h, &b.dims);
    let mut s = DenseSchur::default();
    s.analyze(&h, None).unwrap();
    assert_eq!(s.eliminated_blocks(), 30);
    assert_eq!(s.reduced_dim(), 45);
    let rhs: Vec<f64> = (0..h.n).map(|i| (i as f64).sin()).collect();
    let reference = solve(&mut SparseCholesky::default(), &h, &[], &rhs);
    for mut solver in schur_solvers(SchurOrdering::Blocks((0..5).collect())) {
        let x = solve(solver.as_mut(), &h, &[], &rhs);
        assert!(max_rel_diff(&x, &reference) < 1e-9, "{}", solver.name());
    }
    // Nothing to eliminate (all blocks the same size): the Schur solvers are plain Cholesky.
    let uniform = system(
        &DMatrix::from_fn(12, 12, |i, j| if i == j { 4.0 } else { 0.5 }),
        &[3; 4],
    );
    let rhs: Vec<f64> = (0..12).map(|i| i as f64).collect();
    let reference = solve(&mut SparseCholesky::default(), &uniform, &[], &rhs);
    let mut none = SparseSchur::default();
    let x = solve(&mut none, &uniform, &[], &rhs);
    assert_eq!(none.eliminated_blocks(), 0);
    assert!(max_rel_diff(&x, &reference) < 1e-12);
}

#[test]
fn connected_or_unknown_blocks_are_refused() {
    let b = bundle(4, 10, false, 5);
    let h = system(&b.h, &b.dims);
    // Camera 0 and a point it sees are connected.
    let mut s = SparseSchur::new(SchurOrdering::Blocks(vec![0, b.points[0]]));
    assert!(
        matches!(s.analyze(&h, None), Err(LinearSolverError::Invalid(m)) if m.contains("unconnected"))
    );
    let mut s = DenseSchur::new(SchurOrdering::Blocks(vec![99]));
    assert!(matches!(
        s.analyze(&h, None),
        Err(LinearSolverError::Invalid(_))
    ));
    let mut s = IterativeSchur::new(SchurOrdering::Blocks(vec![4, 4]));
    assert!(matches!(
        s.analyze(&h, None),
        Err(LinearSolverError::Invalid(_))
    ));
}

/// A point block that is not positive definite is reported with its column in H's numbering,
/// so LM can raise its damping; the same for a kept (camera) column.
#[test]
fn not_positive_definite_names_the_column() {
    let b = bundle(3, 8, false, 11);
    let mut h = b.h.clone();
    let point_col = 27 + 3 * 2 + 1; // point 2, second coordinate
    h[(point_col, point_col)] = -50.0;
    let sys = system(&h, &b.dims);
    let rhs = vec![1.0; sys.n];
    for mut solver in schur_solvers(SchurOrdering::Auto) {
        let mut x = vec![0.0; sys.n];
        solver.analyze(&sys, None).unwrap();
        assert_eq!(
            solver.solve(&sys, None, &[], &rhs, &mut x),
            Err(LinearSolverError::NotPositiveDefinite { column: point_col }),
            "{}",
            solver.name()
        );
    }
    let mut h = b.h.clone();
    h[(4, 4)] = -1e6;
    let sys = system(&h, &b.dims);
    let mut dense = DenseSchur::default();
    let mut x = vec![0.0; sys.n];
    dense.analyze(&sys, None).unwrap();
    assert_eq!(
        dense.solve(&sys, None, &[], &rhs, &mut x),
        Err(LinearSolverError::NotPositiveDefinite { column: 4 })
    );
}
