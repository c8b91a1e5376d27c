//! [`Values`]: a heterogeneous container of variables of any [`Manifold`].

use core::any::Any;
use core::fmt::Debug;
use rustc_hash::FxHashMap;

use sextant_manifolds::{Manifold, TangentVector};

use crate::Key;
use crate::error::Error;

/// A variable as the optimiser sees it: any `f64` [`Manifold`], behind a trait object.
///
/// Implemented for every `M: Manifold<Scalar = f64>`, so user types that implement
/// [`Manifold`] (a calibration parameter, a covariance) are variables with no more code.
pub trait Variable: Any + Debug + Send + Sync {
    /// The tangent dimension.
    fn tangent_dim(&self) -> usize;
    /// x ← x ⊕ δ, with δ read from `delta` (length [`tangent_dim`](Variable::tangent_dim)).
    fn retract(&mut self, delta: &[f64]);
    /// self ← base ⊕ δ without allocating; `false` (and no change) when `base` is of another
    /// type.
    fn retract_from(&mut self, base: &dyn Variable, delta: &[f64]) -> bool;
    /// (self ⊖ other) written into `out`; `false` when `other` is of another type.
    fn local(&self, other: &dyn Variable, out: &mut [f64]) -> bool;
    /// A boxed copy.
    fn clone_box(&self) -> Box<dyn Variable>;
    /// The value as [`Any`], for downcasting.
    fn as_any(&self) -> &dyn Any;
    /// The value as mutable [`Any`].
    fn as_any_mut(&mut self) -> &mut dyn Any;
    /// The Rust type name, for error messages.
    fn type_name(&self) -> &'static str;
}

impl<M: Manifold<Scalar = f64>> Variable for M {
    fn tangent_dim(&self) -> usize {
        self.dim()
    }
    fn retract(&mut self, delta: &[f64]) {
        *self = self.plus(&M::Tangent::from_slice(delta)).renormalised();
    }
    fn retract_from(&mut self, base: &dyn Variable, delta: &[f64]) -> bool {
        match base.as_any().downcast_ref::<M>() {
            Some(b) => {
                *self = b.plus(&M::Tangent::from_slice(delta)).renormalised();
                true
            }
            None => false,
        }
    }
    fn local(&self, other: &dyn Variable, out: &mut [f64]) -> bool {
        match other.as_any().downcast_ref::<M>() {
            Some(o) => {
                out.copy_from_slice(self.minus(o).as_slice());
                true
            }
            None => false,
        }
    }
    fn clone_box(&self) -> Box<dyn Variable> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
    fn type_name(&self) -> &'static str {
        core::any::type_name::<M>()
    }
}

impl Clone for Box<dyn Variable> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

/// Downcasts a variable, with an error naming the key and both types on a mismatch: what a
/// hand-written [`Factor`](crate::Factor) calls on each of its variables.
pub fn downcast<M: 'static>(key: Key, v: &dyn Variable) -> Result<&M, Error> {
    v.as_any()
        .downcast_ref::<M>()
        .ok_or_else(|| Error::WrongType {
            key,
            expected: core::any::type_name::<M>(),
            found: v.type_name(),
        })
}

/// A heterogeneous map from [`Key`]s to variables, in insertion order.
///
/// ```
/// use sextant_core::{Values, symbols::{X, L}};
/// use sextant_manifolds::Se2;
/// use nalgebra::Vector2;
///
/// let mut values = Values::new();
/// values.insert(X(0), Se2::new(0.0, 0.0, 0.0));
/// values.insert(L(1), Vector2::new(2.0, 1.0));
/// assert_eq!(values.get::<Vector2<f64>>(L(1)).unwrap().x, 2.0);
/// assert!(values.get::<Se2>(L(1)).is_err()); // wrong type: a clear error
/// ```
#[derive(Clone, Debug, Default)]
pub struct Values {
    keys: Vec<Key>,
    vars: Vec<Box<dyn Variable>>,
    /// Keys are integers: FxHash, not the DoS-resistant SipHash, which cost a pose graph's
    /// problem build and set-up a tenth of their instructions.
    index: FxHashMap<Key, usize>,
}

impl Values {
    /// An empty container.
    pub fn new() -> Self {
        Self::default()
    }

    /// Inserts or replaces the variable `key`; returns the previous value, if any.
    pub fn insert<M: Manifold<Scalar = f64>>(
        &mut self,
        key: Key,
        value: M,
    ) -> Option<Box<dyn Variable>> {
        self.insert_boxed(key, Box::new(value))
    }

    /// Inserts or replaces the variable `key` from a boxed value.
    pub fn insert_boxed(
        &mut self,
        key: Key,
        value: Box<dyn Variable>,
    ) -> Option<Box<dyn Variable>> {
        match self.index.get(&key) {
            Some(&i) => Some(core::mem::replace(&mut self.vars[i], value)),
            None => {
                self.index.insert(key, self.vars.len());
                self.keys.push(key);
                self.vars.push(value);
                None
            }
        }
    }

    /// Removes the variable `key`; the last variable takes its place in the order.
    pub fn remove(&mut self, key: Key) -> Option<Box<dyn Variable>> {
        let i = self.index.remove(&key)?;
        self.keys.swap_remove(i);
        let v = self.vars.swap_remove(i);
        if let Some(&moved) = self.keys.get(i) {
            self.index.insert(moved, i);
        }
        Some(v)
    }

    /// The variable `key` as type `M`: an error when it is missing or of another type.
    pub fn get<M: Manifold<Scalar = f64>>(&self, key: Key) -> Result<&M, Error> {
        downcast(key, self.get_dyn(key)?)
    }

    /// The variable `key` as mutable `M`.
    pub fn get_mut<M: Manifold<Scalar = f64>>(&mut self, key: Key) -> Result<&mut M, Error> {
        let i = *self.index.get(&key).ok_or(Error::MissingKey(key))?;
        let found = self.vars[i].type_name();
        self.vars[i]
            .as_any_mut()
            .downcast_mut::<M>()
            .ok_or(Error::WrongType {
                key,
                expected: core::any::type_name::<M>(),
                found,
            })
    }

    /// The variable `key` as a trait object.
    pub fn get_dyn(&self, key: Key) -> Result<&dyn Variable, Error> {
        self.position(key)
            .map(|i| self.vars[i].as_ref())
            .ok_or(Error::MissingKey(key))
    }

    /// Whether `key` is present.
    pub fn contains(&self, key: Key) -> bool {
        self.index.contains_key(&key)
    }

    /// The number of variables.
    pub fn len(&self) -> usize {
        self.vars.len()
    }

    /// Whether there are no variables.
    pub fn is_empty(&self) -> bool {
        self.vars.is_empty()
    }

    /// The keys, in storage order.
    pub fn keys(&self) -> &[Key] {
        &self.keys
    }

    /// (key, variable) pairs in storage order.
    pub fn iter(&self) -> impl Iterator<Item = (Key, &dyn Variable)> {
        self.keys
            .iter()
            .copied()
            .zip(self.vars.iter().map(|v| v.as_ref()))
    }

    /// The storage position of `key`.
    pub(crate) fn position(&self, key: Key) -> Option<usize> {
        self.index.get(&key).copied()
    }

    /// The variable at storage position `i`.
    pub(crate) fn at(&self, i: usize) -> &dyn Variable {
        self.vars[i].as_ref()
    }

    /// The variable at storage position `i`, mutably.
    pub(crate) fn at_mut(&mut self, i: usize) -> &mut dyn Variable {
        self.vars[i].as_mut()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::symbols::{L, X};
    use nalgebra::Vector2;
    use sextant_manifolds::Se2;

    #[test]
    fn typed_access_and_removal() {
        let mut v = Values::new();
        v.insert(X(0), Se2::new(1.0, 0.0, 0.0));
        v.insert(X(1), Se2::new(2.0, 0.0, 0.0));
        v.insert(L(0), Vector2::new(3.0, 4.0));
        assert_eq!(v.len(), 3);
        assert!(matches!(v.get::<Se2>(X(7)), Err(Error::MissingKey(k)) if k == X(7)));
        let err = v.get::<Se2>(L(0)).unwrap_err().to_string();
        assert!(err.contains("l0") && err.contains("Se2"), "{err}");
        v.get_mut::<Se2>(X(1))
            .unwrap()
            .clone_from(&Se2::new(5.0, 0.0, 0.0));
        assert!(v.remove(X(0)).is_some());
        assert_eq!(v.get::<Se2>(X(1)).unwrap().translation().x, 5.0);
        assert_eq!(v.get::<Vector2<f64>>(L(0)).unwrap().y, 4.0);
        assert_eq!(v.keys().len(), 2);
        let mut d = [0.0; 3];
        assert!(
            v.get_dyn(X(1))
                .unwrap()
                .local(&Se2::new(5.0, 0.0, 0.0), &mut d)
        );
        assert_eq!(d, [0.0; 3]);
        assert!(
            !v.get_dyn(X(1))
                .unwrap()
                .local(&Vector2::new(0.0, 0.0), &mut d)
        );
    }
}
