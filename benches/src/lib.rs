//! Benchmarks of sextant. The criterion benchmarks live in `benches/`:
//!
//! | bench | what |
//! | --- | --- |
//! | `groups` | SE(3)/SE(2) compose, inverse, Exp, Log, act, beside nalgebra's isometries |
//! | `core` | a Gauss-Newton iteration on sphere2500, split into linearisation and solve |
//! | `autodiff` | dual-number Jacobians against analytic ones, per factor, with their ratio |
//! | `robust` | robust solves of M3500 and City10000 with 1000 outliers against the clean L2 solve |
//!
//! Run them with `cargo bench -p sextant-benches`. This library holds what the benches share:
//! the paired timing of two factors ([`timing`]).

pub mod timing;
