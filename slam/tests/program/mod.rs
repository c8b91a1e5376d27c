//! Running the `sextant` program from the integration tests, on the data shipped in `data/`.
// Each test binary that includes this module uses only part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A file of the repository's `data/`.
pub fn data(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data")
        .join(file)
}

/// Runs `sextant` with `args`.
pub fn sextant(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sextant"))
        .args(args)
        .output()
        .expect("the sextant binary runs")
}

/// Program output as text.
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// The fields of the program's JSON that depend on the clock.
pub fn is_time(field: &str) -> bool {
    field.ends_with("seconds")
}

/// Whether `a` and `b` are the same JSON but for the clock's fields and rounding (relative
/// 1e-6 and absolute 1e-9 on numbers: another CPU may take other SIMD paths in faer, and
/// serde_json's parser is not correctly rounded); the first difference otherwise.
pub fn same(a: &serde_json::Value, b: &serde_json::Value, at: &str) -> Result<(), String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys = |m: &serde_json::Map<String, Value>| -> Vec<String> {
                m.keys().filter(|k| !is_time(k)).cloned().collect()
            };
            if keys(x) != keys(y) {
                return Err(format!("{at}: fields {:?} vs {:?}", keys(x), keys(y)));
            }
            for k in keys(x) {
                same(&x[&k], &y[&k], &format!("{at}.{k}"))?;
            }
            Ok(())
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .try_for_each(|(i, (p, q))| same(p, q, &format!("{at}[{i}]"))),
        (Value::Number(x), Value::Number(y)) => {
            let (p, q) = (
                x.as_f64().unwrap_or(f64::NAN),
                y.as_f64().unwrap_or(f64::NAN),
            );
            if (p - q).abs() <= 1e-6 * p.abs().max(q.abs()) + 1e-9 {
                Ok(())
            } else {
                Err(format!("{at}: {p} vs {q}"))
            }
        }
        _ if a == b => Ok(()),
        _ => Err(format!("{at}: {a} vs {b}")),
    }
}
