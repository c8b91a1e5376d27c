//! The optimiser's costs. `cargo bench -p sextant-benches --bench core`.
//!
//! - `eval_se3`, `eval_se2`: one residual + Jacobian of a between factor through
//!   [`Factor::evaluate`], by dual numbers (a generic [`Residual`] in [`AutoDiff`]) and analytic
//!   ([`sextant_factors::Between`] in the Lie chart, the same error Log(z⁻¹ a⁻¹ b)), in
//!   evaluations per second; the autodiff/analytic ratio is printed from a separate,
//!   interleaved timing.
//! - `sphere2500`: one Gauss-Newton iteration on the 3D pose graph sphere2500 (2500 poses,
//!   4949 edges) with the structure and symbolic factorisation cached across calls, and the
//!   medians of the iteration's `linearize_seconds` and `solve_seconds`. The dataset is read
//!   from `$SEXTANT_DATASETS` or `<workspace>/../shared/datasets`; the bench is skipped when it
//!   is absent.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use criterion::{Criterion, SamplingMode, Throughput, criterion_group, criterion_main};
use nalgebra::{SVector, Vector3, Vector6};
use sextant_core::symbols::X;
use sextant_core::{AutoDiff, Factor, GaussNewton, Options, Residual, Variable};
use sextant_factors::Between;
use sextant_manifolds::{LieGroup, Manifold, Real, Se2, Se3};
use sextant_slam::posegraph::{ErrorConvention, build_problem};

/// Log(z⁻¹ a⁻¹ b) on SE(3), by dual numbers.
struct BetweenSe3 {
    z_inv: Se3,
}

impl Residual<12, 6> for BetweenSe3 {
    type Vars = (Se3, Se3);
    fn residual<T: Real>(&self, (a, b): (Se3<T>, Se3<T>)) -> SVector<T, 6> {
        self.z_inv
            .cast::<T>()
            .compose(&a.inverse().compose(&b))
            .log()
    }
}

/// Log(z⁻¹ a⁻¹ b) on SE(2), by dual numbers.
struct BetweenSe2 {
    z_inv: Se2,
}

impl Residual<6, 3> for BetweenSe2 {
    type Vars = (Se2, Se2);
    fn residual<T: Real>(&self, (a, b): (Se2<T>, Se2<T>)) -> SVector<T, 3> {
        self.z_inv
            .cast::<T>()
            .compose(&a.inverse().compose(&b))
            .log()
    }
}

/// Nanoseconds per `f.evaluate` with a Jacobian over a batch of `batch` calls.
fn time_batch(f: &dyn Factor, vars: &[&dyn Variable], batch: u32) -> f64 {
    let m = f.residual_dim();
    let n: usize = vars.iter().map(|v| v.tangent_dim()).sum();
    let (mut r, mut j) = (vec![0.0; m], vec![0.0; m * n]);
    let t = Instant::now();
    for _ in 0..batch {
        let _ = black_box(f.evaluate(black_box(vars), &mut r, Some(&mut j)));
    }
    t.elapsed().as_secs_f64() * 1e9 / f64::from(batch)
}

/// Nanoseconds per evaluation of `a` and of `b` and their ratio, the medians of 31 rounds of
/// a ~2 ms batch of each, interleaved so that the load of a shared machine affects both alike.
fn paired_timing(a: &dyn Factor, b: &dyn Factor, vars: &[&dyn Variable]) -> [f64; 3] {
    let batch = |f: &dyn Factor| (2e6 / time_batch(f, vars, 200)).clamp(10.0, 1e6) as u32;
    let (batch_a, batch_b) = (batch(a), batch(b));
    let (mut ta, mut tb, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..31 {
        let (x, y) = (time_batch(a, vars, batch_a), time_batch(b, vars, batch_b));
        ta.push(x);
        tb.push(y);
        ratio.push(x / y);
    }
    [median(&mut ta), median(&mut tb), median(&mut ratio)]
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n => v[n / 2],
    }
}

/// The largest difference between the two factors' residuals and Jacobians at `vars`.
fn max_difference(a: &dyn Factor, b: &dyn Factor, vars: &[&dyn Variable]) -> f64 {
    let m = a.residual_dim();
    let n: usize = vars.iter().map(|v| v.tangent_dim()).sum();
    let mut out = [
        (vec![0.0; m], vec![0.0; m * n]),
        (vec![0.0; m], vec![0.0; m * n]),
    ];
    for (f, (r, j)) in [a, b].into_iter().zip(&mut out) {
        if f.evaluate(vars, r, Some(j)).is_err() {
            return f64::NAN;
        }
    }
    let [(r0, j0), (r1, j1)] = &out;
    r0.iter()
        .chain(j0)
        .zip(r1.iter().chain(j1))
        .fold(0.0, |d, (x, y)| d.max((x - y).abs()))
}

/// Criterion benchmarks of both factors, then the ratio of a separate timing.
#[allow(clippy::print_stdout)]
fn compare(
    c: &mut Criterion,
    group: &str,
    autodiff: &dyn Factor,
    analytic: &dyn Factor,
    vars: &[&dyn Variable],
) {
    let m = autodiff.residual_dim();
    let n: usize = vars.iter().map(|v| v.tangent_dim()).sum();
    let (mut r, mut j) = (vec![0.0; m], vec![0.0; m * n]);
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements(1));
    for (name, f) in [("autodiff", autodiff), ("analytic", analytic)] {
        g.bench_function(name, |bn| {
            bn.iter(|| black_box(f.evaluate(black_box(vars), &mut r, Some(&mut j))))
        });
    }
    g.finish();
    let [t_auto, t_an, ratio] = paired_timing(autodiff, analytic, vars);
    println!(
        "{group}: autodiff {t_auto:.0} ns ({:.2} M/s), analytic {t_an:.0} ns ({:.2} M/s), \
         autodiff/analytic = {ratio:.2}; max |difference| of r and J = {:.1e}",
        1e3 / t_auto,
        1e3 / t_an,
        max_difference(autodiff, analytic, vars)
    );
}

fn evaluations(c: &mut Criterion) {
    let a = Se3::exp(&Vector6::new(1.0, 2.0, 3.0, 0.3, -0.2, 1.1));
    let b = Se3::exp(&Vector6::new(1.4, 1.5, 3.2, 0.5, -0.1, 1.3));
    let z = a.inverse().compose(&b).compose(&Se3::exp(&Vector6::new(
        0.01, -0.02, 0.03, 0.02, 0.01, -0.03,
    )));
    let autodiff = AutoDiff::new([X(0), X(1)], BetweenSe3 { z_inv: z.inverse() });
    let analytic = Between::<Se3>::new(X(0), X(1), z);
    compare(c, "eval_se3", &autodiff, &analytic, &[&a, &b]);

    let a = Se2::new(1.0, 2.0, 0.7);
    let b = Se2::new(1.5, 2.2, 0.9);
    let z = a
        .inverse()
        .compose(&b)
        .compose(&Se2::exp(&Vector3::new(0.01, -0.02, 0.03)));
    let autodiff = AutoDiff::new([X(0), X(1)], BetweenSe2 { z_inv: z.inverse() });
    let analytic = Between::<Se2>::new(X(0), X(1), z);
    compare(c, "eval_se2", &autodiff, &analytic, &[&a, &b]);
}

/// `sphere2500.g2o` in `$SEXTANT_DATASETS`, else in `<workspace>/../shared/datasets`.
fn dataset(name: &str) -> PathBuf {
    match std::env::var_os("SEXTANT_DATASETS") {
        Some(dir) => PathBuf::from(dir).join(name),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/datasets")
            .join(name),
    }
}

#[allow(clippy::print_stdout)]
fn sphere2500(c: &mut Criterion) {
    let path = dataset("sphere2500.g2o");
    if !path.exists() {
        println!(
            "sphere2500: skipped, {} not found (set SEXTANT_DATASETS)",
            path.display()
        );
        return;
    }
    let built = sextant_slam::io::read_graph(&path, &Default::default())
        .map_err(sextant_slam::SlamError::from)
        .and_then(|loaded| {
            let initial = sextant_slam::init::from_file(&loaded.graph)?;
            let name = path.display().to_string();
            build_problem(&loaded.graph, &initial, ErrorConvention::G2o, &name)
        });
    let mut problem = match built {
        Ok(built) => built.problem,
        Err(e) => {
            println!("sphere2500: skipped, {e}");
            return;
        }
    };
    let initial = problem.values().clone();
    let mut gn = GaussNewton::new(Options {
        max_iterations: 1,
        ..Options::default()
    });
    // The first call builds the structure and the symbolic factorisation; later calls on the
    // unchanged problem reuse them.
    let t = Instant::now();
    if let Err(e) = gn.optimize(&mut problem) {
        println!("sphere2500: skipped, {e}");
        return;
    }
    let first = t.elapsed().as_secs_f64();
    let (mut lin, mut solve, mut calls) = (Vec::new(), Vec::new(), Vec::new());
    let mut g = c.benchmark_group("sphere2500");
    g.sampling_mode(SamplingMode::Flat)
        .sample_size(20)
        .measurement_time(Duration::from_secs(6));
    g.bench_function("gauss_newton_iteration", |bn| {
        bn.iter_custom(|iters| {
            let mut elapsed = Duration::ZERO;
            for _ in 0..iters {
                // values_mut, not set_values: set_values counts as a structure change
                *problem.values_mut() = initial.clone();
                let t = Instant::now();
                let summary = gn.optimize(&mut problem);
                let dt = t.elapsed();
                elapsed += dt;
                if let Some(r) = summary.ok().and_then(|s| s.iterations.first().cloned()) {
                    lin.push(r.linearize_seconds);
                    solve.push(r.solve_seconds);
                    calls.push(dt.as_secs_f64());
                }
            }
            elapsed
        })
    });
    g.finish();
    // An optimize call that stops before its first iteration does the initial linearisation
    // (and the per-call bookkeeping) only: iteration 1's linearize_seconds above covers that
    // one and the relinearisation after the step.
    let mut gn0 = GaussNewton::new(Options {
        max_iterations: 0,
        ..Options::default()
    });
    let mut zero: Vec<f64> = (0..11)
        .filter_map(|_| {
            *problem.values_mut() = initial.clone();
            gn0.optimize(&mut problem).ok().map(|s| s.total_seconds)
        })
        .collect();
    println!(
        "sphere2500: an optimize call with max_iterations = 0 (one linearisation): {:.2} ms",
        median(&mut zero[1..]) * 1e3
    );
    println!(
        "sphere2500: first call {:.1} ms (with structure and symbolic analysis); medians over {} \
         cached calls: call {:.2} ms, iteration 1 linearize_seconds {:.2} ms, solve_seconds \
         {:.2} ms",
        first * 1e3,
        calls.len(),
        median(&mut calls) * 1e3,
        median(&mut lin) * 1e3,
        median(&mut solve) * 1e3
    );
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
}

criterion_group! {
    name = benches;
    config = config();
    targets = evaluations, sphere2500
}
criterion_main!(benches);
