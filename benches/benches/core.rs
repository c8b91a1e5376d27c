//! The optimiser's costs. `cargo bench -p sextant-benches --bench core`. (Dual-number against
//! analytic Jacobians, factor by factor, is the `autodiff` bench.)
//!
//! - `sphere2500`: one Gauss-Newton iteration on the 3D pose graph sphere2500 (2500 poses,
//!   4949 edges) with the structure and symbolic factorisation cached across calls, and the
//!   medians of the iteration's `linearize_seconds` and `solve_seconds`. The dataset is read
//!   from `$SEXTANT_DATASETS` or `<workspace>/../shared/datasets`; the bench is skipped when it
//!   is absent.

use sextant_core::Optimizer as _;
use std::time::{Duration, Instant};

use criterion::{Criterion, SamplingMode, criterion_group, criterion_main};
use sextant_benches::dataset;
use sextant_benches::timing::median;
use sextant_core::{GaussNewton, Options};
use sextant_slam::posegraph::{ErrorConvention, build_problem};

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
    targets = sphere2500
}
criterion_main!(benches);
