//! [`Problem`]: variables, factors, noise models and kernels, and the questions one asks of
//! the graph before solving it (connected components, gauge freedom).

use rustc_hash::FxHashSet;
use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use sextant_manifolds::Manifold;

use crate::error::Error;
use crate::factor::Factor;
use crate::key::{Key, KeyAllocator, KeyRange};
use crate::linearize::{Evaluation, Structure};
use crate::noise::NoiseModel;
use crate::robust::{RobustKernel, RobustMode};
use crate::values::{Values, Variable};

/// A factor's whitened residual R r, its whitened Jacobian R J (column-major, the variables'
/// blocks in key order) and the tangent dimension of each variable
/// ([`Problem::whitened_linearization`]).
pub type WhitenedLinearization = (DVector<f64>, DMatrix<f64>, Vec<usize>);

/// The handle of a factor in a [`Problem`]; stays valid until the factor is removed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FactorId(pub usize);

/// A factor with how its residual enters the cost: ½ρ(‖R r‖²).
pub(crate) struct Entry {
    pub factor: Box<dyn Factor>,
    pub noise: NoiseModel,
    pub kernel: Option<Arc<dyn RobustKernel>>,
}

/// A nonlinear least-squares problem: minimise ½ Σᵢ ρᵢ(‖Rᵢ rᵢ(x)‖²) over the variables that
/// are not held constant.
///
/// ```
/// use sextant_core::{Problem, NoiseModel, AutoDiff, Residual, LevenbergMarquardt, Optimizer, symbols::X};
/// use sextant_manifolds::Real;
/// use nalgebra::{SVector, Vector1};
///
/// /// r(x) = x² − 2
/// struct Root;
/// impl Residual<1, 1> for Root {
///     type Vars = (Vector1<f64>,);
///     fn residual<T: Real>(&self, (x,): (Vector1<T>,)) -> SVector<T, 1> {
///         SVector::from([x.x * x.x - sextant_manifolds::lit(2.0)])
///     }
/// }
/// let mut problem = Problem::new();
/// problem.add_variable(X(0), Vector1::new(1.0));
/// problem.add_factor(AutoDiff::new([X(0)], Root), NoiseModel::unit(1)).unwrap();
/// let summary = LevenbergMarquardt::default().optimize(&mut problem).unwrap();
/// let x = problem.values().get::<Vector1<f64>>(X(0)).unwrap().x;
/// assert!((x - 2f64.sqrt()).abs() < 1e-10, "{summary}");
/// ```
pub struct Problem {
    /// Unique per problem, so an optimiser's cached structure is never reused for another.
    pub(crate) uid: u64,
    pub(crate) values: Values,
    pub(crate) constant: FxHashSet<Key>,
    pub(crate) factors: Vec<Option<Entry>>,
    /// Bumped whenever the sparsity structure may have changed.
    pub(crate) revision: u64,
    /// Hands out the keys of auxiliary variables ([`Problem::allocate_keys`]).
    keys: KeyAllocator,
}

/// A connected component of the factor graph without a unary factor or a constant variable:
/// its variables can all move together at no cost (gauge freedom).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GaugeWarning {
    /// The component's variables.
    pub keys: Vec<Key>,
}

impl core::fmt::Display for GaugeWarning {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{} variable(s) starting at {} have no prior and no constant variable: \
             the solution is determined only up to a common motion (gauge freedom); \
             add a prior or call set_constant on one of them",
            self.keys.len(),
            self.keys.first().map(|k| k.to_string()).unwrap_or_default()
        )
    }
}

impl Default for Problem {
    fn default() -> Self {
        Self::new()
    }
}

impl Problem {
    /// An empty problem.
    pub fn new() -> Self {
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        Self {
            uid: NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            values: Values::new(),
            constant: FxHashSet::default(),
            factors: Vec::new(),
            revision: 0,
            keys: KeyAllocator::default(),
        }
    }

    /// `len` fresh keys for auxiliary variables (switches, covariances, calibration
    /// parameters): they never equal a key made by [`Key::new`] nor one of another range of
    /// this problem, so modules that add variables of their own cannot collide.
    pub fn allocate_keys(&mut self, len: u64) -> KeyRange {
        self.keys.range(len)
    }

    /// Adds the variable `key` with initial value `value`, or replaces its value.
    pub fn add_variable<M: Manifold<Scalar = f64>>(&mut self, key: Key, value: M) {
        if self.values.insert(key, value).is_none() {
            self.revision += 1;
        }
    }

    /// Adds a boxed variable, or replaces its value.
    pub fn add_variable_boxed(&mut self, key: Key, value: Box<dyn Variable>) {
        if self.values.insert_boxed(key, value).is_none() {
            self.revision += 1;
        }
    }

    /// Removes the variable `key` and every factor on it (as Ceres'
    /// `RemoveParameterBlock`); returns how many factors went with it.
    pub fn remove_variable(&mut self, key: Key) -> Result<usize, Error> {
        self.values.remove(key).ok_or(Error::MissingKey(key))?;
        self.constant.remove(&key);
        let mut removed = 0;
        for slot in &mut self.factors {
            if slot
                .as_ref()
                .is_some_and(|e| e.factor.keys().contains(&key))
            {
                *slot = None;
                removed += 1;
            }
        }
        self.revision += 1;
        Ok(removed)
    }

    /// Holds `key` at its value (`true`) or lets it be optimised again (`false`).
    pub fn set_constant(&mut self, key: Key, constant: bool) -> Result<(), Error> {
        if !self.values.contains(key) {
            return Err(Error::MissingKey(key));
        }
        let changed = if constant {
            self.constant.insert(key)
        } else {
            self.constant.remove(&key)
        };
        if changed {
            self.revision += 1;
        }
        Ok(())
    }

    /// Whether `key` is held constant.
    pub fn is_constant(&self, key: Key) -> bool {
        self.constant.contains(&key)
    }

    /// Adds a factor with its noise model.
    pub fn add_factor(
        &mut self,
        factor: impl Factor + 'static,
        noise: NoiseModel,
    ) -> Result<FactorId, Error> {
        self.add_entry(Box::new(factor), noise, None)
    }

    /// Adds a factor whose whitened residual goes through the robust kernel `kernel`.
    pub fn add_robust_factor(
        &mut self,
        factor: impl Factor + 'static,
        noise: NoiseModel,
        kernel: Arc<dyn RobustKernel>,
    ) -> Result<FactorId, Error> {
        self.add_entry(Box::new(factor), noise, Some(kernel))
    }

    /// Adds a boxed factor, with an optional kernel.
    pub fn add_entry(
        &mut self,
        factor: Box<dyn Factor>,
        noise: NoiseModel,
        kernel: Option<Arc<dyn RobustKernel>>,
    ) -> Result<FactorId, Error> {
        let keys = factor.keys();
        if keys.is_empty() || has_repeats(keys) {
            return Err(Error::InvalidKeys {
                factor: factor.name(),
                keys: keys.to_vec(),
            });
        }
        if noise.dim() != factor.residual_dim() {
            return Err(Error::NoiseDimension {
                factor: factor.name(),
                keys: keys.to_vec(),
                noise: noise.dim(),
                residual: factor.residual_dim(),
            });
        }
        self.factors.push(Some(Entry {
            factor,
            noise,
            kernel,
        }));
        self.revision += 1;
        Ok(FactorId(self.factors.len() - 1))
    }

    /// Removes a factor.
    pub fn remove_factor(&mut self, id: FactorId) -> Result<(), Error> {
        match self.factors.get_mut(id.0) {
            Some(slot @ Some(_)) => {
                *slot = None;
                self.revision += 1;
                Ok(())
            }
            _ => Err(Error::MissingFactor(id.0)),
        }
    }

    /// Sets or clears the robust kernel of a factor.
    pub fn set_kernel(
        &mut self,
        id: FactorId,
        kernel: Option<Arc<dyn RobustKernel>>,
    ) -> Result<(), Error> {
        let entry = self.entry_mut(id)?;
        entry.kernel = kernel;
        Ok(())
    }

    /// The factor `id`.
    pub fn factor(&self, id: FactorId) -> Option<&dyn Factor> {
        self.entry(id).map(|e| e.factor.as_ref())
    }

    /// The robust kernel of factor `id`, if it has one (`None` also for a missing factor).
    pub fn kernel(&self, id: FactorId) -> Option<&Arc<dyn RobustKernel>> {
        self.entry(id).and_then(|e| e.kernel.as_ref())
    }

    /// The noise model of factor `id`.
    pub fn noise(&self, id: FactorId) -> Option<&NoiseModel> {
        self.entry(id).map(|e| &e.noise)
    }

    /// The ids of the factors, in insertion order.
    pub fn factor_ids(&self) -> impl Iterator<Item = FactorId> + '_ {
        self.factors
            .iter()
            .enumerate()
            .filter(|(_, e)| e.is_some())
            .map(|(i, _)| FactorId(i))
    }

    /// The number of factors.
    pub fn num_factors(&self) -> usize {
        self.factors.iter().filter(|e| e.is_some()).count()
    }

    /// The number of variables (constant ones included).
    pub fn num_variables(&self) -> usize {
        self.values.len()
    }

    /// The current values.
    pub fn values(&self) -> &Values {
        &self.values
    }

    /// The current values, mutably (to set initial guesses). Changing a variable's type makes
    /// the factors on it fail with [`Error::WrongType`].
    pub fn values_mut(&mut self) -> &mut Values {
        &mut self.values
    }

    /// Replaces all values at once (same keys expected).
    pub fn set_values(&mut self, values: Values) {
        self.values = values;
        self.revision += 1;
    }

    /// The cost ½Σρ and the χ² Σ‖Rr‖² at the current values.
    pub fn evaluate(&self, mode: RobustMode) -> Result<Evaluation, Error> {
        let mut structure = Structure::new(self, false)?;
        structure.evaluate(self, &self.values, mode)
    }

    /// The whitened squared norm sᵢ = ‖Rᵢ rᵢ‖² of every factor at the current values, before
    /// any kernel: what robust methods that reweight between solves (graduated
    /// non-convexity, outlier reports) look at.
    pub fn squared_norms(&self) -> Result<Vec<(FactorId, f64)>, Error> {
        self.factor_ids()
            .map(|id| Ok((id, self.squared_norm(id)?)))
            .collect()
    }

    /// The whitened squared norm ‖Rᵢ rᵢ‖² of factor `id` at the current values (see
    /// [`squared_norms`](Problem::squared_norms)).
    ///
    /// # Errors
    /// [`Error::MissingFactor`] for an id that is not a factor; a variable missing or of the
    /// wrong type.
    pub fn squared_norm(&self, id: FactorId) -> Result<f64, Error> {
        let entry = self.entry(id).ok_or(Error::MissingFactor(id.0))?;
        let vars = crate::numeric::gather(entry.factor.keys(), &self.values)?;
        let mut r = vec![0.0; entry.factor.residual_dim()];
        entry.factor.evaluate(&vars, &mut r, None)?;
        entry.noise.whiten(&mut r);
        Ok(r.iter().map(|v| v * v).sum())
    }

    /// Factor `id` linearised at the current values, whitened by its noise model and without
    /// its kernel: R r and R J, J = ∂r(x ⊕ δ)/∂δ at 0 with the variables' column blocks in key
    /// order (constant variables included), and the tangent dimension of each variable.
    ///
    /// # Errors
    /// [`Error::MissingFactor`] for an id that is not a factor; a variable missing or of the
    /// wrong type.
    pub fn whitened_linearization(&self, id: FactorId) -> Result<WhitenedLinearization, Error> {
        let entry = self.entry(id).ok_or(Error::MissingFactor(id.0))?;
        let vars = crate::numeric::gather(entry.factor.keys(), &self.values)?;
        let m = entry.factor.residual_dim();
        let dims: Vec<usize> = vars.iter().map(|v| v.tangent_dim()).collect();
        let mut r = vec![0.0; m];
        let mut jac = vec![0.0; m * dims.iter().sum::<usize>()];
        entry.factor.evaluate(&vars, &mut r, Some(&mut jac))?;
        entry.noise.whiten(&mut r);
        entry.noise.whiten_jacobian(&mut jac);
        let cols = jac.len() / m.max(1);
        Ok((DVector::from_vec(r), DMatrix::from_vec(m, cols, jac), dims))
    }

    /// Each factor's kernel weight ρ′(sᵢ) at the current values, sᵢ = ‖Rᵢ rᵢ‖² (see
    /// [`squared_norms`](Problem::squared_norms)): the factor by which its information is
    /// scaled in the reweighted system, 1 for a factor without a kernel, near 0 for one the
    /// kernel treats as an outlier. In the units of the kernel's parameter, a factor is
    /// down-weighted once √sᵢ passes the kernel's width.
    ///
    /// ```
    /// # use sextant_core::{Problem, NoiseModel, AutoDiff, Residual, RobustKernel, symbols::X};
    /// # use sextant_manifolds::Real;
    /// # use nalgebra::{SVector, Vector1};
    /// # use std::sync::Arc;
    /// # struct At(f64);
    /// # impl Residual<1, 1> for At {
    /// #     type Vars = (Vector1<f64>,);
    /// #     fn residual<T: Real>(&self, (x,): (Vector1<T>,)) -> SVector<T, 1> {
    /// #         SVector::from([x.x - sextant_manifolds::lit(self.0)])
    /// #     }
    /// # }
    /// /// ρ(s) = ln(1 + s), ρ′(s) = 1/(1 + s)
    /// #[derive(Debug)]
    /// struct Cauchy;
    /// impl RobustKernel for Cauchy {
    ///     fn evaluate(&self, s: f64) -> [f64; 3] {
    ///         [(1.0 + s).ln(), 1.0 / (1.0 + s), -1.0 / ((1.0 + s) * (1.0 + s))]
    ///     }
    /// }
    /// let mut problem = Problem::new();
    /// problem.add_variable(X(0), Vector1::new(0.0));
    /// let plain = problem.add_factor(AutoDiff::new([X(0)], At(0.0)), NoiseModel::unit(1)).unwrap();
    /// let robust = problem
    ///     .add_robust_factor(AutoDiff::new([X(0)], At(3.0)), NoiseModel::unit(1), Arc::new(Cauchy))
    ///     .unwrap();
    /// let weights = problem.kernel_weights().unwrap();
    /// assert_eq!(weights, vec![(plain, 1.0), (robust, 0.1)]);
    /// assert!(problem.kernel(robust).is_some() && problem.kernel(plain).is_none());
    /// ```
    pub fn kernel_weights(&self) -> Result<Vec<(FactorId, f64)>, Error> {
        let norms = self.squared_norms()?;
        Ok(norms
            .into_iter()
            .map(|(id, s)| {
                let weight = self.kernel(id).map_or(1.0, |k| k.evaluate(s)[1]);
                (id, weight)
            })
            .collect())
    }

    /// The block index of each of `keys` in the linear systems the optimisers solve (the
    /// free variables that some factor touches, in the order they were added): what
    /// [`SchurOrdering::Blocks`](crate::linear::SchurOrdering::Blocks) takes.
    ///
    /// # Errors
    /// [`Error::MissingKey`] for a key that is not a variable; [`Error::NotOptimised`] for a
    /// constant variable or one on no factor, which has no block.
    pub fn block_indices(&self, keys: &[Key]) -> Result<Vec<usize>, Error> {
        let structure = Structure::new(self, false)?;
        let index: rustc_hash::FxHashMap<Key, usize> = structure
            .keys
            .iter()
            .enumerate()
            .map(|(b, &k)| (k, b))
            .collect();
        keys.iter()
            .map(|&k| {
                if !self.values.contains(k) {
                    return Err(Error::MissingKey(k));
                }
                index.get(&k).copied().ok_or(Error::NotOptimised(k))
            })
            .collect()
    }

    pub(crate) fn entry(&self, id: FactorId) -> Option<&Entry> {
        self.factors.get(id.0).and_then(|e| e.as_ref())
    }

    fn entry_mut(&mut self, id: FactorId) -> Result<&mut Entry, Error> {
        self.factors
            .get_mut(id.0)
            .and_then(|e| e.as_mut())
            .ok_or(Error::MissingFactor(id.0))
    }

    /// The connected components of the factor graph over the variables (each sorted by key,
    /// the components by their first key). A variable no factor touches is its own component.
    pub fn components(&self) -> Vec<Vec<Key>> {
        self.components_with_anchor()
            .into_iter()
            .map(|(keys, _)| keys)
            .collect()
    }

    /// Components that no unary factor and no constant variable pins down.
    pub fn gauge_warnings(&self) -> Vec<GaugeWarning> {
        self.components_with_anchor()
            .into_iter()
            .filter(|(keys, anchored)| !anchored && keys.iter().any(|k| !self.is_constant(*k)))
            .map(|(keys, _)| GaugeWarning { keys })
            .collect()
    }

    fn components_with_anchor(&self) -> Vec<(Vec<Key>, bool)> {
        let n = self.values.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        let mut unary = vec![false; n];
        for entry in self.factors.iter().flatten() {
            let pos: Vec<usize> = entry
                .factor
                .keys()
                .iter()
                .filter_map(|k| self.values.position(*k))
                .collect();
            if pos.len() == 1 {
                unary[pos[0]] = true;
            }
            for w in pos.windows(2) {
                let (a, b) = (find(&mut parent, w[0]), find(&mut parent, w[1]));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
        let mut groups: std::collections::BTreeMap<usize, (Vec<Key>, bool)> = Default::default();
        for (i, (&key, &pinned)) in self.values.keys().iter().zip(&unary).enumerate() {
            let root = find(&mut parent, i);
            let g = groups.entry(root).or_default();
            g.0.push(key);
            g.1 |= pinned || self.constant.contains(&key);
        }
        let mut out: Vec<(Vec<Key>, bool)> = groups.into_values().collect();
        for (keys, _) in &mut out {
            keys.sort();
        }
        out.sort_by_key(|(keys, _)| keys[0]);
        out
    }
}

/// Whether some key appears twice: by pairs for the few keys of most factors (no
/// allocation; a factor is added per edge), sorted beyond.
fn has_repeats(keys: &[Key]) -> bool {
    if keys.len() <= 16 {
        return keys.iter().enumerate().any(|(i, k)| keys[..i].contains(k));
    }
    let mut sorted = keys.to_vec();
    sorted.sort_unstable();
    sorted.windows(2).any(|w| w[0] == w[1])
}

#[cfg(test)]
mod tests {
    use super::has_repeats;
    use crate::Key;

    #[test]
    fn repeated_keys_are_found_in_short_and_long_lists() {
        for n in [1, 2, 5, 16, 17, 40] {
            let mut keys: Vec<Key> = (0..n).map(|i| Key::new('x', 3 * i as u64 + 1)).collect();
            assert!(!has_repeats(&keys), "{n} distinct keys");
            if n > 1 {
                keys[n - 1] = keys[(n - 2) / 2];
                assert!(has_repeats(&keys), "{n} keys, one twice");
            }
        }
    }
}
