//! Writes the demo pose graph shipped in `data/`: a simulated Manhattan world
//! ([`sextant_slam::synthetic::manhattan`]) with its ground truth.
//!
//! `cargo run --release -p sextant-examples --bin demo_graph -- data/`

use std::path::PathBuf;
use std::process::ExitCode;

use sextant_slam::graph::{PoseGraph, Vertex};
use sextant_slam::io::{Format, write_graph};
use sextant_slam::synthetic::{ManhattanOptions, manhattan};

fn main() -> ExitCode {
    let dir = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "data".into()));
    let (graph, truth) = manhattan(&ManhattanOptions::default());
    let mut gt = PoseGraph::new();
    for (id, x) in truth.iter().enumerate() {
        gt.vertices.insert(id as u64, Vertex::Se2(*x));
    }
    let written = write_graph(&graph, &dir.join("manhattan1000.g2o"), Format::G2o)
        .and_then(|_| write_graph(&gt, &dir.join("manhattan1000_groundtruth.g2o"), Format::G2o));
    match written {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
