//! Group operations on SE(3) and SE(2), beside nalgebra's `Isometry3`/`Isometry2` doing the
//! same work. `cargo bench -p sextant-benches --bench groups`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry2, Isometry3, Point2, Point3, Vector2, Vector3, Vector6};
use sextant_manifolds::{LieGroup, Se2, Se3};

fn se3(c: &mut Criterion) {
    let a = Se3::exp(&Vector6::new(1.0, 2.0, 3.0, 0.3, -0.2, 1.1));
    let b = Se3::exp(&Vector6::new(-1.0, 0.5, 0.2, -2.0, 0.4, 0.1));
    let (ia, ib): (Isometry3<f64>, Isometry3<f64>) = (a.into(), b.into());
    let tau = a.log();
    let p = Vector3::new(0.3, -0.4, 2.0);
    let mut g = c.benchmark_group("se3");
    g.bench_function("compose", |bn| {
        bn.iter(|| black_box(&a).compose(black_box(&b)))
    });
    g.bench_function("isometry3_mul", |bn| {
        bn.iter(|| black_box(&ia) * black_box(&ib))
    });
    g.bench_function("inverse", |bn| bn.iter(|| black_box(&a).inverse()));
    g.bench_function("isometry3_inverse", |bn| {
        bn.iter(|| black_box(&ia).inverse())
    });
    g.bench_function("exp", |bn| bn.iter(|| Se3::exp(black_box(&tau))));
    g.bench_function("log", |bn| bn.iter(|| black_box(&a).log()));
    g.bench_function("act", |bn| bn.iter(|| black_box(&a).act(black_box(&p))));
    g.bench_function("isometry3_act", |bn| {
        bn.iter(|| black_box(&ia) * Point3::from(*black_box(&p)))
    });
    g.bench_function("right_jacobian", |bn| {
        bn.iter(|| Se3::right_jacobian(black_box(&tau)))
    });
    g.finish();
}

fn se2(c: &mut Criterion) {
    let a = Se2::new(1.0, 2.0, 0.7);
    let b = Se2::new(-0.4, 0.3, -2.2);
    let (ia, ib): (Isometry2<f64>, Isometry2<f64>) = (a.into(), b.into());
    let tau = a.log();
    let p = Vector2::new(0.3, -0.4);
    let mut g = c.benchmark_group("se2");
    g.bench_function("compose", |bn| {
        bn.iter(|| black_box(&a).compose(black_box(&b)))
    });
    g.bench_function("isometry2_mul", |bn| {
        bn.iter(|| black_box(&ia) * black_box(&ib))
    });
    g.bench_function("inverse", |bn| bn.iter(|| black_box(&a).inverse()));
    g.bench_function("isometry2_inverse", |bn| {
        bn.iter(|| black_box(&ia).inverse())
    });
    g.bench_function("exp", |bn| bn.iter(|| Se2::exp(black_box(&tau))));
    g.bench_function("log", |bn| bn.iter(|| black_box(&a).log()));
    g.bench_function("act", |bn| bn.iter(|| black_box(&a).act(black_box(&p))));
    g.bench_function("isometry2_act", |bn| {
        bn.iter(|| black_box(&ia) * Point2::from(*black_box(&p)))
    });
    g.finish();
}

criterion_group!(benches, se3, se2);
criterion_main!(benches);
