//! Checks every linear solver against dense nalgebra solves on random sparse systems.

// clippy's allow-unwrap-in-tests covers only `#[test]` functions, not the shared helpers.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use faer::Par;
use nalgebra::{DMatrix, DVector};
use sextant_core::linear::{
    ConjugateGradient, DenseCholesky, JacobianSystem, LinearSolver, LinearSolverError, Ordering,
    SparseCholesky, SparseLdlt, SparseQr, SparseSystem,
};

/// xorshift64*: deterministic and dependency-free.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [-1, 1).
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut p: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            p.swap(i, self.below(i + 1));
        }
        p
    }
}

/// A symmetric matrix with the structural pattern its sparse form must keep, even where a
/// value happens to be zero.
struct Problem {
    h: DMatrix<f64>,
    mask: DMatrix<bool>,
    blocks: Vec<usize>,
}

impl Problem {
    fn n(&self) -> usize {
        self.h.nrows()
    }

    /// The lower triangle in the form the solvers take.
    fn system(&self) -> SparseSystem {
        let n = self.n();
        let mut s = SparseSystem {
            n,
            col_ptr: vec![0],
            block_offsets: self.blocks.clone(),
            ..Default::default()
        };
        for j in 0..n {
            for i in j..n {
                if i == j || self.mask[(i, j)] {
                    if i == j {
                        s.diag.push(s.values.len());
                    }
                    s.row_idx.push(i);
                    s.values.push(self.h[(i, j)]);
                }
            }
            s.col_ptr.push(s.values.len());
        }
        s
    }
}

/// A sparse m × n matrix given by its structure (mask) and values.
struct Sparse {
    a: DMatrix<f64>,
    mask: DMatrix<bool>,
}

impl Sparse {
    fn new(m: usize, n: usize) -> Self {
        Self {
            a: DMatrix::zeros(m, n),
            mask: DMatrix::from_element(m, n, false),
        }
    }
    fn set(&mut self, i: usize, j: usize, v: f64) {
        self.a[(i, j)] = v;
        self.mask[(i, j)] = true;
    }
    /// AᵀA + shift·I, with the symbolic pattern of AᵀA.
    fn gram(&self, shift: f64, blocks: Vec<usize>) -> Problem {
        let n = self.a.ncols();
        let h = self.a.transpose() * &self.a + DMatrix::identity(n, n) * shift;
        let mut mask = DMatrix::from_element(n, n, false);
        for r in 0..self.a.nrows() {
            let cols: Vec<usize> = (0..n).filter(|&c| self.mask[(r, c)]).collect();
            for &i in &cols {
                for &j in &cols {
                    mask[(i, j)] = true;
                }
            }
        }
        Problem { h, mask, blocks }
    }
    fn jacobian(&self, residual: Vec<f64>) -> JacobianSystem {
        let (m, n) = self.a.shape();
        let mut j = JacobianSystem {
            m,
            n,
            col_ptr: vec![0],
            residual,
            ..Default::default()
        };
        for c in 0..n {
            for r in 0..m {
                if self.mask[(r, c)] {
                    j.row_idx.push(r);
                    j.values.push(self.a[(r, c)]);
                }
            }
            j.col_ptr.push(j.values.len());
        }
        j
    }
}

/// A pose-graph-like Jacobian on `nblocks` variables of size `bs`: a prior on block 0 and a
/// dense bs-row factor for each edge. The structure depends only on the edges, the values
/// on `seed`.
fn block_graph_jacobian(nblocks: usize, bs: usize, edges: &[(usize, usize)], seed: u64) -> Sparse {
    let mut rng = Rng::new(seed);
    let mut a = Sparse::new(bs * (edges.len() + 1), nblocks * bs);
    for r in 0..bs {
        for c in 0..bs {
            a.set(r, c, if r == c { 2.0 } else { 0.1 * rng.uniform() });
        }
    }
    for (e, &(u, v)) in edges.iter().enumerate() {
        for r in 0..bs {
            let row = bs * (e + 1) + r;
            for c in 0..bs {
                let diag = if r == c { 1.0 } else { 0.0 };
                a.set(row, u * bs + c, -diag + 0.3 * rng.uniform());
                a.set(row, v * bs + c, diag + 0.3 * rng.uniform());
            }
        }
    }
    a
}

fn block_offsets(nblocks: usize, bs: usize) -> Vec<usize> {
    (0..=nblocks).map(|k| k * bs).collect()
}

fn chain_edges(nblocks: usize) -> Vec<(usize, usize)> {
    let mut e: Vec<_> = (0..nblocks - 1).map(|k| (k, k + 1)).collect();
    e.push((0, nblocks - 1)); // a loop closure
    e.push((3, nblocks / 2));
    e
}

fn grid_edges(w: usize, h: usize) -> Vec<(usize, usize)> {
    let mut e = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let k = y * w + x;
            if x + 1 < w {
                e.push((k, k + 1));
            }
            if y + 1 < h {
                e.push((k, k + w));
            }
        }
    }
    e
}

/// A 20-block chain of 3 × 3 blocks with loop closures, H = AᵀA + 0.1 I.
fn chain_problem(seed: u64) -> Problem {
    let nb = 20;
    block_graph_jacobian(nb, 3, &chain_edges(nb), seed).gram(0.1, block_offsets(nb, 3))
}

fn grid_problem(w: usize, h: usize, seed: u64) -> Problem {
    block_graph_jacobian(w * h, 3, &grid_edges(w, h), seed).gram(0.1, block_offsets(w * h, 3))
}

/// A random sparse 50 × 50 AᵀA + I, A with three entries per row (structure from
/// `structure_seed`, values from `value_seed`).
fn random_problem(structure_seed: u64, value_seed: u64) -> Problem {
    let (m, n) = (70, 50);
    let mut structure = Rng::new(structure_seed);
    let mut values = Rng::new(value_seed);
    let mut a = Sparse::new(m, n);
    for r in 0..m {
        for _ in 0..3 {
            a.set(r, structure.below(n), values.uniform());
        }
    }
    a.gram(1.0, Vec::new())
}

/// A random symmetric, strictly diagonally dominant matrix with the given diagonal signs:
/// Gaussian elimination without pivoting keeps strict diagonal dominance, so every
/// symmetric ordering gives nonzero pivots of the same signs.
fn diagonally_dominant(n: usize, seed: u64, negative: &[usize]) -> Problem {
    let mut rng = Rng::new(seed);
    let mut h = DMatrix::zeros(n, n);
    let mut mask = DMatrix::from_element(n, n, false);
    for _ in 0..3 * n {
        let (i, j) = (rng.below(n), rng.below(n));
        if i != j {
            let v = rng.uniform();
            h[(i, j)] = v;
            h[(j, i)] = v;
            mask[(i, j)] = true;
            mask[(j, i)] = true;
        }
    }
    for i in 0..n {
        let off: f64 = (0..n).filter(|&j| j != i).map(|j| h[(i, j)].abs()).sum();
        h[(i, i)] = if negative.contains(&i) {
            -(off + 100.0)
        } else {
            off + 1.0
        };
    }
    Problem {
        h,
        mask,
        blocks: Vec::new(),
    }
}

fn damped(p: &Problem, damping: &[f64]) -> DMatrix<f64> {
    let mut a = p.h.clone();
    for (i, d) in damping.iter().enumerate() {
        a[(i, i)] += d;
    }
    a
}

fn reference(p: &Problem, damping: &[f64], b: &[f64]) -> DVector<f64> {
    damped(p, damping)
        .lu()
        .solve(&DVector::from_column_slice(b))
        .expect("reference system is nonsingular")
}

fn rel_err(x: &[f64], reference: &DVector<f64>) -> f64 {
    let x = DVector::from_column_slice(x);
    (x - reference).norm() / reference.norm()
}

fn random_vec(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = Rng::new(seed);
    (0..n).map(|_| rng.uniform()).collect()
}

fn random_damping(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = Rng::new(seed);
    (0..n).map(|_| 0.5 * (rng.uniform() + 1.0)).collect()
}

/// Every normal-equation solver, named for failure messages. PCG's tolerance is set tight
/// enough that its error is comparable to the direct solvers'.
fn spd_solvers(n: usize) -> Vec<(String, Box<dyn LinearSolver>)> {
    let mut reverse: Vec<usize> = (0..n).collect();
    reverse.reverse();
    vec![
        ("cholesky-amd".into(), Box::new(SparseCholesky::default())),
        (
            "cholesky-identity".into(),
            Box::new(SparseCholesky::new(Ordering::Identity)),
        ),
        (
            "cholesky-custom".into(),
            Box::new(SparseCholesky::new(Ordering::Custom(
                Rng::new(n as u64).permutation(n),
            ))),
        ),
        (
            "cholesky-reverse".into(),
            Box::new(SparseCholesky::new(Ordering::Custom(reverse))),
        ),
        (
            "cholesky-rayon".into(),
            Box::new(SparseCholesky::default().with_parallelism(Par::rayon(2))),
        ),
        ("ldlt-amd".into(), Box::new(SparseLdlt::default())),
        (
            "ldlt-identity".into(),
            Box::new(SparseLdlt::new(Ordering::Identity)),
        ),
        ("dense".into(), Box::new(DenseCholesky::new())),
        (
            "pcg".into(),
            Box::new(
                ConjugateGradient::new()
                    .with_tolerance(1e-13)
                    .with_max_iterations(5000),
            ),
        ),
    ]
}

fn check_all_solvers(p: &Problem, label: &str) {
    let n = p.n();
    let s = p.system();
    let b = random_vec(n, 7);
    let damping = random_damping(n, 8);
    let none: &[f64] = &[];
    for (name, mut solver) in spd_solvers(n) {
        solver.analyze(&s, None).unwrap();
        for d in [none, &damping[..]] {
            let mut x = vec![0.0; n];
            solver
                .solve(&s, None, d, &b, &mut x)
                .unwrap_or_else(|e| panic!("{label}/{name}: {e}"));
            let err = rel_err(&x, &reference(p, d, &b));
            assert!(
                err < 1e-9,
                "{label}/{name} (damping {}): relative error {err:e}",
                !d.is_empty()
            );
        }
    }
}

#[test]
fn solvers_match_dense_on_block_chain() {
    check_all_solvers(&chain_problem(1), "chain");
}

#[test]
fn solvers_match_dense_on_block_grid() {
    check_all_solvers(&grid_problem(6, 5, 2), "grid 6x5");
}

#[test]
fn solvers_match_dense_on_large_grid() {
    // Large enough for faer to choose its supernodal factorisation.
    check_all_solvers(&grid_problem(15, 15, 3), "grid 15x15");
}

#[test]
fn solvers_match_dense_on_random_sparse() {
    check_all_solvers(&random_problem(4, 5), "random 50");
}

#[test]
fn damping_changes_the_solution() {
    let p = chain_problem(9);
    let s = p.system();
    let n = p.n();
    let b = random_vec(n, 10);
    let damping = vec![5.0; n];
    for (name, mut solver) in spd_solvers(n) {
        solver.analyze(&s, None).unwrap();
        let mut undamped = vec![0.0; n];
        let mut with = vec![0.0; n];
        solver.solve(&s, None, &[], &b, &mut undamped).unwrap();
        solver.solve(&s, None, &damping, &b, &mut with).unwrap();
        let reference_damped = reference(&p, &damping, &b);
        assert!(
            rel_err(&undamped, &reference_damped) > 1e-2,
            "{name}: damping had no effect"
        );
        assert!(rel_err(&with, &reference_damped) < 1e-9, "{name}");
    }
}

#[test]
fn refactorisation_on_the_same_pattern_without_reanalysis() {
    let problems: Vec<Problem> = (0..4).map(|v| random_problem(11, 100 + v)).collect();
    let n = problems[0].n();
    let b = random_vec(n, 12);
    for (name, mut solver) in spd_solvers(n) {
        solver.analyze(&problems[0].system(), None).unwrap();
        for (k, p) in problems.iter().enumerate() {
            let damping = vec![0.1 * k as f64; n];
            let mut x = vec![0.0; n];
            solver
                .solve(&p.system(), None, &damping, &b, &mut x)
                .unwrap();
            let err = rel_err(&x, &reference(p, &damping, &b));
            assert!(err < 1e-9, "{name}, values {k}: relative error {err:e}");
        }
    }
}

#[test]
fn changed_pattern_without_analysis_is_rejected() {
    let chain = chain_problem(1).system();
    let a = random_problem(2, 3).system();
    let b = random_problem(4, 3).system();
    assert_eq!(a.n, b.n);
    assert_ne!(a.row_idx, b.row_idx);
    let rhs = vec![1.0; b.n];
    let mut solvers: Vec<Box<dyn LinearSolver>> = vec![
        Box::new(SparseCholesky::default()),
        Box::new(SparseLdlt::default()),
        Box::new(DenseCholesky::new()),
        Box::new(ConjugateGradient::new()),
    ];
    for solver in &mut solvers {
        // A different size is rejected by every solver.
        solver.analyze(&chain, None).unwrap();
        let mut x = vec![0.0; b.n];
        let result = solver.solve(&b, None, &[], &rhs, &mut x);
        assert!(
            matches!(result, Err(LinearSolverError::Invalid(_))),
            "{}: {result:?}",
            solver.name()
        );
        // The sparse factorisations also reject a different pattern of the same size.
        solver.analyze(&a, None).unwrap();
        let result = solver.solve(&b, None, &[], &rhs, &mut x);
        if solver.name().starts_with("sparse") {
            assert!(
                matches!(result, Err(LinearSolverError::Invalid(_))),
                "{}: {result:?}",
                solver.name()
            );
        } else {
            assert_eq!(result, Ok(()), "{}", solver.name());
        }
    }
}

#[test]
fn malformed_systems_are_invalid() {
    let good = chain_problem(1).system();
    let mut upper = good.clone();
    upper.row_idx[1] = 0;
    let mut bad_diag = good.clone();
    bad_diag.diag[2] += 1;
    let mut short = good.clone();
    short.values.pop();
    let mut bad_blocks = good.clone();
    bad_blocks.block_offsets = vec![0, 5, 3, good.n];
    for (what, s) in [("upper", &upper), ("diag", &bad_diag), ("short", &short)] {
        for (name, mut solver) in spd_solvers(good.n) {
            let result = solver.analyze(s, None);
            assert!(
                matches!(result, Err(LinearSolverError::Invalid(_))),
                "{what}/{name}: {result:?}"
            );
        }
    }
    let result = ConjugateGradient::new().analyze(&bad_blocks, None);
    assert!(matches!(result, Err(LinearSolverError::Invalid(_))));
}

#[test]
fn empty_system_solves() {
    let s = SparseSystem {
        col_ptr: vec![0],
        block_offsets: vec![0],
        ..Default::default()
    };
    for (name, mut solver) in spd_solvers(0) {
        solver.analyze(&s, None).unwrap();
        let mut x: Vec<f64> = Vec::new();
        assert_eq!(solver.solve(&s, None, &[], &[], &mut x), Ok(()), "{name}");
    }
}

#[test]
fn invalid_custom_orderings_are_rejected() {
    let s = chain_problem(1).system();
    let n = s.n;
    let mut duplicate: Vec<usize> = (0..n).collect();
    duplicate[3] = 4;
    let out_of_range: Vec<usize> = (1..=n).collect();
    let short: Vec<usize> = (0..n - 1).collect();
    for perm in [duplicate, out_of_range, short] {
        let result = SparseCholesky::new(Ordering::Custom(perm.clone())).analyze(&s, None);
        assert!(
            matches!(result, Err(LinearSolverError::Invalid(_))),
            "{result:?}"
        );
        let result = SparseLdlt::new(Ordering::Custom(perm)).analyze(&s, None);
        assert!(
            matches!(result, Err(LinearSolverError::Invalid(_))),
            "{result:?}"
        );
    }
}

#[test]
fn cholesky_reports_the_original_column_of_a_negative_pivot() {
    let n = 60;
    for k in [0, 13, 37, 59] {
        let p = diagonally_dominant(n, 20 + k as u64, &[k]);
        let s = p.system();
        let orderings = [
            Ordering::Amd,
            Ordering::Identity,
            Ordering::Custom(Rng::new(k as u64).permutation(n)),
        ];
        for ordering in orderings {
            let mut chol = SparseCholesky::new(ordering.clone());
            chol.analyze(&s, None).unwrap();
            let mut x = vec![0.0; n];
            let result = chol.solve(&s, None, &[], &vec![1.0; n], &mut x);
            assert_eq!(
                result,
                Err(LinearSolverError::NotPositiveDefinite { column: k }),
                "{ordering:?}"
            );
        }
        let mut dense = DenseCholesky::new();
        dense.analyze(&s, None).unwrap();
        assert_eq!(
            dense.factorize(&s, &[]),
            Err(LinearSolverError::NotPositiveDefinite { column: k })
        );
        // Enough damping on that column makes it positive definite again.
        let mut damping = vec![0.0; n];
        damping[k] = 2.0 * p.h[(k, k)].abs();
        let mut chol = SparseCholesky::default();
        chol.analyze(&s, None).unwrap();
        assert_eq!(chol.factorize(&s, &damping), Ok(()));
    }
}

#[test]
fn ldlt_solves_symmetric_indefinite_systems() {
    let n = 60;
    let negative: Vec<usize> = (0..n).filter(|i| i % 3 == 0).collect();
    let p = diagonally_dominant(n, 31, &negative);
    let s = p.system();
    let b = random_vec(n, 32);
    let expected = reference(&p, &[], &b);
    let orderings = [
        Ordering::Amd,
        Ordering::Identity,
        Ordering::Custom(Rng::new(33).permutation(n)),
    ];
    for ordering in orderings {
        let mut ldlt = SparseLdlt::new(ordering.clone());
        ldlt.analyze(&s, None).unwrap();
        let mut x = vec![0.0; n];
        ldlt.solve(&s, None, &[], &b, &mut x).unwrap();
        let err = rel_err(&x, &expected);
        assert!(err < 1e-9, "{ordering:?}: relative error {err:e}");
    }
    let mut chol = SparseCholesky::default();
    chol.analyze(&s, None).unwrap();
    assert!(matches!(
        chol.factorize(&s, &[]),
        Err(LinearSolverError::NotPositiveDefinite { column }) if negative.contains(&column)
    ));
}

#[test]
fn ldlt_reports_the_original_column_of_a_zero_pivot() {
    let n = 40;
    let k = 17;
    let mut p = diagonally_dominant(n, 41, &[]);
    for i in 0..n {
        p.h[(i, k)] = 0.0;
        p.h[(k, i)] = 0.0;
        p.mask[(i, k)] = false;
        p.mask[(k, i)] = false;
    }
    let s = p.system();
    for ordering in [Ordering::Amd, Ordering::Identity] {
        let mut ldlt = SparseLdlt::new(ordering.clone());
        ldlt.analyze(&s, None).unwrap();
        assert_eq!(
            ldlt.factorize(&s, &[]),
            Err(LinearSolverError::Singular { column: k }),
            "{ordering:?}"
        );
        assert!(matches!(
            ldlt.solve_factored(&mut vec![0.0; n], 1),
            Err(LinearSolverError::Invalid(_))
        ));
    }
}

#[test]
fn solve_factored_handles_several_right_hand_sides() {
    let p = grid_problem(4, 4, 50);
    let s = p.system();
    let n = p.n();
    let ncols = 5;
    let rhs = random_vec(n * ncols, 51);
    let damping = random_damping(n, 52);
    let a = damped(&p, &damping);
    let expected = a
        .lu()
        .solve(&DMatrix::from_column_slice(n, ncols, &rhs))
        .unwrap();
    let check = |x: &[f64], name: &str| {
        let x = DMatrix::from_column_slice(n, ncols, x);
        let err = (x - &expected).norm() / expected.norm();
        assert!(err < 1e-9, "{name}: relative error {err:e}");
    };

    let mut chol = SparseCholesky::default();
    assert!(matches!(
        chol.factorize(&s, &damping),
        Err(LinearSolverError::Invalid(_))
    ));
    chol.analyze(&s, None).unwrap();
    assert!(matches!(
        chol.solve_factored(&mut rhs.clone(), ncols),
        Err(LinearSolverError::Invalid(_))
    ));
    chol.factorize(&s, &damping).unwrap();
    let mut x = rhs.clone();
    chol.solve_factored(&mut x, ncols).unwrap();
    check(&x, "cholesky");
    assert!(matches!(
        chol.solve_factored(&mut x[1..], ncols),
        Err(LinearSolverError::Invalid(_))
    ));

    let mut ldlt = SparseLdlt::default();
    ldlt.analyze(&s, None).unwrap();
    ldlt.factorize(&s, &damping).unwrap();
    let mut x = rhs.clone();
    ldlt.solve_factored(&mut x, ncols).unwrap();
    check(&x, "ldlt");

    let mut dense = DenseCholesky::new();
    dense.analyze(&s, None).unwrap();
    dense.factorize(&s, &damping).unwrap();
    let mut x = rhs.clone();
    dense.solve_factored(&mut x, ncols).unwrap();
    check(&x, "dense");
}

/// A well-conditioned overdetermined J: the pose-graph Jacobian plus its residual.
fn qr_problem(value_seed: u64) -> (Sparse, Vec<f64>) {
    let nb = 12;
    let a = block_graph_jacobian(nb, 3, &chain_edges(nb), value_seed);
    let r = random_vec(a.a.nrows(), value_seed + 1);
    (a, r)
}

/// The normal-equation solution of (JᵀJ + D) x = −Jᵀr.
fn normal_equations(a: &Sparse, r: &[f64], damping: &[f64]) -> DVector<f64> {
    let mut h = a.a.transpose() * &a.a;
    for (i, d) in damping.iter().enumerate() {
        h[(i, i)] += d;
    }
    let g = a.a.transpose() * DVector::from_column_slice(r);
    h.cholesky().expect("SPD").solve(&(-g))
}

#[test]
fn qr_matches_the_normal_equations() {
    let (a, r) = qr_problem(60);
    let n = a.a.ncols();
    let j = a.jacobian(r.clone());
    let h = a.gram(0.0, block_offsets(12, 3)).system();
    let mut qr = SparseQr::new();
    assert!(qr.needs_jacobian());
    qr.analyze(&h, Some(&j)).unwrap();
    let damping = random_damping(n, 61);
    let none: &[f64] = &[];
    let zeros = vec![0.0; n];
    for d in [none, &zeros[..], &damping[..]] {
        let mut x = vec![0.0; n];
        // rhs is ignored: pass garbage to prove it.
        qr.solve(&h, Some(&j), d, &vec![f64::NAN; n], &mut x)
            .unwrap();
        let err = rel_err(&x, &normal_equations(&a, &r, d));
        assert!(err < 1e-9, "damping {d:?}: relative error {err:e}");
    }
    let undamped = normal_equations(&a, &r, &[]);
    let mut x = vec![0.0; n];
    qr.solve(&h, Some(&j), &damping, &[], &mut x).unwrap();
    assert!(rel_err(&x, &undamped) > 1e-3, "damping had no effect");
}

#[test]
fn qr_refactorises_new_values_on_the_same_pattern() {
    let (a0, r0) = qr_problem(70);
    let h = a0.gram(0.0, Vec::new()).system();
    let mut qr = SparseQr::new();
    qr.analyze(&h, Some(&a0.jacobian(r0))).unwrap();
    for seed in 71..75 {
        let (a, r) = qr_problem(seed * 3);
        let n = a.a.ncols();
        let damping = vec![0.01 * (seed - 70) as f64; n];
        let mut x = vec![0.0; n];
        qr.solve(&h, Some(&a.jacobian(r.clone())), &damping, &[], &mut x)
            .unwrap();
        let err = rel_err(&x, &normal_equations(&a, &r, &damping));
        assert!(err < 1e-9, "seed {seed}: relative error {err:e}");
    }
}

#[test]
fn qr_solves_an_underdetermined_damped_jacobian() {
    let mut rng = Rng::new(80);
    let (m, n) = (10, 25);
    let mut a = Sparse::new(m, n);
    for r in 0..m {
        for _ in 0..4 {
            a.set(r, rng.below(n), rng.uniform());
        }
    }
    let r = random_vec(m, 81);
    let j = a.jacobian(r.clone());
    let damping = random_damping(n, 82);
    let mut qr = SparseQr::new();
    qr.analyze(&SparseSystem::default(), Some(&j)).unwrap();
    let mut x = vec![0.0; n];
    qr.solve(&SparseSystem::default(), Some(&j), &damping, &[], &mut x)
        .unwrap();
    let err = rel_err(&x, &normal_equations(&a, &r, &damping));
    assert!(err < 1e-9, "relative error {err:e}");
}

#[test]
fn qr_rejects_missing_or_mismatched_jacobians_and_negative_damping() {
    let (a, r) = qr_problem(90);
    let n = a.a.ncols();
    let j = a.jacobian(r);
    let h = SparseSystem::default();
    let mut qr = SparseQr::new();
    assert!(matches!(
        qr.analyze(&h, None),
        Err(LinearSolverError::Invalid(_))
    ));
    let mut x = vec![0.0; n];
    assert!(matches!(
        qr.solve(&h, Some(&j), &[], &[], &mut x),
        Err(LinearSolverError::Invalid(_))
    ));
    qr.analyze(&h, Some(&j)).unwrap();
    assert!(matches!(
        qr.solve(&h, None, &[], &[], &mut x),
        Err(LinearSolverError::Invalid(_))
    ));
    assert!(matches!(
        qr.solve(&h, Some(&j), &vec![-1.0; n], &[], &mut x),
        Err(LinearSolverError::Invalid(_))
    ));
    let mut other = j.clone();
    other.row_idx.swap(0, 1);
    assert!(matches!(
        qr.solve(&h, Some(&other), &[], &[], &mut x),
        Err(LinearSolverError::Invalid(_))
    ));
    assert_eq!(qr.solve(&h, Some(&j), &[], &[], &mut x), Ok(()));
}

#[test]
fn qr_reports_a_rank_deficient_jacobian() {
    let (mut a, r) = qr_problem(95);
    let n = a.a.ncols();
    // A zero column (kept in the pattern) makes J rank deficient.
    for row in 0..a.a.nrows() {
        a.a[(row, 7)] = 0.0;
    }
    let j = a.jacobian(r);
    let mut qr = SparseQr::new();
    qr.analyze(&SparseSystem::default(), Some(&j)).unwrap();
    let mut x = vec![0.0; n];
    let result = qr.solve(&SparseSystem::default(), Some(&j), &[], &[], &mut x);
    assert!(
        matches!(result, Err(LinearSolverError::Singular { .. })),
        "{result:?}"
    );
    // Damping regularises it.
    assert_eq!(
        qr.solve(
            &SparseSystem::default(),
            Some(&j),
            &vec![1e-3; n],
            &[],
            &mut x
        ),
        Ok(())
    );
}

#[test]
fn pcg_converges_with_default_settings() {
    for (p, label) in [
        (grid_problem(6, 6, 100), "grid"),
        (random_problem(101, 102), "random"),
    ] {
        let s = p.system();
        let n = p.n();
        let b = random_vec(n, 103);
        let mut cg = ConjugateGradient::new();
        assert_eq!(cg.tolerance(), 1e-9);
        assert_eq!(cg.max_iterations(), 500);
        cg.analyze(&s, None).unwrap();
        let mut x = vec![0.0; n];
        cg.solve(&s, None, &[], &b, &mut x).unwrap();
        assert!(cg.last_iterations() > 1, "{label}");
        let mut ax = vec![0.0; n];
        s.mul_vec(&x, &mut ax);
        let residual = DVector::from_iterator(n, ax.iter().zip(&b).map(|(u, v)| u - v)).norm()
            / DVector::from_column_slice(&b).norm();
        assert!(residual <= 1e-9, "{label}: relative residual {residual:e}");
        let err = rel_err(&x, &reference(&p, &[], &b));
        assert!(err < 1e-6, "{label}: relative error {err:e}");
    }
}

#[test]
fn the_quadratic_form_is_x_dot_the_product() {
    for (p, label) in [
        (grid_problem(6, 6, 120), "grid"),
        (random_problem(101, 121), "random"),
    ] {
        let s = p.system();
        let x = random_vec(p.n(), 122);
        let mut ax = vec![0.0; p.n()];
        s.mul_vec(&x, &mut ax);
        let expected: f64 = ax.iter().zip(&x).map(|(a, b)| a * b).sum();
        let found = s.quadratic_form(&x);
        assert!(
            (found - expected).abs() <= 1e-12 * expected.abs(),
            "{label}: {found} against {expected}"
        );
    }
}

#[test]
fn pcg_reports_non_convergence() {
    let p = grid_problem(10, 10, 110);
    let s = p.system();
    let n = p.n();
    let b = random_vec(n, 111);
    let mut cg = ConjugateGradient::new().with_max_iterations(1);
    cg.analyze(&s, None).unwrap();
    let mut x = vec![0.0; n];
    match cg.solve(&s, None, &[], &b, &mut x) {
        Err(LinearSolverError::NotConverged {
            iterations,
            residual,
        }) => {
            assert_eq!(iterations, 1);
            assert!(
                residual > 1e-9 && residual.is_finite(),
                "residual {residual}"
            );
        }
        other => panic!("expected NotConverged, got {other:?}"),
    }
    assert!(x.iter().any(|&v| v != 0.0), "the last iterate is kept in x");
}

#[test]
fn pcg_detects_an_indefinite_matrix() {
    let n = 30;
    let negative: Vec<usize> = (0..n).collect();
    let p = diagonally_dominant(n, 120, &negative);
    let s = p.system();
    let mut cg = ConjugateGradient::new();
    cg.analyze(&s, None).unwrap();
    let mut x = vec![0.0; n];
    let result = cg.solve(&s, None, &[], &random_vec(n, 121), &mut x);
    assert!(
        matches!(result, Err(LinearSolverError::NotConverged { .. })),
        "{result:?}"
    );
}

#[test]
fn pcg_with_scalar_jacobi_and_zero_rhs() {
    let p = random_problem(130, 131);
    let s = p.system();
    assert!(s.block_offsets.is_empty());
    let n = p.n();
    let mut cg = ConjugateGradient::new().with_tolerance(1e-12);
    cg.analyze(&s, None).unwrap();
    let mut x = vec![1.0; n];
    cg.solve(&s, None, &[], &vec![0.0; n], &mut x).unwrap();
    assert!(x.iter().all(|&v| v == 0.0));
    let b = random_vec(n, 132);
    cg.solve(&s, None, &[], &b, &mut x).unwrap();
    assert!(rel_err(&x, &reference(&p, &[], &b)) < 1e-9);
}
