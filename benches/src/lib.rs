//! Benchmarks of sextant. The criterion benchmarks live in `benches/`:
//!
//! | bench | what |
//! | --- | --- |
//! | `groups` | SE(3)/SE(2) compose, inverse, Exp, Log, act, beside nalgebra's isometries |
//!
//! Run them with `cargo bench -p sextant-benches`.
