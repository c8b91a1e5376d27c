//! The sensor-model trait: everything the data set reader, the solver and the simulator need
//! to know about one kind of sensor, written once per sensor.
//!
//! A sensor model says
//! - what its calibration is: the parameters' names ([`SensorModel::parameters`]), how they
//!   are grouped into variables ([`SensorModel::blocks`]), their nominal values and the weak
//!   priors' σ ([`SensorModel::prior_sigma`]);
//! - what its stream looks like: the columns, how many of them are pose indices, which pose
//!   indices a row may use;
//! - how a row becomes a factor on the pose and calibration variables
//!   ([`SensorModel::factor`]);
//! - how a row is simulated from the ground truth and the true parameters
//!   ([`SensorModel::simulate`]);
//! - optionally, what it contributes to the initial guess ([`SensorModel::role`]).
//!
//! The built-in models are in [`super::models`], whose [`BUILT_IN`](super::models::BUILT_IN)
//! list is the registry the header's `kind` names are looked up in.

use nalgebra::{SVector, Vector3};
use sextant_core::{Factor, Key, NoiseModel, Problem, Variable, downcast};
use sextant_factors::{Between, LogChart, Prior};
use sextant_manifolds::{LieGroup, Manifold, Se2, Se3};

use super::CalibrationError;
use super::dataset::Row;
use super::sensors::random_walk;

/// The manifold a block of calibration parameters lives on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Space {
    /// Rⁿ, n the block's number of parameters (1 to 4).
    Vector,
    /// SE(2), the parameters being (x \[m\], y \[m\], θ \[rad\]).
    Se2,
}

/// One calibration variable of a sensor: `len` consecutive parameters on `space`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Block {
    /// How many parameters it holds.
    pub len: usize,
    /// Its manifold.
    pub space: Space,
}

/// What a sensor contributes to the solver's initial guess (dead reckoning).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// A 2D motion per step: [`SensorModel::dead_reckoning`] gives the twist (x, y, θ) of the
    /// step from pose `row.poses[0]` to the next one.
    PlanarMotion,
    /// A 3D turn rate per step: the body angular velocity [rad/s] from pose `row.poses[0]`
    /// to the next one.
    TurnRate,
    /// A 3D position fix \[m\] of pose `row.poses[0]`.
    Position,
}

/// What a row's factor is built on.
#[derive(Clone, Copy, Debug)]
pub struct RowContext<'a> {
    /// Whether poses are in SE(3).
    pub three_d: bool,
    /// The time between poses \[s\].
    pub dt: f64,
    /// The keys of the calibration variables at the row's time, one per
    /// [`SensorModel::blocks`] entry (empty for a sensor without parameters).
    pub calibration: &'a [Key],
}

impl RowContext<'_> {
    /// The key of pose `i`.
    pub fn pose(&self, i: usize) -> Key {
        pose_key(i)
    }
}

/// The key of pose `i` in a calibration problem.
pub fn pose_key(i: usize) -> Key {
    Key::new('x', i as u64)
}

/// The ground truth a row is simulated from.
#[derive(Clone, Copy, Debug)]
pub enum Trajectory<'a> {
    /// 2D poses, and the exact body twist (x, y, θ) of each step (pose i to i + 1).
    Planar {
        /// The poses, body to world.
        poses: &'a [Se2],
        /// The twist of each step.
        twists: &'a [Vector3<f64>],
        /// The time between poses \[s\].
        dt: f64,
    },
    /// 3D poses.
    Spatial {
        /// The poses, body to world.
        poses: &'a [Se3],
        /// The time between poses \[s\].
        dt: f64,
    },
}

/// A kind of sensor (see the [module docs](self)). Implement it once, add the model to
/// [`BUILT_IN`](super::models::BUILT_IN), and the data set format, the solver and the
/// simulator know the sensor.
pub trait SensorModel: Send + Sync + 'static {
    /// The kind's name in a header (`wheel-encoders`, …).
    fn name(&self) -> &'static str;

    /// The kind's name in messages: the name in camel case (`WheelEncoders`, …).
    fn label(&self) -> String {
        self.name()
            .split('-')
            .flat_map(|word| {
                let mut c = word.chars();
                c.next()
                    .map(|first| first.to_ascii_uppercase())
                    .into_iter()
                    .chain(c)
            })
            .collect()
    }

    /// The calibration parameters' names, in the order of the calibration variables.
    fn parameters(&self, three_d: bool) -> &'static [&'static str];

    /// The parameters' nominal values, in the order of [`parameters`](Self::parameters): what
    /// the simulator's robot has unless told otherwise.
    fn nominal(&self, three_d: bool) -> Vec<f64> {
        vec![0.0; self.parameters(three_d).len()]
    }

    /// How the parameters are grouped into variables: by default one vector of all of them
    /// (none for a sensor without parameters).
    fn blocks(&self, three_d: bool) -> Vec<Block> {
        let len = self.parameters(three_d).len();
        if len == 0 {
            Vec::new()
        } else {
            vec![Block {
                len,
                space: Space::Vector,
            }]
        }
    }

    /// The σ of the weak prior on parameter `parameter` at its initial value `initial`.
    fn prior_sigma(&self, parameter: &str, initial: f64) -> f64;

    /// The stream's columns.
    fn columns(&self, three_d: bool) -> &'static [&'static str];

    /// How many leading columns are pose indices.
    fn index_columns(&self) -> usize {
        1
    }

    /// The dimension of the residual.
    fn residual_dim(&self, three_d: bool) -> usize;

    /// Why the sensor cannot be used in a 2D (or 3D) data set, if it cannot.
    fn unsupported(&self, three_d: bool) -> Option<String> {
        let _ = three_d;
        None
    }

    /// Whether a row on the pose indices `poses` can be used in a data set of `count` poses.
    fn accepts(&self, poses: &[usize], count: usize) -> bool;

    /// The factor of `row`.
    fn factor(&self, row: &Row, ctx: &RowContext<'_>) -> Box<dyn Factor>;

    /// What the sensor contributes to the initial guess, if anything.
    fn role(&self) -> Option<Role> {
        None
    }

    /// The row's contribution to the initial guess under the calibration `calibration` (all
    /// parameters, in order), as [`role`](Self::role) says.
    fn dead_reckoning(&self, values: &[f64], calibration: &[f64], dt: f64) -> Option<Vector3<f64>> {
        let _ = (values, calibration, dt);
        None
    }

    /// Whether the sensor fixes the world frame (so no pose needs to be held).
    fn anchors(&self) -> bool {
        false
    }

    /// A row's values on the pose indices `poses`, simulated from `truth` with the true
    /// parameters `parameters` (in order, at the row's time); `noise(i)` draws the noise of
    /// the i-th measured component.
    ///
    /// # Errors
    /// [`CalibrationError::NotSimulated`] for a sensor the simulator cannot generate.
    fn simulate(
        &self,
        truth: &Trajectory<'_>,
        poses: &[usize],
        parameters: &[f64],
        noise: &mut dyn FnMut(usize) -> f64,
    ) -> Result<Vec<f64>, CalibrationError>;
}

/// The message of a sensor that needs a 3D data set.
pub(crate) fn needs_3d(model: &dyn SensorModel) -> String {
    format!("{} needs a 3D data set", model.label())
}

/// The message of a sensor that has only a 2D form.
pub(crate) fn only_2d(model: &dyn SensorModel) -> String {
    format!("{} is 2D only in this format", model.label())
}

impl Space {
    /// The variable holding `values` (checked against the space's dimension).
    ///
    /// # Errors
    /// [`CalibrationError::BlockSize`] when the space has no variable of that many values.
    pub fn variable(self, values: &[f64]) -> Result<Box<dyn Variable>, CalibrationError> {
        Ok(match (self, values) {
            (Self::Se2, [x, y, t]) => Box::new(Se2::new(*x, *y, *t)),
            (Self::Vector, [_]) => Box::new(SVector::<f64, 1>::from_column_slice(values)),
            (Self::Vector, [_, _]) => Box::new(SVector::<f64, 2>::from_column_slice(values)),
            (Self::Vector, [_, _, _]) => Box::new(SVector::<f64, 3>::from_column_slice(values)),
            (Self::Vector, [_, _, _, _]) => Box::new(SVector::<f64, 4>::from_column_slice(values)),
            _ => {
                return Err(CalibrationError::BlockSize {
                    space: self,
                    len: values.len(),
                });
            }
        })
    }

    /// Adds a prior on `key` (of `len` parameters) at its current value.
    pub fn add_prior(
        self,
        problem: &mut Problem,
        key: Key,
        len: usize,
        noise: NoiseModel,
    ) -> Result<(), crate::SlamError> {
        match (self, len) {
            (Self::Se2, _) => prior_at_current::<Se2>(problem, key, noise),
            (_, 1) => prior_at_current::<SVector<f64, 1>>(problem, key, noise),
            (_, 2) => prior_at_current::<SVector<f64, 2>>(problem, key, noise),
            (_, 3) => prior_at_current::<SVector<f64, 3>>(problem, key, noise),
            _ => prior_at_current::<SVector<f64, 4>>(problem, key, noise),
        }
    }

    /// Ties the copy `to` of a block of `len` parameters to its previous copy `from` by a
    /// random walk of σ `sigma` per step.
    pub fn add_walk(
        self,
        problem: &mut Problem,
        (from, to): (Key, Key),
        len: usize,
        sigma: f64,
    ) -> Result<(), crate::SlamError> {
        match (self, len) {
            (Self::Se2, _) => {
                let between = Between::<Se2, LogChart>::new(from, to, Se2::identity());
                problem.add_factor(between, NoiseModel::isotropic(3, sigma)?)?;
            }
            (_, 1) => add(problem, random_walk::<1>(from, to, sigma)?)?,
            (_, 2) => add(problem, random_walk::<2>(from, to, sigma)?)?,
            (_, 3) => add(problem, random_walk::<3>(from, to, sigma)?)?,
            _ => add(problem, random_walk::<4>(from, to, sigma)?)?,
        }
        Ok(())
    }

    /// The parameters' values of the variable `var`: (x, y, θ) of an SE(2) block, the vector
    /// itself otherwise.
    pub fn coordinates(self, key: Key, var: &dyn Variable) -> Result<Vec<f64>, crate::SlamError> {
        if self == Self::Se2 {
            return Ok(downcast::<Se2>(key, var)?.to_xyt().to_vec());
        }
        let v = match var.tangent_dim() {
            1 => downcast::<SVector<f64, 1>>(key, var)?.as_slice().to_vec(),
            2 => downcast::<SVector<f64, 2>>(key, var)?.as_slice().to_vec(),
            3 => downcast::<SVector<f64, 3>>(key, var)?.as_slice().to_vec(),
            _ => downcast::<SVector<f64, 4>>(key, var)?.as_slice().to_vec(),
        };
        Ok(v)
    }
}

fn add<F: Factor + 'static>(
    problem: &mut Problem,
    (factor, noise): (F, NoiseModel),
) -> Result<(), crate::SlamError> {
    problem.add_factor(factor, noise)?;
    Ok(())
}

/// A prior on `key` at its current value.
fn prior_at_current<M: Manifold<Scalar = f64>>(
    problem: &mut Problem,
    key: Key,
    noise: NoiseModel,
) -> Result<(), crate::SlamError> {
    let at = problem.values().get::<M>(key)?.clone();
    problem.add_factor(Prior::new(key, at), noise)?;
    Ok(())
}
