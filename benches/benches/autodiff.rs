//! Dual-number Jacobians against analytic ones, factor by factor, in the same run.
//! `cargo bench -p sextant-benches --bench autodiff`.
//!
//! Each row times one residual + Jacobian through [`Factor::evaluate`]: by dual numbers (a
//! generic [`Residual`] in [`AutoDiff`], no `analytic`) and by hand (the library's analytic
//! factor, or a wrapper here whose [`Residual::analytic`] is derived by hand, so that both
//! sides pay the same variable look-up). Criterion times each side; the table at the end gives
//! the medians of a separate, interleaved timing and their ratio (`sextant_benches::timing`),
//! and the largest difference between the two Jacobians, which must be below 1e-8.
//!
//! | row | autodiff | analytic |
//! | --- | --- | --- |
//! | `se2_between_lie`, `se3_between_lie` | Log(z⁻¹ a⁻¹ b) | `Between<G, LogChart>` |
//! | `se2_between_g2o`, `se3_between_g2o` | g2o's coordinates of z⁻¹ a⁻¹ b | `Between<G, G2oChart>` |
//! | `range_bearing_2d` | `LandmarkRangeBearing` | its Jacobian by hand, below |
//! | `wheel_odometry` | `WheelOdometry` | its Jacobian by hand, below |
//! | `gyroscope` | `Gyroscope` | its Jacobian by hand, below |
//! | `snavely` | `Snavely` (BAL's reprojection) | `SnavelyFactor` |
//!
//! For instruction counts, `SEXTANT_AUTODIFF_COUNT=row:side:n` runs one side of one row n
//! times and nothing else (see `count_only`).

use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::{Matrix2x3, Matrix3, SMatrix, SVector, Vector1, Vector2, Vector3, Vector6};
use sextant_benches::timing::{max_difference, paired_timing};
use sextant_core::symbols::{C, L, X};
use sextant_core::{AutoDiff, Factor, Residual, Variable};
use sextant_factors::{Between, G2oChart, LogChart, Snavely, SnavelyFactor};
use sextant_manifolds::{LieGroup, Manifold, Real, Se2, Se3, So3};
use sextant_slam::calib::sensors::{Gyroscope, LandmarkRangeBearing, WheelOdometry, wheel_twist};

/// Log(z⁻¹ a⁻¹ b), the Lie chart's error, written once for any scalar.
struct LieBetween<G> {
    z_inv: G,
}

impl Residual<6, 3> for LieBetween<Se2> {
    type Vars = (Se2, Se2);
    fn residual<T: Real>(&self, (a, b): (Se2<T>, Se2<T>)) -> SVector<T, 3> {
        let z_inv = self.z_inv.cast::<T>();
        z_inv.compose(&a.inverse().compose(&b)).log()
    }
}

impl Residual<12, 6> for LieBetween<Se3> {
    type Vars = (Se3, Se3);
    fn residual<T: Real>(&self, (a, b): (Se3<T>, Se3<T>)) -> SVector<T, 6> {
        let z_inv = self.z_inv.cast::<T>();
        z_inv.compose(&a.inverse().compose(&b)).log()
    }
}

/// g2o's error coordinates of Δ = z⁻¹ a⁻¹ b (`sextant_factors::G2oChart`), written once for
/// any scalar: (x, y, θ) on SE(2), the translation and the quaternion's vector part with
/// qw ≥ 0 on SE(3).
struct G2oBetween<G> {
    z_inv: G,
}

impl Residual<6, 3> for G2oBetween<Se2> {
    type Vars = (Se2, Se2);
    fn residual<T: Real>(&self, (a, b): (Se2<T>, Se2<T>)) -> SVector<T, 3> {
        let delta = self.z_inv.cast::<T>().compose(&a.inverse().compose(&b));
        Vector3::from(delta.to_xyt())
    }
}

impl Residual<12, 6> for G2oBetween<Se3> {
    type Vars = (Se3, Se3);
    fn residual<T: Real>(&self, (a, b): (Se3<T>, Se3<T>)) -> SVector<T, 6> {
        let delta = self.z_inv.cast::<T>().compose(&a.inverse().compose(&b));
        let t = delta.translation();
        let [qx, qy, qz, qw] = delta.rotation().to_xyzw();
        let s = if qw < T::zero() { -T::one() } else { T::one() };
        Vector6::new(t.x, t.y, t.z, s * qx, s * qy, s * qz)
    }
}

/// A sensor model with its Jacobian derived by hand in [`Residual::analytic`]; `residual`
/// is the model's own, so the two sides of a row differ only in how J is found.
struct ByHand<R>(R);

/// [`LandmarkRangeBearing`] with its Jacobian by hand, keeping the measured direction
/// (cos β, sin β) as the model does, so that neither side pays a trigonometric function for it.
struct RangeBearingByHand {
    model: LandmarkRangeBearing,
    direction: Vector2<f64>,
}

impl RangeBearingByHand {
    fn new(model: LandmarkRangeBearing) -> Self {
        let (s, c) = model.bearing().sin_cos();
        Self {
            model,
            direction: Vector2::new(c, s),
        }
    }
}

impl Residual<3, 2> for RangeBearingByHand {
    type Vars = (Se2,);
    fn residual<T: Real>(&self, vars: (Se2<T>,)) -> SVector<T, 2> {
        self.model.residual(vars)
    }
    /// With p = x⁻¹ l and x ⊕ τ = (R Exp(θ), t + R ρ): p(τ) = Exp(−θ)(p − ρ), so
    /// ∂p/∂τ = [−I, (p_y, −p_x)]; ∂‖p‖/∂p = pᵀ/‖p‖ and ∂ atan2(p_y, p_x)/∂p = (−p_y, p_x)/‖p‖².
    fn analytic(&self, (x,): &(Se2,)) -> Option<(SVector<f64, 2>, SMatrix<f64, 2, 3>)> {
        let p = x.inverse().act(self.model.landmark());
        let z = &self.direction;
        let r2 = p.norm_squared();
        let r = r2.sqrt();
        let bearing = (z.x * p.y - z.y * p.x).atan2(z.x * p.x + z.y * p.y);
        let j = Matrix2x3::new(-p.x / r, -p.y / r, 0.0, p.y / r2, -p.x / r2, -1.0);
        Some((Vector2::new(r - self.model.range(), bearing), j))
    }
}

impl Residual<9, 3> for ByHand<WheelOdometry> {
    type Vars = (Se2, Se2, SVector<f64, 3>);
    fn residual<T: Real>(&self, vars: (Se2<T>, Se2<T>, SVector<T, 3>)) -> SVector<T, 3> {
        self.0.residual(vars)
    }
    /// e = Log(Δ), Δ = S⁻¹ a⁻¹ b with S = Exp(τ(k)). The poses enter as in `Between`; for k,
    /// Exp(τ + dτ) = S Exp(J_r(τ) dτ) (Solà et al. 2018, eq. 143) and (S Exp(ε))⁻¹ a⁻¹ b =
    /// Δ Exp(−Ad(Δ⁻¹) ε), so ∂e/∂k = −J_r⁻¹(e) Ad(Δ⁻¹) J_r(τ) ∂τ/∂k, with
    /// τ = ((r_l φ_l + r_r φ_r)/2, 0, (r_r φ_r − r_l φ_l)/b).
    fn analytic(
        &self,
        (a, b, k): &(Se2, Se2, SVector<f64, 3>),
    ) -> Option<(SVector<f64, 3>, SMatrix<f64, 3, 9>)> {
        let (pl, pr) = (self.0.increments().x, self.0.increments().y);
        let tau = wheel_twist(k, pl, pr);
        let relative = a.inverse().compose(b);
        let delta = Se2::exp(&tau).inverse().compose(&relative);
        let e = delta.log();
        let jinv = Se2::right_jacobian_inverse(&e);
        let ja = -(jinv * relative.inverse().adjoint());
        let dtau = Matrix3::new(
            0.5 * pl,
            0.5 * pr,
            0.0,
            0.0,
            0.0,
            0.0,
            -pl / k[2],
            pr / k[2],
            -tau.z / k[2],
        );
        let jk = -(jinv * delta.inverse().adjoint() * Se2::right_jacobian(&tau)) * dtau;
        let mut j = SMatrix::<f64, 3, 9>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&ja);
        j.fixed_view_mut::<3, 3>(0, 3).copy_from(&jinv);
        j.fixed_view_mut::<3, 3>(0, 6).copy_from(&jk);
        Some((e, j))
    }
}

impl Residual<16, 3> for ByHand<Gyroscope> {
    type Vars = (Se3, Se3, SVector<f64, 3>, SVector<f64, 1>);
    fn residual<T: Real>(
        &self,
        vars: (Se3<T>, Se3<T>, SVector<T, 3>, SVector<T, 1>),
    ) -> SVector<T, 3> {
        self.0.residual(vars)
    }
    /// e = Log(Δ), Δ = Exp(φ)⁻¹ R_a⁻¹ R_b, φ = (1 + s)(ω_m − b_g) Δτ. The rotations enter as
    /// in `Between` on SO(3) (a pose's rotation is perturbed by its tangent's last three
    /// coordinates); φ as in the wheel odometry above, ∂e/∂φ = −J_r⁻¹(e) Δᵀ J_r(φ).
    fn analytic(
        &self,
        (a, b, bias, scale): &(Se3, Se3, SVector<f64, 3>, SVector<f64, 1>),
    ) -> Option<(SVector<f64, 3>, SMatrix<f64, 3, 16>)> {
        let (dt, gain) = (self.0.dt(), 1.0 + scale.x);
        let rate = self.0.omega() - bias;
        let phi = rate * (gain * dt);
        let relative = a.rotation().inverse().compose(b.rotation());
        let delta = So3::exp(&phi).inverse().compose(&relative);
        let e = delta.log();
        let jinv = So3::right_jacobian_inverse(&e);
        let jphi = -(jinv * delta.inverse().adjoint() * So3::right_jacobian(&phi));
        let mut j = SMatrix::<f64, 3, 16>::zeros();
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&-(jinv * relative.inverse().adjoint()));
        j.fixed_view_mut::<3, 3>(0, 9).copy_from(&jinv);
        j.fixed_view_mut::<3, 3>(0, 12)
            .copy_from(&(jphi * -(gain * dt)));
        j.fixed_view_mut::<3, 1>(0, 15)
            .copy_from(&(jphi * rate * dt));
        Some((e, j))
    }
}

/// One row of the final table.
struct Row {
    name: &'static str,
    autodiff_ns: f64,
    analytic_ns: f64,
    ratio: f64,
    difference: f64,
}

/// Criterion timings of both sides, then the paired timing for the table.
///
/// # Panics
/// When the two Jacobians differ by more than 1e-8 (a wrong hand-derived Jacobian, or a wrong
/// dual one).
fn compare(
    c: &mut Criterion,
    rows: &mut Vec<Row>,
    name: &'static str,
    autodiff: &dyn Factor,
    analytic: &dyn Factor,
    vars: &[&dyn Variable],
) {
    if let Ok(request) = std::env::var("SEXTANT_AUTODIFF_COUNT") {
        count_only(&request, name, autodiff, analytic, vars);
        return;
    }
    let difference = max_difference(autodiff, analytic, vars);
    assert!(
        difference < 1e-8,
        "{name}: autodiff and analytic differ by {difference:e}"
    );
    let m = autodiff.residual_dim();
    let n: usize = vars.iter().map(|v| v.tangent_dim()).sum();
    let (mut r, mut j) = (vec![0.0; m], vec![0.0; m * n]);
    let mut g = c.benchmark_group(name);
    g.throughput(Throughput::Elements(1));
    for (side, f) in [("autodiff", autodiff), ("analytic", analytic)] {
        g.bench_function(side, |bn| {
            bn.iter(|| {
                std::hint::black_box(f.evaluate(std::hint::black_box(vars), &mut r, Some(&mut j)))
            })
        });
    }
    g.finish();
    let [autodiff_ns, analytic_ns, ratio] = paired_timing(autodiff, analytic, vars);
    rows.push(Row {
        name,
        autodiff_ns,
        analytic_ns,
        ratio,
        difference,
    });
}

/// With `SEXTANT_AUTODIFF_COUNT=row:side:n` (side `autodiff` or `analytic`), the bench only
/// evaluates that side of that row n times, for instruction counts that do not depend on the
/// machine's load: `valgrind --tool=callgrind` at two n, difference over the difference of n.
fn count_only(
    request: &str,
    name: &str,
    autodiff: &dyn Factor,
    analytic: &dyn Factor,
    vars: &[&dyn Variable],
) {
    let mut parts = request.split(':');
    let (row, side, n) = (parts.next(), parts.next(), parts.next());
    let n: u32 = n.and_then(|n| n.parse().ok()).unwrap_or(0);
    let f = match side {
        _ if row != Some(name) => return,
        Some("autodiff") => autodiff,
        Some("analytic") => analytic,
        _ => return,
    };
    sextant_benches::timing::time_batch(f, vars, n);
}

/// Two SE(2) poses and a measurement near their relative motion.
fn se2_case() -> (Se2, Se2, Se2) {
    let a = Se2::new(1.0, 2.0, 0.7);
    let b = Se2::new(1.5, 2.2, 0.9);
    let z = a
        .inverse()
        .compose(&b)
        .compose(&Se2::exp(&Vector3::new(0.01, -0.02, 0.03)));
    (a, b, z)
}

/// Two SE(3) poses and a measurement near their relative motion.
fn se3_case() -> (Se3, Se3, Se3) {
    let a = Se3::exp(&Vector6::new(1.0, 2.0, 3.0, 0.3, -0.2, 1.1));
    let b = Se3::exp(&Vector6::new(1.4, 1.5, 3.2, 0.5, -0.1, 1.3));
    let z = a.inverse().compose(&b).compose(&Se3::exp(&Vector6::new(
        0.01, -0.02, 0.03, 0.02, 0.01, -0.03,
    )));
    (a, b, z)
}

#[allow(clippy::print_stdout)]
fn evaluations(c: &mut Criterion) {
    let mut rows = Vec::new();
    let keys = [X(0), X(1)];

    let (a, b, z) = se2_case();
    let z_inv = z.inverse();
    let vars: [&dyn Variable; 2] = [&a, &b];
    let ad = AutoDiff::new(keys, LieBetween { z_inv });
    let an = Between::<Se2, LogChart>::new(X(0), X(1), z);
    compare(c, &mut rows, "se2_between_lie", &ad, &an, &vars);
    let ad = AutoDiff::new(keys, G2oBetween { z_inv });
    let an = Between::<Se2, G2oChart>::with_chart(X(0), X(1), z, G2oChart);
    compare(c, &mut rows, "se2_between_g2o", &ad, &an, &vars);

    let (a, b, z) = se3_case();
    let z_inv = z.inverse();
    let vars: [&dyn Variable; 2] = [&a, &b];
    let ad = AutoDiff::new(keys, LieBetween { z_inv });
    let an = Between::<Se3, LogChart>::new(X(0), X(1), z);
    compare(c, &mut rows, "se3_between_lie", &ad, &an, &vars);
    let ad = AutoDiff::new(keys, G2oBetween { z_inv });
    let an = Between::<Se3, G2oChart>::with_chart(X(0), X(1), z, G2oChart);
    compare(c, &mut rows, "se3_between_g2o", &ad, &an, &vars);

    let x = Se2::new(1.0, -0.5, 2.5);
    let model = || LandmarkRangeBearing::new(Vector2::new(4.0, 3.0), 5.2, -2.0);
    let ad = AutoDiff::new([X(0)], model());
    let an = AutoDiff::new([X(0)], RangeBearingByHand::new(model()));
    compare(c, &mut rows, "range_bearing_2d", &ad, &an, &[&x]);

    let (a, b) = (Se2::new(1.0, 2.0, 0.7), Se2::new(1.3, 2.25, 0.78));
    let k = Vector3::new(0.105, 0.095, 0.55);
    let model = || WheelOdometry::new(3.1, 3.4);
    let ad = AutoDiff::new([X(0), X(1), C(0)], model());
    let an = AutoDiff::new([X(0), X(1), C(0)], ByHand(model()));
    compare(c, &mut rows, "wheel_odometry", &ad, &an, &[&a, &b, &k]);

    let (a, b, _) = se3_case();
    let (bias, scale) = (Vector3::new(0.01, -0.02, 0.005), Vector1::new(0.003));
    let model = || Gyroscope::new(Vector3::new(2.0, 1.0, -1.0), 0.1);
    let keys = [X(0), X(1), C(0), C(1)];
    let ad = AutoDiff::new(keys, model());
    let an = AutoDiff::new(keys, ByHand(model()));
    compare(
        c,
        &mut rows,
        "gyroscope",
        &ad,
        &an,
        &[&a, &b, &bias, &scale],
    );

    // A BAL camera (angle-axis, translation, focal length, k1, k2) and a point in front of it
    // (BAL cameras look down their −z axis).
    let camera = SVector::<f64, 9>::from([0.1, -0.2, 0.05, 0.3, -0.1, -2.0, 500.0, -1e-7, 1e-13]);
    let point = Vector3::new(0.4, -0.3, -3.0);
    let observed = Vector2::new(60.0, -40.0);
    let ad = AutoDiff::new([C(0), L(0)], Snavely::new(observed));
    let an = SnavelyFactor::new(C(0), L(0), observed);
    compare(c, &mut rows, "snavely", &ad, &an, &[&camera, &point]);

    println!("\n| row | autodiff [ns] | analytic [ns] | autodiff / analytic | max abs diff |");
    println!("|---|---:|---:|---:|---:|");
    for r in &rows {
        println!(
            "| {} | {:.0} | {:.0} | {:.2} | {:.1e} |",
            r.name, r.autodiff_ns, r.analytic_ns, r.ratio, r.difference
        );
    }
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
}

criterion_group! {
    name = benches;
    config = config();
    targets = evaluations
}
criterion_main!(benches);
