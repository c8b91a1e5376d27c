//! Paired timing of two factors on the same variables, robust to a shared, loaded machine.

use std::hint::black_box;
use std::time::Instant;

use sextant_core::{Factor, Variable};

/// Nanoseconds per `f.evaluate` with a Jacobian, over a batch of `batch` calls.
pub fn time_batch(f: &dyn Factor, vars: &[&dyn Variable], batch: u32) -> f64 {
    let m = f.residual_dim();
    let n: usize = vars.iter().map(|v| v.tangent_dim()).sum();
    let (mut r, mut j) = (vec![0.0; m], vec![0.0; m * n]);
    let t = Instant::now();
    for _ in 0..batch {
        let _ = black_box(f.evaluate(black_box(vars), &mut r, Some(&mut j)));
    }
    t.elapsed().as_secs_f64() * 1e9 / f64::from(batch)
}

/// Nanoseconds per evaluation of `a` and of `b` and their ratio: the medians of 31 rounds of a
/// ~2 ms batch of each, interleaved so that the load of a shared machine affects both alike
/// (the ratio is the median of the per-round ratios, not the ratio of the medians).
pub fn paired_timing(a: &dyn Factor, b: &dyn Factor, vars: &[&dyn Variable]) -> [f64; 3] {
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

/// The median (the upper one for an even count; NaN when empty), sorting `v` in place.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n => v[n / 2],
    }
}

/// The largest absolute difference between the two factors' residuals and Jacobians at
/// `vars`; NaN when either fails to evaluate.
pub fn max_difference(a: &dyn Factor, b: &dyn Factor, vars: &[&dyn Variable]) -> f64 {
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
