//! The cost of robustness: `sextant optimize FILE --robust M --threads 1` (the program's
//! defaults otherwise) on a standard pose graph with 1000 random outlier loop closures
//! (`sextant corrupt --outliers 1000 --mode random --seed 1`), against the clean file's
//! least-squares solve, measured in the same run. `cargo bench -p sextant-benches --bench
//! robust`.
//!
//! Each row is the best of `SEXTANT_ROBUST_REPEATS` runs (default 3), the runs of all rows
//! interleaved; a solve that takes more than [`SLOW`] seconds runs once. The time is the
//! optimiser's alone (`solve_seconds`, summed over every solve a robust method makes), as
//! `sextant optimize --json` reports it. The goal is a ratio of at most 2. The
//! datasets are read from `$SEXTANT_DATASETS` or `<workspace>/../shared/datasets`; a file that
//! is absent is skipped.

#![allow(clippy::print_stdout)]

use sextant_benches::dataset;
use sextant_core::{OptimizerSpec, Options};
use sextant_slam::SlamError;
use sextant_slam::corrupt::{CorruptOptions, OutlierMode, corrupt};
use sextant_slam::io::{Loaded, ReadOptions, read_graph};
use sextant_slam::pipeline::{Job, run};
use sextant_slam::robust::RobustMethod;

/// A solve slower than this many seconds is not repeated.
const SLOW: f64 = 30.0;

/// The files, and the methods timed on each.
const FILES: [&str; 2] = ["M3500.g2o", "city10000.g2o"];
const METHODS: [&str; 3] = ["auto", "sc", "dcs:1"];

/// One row: what is solved, and its best time so far.
struct Row {
    file: &'static str,
    method: &'static str,
    loaded: Loaded,
    robust: RobustMethod,
    best: f64,
    iterations: usize,
    final_chi2: f64,
}

/// `sextant optimize --robust robust --threads 1`: the solve seconds, iterations and χ².
fn solve(
    loaded: &Loaded,
    file: &str,
    robust: RobustMethod,
) -> Result<(f64, usize, f64), SlamError> {
    let job = Job {
        robust,
        optimizer: OptimizerSpec {
            options: Options {
                num_threads: 1,
                ..Options::default()
            },
            ..OptimizerSpec::default()
        },
        ..Job::default()
    };
    let report = run(loaded, file, &job, None)?.report;
    Ok((report.solve_seconds, report.iterations, report.final_chi2))
}

fn rows() -> Result<Vec<Row>, SlamError> {
    let mut rows = Vec::new();
    for file in FILES {
        let path = dataset(file);
        if !path.exists() {
            println!(
                "{file}: skipped, {} not found (set SEXTANT_DATASETS)",
                path.display()
            );
            continue;
        }
        let clean = read_graph(&path, &ReadOptions::default())?;
        let spoiled = corrupt(
            &clean.graph,
            &CorruptOptions {
                outliers: 1000,
                mode: OutlierMode::Random,
                seed: 1,
                ..CorruptOptions::default()
            },
        )?;
        let row = |method, loaded, robust| Row {
            file,
            method,
            loaded,
            robust,
            best: f64::INFINITY,
            iterations: 0,
            final_chi2: f64::NAN,
        };
        for method in METHODS {
            let robust: RobustMethod = method.parse().map_err(|e| SlamError::InvalidOption {
                option: "method",
                value: method.to_string(),
                reason: format!("{e}"),
            })?;
            let loaded = Loaded {
                graph: spoiled.graph.clone(),
                warnings: Vec::new(),
                repaired_information: 0,
            };
            rows.push(row(method, loaded, robust));
        }
        rows.push(row("l2, clean", clean, RobustMethod::None));
    }
    Ok(rows)
}

fn main() -> Result<(), SlamError> {
    let repeats: usize = std::env::var("SEXTANT_ROBUST_REPEATS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3)
        .max(1);
    let mut rows = rows()?;
    for _ in 0..repeats {
        for r in rows
            .iter_mut()
            .filter(|r| r.best <= SLOW || r.best.is_infinite())
        {
            let (seconds, iterations, chi2) = solve(&r.loaded, r.file, r.robust)?;
            r.best = r.best.min(seconds);
            r.iterations = iterations;
            r.final_chi2 = chi2;
        }
    }
    println!("| file | method | iterations | final χ² | solve [s] | × clean L2 |");
    println!("|---|---|---:|---:|---:|---:|");
    for r in &rows {
        let clean = rows
            .iter()
            .find(|c| c.file == r.file && c.robust == RobustMethod::None)
            .map_or(f64::NAN, |c| c.best);
        let outliers = if r.robust == RobustMethod::None {
            ""
        } else {
            " + 1000"
        };
        println!(
            "| {}{outliers} | {} | {} | {:.6e} | {:.3} | {:.1} |",
            r.file,
            r.method,
            r.iterations,
            r.final_chi2,
            r.best,
            r.best / clean
        );
    }
    Ok(())
}
