//! Benchmarks of sextant. The benchmarks live in `benches/` (criterion, but for `robust`, a table
//! of whole solves):
//!
//! | bench | what |
//! | --- | --- |
//! | `groups` | SE(3)/SE(2) compose, inverse, Exp, Log, act, beside nalgebra's isometries |
//! | `core` | a Gauss-Newton iteration on sphere2500, split into linearisation and solve |
//! | `autodiff` | dual-number Jacobians against analytic ones, per factor, with their ratio |
//! | `robust` | robust solves of M3500 and City10000 with 1000 outliers against the clean L2 solve |
//!
//! Run them with `cargo bench -p sextant-benches`. This library holds what the benches share:
//! the paired timing of two factors ([`timing`]) and where the datasets are ([`dataset`]).

use std::path::PathBuf;

pub mod timing;

/// The shared dataset `name`: in `$SEXTANT_DATASETS`, else in `<workspace>/../shared/datasets`.
pub fn dataset(name: &str) -> PathBuf {
    match std::env::var_os("SEXTANT_DATASETS") {
        Some(dir) => PathBuf::from(dir).join(name),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/datasets")
            .join(name),
    }
}
