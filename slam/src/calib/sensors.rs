//! Sensor models whose calibration parameters are optimisation variables (van Liere 2021,
//! "Self-calibrating SLAM", table 7-1).
//!
//! Every model but [`ScaleBias`] is a [`Residual`] written once for any scalar, so wrapping it
//! in [`AutoDiff`](sextant_core::AutoDiff) with its keys (in the order of its `Vars`) gives the
//! factor and its Jacobian by dual numbers. The calibration is an ordinary variable: hold it
//! constant ([`Problem::set_constant`](sextant_core::Problem::set_constant)) to use the model with
//! a known calibration, give it a prior, or chain copies of it with [`random_walk`] when it
//! drifts.
//!
//! | model | variables (key order) | residual | dim |
//! | --- | --- | --- | --- |
//! | [`ScanOdometry<G>`] | x_t, x_{t+1}, ℓ | Log(z⁻¹ ∘ ℓ⁻¹ ∘ x_t⁻¹ ∘ x_{t+1} ∘ ℓ) | 3 / 6 |
//! | [`Odometer<G>`] | x_t, x_{t+1}, (s, b) | Log(Exp(τ)⁻¹ ∘ x_t⁻¹ ∘ x_{t+1}) | 3 / 6 |
//! | [`WheelOdometry`] | x_t, x_{t+1}, (r_l, r_r, b) | Log(Exp(τ)⁻¹ ∘ x_t⁻¹ ∘ x_{t+1}) | 3 |
//! | [`Gyroscope`] | x_t, x_{t+1}, b, s | Log(Exp(ω Δτ)⁻¹ ∘ R_t⁻¹ ∘ R_{t+1}) | 3 |
//! | [`Accelerometer`] | x_{t−1}, x_t, x_{t+1}, b | R_tᵀ(a − g) + b − f_m | 3 |
//! | [`AbsolutePosition<G>`] | x_t, t_ℓ | p_t + R_t t_ℓ − z | 2 / 3 |
//! | [`LandmarkRangeBearing`] | x_t | (‖p‖ − ρ, wrap(∠p − β)), p = x_t⁻¹ · l | 2 |
//! | [`ScaleBias<F>`] | F's keys, (c₁, c₂) | c₁ h(x) + c₂ − z | F's |
//!
//! Poses are body-to-world, x = (R, p): p_world = R p_body + p. Tangent vectors follow
//! `sextant_manifolds`: right perturbations, translation before rotation.

use nalgebra::{SVector, Vector2, Vector3};
use sextant_core::{Error, Factor, Key, NoiseModel, Residual, Variable, downcast};
use sextant_factors::{Between, LogChart};
use sextant_manifolds::{LieGroup, Manifold, Real, Se2, Se3, So3, lit};

/// Standard gravity in the world frame, g = (0, 0, −9.80665) m/s² (z up), as
/// [`Accelerometer`] uses it.
pub const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.80665);

/// Log(step⁻¹ ∘ a⁻¹ ∘ b): how far the relative motion of two poses is from a predicted step,
/// shared by the odometry models so that they agree on the error's frame and sign.
fn motion_error<H: LieGroup>(step: &H, a: &H, b: &H) -> H::Tangent {
    step.inverse().compose(&a.inverse().compose(b)).log()
}

// ---------------------------------------------------------------------------------------------
// Scan odometry

/// Scan (visual or LiDAR) odometry from a sensor mounted at ℓ on the robot, with ℓ a variable
/// (the extrinsic calibration); van Liere (2021), table 7-1.
///
/// The sensor measures its own motion between two scans, so the prediction is the robot's
/// motion seen from the sensor frame:
///
/// ẑ = ℓ⁻¹ ∘ x_t⁻¹ ∘ x_{t+1} ∘ ℓ,  e = Log(z⁻¹ ∘ ẑ) ∈ R³ (SE(2)) or R⁶ (SE(3)).
///
/// Variables, in key order:
/// 1. x_t ∈ G, the robot (body) pose at the first scan, body to world (m, rad);
/// 2. x_{t+1} ∈ G, the robot pose at the second scan;
/// 3. ℓ ∈ G, the sensor's pose in the body frame, sensor to body (m, rad).
///
/// The two poses need not be consecutive: the same residual is a loop closure seen by the same
/// sensor. With ℓ the identity it is [`Between`] in the Lie chart.
#[derive(Clone, Debug)]
pub struct ScanOdometry<G> {
    measured: G,
    inverse: G,
}

impl<G: LieGroup<Scalar = f64>> ScanOdometry<G> {
    /// The measured sensor motion z (sensor frame at t to sensor frame at t+1).
    pub fn new(z: G) -> Self {
        Self {
            inverse: z.inverse(),
            measured: z,
        }
    }

    /// The measurement z.
    pub fn measured(&self) -> &G {
        &self.measured
    }
}

/// Log(z⁻¹ ∘ ℓ⁻¹ ∘ a⁻¹ ∘ b ∘ ℓ), for any group over any scalar.
fn scan_error<H: LieGroup>(z_inverse: &H, a: &H, b: &H, l: &H) -> H::Tangent {
    let predicted = l.inverse().compose(&a.inverse().compose(b)).compose(l);
    z_inverse.compose(&predicted).log()
}

impl Residual<9, 3> for ScanOdometry<Se2> {
    type Vars = (Se2, Se2, Se2);
    fn residual<T: Real>(&self, (a, b, l): (Se2<T>, Se2<T>, Se2<T>)) -> SVector<T, 3> {
        scan_error(&self.inverse.cast::<T>(), &a, &b, &l)
    }
}

impl Residual<18, 6> for ScanOdometry<Se3> {
    type Vars = (Se3, Se3, Se3);
    fn residual<T: Real>(&self, (a, b, l): (Se3<T>, Se3<T>, Se3<T>)) -> SVector<T, 6> {
        scan_error(&self.inverse.cast::<T>(), &a, &b, &l)
    }
}

// ---------------------------------------------------------------------------------------------
// Odometer

/// A body-velocity odometer with a velocity scale s and a turn-rate bias b as calibration;
/// van Liere (2021), table 7-1.
///
/// The odometer reports the body-frame linear velocity v and turn rate ω, taken constant over
/// the step Δτ. The corrected twist integrated over the step is
///
/// - SE(2): τ = (s v_x Δτ, s v_y Δτ, (ω − b) Δτ), with c = (s, b);
/// - SE(3): τ = (s v Δτ, (ω − b) Δτ), with c = (s, b_x, b_y, b_z);
///
/// and e = Log(Exp(τ)⁻¹ ∘ x_t⁻¹ ∘ x_{t+1}). Exp integrates the constant twist exactly.
///
/// Variables, in key order:
/// 1. x_t ∈ G, the pose at the start of the step, body to world (m, rad);
/// 2. x_{t+1} ∈ G, the pose at its end;
/// 3. c ∈ R² (SE(2)) or R⁴ (SE(3)): the scale s (dimensionless, nominally 1) and the bias b
///    (rad/s, one per axis in 3D).
///
/// With c = (1, 0) it is the plain odometer.
#[derive(Clone, Debug)]
pub struct Odometer<G: LieGroup<Scalar = f64>> {
    /// (v, ω), stacked as a tangent vector of G (translation first).
    rate: G::Tangent,
    dt: f64,
}

impl<G: LieGroup<Scalar = f64>> Odometer<G> {
    /// The measured body twist (v, ω) in the order of G's tangent vectors: v in m/s, ω in rad/s.
    pub fn rate(&self) -> &G::Tangent {
        &self.rate
    }

    /// The step Δτ in seconds.
    pub fn dt(&self) -> f64 {
        self.dt
    }
}

impl Odometer<Se2> {
    /// The measured body velocity `v` = (v_x, v_y) [m/s] and turn rate `omega` [rad/s] over the
    /// step `dt` \[s\].
    pub fn new(v: Vector2<f64>, omega: f64, dt: f64) -> Self {
        Self {
            rate: Vector3::new(v.x, v.y, omega),
            dt,
        }
    }
}

impl Odometer<Se3> {
    /// The measured body velocity `v` [m/s] and angular velocity `omega` [rad/s] over the step
    /// `dt` \[s\].
    pub fn new(v: Vector3<f64>, omega: Vector3<f64>, dt: f64) -> Self {
        Self {
            rate: nalgebra::Vector6::new(v.x, v.y, v.z, omega.x, omega.y, omega.z),
            dt,
        }
    }
}

impl Residual<8, 3> for Odometer<Se2> {
    type Vars = (Se2, Se2, SVector<f64, 2>);
    fn residual<T: Real>(&self, (a, b, c): (Se2<T>, Se2<T>, SVector<T, 2>)) -> SVector<T, 3> {
        let dt = lit::<T>(self.dt);
        let r = self.rate.map(lit::<T>);
        let (scale, bias) = (c[0], c[1]);
        let tau = Vector3::new(scale * r[0] * dt, scale * r[1] * dt, (r[2] - bias) * dt);
        motion_error(&Se2::exp(&tau), &a, &b)
    }
}

impl Residual<16, 6> for Odometer<Se3> {
    type Vars = (Se3, Se3, SVector<f64, 4>);
    fn residual<T: Real>(&self, (a, b, c): (Se3<T>, Se3<T>, SVector<T, 4>)) -> SVector<T, 6> {
        let dt = lit::<T>(self.dt);
        let r = self.rate.map(lit::<T>);
        let scale = c[0];
        let tau = nalgebra::Vector6::new(
            scale * r[0] * dt,
            scale * r[1] * dt,
            scale * r[2] * dt,
            (r[3] - c[1]) * dt,
            (r[4] - c[2]) * dt,
            (r[5] - c[3]) * dt,
        );
        motion_error(&Se3::exp(&tau), &a, &b)
    }
}

// ---------------------------------------------------------------------------------------------
// Wheel odometry

/// The wheel encoders of a differential-drive robot, with the wheel radii and the baseline as
/// calibration; van Liere (2021), table 7-1.
///
/// The encoders measure the wheels' angle increments (Δφ_l, Δφ_r) \[rad\] over the step. The
/// wheels roll r_l Δφ_l and r_r Δφ_r, so the body advances and turns by
///
/// v Δτ = (r_l Δφ_l + r_r Δφ_r) / 2,  ω Δτ = (r_r Δφ_r − r_l Δφ_l) / b,
///
/// along the constant-curvature arc Exp(τ), τ = (v Δτ, 0, ω Δτ) (see [`wheel_twist`]), and
/// e = Log(Exp(τ)⁻¹ ∘ x_t⁻¹ ∘ x_{t+1}) ∈ R³. The middle component is the lateral slip, which
/// the model says is zero.
///
/// Variables, in key order:
/// 1. x_t ∈ SE(2), the pose at the start of the step (the midpoint of the axle), body to
///    world, x forward (m, rad);
/// 2. x_{t+1} ∈ SE(2), the pose at its end;
/// 3. k = (r_l, r_r, b) ∈ R³: the left and right wheel radii and the baseline (the distance
///    between the wheels' contact points), all in metres.
///
/// A zero baseline gives an infinite turn, which the optimiser reports as a non-finite
/// residual.
#[derive(Clone, Debug)]
pub struct WheelOdometry {
    dphi: Vector2<f64>,
}

impl WheelOdometry {
    /// The measured angle increments of the left and right wheels over the step \[rad\].
    pub fn new(dphi_left: f64, dphi_right: f64) -> Self {
        Self {
            dphi: Vector2::new(dphi_left, dphi_right),
        }
    }

    /// The measured increments (Δφ_l, Δφ_r) \[rad\].
    pub fn increments(&self) -> &Vector2<f64> {
        &self.dphi
    }
}

/// The arc's twist, written once for any scalar so that [`wheel_twist`] (which a simulator
/// calls) and [`WheelOdometry`]'s residual cannot disagree.
fn arc_twist<T: Real>(k: &SVector<T, 3>, dphi_left: T, dphi_right: T) -> Vector3<T> {
    let left = k[0] * dphi_left;
    let right = k[1] * dphi_right;
    Vector3::new(
        (left + right) * lit::<T>(0.5),
        T::zero(),
        (right - left) / k[2],
    )
}

/// The twist τ = (v Δτ, 0, ω Δτ) of a differential-drive step: with k = (r_l, r_r, b) \[m\] and
/// the wheel angle increments \[rad\], v Δτ = (r_l Δφ_l + r_r Δφ_r)/2 \[m\] and
/// ω Δτ = (r_r Δφ_r − r_l Δφ_l)/b \[rad\]. `Se2::exp` of it is the robot's motion in its own
/// frame over the step (the exact constant-curvature arc); [`WheelOdometry`] uses the same
/// formula.
pub fn wheel_twist(k: &SVector<f64, 3>, dphi_left: f64, dphi_right: f64) -> Vector3<f64> {
    arc_twist(k, dphi_left, dphi_right)
}

impl Residual<9, 3> for WheelOdometry {
    type Vars = (Se2, Se2, SVector<f64, 3>);
    fn residual<T: Real>(&self, (a, b, k): (Se2<T>, Se2<T>, SVector<T, 3>)) -> SVector<T, 3> {
        let tau = arc_twist(&k, lit::<T>(self.dphi.x), lit::<T>(self.dphi.y));
        motion_error(&Se2::exp(&tau), &a, &b)
    }
}

// ---------------------------------------------------------------------------------------------
// Gyroscope

/// A three-axis gyroscope with a bias and a scale error as calibration; van Liere (2021),
/// table 7-1.
///
/// The gyroscope measures the body angular velocity ω_m [rad/s], taken constant over the step
/// Δτ \[s\]. The true rate is ω = (1 + s)(ω_m − b), and the residual compares its rotation with
/// the poses' relative rotation:
///
/// e = Log_SO(3)(Exp(ω Δτ)⁻¹ ∘ R_t⁻¹ ∘ R_{t+1}) ∈ R³ \[rad\].
///
/// Only the rotations of the poses enter: their translation columns of the Jacobian are zero.
///
/// Variables, in key order:
/// 1. x_t ∈ SE(3), the pose at the start of the step, body to world (m, rad);
/// 2. x_{t+1} ∈ SE(3), the pose at its end;
/// 3. b ∈ R³, the bias [rad/s], in the body (gyroscope) frame;
/// 4. s ∈ R¹, the scale error (dimensionless, nominally 0; the same on all axes).
///
/// Holding s constant at 0 gives the bias-only model.
#[derive(Clone, Debug)]
pub struct Gyroscope {
    omega: Vector3<f64>,
    dt: f64,
}

impl Gyroscope {
    /// The measured angular velocity `omega` [rad/s] over the step `dt` \[s\].
    pub fn new(omega: Vector3<f64>, dt: f64) -> Self {
        Self { omega, dt }
    }

    /// The measured angular velocity ω_m [rad/s].
    pub fn omega(&self) -> &Vector3<f64> {
        &self.omega
    }

    /// The step Δτ \[s\].
    pub fn dt(&self) -> f64 {
        self.dt
    }
}

impl Residual<16, 3> for Gyroscope {
    type Vars = (Se3, Se3, SVector<f64, 3>, SVector<f64, 1>);
    fn residual<T: Real>(
        &self,
        (a, b, bias, scale): (Se3<T>, Se3<T>, SVector<T, 3>, SVector<T, 1>),
    ) -> SVector<T, 3> {
        let omega = (self.omega.map(lit::<T>) - bias) * (T::one() + scale[0]);
        let step = So3::exp(&(omega * lit::<T>(self.dt)));
        motion_error(&step, a.rotation(), b.rotation())
    }
}

// ---------------------------------------------------------------------------------------------
// Accelerometer

/// A three-axis accelerometer with a bias as calibration, on three consecutive poses; van
/// Liere (2021), table 7-1.
///
/// The accelerometer measures the specific force f_m [m/s²] in the body frame at t. The
/// world acceleration is the central second difference of the positions, with Δτ the uniform
/// step \[s\]:
///
/// e = R_tᵀ((p_{t+1} − 2 p_t + p_{t−1}) / Δτ² − g) + b − f_m ∈ R³ [m/s²],
///
/// with g = [`GRAVITY`] in the world frame (so a robot at rest measures f_m = R_tᵀ (0, 0, g₀)
/// + b, pointing up).
///
/// Variables, in key order:
/// 1. x_{t−1} ∈ SE(3), the pose one step before, body to world (m, rad);
/// 2. x_t ∈ SE(3), the pose at the measurement, whose rotation takes the force to the body
///    frame;
/// 3. x_{t+1} ∈ SE(3), the pose one step after;
/// 4. b ∈ R³, the bias [m/s²], in the body frame.
#[derive(Clone, Debug)]
pub struct Accelerometer {
    force: Vector3<f64>,
    dt: f64,
}

impl Accelerometer {
    /// The measured specific force `f` [m/s², body frame] and the step `dt` \[s\] between the
    /// three poses.
    pub fn new(f: Vector3<f64>, dt: f64) -> Self {
        Self { force: f, dt }
    }

    /// The measured specific force f_m [m/s²].
    pub fn force(&self) -> &Vector3<f64> {
        &self.force
    }

    /// The step Δτ \[s\].
    pub fn dt(&self) -> f64 {
        self.dt
    }
}

impl Residual<21, 3> for Accelerometer {
    type Vars = (Se3, Se3, Se3, SVector<f64, 3>);
    fn residual<T: Real>(
        &self,
        (prev, x, next, bias): (Se3<T>, Se3<T>, Se3<T>, SVector<T, 3>),
    ) -> SVector<T, 3> {
        let dt = lit::<T>(self.dt);
        let second = next.translation() - x.translation() * lit::<T>(2.0) + prev.translation();
        let accel = second / (dt * dt);
        x.rotation()
            .inverse_rotate(&(accel - GRAVITY.map(lit::<T>)))
            + bias
            - self.force.map(lit::<T>)
    }
}

// ---------------------------------------------------------------------------------------------
// Absolute position

/// A GNSS-like absolute position of an antenna mounted at the lever arm t_ℓ on the robot, with
/// t_ℓ a variable; van Liere (2021), table 7-1.
///
/// e = p_t + R_t t_ℓ − z = x_t · t_ℓ − z ∈ R² (SE(2)) or R³ (SE(3)) \[m\],
///
/// with z the measured antenna position in the world frame \[m\].
///
/// Variables, in key order:
/// 1. x_t ∈ G, the robot pose, body to world (m, rad);
/// 2. t_ℓ ∈ R² or R³, the antenna's position in the body frame \[m\].
#[derive(Clone, Debug)]
pub struct AbsolutePosition<G: LieGroup<Scalar = f64>> {
    measured: G::Point,
}

impl<G: LieGroup<Scalar = f64>> AbsolutePosition<G> {
    /// The measured antenna position `z` in the world frame \[m\].
    pub fn new(z: G::Point) -> Self {
        Self { measured: z }
    }

    /// The measurement z.
    pub fn measured(&self) -> &G::Point {
        &self.measured
    }
}

impl Residual<5, 2> for AbsolutePosition<Se2> {
    type Vars = (Se2, SVector<f64, 2>);
    fn residual<T: Real>(&self, (x, lever): (Se2<T>, SVector<T, 2>)) -> SVector<T, 2> {
        x.act(&lever) - self.measured.map(lit::<T>)
    }
}

impl Residual<9, 3> for AbsolutePosition<Se3> {
    type Vars = (Se3, SVector<f64, 3>);
    fn residual<T: Real>(&self, (x, lever): (Se3<T>, SVector<T, 3>)) -> SVector<T, 3> {
        x.act(&lever) - self.measured.map(lit::<T>)
    }
}

// ---------------------------------------------------------------------------------------------
// Range and bearing to a known landmark

/// Range and bearing to a landmark whose position is known (surveyed, or from a motion-capture
/// system), measured from the robot's body frame; no calibration.
///
/// With p = x_t⁻¹ · l the landmark in the body frame,
///
/// e = (‖p‖ − ρ, wrap(atan2(p_y, p_x) − β)) ∈ R² [m, rad],
///
/// with ρ the measured range and β the measured bearing (from the body x axis,
/// counter-clockwise). The angle difference is taken as atan2 of the cross and dot products of
/// the predicted and measured directions, which wraps it to (−π, π] without a branch (as
/// `sextant_factors::Bearing` does).
///
/// Variables: x_t ∈ SE(2), the robot pose, body to world (m, rad). The landmark is a constant
/// of the factor, not a variable: a landmark whose position is to be estimated needs
/// `sextant_factors::Range` and `Bearing` instead.
#[derive(Clone, Debug)]
pub struct LandmarkRangeBearing {
    landmark: Vector2<f64>,
    range: f64,
    /// The measured bearing as a unit vector (cos β, sin β).
    direction: Vector2<f64>,
}

impl LandmarkRangeBearing {
    /// The landmark's position `landmark` [m, world frame], the measured `range` \[m\] and
    /// `bearing` \[rad\].
    pub fn new(landmark: Vector2<f64>, range: f64, bearing: f64) -> Self {
        Self {
            landmark,
            range,
            direction: Vector2::new(bearing.cos(), bearing.sin()),
        }
    }

    /// The landmark's position \[m\].
    pub fn landmark(&self) -> &Vector2<f64> {
        &self.landmark
    }

    /// The measured range \[m\].
    pub fn range(&self) -> f64 {
        self.range
    }

    /// The measured bearing \[rad\], in (−π, π].
    pub fn bearing(&self) -> f64 {
        self.direction.y.atan2(self.direction.x)
    }
}

impl Residual<3, 2> for LandmarkRangeBearing {
    type Vars = (Se2,);
    fn residual<T: Real>(&self, (x,): (Se2<T>,)) -> SVector<T, 2> {
        let p = x.inverse().act(&self.landmark.map(lit::<T>));
        let z = self.direction.map(lit::<T>);
        SVector::from([
            p.norm() - lit::<T>(self.range),
            (z.x * p.y - z.y * p.x).atan2(z.x * p.x + z.y * p.y),
        ])
    }
}

// ---------------------------------------------------------------------------------------------
// Scale and bias on any factor

/// Any factor F whose residual is h(x) − z, given a scale and bias (c₁, c₂) on its measured
/// quantity; van Liere (2021), table 7-1.
///
/// The sensor reads c₁ h(x) + c₂ for the true quantity h(x), so the residual becomes
///
/// e = c₁ h(x) + c₂ − z = c₁ (e_F + z) + c₂ − z,
///
/// the same (c₁, c₂) for every component, with e_F F's own residual and z its measurement
/// (which F does not expose, hence `measured`). The identity calibration is c = (1, 0).
///
/// Variables, in key order: F's variables, then c = (c₁, c₂) ∈ R² (c₁ dimensionless, c₂ in
/// the measured quantity's unit).
///
/// The Jacobian is written by hand from F's: [c₁ J_F, e_F + z, 1].
#[derive(Clone, Debug)]
pub struct ScaleBias<F> {
    inner: F,
    measured: Vec<f64>,
    /// F's keys, then the calibration's.
    keys: Vec<Key>,
    calibration: Key,
}

impl<F: Factor> ScaleBias<F> {
    /// Wraps `inner`, whose measurement is `measured` (one value per residual component), with
    /// the calibration variable `calibration` (an `SVector<f64, 2>`).
    ///
    /// # Errors
    /// [`Error::InvalidOption`] when `measured` has not one finite value per component of
    /// `inner`'s residual; [`Error::InvalidKeys`] when `calibration` is one of `inner`'s keys.
    pub fn new(inner: F, measured: Vec<f64>, calibration: Key) -> Result<Self, Error> {
        let name = format!("ScaleBias<{}>", inner.name());
        if measured.len() != inner.residual_dim() {
            return Err(Error::InvalidOption(format!(
                "{name}: {} measured values for a residual of dimension {}",
                measured.len(),
                inner.residual_dim()
            )));
        }
        if let Some(bad) = measured.iter().find(|v| !v.is_finite()) {
            return Err(Error::InvalidOption(format!(
                "{name}: the measurement {bad} is not finite"
            )));
        }
        let mut keys = inner.keys().to_vec();
        if keys.contains(&calibration) {
            keys.push(calibration);
            return Err(Error::InvalidKeys { factor: name, keys });
        }
        keys.push(calibration);
        Ok(Self {
            inner,
            measured,
            keys,
            calibration,
        })
    }

    /// The wrapped factor.
    pub fn inner(&self) -> &F {
        &self.inner
    }

    /// The measurement z.
    pub fn measured(&self) -> &[f64] {
        &self.measured
    }

    /// The key of the calibration (c₁, c₂).
    pub fn calibration(&self) -> Key {
        self.calibration
    }
}

impl<F: Factor> Factor for ScaleBias<F> {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn residual_dim(&self) -> usize {
        self.measured.len()
    }
    fn evaluate(
        &self,
        vars: &[&dyn Variable],
        residual: &mut [f64],
        jacobian: Option<&mut [f64]>,
    ) -> Result<(), Error> {
        // The problem passes one variable per key; anything else is a caller's bug, reported
        // rather than indexed out of bounds.
        let split = vars.split_last().filter(|_| vars.len() == self.keys.len());
        let Some((calibration, inner_vars)) = split else {
            return Err(Error::InvalidKeys {
                factor: self.name(),
                keys: self.keys.clone(),
            });
        };
        let c = downcast::<SVector<f64, 2>>(self.calibration, *calibration)?;
        let m = self.measured.len();
        let mut j_cal = match jacobian {
            None => {
                self.inner.evaluate(inner_vars, residual, None)?;
                None
            }
            Some(jac) => {
                let inner_dim: usize = inner_vars.iter().map(|v| v.tangent_dim()).sum();
                // The caller sizes the Jacobian from the variables; checking it here turns a
                // mismatch into an error instead of a slice panic below.
                if jac.len() != m * (inner_dim + 2) {
                    return Err(Error::FactorDimension {
                        factor: self.name(),
                        keys: self.keys.clone(),
                        expected: jac.len() / m.max(1),
                        found: inner_dim + 2,
                    });
                }
                let (j_inner, j_cal) = jac.split_at_mut(m * inner_dim);
                self.inner.evaluate(inner_vars, residual, Some(j_inner))?;
                // ∂(c₁ h)/∂x = c₁ J_F, since J_F = ∂e_F/∂x = ∂h/∂x.
                for v in j_inner.iter_mut() {
                    *v *= c[0];
                }
                Some(j_cal)
            }
        };
        // `residual` holds e_F here; h = e_F + z is the predicted quantity.
        for (i, (r, z)) in residual.iter_mut().zip(&self.measured).enumerate() {
            let h = *r + z;
            *r = c[0] * h + c[1] - z;
            if let Some(j) = j_cal.as_deref_mut() {
                // Column-major: the c₁ column is j[0..m], the c₂ column j[m..2m].
                j[i] = h;
                j[m + i] = 1.0;
            }
        }
        Ok(())
    }
    fn name(&self) -> String {
        format!("ScaleBias<{}>", self.inner.name())
    }
}

// ---------------------------------------------------------------------------------------------
// Random walk

/// The random-walk factor between successive copies of a calibration variable,
/// c_{t+1} = c_t + ε with ε ~ N(0, σ² I); van Liere (2021), table 7-1.
///
/// It is [`Between`] on Rᴺ with a zero measurement, e = c_{to} − c_{from}, and the isotropic
/// noise model of σ (in the calibration's unit, per step; a continuous-time random walk of
/// density σ_c gives σ = σ_c √Δτ).
///
/// # Errors
/// [`Error::Noise`] when σ is not positive and finite.
pub fn random_walk<const N: usize>(
    from: Key,
    to: Key,
    sigma: f64,
) -> Result<(Between<SVector<f64, N>, LogChart>, NoiseModel), Error> {
    let noise = NoiseModel::isotropic(N, sigma)?;
    Ok((Between::new(from, to, SVector::zeros()), noise))
}
